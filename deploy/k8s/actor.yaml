# Rollout actors on any node: each steps its envs with the newest weights, streamed from the
# learner over gRPC, and streams chunks back (`kubectl scale deployment pofd-actor
# --replicas=N`). A replica that dies is simply no longer heard from; its replacement
# rejoins with the newest weights.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: pofd-actor
  labels:
    app.kubernetes.io/name: pofd-actor
    app.kubernetes.io/part-of: pofd
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: pofd-actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: pofd-actor
        app.kubernetes.io/part-of: pofd
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: actor
          image: pofd:latest
          # --actor-id auto: a seed from the pod's host name, distinct per replica.
          args: [actor, --run, $(POFD_RUN), --preset, $(POFD_PRESET),
                 --config, /etc/pofd/config/config.toml,
                 --actor-id, auto, --actor-envs, $(POFD_ACTOR_ENVS),
                 --transport, grpc, --learner, "https://pofd-learner:50052",
                 --token-file, /etc/pofd/token/token, --tls, /etc/pofd/tls]
          env:
            - name: POFD_RUN
              valueFrom:
                configMapKeyRef: {name: pofd-config, key: run}
            - name: POFD_PRESET
              valueFrom:
                configMapKeyRef: {name: pofd-config, key: preset}
            - name: POFD_ACTOR_ENVS
              valueFrom:
                configMapKeyRef: {name: pofd-config, key: actor-envs}
          # One core steps the envs; an actor uses about 21 MiB.
          resources:
            requests:
              cpu: "1"
              memory: 64Mi
            limits:
              memory: 256Mi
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
