# pofd as separate containers on one host: `docker compose up` from deploy/ trains the
# default preset; `docker compose up --scale actor=N` runs N actor replicas. Variables are
# in .env. Learner and actors share one IPC namespace (the learner's), iceoryx2's root
# directory (a volume) and one UID, so they talk over shared memory as `pofd up` does.
name: pofd

services:
  demo-store:
    image: ${POFD_IMAGE:-pofd:latest}
    command: ["demo-store", "--listen", "0.0.0.0:50051", "--data", "/data"]
    volumes:
      - store-data:/data
    healthcheck:
      test: ["CMD", "pofd", "health", "http://127.0.0.1:50051"]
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
      - http://demo-store:50051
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
    ports:
      - ${POFD_POLICY_PORT:-50052}:50052
    depends_on:
      demo-store:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "pofd", "health", "http://127.0.0.1:50052"]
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
  store-data:
  run-data:
  iceoryx2:
