//! The optional bearer token that guards writes (reads stay open).

use tonic::Status;
use tonic::metadata::MetadataMap;

#[derive(Clone, Default)]
pub struct Auth {
    token: Option<String>,
}

impl Auth {
    pub fn new(token: Option<String>) -> Auth {
        Auth { token }
    }

    /// Reads the token from a file (whitespace around it ignored); an empty file is an error.
    pub fn from_file(path: &std::path::Path) -> Result<Auth, crate::Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| crate::Error::Invalid(format!("--token-file {}: {e}", path.display())))?;
        let token = text.trim();
        if token.is_empty() {
            return Err(crate::Error::Invalid(format!(
                "--token-file {} is empty",
                path.display()
            )));
        }
        Ok(Auth::new(Some(token.to_string())))
    }

    /// Passes when no token is configured or the request carries `authorization: Bearer T`.
    pub fn check_write(&self, metadata: &MetadataMap) -> Result<(), Status> {
        let Some(token) = &self.token else {
            return Ok(());
        };
        let given = metadata
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match given {
            Some(t) if constant_time_eq(t.as_bytes(), token.as_bytes()) => Ok(()),
            Some(_) => Err(Status::unauthenticated("wrong bearer token for a write")),
            None => Err(Status::unauthenticated(
                "writes to this store need `authorization: Bearer <token>`",
            )),
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
