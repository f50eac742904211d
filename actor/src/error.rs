//! The error type of pofd-actor.

/// Everything that can go wrong while building or running environments.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] pofd_core::Error),
    #[error(
        "libmujoco reports version {found}, pofd needs {expected} (PyPI's mujoco 2.2.2 wheel or Debian's libmujoco-dev 2.2.2, scripts/setup.sh)"
    )]
    MujocoVersion { found: i32, expected: i32 },
    #[error("cannot load MuJoCo model {name}: {message}")]
    ModelLoad { name: String, message: String },
    #[error("MuJoCo could not allocate simulation data")]
    DataAlloc,
    #[error("the model has no {kind} named `{name}`")]
    MissingName { kind: String, name: String },
    #[error("{env}: the model does not match the env: {what}")]
    ModelMismatch { env: &'static str, what: String },
    #[error("a vectorised env needs at least one env")]
    NoEnvs,
    #[error(
        "the policy's critic reads {critic} entries of the sparse reward's state, the envs \
         report {envs} (policy.critic_reward_state needs a sparse reward with a state: \
         progress, survival or reach)"
    )]
    RewardStateMismatch { critic: usize, envs: usize },
    #[error(transparent)]
    Transport(#[from] pofd_core::link::LinkError),
    /// An evaluation or recording asked for something it cannot do, said as its flag.
    #[error("{0}")]
    Options(String),
}
