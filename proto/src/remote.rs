//! A service as its clients see it: where it is, the TLS directory an `https://` URL needs,
//! and the bearer token every request carries. Every pofd client connects through one.

use std::time::Duration;

use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::Error;
use crate::auth::Bearer;
use crate::tls::TlsDir;

/// A channel whose requests carry the remote's token.
pub type AuthedChannel = InterceptedService<Channel, Bearer>;

#[derive(Clone)]
pub struct Remote {
    pub url: String,
    pub tls: Option<TlsDir>,
    pub token: Option<String>,
}

impl Remote {
    /// A plaintext remote without a token (add them with the `with_` methods).
    pub fn new(url: impl Into<String>) -> Remote {
        Remote {
            url: url.into(),
            tls: None,
            token: None,
        }
    }

    pub fn with_tls(self, tls: Option<TlsDir>) -> Remote {
        Remote { tls, ..self }
    }

    pub fn with_token(self, token: Option<String>) -> Remote {
        Remote { token, ..self }
    }

    /// The endpoint (TLS as the URL's scheme says), not yet connected.
    pub fn endpoint(&self) -> Result<tonic::transport::Endpoint, Error> {
        Ok(crate::tls::endpoint(&self.url, self.tls.as_ref())?
            .tcp_nodelay(true)
            .connect_timeout(Duration::from_secs(2)))
    }

    /// The token as call credentials.
    pub fn bearer(&self) -> Result<Bearer, Error> {
        Bearer::new(self.token.as_deref())
    }

    /// Connects now: a server that is not there (or refuses the handshake) is an error here.
    pub async fn connect(&self) -> Result<AuthedChannel, Error> {
        let channel = self
            .endpoint()?
            .connect()
            .await
            .map_err(|e| Error::Tls(format!("cannot reach {}: {}", self.url, chain(&e))))?;
        Ok(InterceptedService::new(channel, self.bearer()?))
    }

    /// Connects on first use (needs a tokio runtime entered).
    pub fn connect_lazy(&self) -> Result<AuthedChannel, Error> {
        Ok(InterceptedService::new(
            self.endpoint()?.connect_lazy(),
            self.bearer()?,
        ))
    }
}

/// An error with its sources, which is where a TLS failure says what it was.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let s_text = s.to_string();
        if !text.contains(&s_text) {
            text.push_str(": ");
            text.push_str(&s_text);
        }
        source = s.source();
    }
    text
}

/// Whether a call failed in the TLS handshake (a certificate one side would not accept, or
/// TLS against plaintext): retrying cannot help, so clients that retry give up on it.
pub fn refused_by_tls(e: &dyn std::error::Error) -> bool {
    let text = chain(e).to_lowercase();
    ["certificate", "handshake", "corrupt message", "alert"]
        .iter()
        .any(|w| text.contains(w))
}

/// A failed call as a user reads it: the server's code and message, or, for a call that
/// never reached the server's handler (a TLS alert, a refused connection), what the
/// connection said.
pub fn describe(status: &tonic::Status) -> String {
    use std::error::Error as _;
    match status.source() {
        Some(source) => chain(source),
        None => format!("{}: {}", status.code(), status.message()),
    }
}
