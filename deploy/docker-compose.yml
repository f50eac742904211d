# pofd as separate containers on one host: `docker compose up` from deploy/ trains the
# default preset; `docker compose up --scale actor=N` runs N actor replicas. Variables are
# in .env. Learner and actors share one IPC namespace (the learner's), iceoryx2's root
# directory (a volume) and one UID, so they talk over shared memory as `pofd up` does.
#
# Secure by default: the `secrets` service makes a development CA, one certificate for the
# services and a bearer token (kept across restarts, in volumes); the store and the learner
# serve TLS, writes and gRPC actors need the token, and the learner's port is published on
# 127.0.0.1 only. From the host:
#   mkdir -p ca && docker compose cp learner:/secrets/tls/ca.crt ca/ca.crt
#   pofd policy --learner https://127.0.0.1:50052 --tls ./ca info
name: pofd

services:
  secrets:
    image: ${POFD_IMAGE:-pofd:latest}
    entrypoint: ["/bin/sh", "-ec"]
    command:
      - >-
        pofd certs --out /secrets/tls --ca /ca --name pofd-compose
        --host demo-store --host learner &&
        pofd token /secrets/token
    volumes:
      - ca:/ca
      - secrets:/secrets

  demo-store:
    image: ${POFD_IMAGE:-pofd:latest}
    command: ["demo-store", "--listen", "0.0.0.0:50051", "--data", "/data",
              "--tls", "/secrets/tls", "--token-file", "/secrets/token"]
    volumes:
      - store-data:/data
      - secrets:/secrets:ro
    depends_on:
      secrets:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "pofd", "health", "https://127.0.0.1:50051", "--tls", "/secrets/tls"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  learner:
    image: ${POFD_IMAGE:-pofd:latest}
    command:
      - learner
      - --run
      - ${POFD_RUN:-compose}
      - --preset
      - ${POFD_PRESET:-cartpole-sparse}
      - --store
      - https://demo-store:50051
      - --store-token-file
      - /secrets/token
      - --actor-token-file
      - /secrets/token
      - --tls
      - /secrets/tls
      - --listen
      - 0.0.0.0:50052
      - --out
      - /home/pofd/run
    ipc: shareable
    # The chunk and weights services live in this namespace's /dev/shm.
    shm_size: 1gb
    volumes:
      - iceoryx2:/tmp/iceoryx2
      - run-data:/home/pofd/run
      - secrets:/secrets:ro
    ports:
      # This host only; publish on another address deliberately (the service is TLS and
      # actors need the token, but the PolicyService answers anyone who trusts the CA).
      - 127.0.0.1:${POFD_POLICY_PORT:-50052}:50052
    depends_on:
      demo-store:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "pofd", "health", "https://127.0.0.1:50052", "--tls", "/secrets/tls"]
      interval: 2s
      timeout: 5s
      retries: 30
    # A finished run exits 0 and stays down; a crash restarts and resumes from the store.
    restart: on-failure

  actor:
    image: ${POFD_IMAGE:-pofd:latest}
    command:
      - actor
      - --run
      - ${POFD_RUN:-compose}
      - --preset
      - ${POFD_PRESET:-cartpole-sparse}
      - --actor-id
      - auto
      - --actor-envs
      - ${POFD_ACTOR_ENVS:-4}
    ipc: service:learner
    volumes:
      - iceoryx2:/tmp/iceoryx2
    depends_on:
      learner:
        condition: service_healthy
    restart: unless-stopped

volumes:
  ca:
  secrets:
  store-data:
  run-data:
  iceoryx2:
