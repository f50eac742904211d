//! TLS and the exposure rule on real processes: certificates from `pofd certs`, the demo
//! store and the PolicyService served over mutual TLS and used by the CLI's clients, a
//! plaintext client, a client without a certificate and one whose certificate another CA
//! signed all refused, the ActorService over mutual TLS, and listeners beyond loopback
//! refused without TLS and a token.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;

use pofd_e2e::*;

/// The directories of one test: a server's and a client's certificates from one CA; the CA
/// directory alone (trust, no certificate); a stranger from another CA; and a forgery: the
/// right CA to trust, the stranger's certificate to present.
struct Certs {
    server: PathBuf,
    client: PathBuf,
    bare: PathBuf,
    stranger: PathBuf,
    forged: PathBuf,
}

fn certs(dir: &Path) -> Certs {
    let d = |name: &str| dir.join(name);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let made = pofd_ok(&["certs", "--out", &s(&d("server")), "--host", "127.0.0.1"]);
    let said = String::from_utf8_lossy(&made.stdout);
    assert!(said.contains("made a CA"), "{said}");
    let ca = d("server").join("ca");
    pofd_ok(&[
        "certs",
        "--out",
        &s(&d("client")),
        "--ca",
        &s(&ca),
        "--name",
        "client",
    ]);
    pofd_ok(&["certs", "--out", &s(&d("stranger")), "--name", "stranger"]);
    std::fs::create_dir_all(d("forged")).unwrap();
    std::fs::copy(ca.join("ca.crt"), d("forged").join("ca.crt")).unwrap();
    for f in ["tls.crt", "tls.key"] {
        std::fs::copy(d("stranger").join(f), d("forged").join(f)).unwrap();
    }
    use std::os::unix::fs::PermissionsExt;
    let key_mode = std::fs::metadata(d("client").join("tls.key"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(key_mode & 0o077, 0, "a key others may read: {key_mode:o}");
    Certs {
        server: d("server"),
        client: d("client"),
        bare: ca,
        stranger: d("stranger"),
        forged: d("forged"),
    }
}

fn refused(out: &std::process::Output, what: &str) -> String {
    let why = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{what} was not refused: {why}");
    why
}

#[test]
fn store_and_policy_serve_mutual_tls_and_refuse_plaintext_and_wrong_certificates() {
    let dir = scratch("tls");
    let c = certs(&dir);
    let token = dir.join("token");
    write_token(&token, "tls-token");
    let (store, url) = spawn_store(
        &dir.join("data"),
        &[
            "--tls",
            c.server.to_str().unwrap(),
            "--mtls",
            "--token-file",
            token.to_str().unwrap(),
        ],
    );
    let _store = Reaped(store);
    assert!(url.starts_with("https://127.0.0.1:"), "{url}");
    let demos = |tls: &Path, args: &[&str]| {
        pofd()
            .args(["demos", "--store", &url, "--tls"])
            .arg(tls)
            .arg("--token-file")
            .arg(&token)
            .args(args)
            .output()
            .unwrap()
    };
    // A write and a read over TLS, the client presenting its certificate.
    let demo = &builtin_cartpole_demo();
    let put = demos(&c.client, &["import", demo, "--env", "CartPole-v1"]);
    assert!(
        put.status.success(),
        "{}",
        String::from_utf8_lossy(&put.stderr)
    );
    let listed = demos(&c.client, &["--json", "ls"]);
    let rows: serde_json::Value = serde_json::from_slice(&listed.stdout).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 1, "{rows}");

    let plain_url = url.replacen("https://", "http://", 1);
    let plaintext = pofd()
        .args(["demos", "--store", &plain_url, "ls"])
        .output()
        .unwrap();
    refused(&plaintext, "a plaintext client");
    // Under TLS 1.3 the server refuses a client's certificate after the client's side of
    // the handshake is done: the client sees the alert, or only the closed connection,
    // whichever reaches it first.
    let why = refused(&demos(&c.bare, &["ls"]), "a client without a certificate");
    assert!(why.contains("cannot reach the demo store"), "{why}");
    let why = refused(
        &demos(&c.forged, &["ls"]),
        "a certificate another CA signed",
    );
    assert!(why.contains("cannot reach the demo store"), "{why}");
    // Trusting another CA (and presenting nothing): the server's certificate is refused.
    let other_ca = c.stranger.join("ca");
    let why = refused(&demos(&other_ca, &["ls"]), "a server another CA signed");
    assert!(why.contains("certificate"), "{why}");
    // https without a CA to check the server against is refused before it connects.
    let no_tls = pofd()
        .args(["demos", "--store", &url, "ls"])
        .output()
        .unwrap();
    let why = refused(&no_tls, "https without --tls");
    assert!(why.contains("give --tls DIR"), "{why}");

    // The PolicyService, over a checkpoint, with its token.
    let ckpt_dir = dir.join("train");
    pofd_ok(&[
        "train",
        "--preset",
        "cartpole",
        "--steps",
        "4096",
        "--quiet",
        "--out",
        ckpt_dir.to_str().unwrap(),
    ]);
    let mut serve = Reaped(
        pofd()
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--run",
                "tls-test",
                "--mtls",
            ])
            .arg("--tls")
            .arg(&c.server)
            .arg("--token-file")
            .arg(&token)
            .arg("--checkpoint")
            .arg(ckpt_dir.join("final.ckpt"))
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(serve.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let policy_url = line.split_whitespace().last().unwrap().to_string();
    assert!(policy_url.starts_with("https://"), "{line}");
    let policy = |tls: &Path, token_file: Option<&Path>| {
        let mut cmd = pofd();
        cmd.args(["policy", "--learner", &policy_url, "--json", "--tls"])
            .arg(tls);
        if let Some(t) = token_file {
            cmd.arg("--token-file").arg(t);
        }
        cmd.arg("info").output().unwrap()
    };
    let info = policy(&c.client, Some(&token));
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["run"], "tls-test");
    let why = refused(
        &policy(&c.client, None),
        "a policy client without the token",
    );
    assert!(
        why.contains("Unauthenticated") || why.contains("needs"),
        "{why}"
    );
    refused(
        &policy(&c.forged, Some(&token)),
        "a forged client certificate",
    );
    // Probes: health needs the TLS client, not the token.
    let health = pofd()
        .args(["health", &policy_url, "--tls"])
        .arg(&c.client)
        .output()
        .unwrap();
    assert!(
        health.status.success(),
        "{}",
        String::from_utf8_lossy(&health.stderr)
    );
    let plain_policy = policy_url.replacen("https://", "http://", 1);
    refused(
        &pofd().args(["health", &plain_policy]).output().unwrap(),
        "a plaintext health check",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_actor_service_round_trips_over_mutual_tls_and_refuses_a_forged_certificate() {
    use pofd_proto::tls::{ServerTls, TlsDir};
    use pofd_transport::bench::{LoopbackTls, grpc_round_trip};
    let dir = scratch("tls-actors");
    let c = certs(&dir);
    let server = ServerTls {
        dir: TlsDir::load(&c.server).unwrap(),
        mutual: true,
    };
    let run = format!("tls-actors-{}", std::process::id());
    let over = |client: &Path| {
        let client = TlsDir::load(client).unwrap();
        grpc_round_trip(
            &run,
            4096,
            20,
            Some(LoopbackTls {
                server: &server,
                client: &client,
            }),
        )
    };
    let (us, _) = over(&c.client).expect("chunks over mutual TLS");
    assert!(us > 0.0);
    // Refused: the stream fails (the alert) or no chunk ever arrives (the connection closed).
    over(&c.forged).expect_err("a forged certificate is refused");
    over(&c.bare).expect_err("no client certificate is refused");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn listeners_beyond_loopback_need_tls_and_a_token_unless_insecure() {
    let dir = scratch("exposure");
    let c = certs(&dir);
    let token = dir.join("token");
    write_token(&token, "exposure-token");
    let data = dir.join("data");
    let store = |extra: &[&str]| {
        pofd()
            .args(["demo-store", "--listen", "0.0.0.0:0", "--data"])
            .arg(&data)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    for (extra, missing) in [
        (vec![], "TLS (--tls DIR) and a token"),
        (
            vec!["--token-file", token.to_str().unwrap()],
            "TLS (--tls DIR)",
        ),
        (vec!["--tls", c.server.to_str().unwrap()], "a token"),
    ] {
        let out = store(&extra).wait_with_output().unwrap();
        let why = refused(&out, &format!("0.0.0.0 with {extra:?}"));
        assert!(
            why.contains("--listen 0.0.0.0:0")
                && why.contains(missing)
                && why.contains("--insecure"),
            "{why}"
        );
    }
    // With both, or said to be insecure, it serves.
    for extra in [
        vec![
            "--tls",
            c.server.to_str().unwrap(),
            "--token-file",
            token.to_str().unwrap(),
        ],
        vec!["--insecure"],
    ] {
        let mut child = Reaped(store(&extra));
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(line.contains("listening on"), "{extra:?}: {line:?}");
    }
    let up = pofd()
        .args([
            "up",
            "--store-listen",
            "0.0.0.0:0",
            "--policy-listen",
            "127.0.0.1:0",
        ])
        .arg("--out")
        .arg(dir.join("up"))
        .output()
        .unwrap();
    let why = refused(&up, "pofd up with its store on 0.0.0.0");
    assert!(why.contains("--store-listen 0.0.0.0:0"), "{why}");
    std::fs::remove_dir_all(&dir).ok();
}
