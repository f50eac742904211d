# The learner: one per run (Recreate, never two at once: they would publish competing
# versions). It fetches the demonstration, checkpoints to the demo store every 10 iterations
# and resumes from the newest after a restart; it serves the PolicyService and, for actors on
# other nodes, the ActorService (chunks in, weights out) on one port.
apiVersion: v1
kind: Service
metadata:
  name: pofd-learner
  labels:
    app.kubernetes.io/name: pofd-learner
    app.kubernetes.io/part-of: pofd
spec:
  selector:
    app.kubernetes.io/name: pofd-learner
  ports:
    - name: grpc
      port: 50052
      targetPort: grpc
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: pofd-learner
  labels:
    app.kubernetes.io/name: pofd-learner
    app.kubernetes.io/part-of: pofd
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: pofd-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: pofd-learner
        app.kubernetes.io/part-of: pofd
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: learner
          image: pofd:latest
          args: [learner, --run, $(POFD_RUN), --preset, $(POFD_PRESET),
                 --config, /etc/pofd/config/config.toml,
                 --store, "https://pofd-demo-store:50051",
                 --store-token-file, /etc/pofd/token/token,
                 --actor-token-file, /etc/pofd/token/token,
                 --tls, /etc/pofd/tls, --mtls,
                 --listen, "0.0.0.0:50052", --out, /home/pofd/run]
          env:
            - name: POFD_RUN
              valueFrom:
                configMapKeyRef: {name: pofd-config, key: run}
            - name: POFD_PRESET
              valueFrom:
                configMapKeyRef: {name: pofd-config, key: preset}
          ports:
            - name: grpc
              containerPort: 50052
          # Kubernetes' own gRPC probe speaks no TLS: `pofd health` does, with the pod's
          # certificate.
          readinessProbe:
            exec:
              command: [pofd, health, "https://127.0.0.1:50052", --tls, /etc/pofd/tls]
            periodSeconds: 2
            timeoutSeconds: 5
          livenessProbe:
            exec:
              command: [pofd, health, "https://127.0.0.1:50052", --tls, /etc/pofd/tls]
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          # The PPO and discriminator updates run on one core.
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: config
              mountPath: /etc/pofd/config
              readOnly: true
            - name: token
              mountPath: /etc/pofd/token
              readOnly: true
            - name: tls
              mountPath: /etc/pofd/tls
              readOnly: true
            - name: run
              mountPath: /home/pofd/run
            # iceoryx2's services live in /dev/shm, which is 64 MiB in a pod by default.
            - name: shm
              mountPath: /dev/shm
      volumes:
        - name: tls
          secret:
            secretName: pofd-tls
            defaultMode: 0400
        - name: config
          configMap:
            name: pofd-config
            items:
              - {key: config.toml, path: config.toml}
        - name: token
          secret:
            secretName: pofd-token
            # Readable by the container's user only: the token is a password.
            defaultMode: 0400
        # Metrics and local checkpoints; the durable ones are in the demo store.
        - name: run
          emptyDir: {}
        - name: shm
          emptyDir:
            medium: Memory
            sizeLimit: 1Gi
