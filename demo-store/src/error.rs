//! The error type of pofd-demo-store, and its gRPC status.

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Invalid(String),
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    #[error("storage: {0}")]
    Storage(String),
    /// Stored or received bytes that do not match their content hash: never served or used.
    #[error("{0}")]
    Corrupt(String),
    #[error("{0}")]
    Npz(String),
    #[error("cannot reach the demo store: {0}")]
    Transport(String),
    #[error("{}: {}", .0.code(), .0.message())]
    Status(tonic::Status),
}

impl From<tonic::Status> for Error {
    /// A status the server sent stays one (its code matters to callers); one the connection
    /// made (a TLS alert, nobody listening) says what happened to the connection.
    fn from(status: tonic::Status) -> Error {
        use std::error::Error as _;
        if status.source().is_some() {
            Error::Transport(pofd_proto::remote::describe(&status))
        } else {
            Error::Status(status)
        }
    }
}

impl From<Error> for tonic::Status {
    fn from(e: Error) -> tonic::Status {
        match e {
            Error::Invalid(m) | Error::Npz(m) => tonic::Status::invalid_argument(m),
            Error::NotFound(m) => tonic::Status::not_found(m),
            Error::Conflict(m) => tonic::Status::already_exists(m),
            Error::Corrupt(m) => tonic::Status::data_loss(m),
            Error::Storage(m) | Error::Transport(m) => tonic::Status::internal(m),
            Error::Status(s) => s,
        }
    }
}
