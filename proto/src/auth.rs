//! The optional bearer token of pofd's gRPC services: the demo store guards its writes with
//! it (and its reads, if told), the learner its actor service and, if told, its
//! PolicyService. Clients attach it to every request with [`Bearer`].

use crate::Error;
use tonic::Status;
use tonic::metadata::MetadataMap;

#[derive(Clone, Default)]
pub struct Auth {
    token: Option<String>,
    guard_reads: bool,
}

/// Reads a token file (whitespace around the token ignored); an empty file is an error.
pub fn read_token_file(path: &std::path::Path) -> Result<String, Error> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Token(format!("--token-file {}: {e}", path.display())))?;
    let token = text.trim();
    if token.is_empty() {
        return Err(Error::Token(format!(
            "--token-file {} is empty",
            path.display()
        )));
    }
    Ok(token.to_string())
}

impl Auth {
    pub fn new(token: Option<String>) -> Auth {
        Auth {
            token,
            guard_reads: false,
        }
    }

    /// Passes when no token is configured or the request carries `authorization: Bearer T`;
    /// `what` names the guarded thing in the refusal ("a write", "an actor").
    pub fn check(&self, metadata: &MetadataMap, what: &str) -> Result<(), Status> {
        let Some(token) = &self.token else {
            return Ok(());
        };
        let given = metadata
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match given {
            Some(t) if constant_time_eq(t.as_bytes(), token.as_bytes()) => Ok(()),
            Some(_) => Err(Status::unauthenticated(format!(
                "wrong bearer token for {what}"
            ))),
            None => Err(Status::unauthenticated(format!(
                "{what} needs `authorization: Bearer <token>`"
            ))),
        }
    }

    /// The demo store's check of a write.
    pub fn check_write(&self, metadata: &MetadataMap) -> Result<(), Status> {
        self.check(metadata, "a write to this store")
    }

    /// The demo store's check of a read: open unless the store guards its reads too.
    pub fn check_read(&self, metadata: &MetadataMap) -> Result<(), Status> {
        if self.guard_reads {
            self.check(metadata, "a read of this store")
        } else {
            Ok(())
        }
    }

    /// Reads need the token too (with a token configured).
    pub fn guarding_reads(self, guard_reads: bool) -> Auth {
        Auth {
            guard_reads,
            ..self
        }
    }

    /// Whether a token is configured.
    pub fn has_token(&self) -> bool {
        self.token.is_some()
    }
}

/// What guards a listener: the token check of its service, and TLS when it has any.
#[derive(Clone, Default)]
pub struct Guard {
    pub auth: Auth,
    pub tls: Option<crate::tls::ServerTls>,
}

impl From<Auth> for Guard {
    /// A plaintext listener checking `auth`.
    fn from(auth: Auth) -> Guard {
        Guard { auth, tls: None }
    }
}

/// A client's bearer token, attached to every request of its channel (gRPC's call
/// credentials), reads and writes alike.
#[derive(Clone, Default)]
pub struct Bearer {
    value: Option<tonic::metadata::AsciiMetadataValue>,
}

impl Bearer {
    pub fn new(token: Option<&str>) -> Result<Bearer, Error> {
        let mut probe = tonic::Request::new(());
        bearer(&mut probe, token)?;
        Ok(Bearer {
            value: probe.metadata().get("authorization").cloned(),
        })
    }
}

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, Status> {
        if let Some(v) = &self.value {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// Attaches `authorization: Bearer <token>` to a request.
pub fn bearer<T>(req: &mut tonic::Request<T>, token: Option<&str>) -> Result<(), Error> {
    if let Some(t) = token {
        let value = format!("Bearer {t}").parse().map_err(|_| {
            Error::Token("the token holds characters not allowed in a header".into())
        })?;
        req.metadata_mut().insert("authorization", value);
    }
    Ok(())
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
