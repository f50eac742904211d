//! The flags that secure a process's gRPC: `--tls DIR` for clients and servers alike,
//! `--mtls` and `--insecure` for servers, and the token files. The rule itself (what may
//! listen beyond loopback) is `pofd_proto::tls::check_exposure`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use pofd_proto::auth::{Auth, Guard};
use pofd_proto::remote::Remote;
use pofd_proto::tls::{ServerTls, TlsDir};

/// A process's TLS directory.
#[derive(clap::Args, Clone, Default)]
pub struct TlsArgs {
    /// TLS directory: ca.crt, and tls.crt + tls.key (a Kubernetes TLS secret's layout;
    /// `pofd certs` makes one). Servers serve TLS with tls.crt; clients trust servers
    /// signed by ca.crt (use https:// URLs) and present tls.crt when there is one.
    #[arg(long, value_name = "DIR", global = true)]
    pub tls: Option<PathBuf>,
}

impl TlsArgs {
    pub fn load(&self) -> anyhow::Result<Option<TlsDir>> {
        Ok(self.tls.as_deref().map(TlsDir::load).transpose()?)
    }

    /// `url` as a client reaches it with this TLS directory and `token`.
    pub fn remote(&self, url: &str, token: Option<String>) -> anyhow::Result<Remote> {
        Ok(Remote::new(url).with_tls(self.load()?).with_token(token))
    }

    /// `--tls DIR` again, for a child process.
    pub fn child_flags(&self) -> Vec<String> {
        match &self.tls {
            Some(dir) => vec!["--tls".into(), dir.display().to_string()],
            None => vec![],
        }
    }
}

/// A server's TLS and its exposure.
#[derive(clap::Args, Clone, Default)]
pub struct ServeTlsArgs {
    #[command(flatten)]
    pub tls: TlsArgs,
    /// Mutual TLS: clients must present a certificate signed by the TLS directory's ca.crt.
    #[arg(long, requires = "tls")]
    pub mtls: bool,
    /// Allow listening beyond loopback without TLS or without a token (traffic and, without
    /// a token, control open to anyone who can reach the address).
    #[arg(long)]
    pub insecure: bool,
}

impl ServeTlsArgs {
    /// The guard of a listener on `addr` (named `flag` in a refusal) whose service checks
    /// `auth`: refused when the address is reachable beyond this host without TLS and a
    /// token, unless --insecure.
    pub fn guard(&self, flag: &str, addr: SocketAddr, auth: Auth) -> anyhow::Result<Guard> {
        let tls = self.tls.load()?.map(|dir| ServerTls {
            dir,
            mutual: self.mtls,
        });
        pofd_proto::tls::check_exposure(
            flag,
            addr,
            tls.is_some(),
            auth.has_token(),
            self.insecure,
        )?;
        Ok(Guard { auth, tls })
    }

    /// These flags again, for a child process that serves.
    pub fn child_flags(&self) -> Vec<String> {
        let mut flags = self.tls.child_flags();
        if self.mtls {
            flags.push("--mtls".into());
        }
        if self.insecure {
            flags.push("--insecure".into());
        }
        flags
    }

    /// The scheme of URLs to this process's servers.
    pub fn scheme(&self) -> &'static str {
        if self.tls.tls.is_some() {
            "https"
        } else {
            "http"
        }
    }
}

/// A bearer token file, read (an empty one is refused), with a warning when users other than
/// its owner may read it: the token is a password.
pub fn token_file(path: &Path) -> anyhow::Result<String> {
    use std::os::unix::fs::PermissionsExt;
    let token = pofd_proto::auth::read_token_file(path)?;
    if let Ok(meta) = std::fs::metadata(path)
        && meta.permissions().mode() & 0o044 != 0
    {
        eprintln!(
            "pofd: warning: token file {} can be read by other users (mode {:o}); chmod 600 it",
            path.display(),
            meta.permissions().mode() & 0o777
        );
    }
    Ok(token)
}

/// An optional token file, read.
pub fn token(path: Option<&Path>) -> anyhow::Result<Option<String>> {
    path.map(token_file).transpose()
}

/// The token at `path`, made there (readable by its owner only) when absent: 32 random
/// bytes from the kernel, in hex.
pub fn ensure_token_file(path: &Path) -> anyhow::Result<()> {
    use std::io::Read;
    if path.exists() {
        token_file(path)?;
        return Ok(());
    }
    let mut bytes = [0u8; 32];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    pofd_core::file::write_private(path, hex.as_bytes())
        .map_err(|e| anyhow::anyhow!("cannot write the run's token {}: {e}", path.display()))
}
