# The farm's shared token: the coordinator requires it on every API call but /healthz, and
# workers present it on their gRPC stream. Replace the value before applying, or create the
# Secret directly and skip this file:
#   kubectl create secret generic hemifarm-token --from-literal=token="$(openssl rand -hex 24)"
apiVersion: v1
kind: Secret
metadata:
  name: hemifarm-token
  labels:
    app.kubernetes.io/name: hemifarm
type: Opaque
stringData:
  token: REPLACE-ME-with-openssl-rand-hex-24
