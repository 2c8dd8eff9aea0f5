# The coordinator: one replica (the job store is a SQLite file on its volume), a
# PersistentVolumeClaim for the data dir, and a Service with the HTTP API (dashboard,
# /metrics) and the gRPC port workers dial.
apiVersion: v1
kind: Service
metadata:
  name: hemifarm-coordinator
  labels:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: coordinator
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "8080"
    prometheus.io/path: /metrics
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: coordinator
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
---
# The StatefulSet's governing Service (stable pod DNS: hemifarm-coordinator-0.hemifarm-coordinator-pods).
apiVersion: v1
kind: Service
metadata:
  name: hemifarm-coordinator-pods
  labels:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: coordinator
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: coordinator
  ports:
    - name: http
      port: 8080
      targetPort: http
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: hemifarm-coordinator
  labels:
    app.kubernetes.io/name: hemifarm
    app.kubernetes.io/component: coordinator
spec:
  serviceName: hemifarm-coordinator-pods
  # Exactly one: two coordinators on one store would hand out the same tiles.
  replicas: 1
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: hemifarm
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hemifarm
        app.kubernetes.io/component: coordinator
    spec:
      # SIGTERM lets queued store writes land (serve waits up to 5 s for them).
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: coordinator
          image: hemifarm:latest
          imagePullPolicy: IfNotPresent
          args:
            - hemifarm
            - serve
            - --listen=0.0.0.0:8080
            - --grpc-listen=0.0.0.0:50051
            - --data-dir=/var/lib/hemifarm
            - --local-workers=0
            - --log-format=json
          env:
            - name: HEMIFARM_TOKEN
              valueFrom:
                secretKeyRef:
                  name: hemifarm-token
                  key: token
            - name: RUST_LOG
              value: info
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
          # /healthz answers without the token. Startup covers opening a large store (every
          # unfinished job is loaded and resumed before the listeners open).
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 150
          readinessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 6
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/hemifarm
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: hemifarm
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
