# The bearer token: the demo store refuses writes without it, and the learner refuses gRPC
# actors without it. The value here is a placeholder: create the real one instead of applying
# this file,
#   pofd token token && kubectl create secret generic pofd-token --from-file=token=token
apiVersion: v1
kind: Secret
metadata:
  name: pofd-token
  labels:
    app.kubernetes.io/part-of: pofd
type: Opaque
stringData:
  token: replace-me-with-a-long-random-string
---
# The TLS material every pofd pod mounts at /etc/pofd/tls, in cert-manager's layout (ca.crt,
# tls.crt, tls.key): the store and the learner serve TLS with it and require client
# certificates signed by ca.crt (mutual TLS); actors and probes present it. The values here are
# placeholders: make a development CA and certificate and create the secret from them,
#   pofd certs --out tls --host pofd-demo-store --host pofd-learner
#   kubectl create secret generic pofd-tls \
#     --from-file=ca.crt=tls/ca.crt --from-file=tls.crt=tls/tls.crt --from-file=tls.key=tls/tls.key
# (keep tls/ca/ca.key out of the cluster), or let cert-manager issue one per service.
apiVersion: v1
kind: Secret
metadata:
  name: pofd-tls
  labels:
    app.kubernetes.io/part-of: pofd
type: kubernetes.io/tls
stringData:
  ca.crt: replace-me-with-the-ca-certificate
  tls.crt: replace-me-with-the-certificate
  tls.key: replace-me-with-the-private-key
