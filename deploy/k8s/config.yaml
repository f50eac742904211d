# What the run trains. Every pofd process reads the same values: the run id scopes its
# checkpoints in the demo store, and learner and actors must agree on preset and config.
apiVersion: v1
kind: ConfigMap
metadata:
  name: pofd-config
  labels:
    app.kubernetes.io/part-of: pofd
data:
  # The run id (checkpoints in the demo store; a restarted learner resumes from the newest).
  run: k8s
  # An embedded preset (`pofd presets` lists them).
  preset: cartpole-sparse
  # Envs each actor replica steps (the learner's batch is the preset's).
  actor-envs: "4"
  # Applied after the preset (same keys as the preset files in learner/presets/).
  config.toml: |
    # steps = 150_000
