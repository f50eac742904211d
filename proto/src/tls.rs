//! TLS for pofd's gRPC services (rustls, through tonic), the rule for who may be reached
//! without it, and development certificates.
//!
//! A process's TLS material is one directory in the layout of a Kubernetes TLS secret as
//! cert-manager writes it, so a mounted secret is used as it is:
//! - `ca.crt`: the CA its peers' certificates are checked against;
//! - `tls.crt`, `tls.key`: its own certificate (chain) and private key.
//!
//! A server needs all three. A client needs `ca.crt`, and presents `tls.crt` when the
//! directory has one (a server started with mutual TLS refuses clients that do not).
//! [`issue`] makes such a directory from a CA it makes or reuses (`pofd certs`).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig};

use crate::Error;

/// The CA certificate of a TLS directory.
pub const CA_CERT: &str = "ca.crt";
/// The certificate of a TLS directory's own identity.
pub const CERT: &str = "tls.crt";
/// The private key of a TLS directory's own identity.
pub const KEY: &str = "tls.key";
/// The CA's private key, kept beside its certificate in the CA directory only.
pub const CA_KEY: &str = "ca.key";

/// A loaded TLS directory.
#[derive(Clone)]
pub struct TlsDir {
    dir: PathBuf,
    ca: Certificate,
    identity: Option<Identity>,
}

impl TlsDir {
    /// Reads `dir`; each file must be PEM of the right kind, and a certificate comes with its
    /// key.
    pub fn load(dir: &Path) -> Result<TlsDir, Error> {
        let ca = Certificate::from_pem(read_pem(dir, CA_CERT, "CERTIFICATE")?);
        let (has_cert, has_key) = (dir.join(CERT).exists(), dir.join(KEY).exists());
        let identity = match (has_cert, has_key) {
            (true, true) => Some(Identity::from_pem(
                read_pem(dir, CERT, "CERTIFICATE")?,
                read_pem(dir, KEY, "PRIVATE KEY")?,
            )),
            (false, false) => None,
            _ => {
                return Err(Error::Tls(format!(
                    "--tls {}: {CERT} and {KEY} come together (one of them is missing)",
                    dir.display()
                )));
            }
        };
        Ok(TlsDir {
            dir: dir.to_path_buf(),
            ca,
            identity,
        })
    }

    /// The server's configuration; with `mutual`, clients must present a certificate signed
    /// by this directory's CA.
    pub fn server(&self, mutual: bool) -> Result<ServerTlsConfig, Error> {
        let identity = self.identity.clone().ok_or_else(|| {
            Error::Tls(format!(
                "--tls {}: a server needs {CERT} and {KEY} there",
                self.dir.display()
            ))
        })?;
        let config = ServerTlsConfig::new().identity(identity);
        Ok(if mutual {
            config.client_ca_root(self.ca.clone())
        } else {
            config
        })
    }

    /// The client's configuration: trust this directory's CA, present its certificate if
    /// it has one.
    pub fn client(&self) -> ClientTlsConfig {
        let config = ClientTlsConfig::new().ca_certificate(self.ca.clone());
        match &self.identity {
            Some(id) => config.identity(id.clone()),
            None => config,
        }
    }
}

fn read_pem(dir: &Path, name: &str, label: &str) -> Result<Vec<u8>, Error> {
    let path = dir.join(name);
    let bytes = std::fs::read(&path)
        .map_err(|e| Error::Tls(format!("--tls {}: cannot read {name}: {e}", dir.display())))?;
    let text = String::from_utf8_lossy(&bytes);
    if !text.contains("-----BEGIN ") || !text.contains(&format!("{label}-----")) {
        return Err(Error::Tls(format!(
            "{} is not a PEM {}",
            path.display(),
            label.to_lowercase()
        )));
    }
    Ok(bytes)
}

/// A server's TLS: its directory, and whether clients must present certificates.
#[derive(Clone)]
pub struct ServerTls {
    pub dir: TlsDir,
    pub mutual: bool,
}

