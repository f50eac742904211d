# The demo store: demonstrations and checkpoints on a persistent volume, one replica (its
# files are the single source of truth; writes are atomic renames on that volume).
apiVersion: v1
kind: Service
metadata:
  name: pofd-demo-store
  labels:
    app.kubernetes.io/name: pofd-demo-store
    app.kubernetes.io/part-of: pofd
spec:
  selector:
    app.kubernetes.io/name: pofd-demo-store
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: pofd-demo-store
  labels:
    app.kubernetes.io/name: pofd-demo-store
    app.kubernetes.io/part-of: pofd
spec:
  serviceName: pofd-demo-store
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: pofd-demo-store
  template:
    metadata:
      labels:
        app.kubernetes.io/name: pofd-demo-store
        app.kubernetes.io/part-of: pofd
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: demo-store
          image: pofd:latest
          args: [demo-store, --listen, "0.0.0.0:50051", --data, /data,
                 --token-file, /etc/pofd/token/token, --tls, /etc/pofd/tls, --mtls]
          ports:
            - name: grpc
              containerPort: 50051
          # Kubernetes' own gRPC probe speaks no TLS: `pofd health` does, with the pod's
          # certificate.
          readinessProbe:
            exec:
              command: [pofd, health, "https://127.0.0.1:50051", --tls, /etc/pofd/tls]
            periodSeconds: 2
            timeoutSeconds: 5
          livenessProbe:
            exec:
              command: [pofd, health, "https://127.0.0.1:50051", --tls, /etc/pofd/tls]
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              memory: 512Mi
          volumeMounts:
            - name: data
              mountPath: /data
            - name: token
              mountPath: /etc/pofd/token
              readOnly: true
            - name: tls
              mountPath: /etc/pofd/tls
              readOnly: true
      volumes:
        - name: tls
          secret:
            secretName: pofd-tls
            defaultMode: 0400
        - name: token
          secret:
            secretName: pofd-token
            # Readable by the container's user only: the token is a password.
            defaultMode: 0400
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests:
            storage: 1Gi
