# Render workers: a Deployment (stateless: a killed worker's tiles are requeued by the
# coordinator at once, its scene cache is refilled from GetScene) scaled by an HPA.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hemifarm-worker
  labels:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: hemifarm
      app.kubernetes.io/component: worker
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 25%
      maxUnavailable: 25%
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hemifarm
        app.kubernetes.io/component: worker
    spec:
      terminationGracePeriodSeconds: 5
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: hemifarm:latest
          imagePullPolicy: IfNotPresent
          args:
            - hemifarm-worker
            - --coordinator=http://hemifarm-coordinator:50051
            - --health-listen=0.0.0.0:8081
            - --log-format=json
          env:
            - name: HEMIFARM_TOKEN
              valueFrom:
                secretKeyRef:
                  name: hemifarm-token
                  key: token
            # One tile slot per requested core; keep in step with resources.requests.cpu.
            - name: HEMIFARM_SLOTS
              value: "2"
            - name: RUST_LOG
              value: info
          ports:
            - name: health
              containerPort: 8081
              protocol: TCP
          # /readyz: the coordinator's gRPC port is reachable from this pod; /healthz: the
          # worker's runtime answers at all.
          readinessProbe:
            httpGet:
              path: /readyz
              port: health
            periodSeconds: 10
            timeoutSeconds: 3
          livenessProbe:
            httpGet:
              path: /healthz
              port: health
            initialDelaySeconds: 5
            periodSeconds: 20
            timeoutSeconds: 3
            failureThreshold: 3
          resources:
            # The HPA scales on CPU utilisation, which needs a request.
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
---
# Busy workers run at ~100% CPU per slot and idle ones near 0, so CPU utilisation is a fair
# proxy for "tiles are waiting". docs/deploy.md shows scaling on hemifarm_queue_depth_tiles
# instead, through a custom-metrics adapter.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: hemifarm-worker
  labels:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: hemifarm-worker
  minReplicas: 1
  maxReplicas: 32
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - type: Percent
          value: 100
          periodSeconds: 30
    scaleDown:
      # A frame's last tiles leave most workers idle for a moment; don't drop them at once.
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