/// A `tonic` server builder, with TLS when `tls` is given.
pub fn server(tls: Option<&ServerTls>) -> Result<tonic::transport::Server, Error> {
    let builder = tonic::transport::Server::builder();
    match tls {
        None => Ok(builder),
        Some(t) => builder
            .tls_config(t.dir.server(t.mutual)?)
            .map_err(|e| Error::Tls(format!("--tls {}: {e}", t.dir.dir.display()))),
    }
}

/// A client endpoint for `url`. An `https://` URL needs a TLS directory (its CA), and one
/// is only used with `https://`: tonic would quietly speak plaintext to an `http://` URL.
pub fn endpoint(url: &str, tls: Option<&TlsDir>) -> Result<Endpoint, Error> {
    let endpoint = Endpoint::from_shared(url.to_string())
        .map_err(|e| Error::Tls(format!("{url} is not a URL: {e}")))?;
    match (url.starts_with("https://"), tls) {
        (false, None) => Ok(endpoint),
        (true, Some(dir)) => endpoint
            .tls_config(dir.client())
            .map_err(|e| Error::Tls(format!("{url}: {e}"))),
        (true, None) => Err(Error::Tls(format!(
            "{url} is https: give --tls DIR, whose {CA_CERT} signed the server's certificate"
        ))),
        (false, Some(dir)) => Err(Error::Tls(format!(
            "{url} is plaintext but --tls {} was given: use https://",
            dir.dir.display()
        ))),
    }
}

/// The rule for listeners: one that can be reached beyond this host (any address but
/// loopback) needs TLS and a token, unless the user said `--insecure`. `flag` names the
/// listen flag in the refusal.
pub fn check_exposure(
    flag: &str,
    addr: SocketAddr,
    tls: bool,
    token: bool,
    insecure: bool,
) -> Result<(), Error> {
    if addr.ip().is_loopback() || insecure || (tls && token) {
        return Ok(());
    }
    let missing = match (tls, token) {
        (false, false) => "TLS (--tls DIR) and a token",
        (false, true) => "TLS (--tls DIR)",
        _ => "a token",
    };
    Err(Error::Exposed(format!(
        "{flag} {addr} can be reached beyond this host, and it lacks {missing}: add them, \
         or say --insecure to serve it in the clear"
    )))
}

/// What [`issue`] makes.
pub struct Issue<'a> {
    /// The CA directory (`ca.crt`, `ca.key`); a new CA is made there when it has none.
    pub ca_dir: &'a Path,
    /// The directory of the new identity: `ca.crt`, `tls.crt`, `tls.key`.
    pub out: &'a Path,
    /// The identity's common name.
    pub name: &'a str,
    /// DNS names and IP addresses the certificate is valid for, beside localhost,
    /// 127.0.0.1 and ::1.
    pub hosts: &'a [String],
    /// Days the certificate is valid.
    pub days: u32,
}

/// What [`issue`] did.
pub struct Issued {
    /// Whether the CA was made now (else an existing one signed).
    pub new_ca: bool,
    /// The names the certificate covers.
    pub hosts: Vec<String>,
}

fn failed(what: impl std::fmt::Display) -> impl FnOnce(rcgen::Error) -> Error {
    move |e| Error::Tls(format!("{what}: {e}"))
}

