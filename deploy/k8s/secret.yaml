# The bearer token: the demo store refuses writes without it, and the learner refuses gRPC
# actors without it. The value here is a placeholder: create the real one instead of applying
# this file,
#   kubectl create secret generic pofd-token --from-literal=token="$(openssl rand -hex 32)"
apiVersion: v1
kind: Secret
metadata:
  name: pofd-token
  labels:
    app.kubernetes.io/part-of: pofd
type: Opaque
stringData:
  token: replace-me-with-a-long-random-string
