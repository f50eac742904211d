//! The optional bearer token of pofd's gRPC services: the demo store guards its writes with
//! it, the learner its actor service. Clients attach it with [`bearer`].

use tonic::Status;
use tonic::metadata::MetadataMap;

#[derive(Clone, Default)]
pub struct Auth {
    token: Option<String>,
}

/// A token file that cannot be used.
#[derive(Debug)]
pub struct TokenFileError(pub String);

impl std::fmt::Display for TokenFileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TokenFileError {}

/// Reads a token file (whitespace around the token ignored); an empty file is an error.
pub fn read_token_file(path: &std::path::Path) -> Result<String, TokenFileError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| TokenFileError(format!("--token-file {}: {e}", path.display())))?;
    let token = text.trim();
    if token.is_empty() {
        return Err(TokenFileError(format!(
            "--token-file {} is empty",
            path.display()
        )));
    }
    Ok(token.to_string())
}

impl Auth {
    pub fn new(token: Option<String>) -> Auth {
        Auth { token }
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

    /// The demo store's check: writes carry the token, reads stay open.
    pub fn check_write(&self, metadata: &MetadataMap) -> Result<(), Status> {
        self.check(metadata, "a write to this store")
    }
}

/// Attaches `authorization: Bearer <token>` to a request.
pub fn bearer<T>(req: &mut tonic::Request<T>, token: Option<&str>) -> Result<(), TokenFileError> {
    if let Some(t) = token {
        let value = format!("Bearer {t}").parse().map_err(|_| {
            TokenFileError("the token holds characters not allowed in a header".into())
        })?;
        req.metadata_mut().insert("authorization", value);
    }
    Ok(())
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