/// Issues a certificate for both server and client use (a process is often both), signed
/// by the CA in `ca_dir`, made there first if absent. Keys are written readable by their
/// owner only.
pub fn issue(req: &Issue) -> Result<Issued, Error> {
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
        KeyPair, KeyUsagePurpose,
    };
    let io = |path: &Path| {
        let shown = path.display().to_string();
        move |e: std::io::Error| Error::Tls(format!("{shown}: {e}"))
    };
    let now = time::OffsetDateTime::now_utc();
    let (ca_cert, ca_key) = (req.ca_dir.join(CA_CERT), req.ca_dir.join(CA_KEY));
    let new_ca = !ca_key.exists();
    if new_ca {
        std::fs::create_dir_all(req.ca_dir).map_err(io(req.ca_dir))?;
        let mut params = CertificateParams::default();
        params
            .distinguished_name
            .push(DnType::CommonName, "pofd development CA");
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        params.not_before = now - time::Duration::hours(1);
        params.not_after = now + time::Duration::days(3650);
        let key = KeyPair::generate().map_err(failed("the CA's key"))?;
        let cert = params.self_signed(&key).map_err(failed("the CA"))?;
        pofd_core::file::write_private(&ca_key, key.serialize_pem().as_bytes())
            .map_err(io(&ca_key))?;
        pofd_core::file::write_atomically(&ca_cert, cert.pem().as_bytes()).map_err(io(&ca_cert))?;
    }
    let ca_pem = std::fs::read_to_string(&ca_cert).map_err(io(&ca_cert))?;
    let ca_key_pem = std::fs::read_to_string(&ca_key).map_err(io(&ca_key))?;
    let signer = KeyPair::from_pem(&ca_key_pem).map_err(failed(ca_key.display()))?;
    let issuer = Issuer::from_ca_cert_pem(&ca_pem, signer).map_err(failed(ca_cert.display()))?;

    let mut hosts: Vec<String> = ["localhost", "127.0.0.1", "::1"]
        .iter()
        .map(|h| h.to_string())
        .collect();
    for h in req.hosts {
        if !hosts.contains(h) {
            hosts.push(h.clone());
        }
    }
    let mut params = CertificateParams::new(hosts.clone()).map_err(failed("--host"))?;
    params.distinguished_name.push(DnType::CommonName, req.name);
    params.is_ca = IsCa::NoCa;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(i64::from(req.days));
    let key = KeyPair::generate().map_err(failed("the key"))?;
    let cert = params
        .signed_by(&key, &issuer)
        .map_err(failed("the certificate"))?;

    std::fs::create_dir_all(req.out).map_err(io(req.out))?;
    let write = |name: &str, text: &str, private: bool| {
        let path = req.out.join(name);
        let written = if private {
            pofd_core::file::write_private(&path, text.as_bytes())
        } else {
            pofd_core::file::write_atomically(&path, text.as_bytes())
        };
        written.map_err(io(&path))
    };
    write(CA_CERT, &ca_pem, false)?;
    write(CERT, &cert.pem(), false)?;
    write(KEY, &key.serialize_pem(), true)?;
    Ok(Issued { new_ca, hosts })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposure_needs_tls_and_a_token_beyond_loopback() {
        let local: SocketAddr = "127.0.0.1:1".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:1".parse().unwrap();
        assert!(check_exposure("--listen", local, false, false, false).is_ok());
        assert!(check_exposure("--listen", any, true, true, false).is_ok());
        assert!(check_exposure("--listen", any, false, false, true).is_ok());
        let e = check_exposure("--listen", any, true, false, false).unwrap_err();
        assert!(e.to_string().contains("lacks a token"), "{e}");
        let e = check_exposure("--listen", "[::]:1".parse().unwrap(), false, true, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--listen [::]:1") && e.contains("TLS"), "{e}");
    }

    #[test]
    fn a_url_and_its_tls_must_agree() {
        let dir = std::env::temp_dir().join(format!("pofd-tls-unit-{}", std::process::id()));
        let ca = dir.join("ca");
        issue(&Issue {
            ca_dir: &ca,
            out: &dir,
            name: "unit",
            hosts: &[],
            days: 1,
        })
        .unwrap();
        let tls = TlsDir::load(&dir).unwrap();
        assert!(endpoint("https://127.0.0.1:1", Some(&tls)).is_ok());
        assert!(endpoint("http://127.0.0.1:1", None).is_ok());
        assert!(endpoint("https://127.0.0.1:1", None).is_err());
        assert!(endpoint("http://127.0.0.1:1", Some(&tls)).is_err());
        // A CA directory alone is a client's directory: it cannot serve.
        let client_only = TlsDir::load(&ca).unwrap();
        assert!(client_only.server(false).is_err());
        // A key that is not PEM is named.
        std::fs::write(dir.join(KEY), b"garbage").unwrap();
        let e = TlsDir::load(&dir).err().unwrap().to_string();
        assert!(e.contains("tls.key") && e.contains("PEM"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
