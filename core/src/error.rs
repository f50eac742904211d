//! The error type of pofd-core.

/// Everything that can go wrong with the types of this crate.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum Error {
    #[error("unknown environment id `{id}`; valid ids: {valid}")]
    UnknownEnv { id: String, valid: String },
    #[error("{env}: action has {got} entries, the action space {space} needs {expected}")]
    ActionLength {
        env: &'static str,
        space: String,
        expected: usize,
        got: usize,
    },
    #[error("{env}: action entry {index} is {value}, not a finite number")]
    NonFiniteAction {
        env: &'static str,
        index: usize,
        value: f64,
    },
    #[error("{env}: discrete action {value} is not a whole number in 0..{n}")]
    DiscreteAction {
        env: &'static str,
        value: f64,
        n: usize,
    },
    #[error("{env}: {what} has {got} entries, expected {expected}")]
    StateShape {
        env: &'static str,
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{env}: {what} holds a non-finite value")]
    NonFiniteState {
        env: &'static str,
        what: &'static str,
    },
    #[error("{env}: a {got} state was given, this environment needs a {expected} state")]
    StateKind {
        env: &'static str,
        expected: &'static str,
        got: &'static str,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("malformed sparse reward spec `{spec}`: {reason}; valid forms: {forms}", forms = crate::sparse::SPEC_FORMS)]
    SparseSpec { spec: String, reason: String },
    #[error("sparse reward `{spec}` does not apply to {env}: {reason}")]
    SparseNotApplicable {
        spec: String,
        env: &'static str,
        reason: String,
    },
    #[error("bad demonstration: {0}")]
    Demo(String),
    #[error("bad chunk: {0}")]
    Chunk(String),
    #[error("optimizer state: {0}")]
    Optimizer(String),
    #[error("bad policy weights: {0}")]
    Weights(String),
    #[error("{env}: observation buffer has {got} entries, expected {expected}")]
    ObsBuffer {
        env: &'static str,
        expected: usize,
        got: usize,
    },
}
