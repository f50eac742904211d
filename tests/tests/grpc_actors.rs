//! Actors on "other hosts": two `pofd actor --transport grpc` processes against a learner on
//! 127.0.0.1, next to one shared-memory actor of `pofd up`, in one run, all of it over
//! mutual TLS (`pofd certs`); a remote actor with the wrong token is refused. One token
//! guards both the learner's actors and the demo store's writes, as in deploy/k8s: the
//! learner checkpoints to the store with it, and a write without it is refused.

use std::process::Stdio;
use std::time::Duration;

use pofd_e2e::*;

#[test]
fn grpc_and_shared_memory_actors_train_one_run_and_a_wrong_token_is_refused() {
    let dir = scratch("grpc");
    let run = format!("e2e-grpc-{}", std::process::id());
    let (token, wrong) = (dir.join("token"), dir.join("wrong"));
    write_token(&token, "s3cret-token");
    write_token(&wrong, "not-the-token");
    let (server_tls, client_tls) = (dir.join("tls-server"), dir.join("tls-client"));
    let ca = server_tls.join("ca");
    pofd_ok(&["certs", "--out", server_tls.to_str().unwrap()]);
    pofd_ok(&[
        "certs",
        "--out",
        client_tls.to_str().unwrap(),
        "--ca",
        ca.to_str().unwrap(),
    ]);
    let out = dir.join("run");
    let mut up = Reaped(
        up_cartpole_sparse(&run, 1)
            .arg("--tls")
            .arg(&server_tls)
            .arg("--mtls")
            .arg("--actor-token-file")
            .arg(&token)
            .arg("--store-token-file")
            .arg(&token)
            .arg("--out")
            .arg(&out)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let endpoints: serde_json::Value = wait_for(Duration::from_secs(60), "endpoints.json", || {
        serde_json::from_str(&std::fs::read_to_string(out.join("endpoints.json")).ok()?).ok()
    });
    let learner = endpoints["policy"].as_str().unwrap().to_string();
    let store = endpoints["store"].as_str().unwrap().to_string();
    assert!(learner.starts_with("https://") && store.starts_with("https://"));
    let config = out.join("up.toml");
    let remote = |id: &str, token: &std::path::Path| {
        let mut cmd = pofd();
        cmd.args([
            "actor",
            "--run",
            &run,
            "--transport",
            "grpc",
            "--learner",
            &learner,
        ])
        .args(["--actor-id", id, "--actor-envs", "4", "--config"])
        .arg(&config)
        .arg("--token-file")
        .arg(token)
        .arg("--tls")
        .arg(&client_tls);
        cmd
    };

    let refused = remote("9", &wrong).output().unwrap();
    let why = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "a wrong token is refused");
    assert!(why.contains("wrong bearer token"), "{why}");

    let actors: Vec<_> = ["1", "2"]
        .iter()
        .map(|id| remote(id, &token).stderr(Stdio::piped()).spawn().unwrap())
        .collect();
    wait_for(
        Duration::from_secs(120),
        "a checkpoint written with the token",
        || {
            let listed = pofd()
                .args([
                    "checkpoints",
                    "--store",
                    &store,
                    "--json",
                    "ls",
                    "--run",
                    &run,
                ])
                .arg("--tls")
                .arg(&client_tls)
                .output()
                .unwrap();
            let rows: serde_json::Value = serde_json::from_slice(&listed.stdout).ok()?;
            (!rows.as_array()?.is_empty()).then_some(())
        },
    );
    let untokened = pofd()
        .args(["demos", "rm", "--store", &store, "any-id"])
        .arg("--tls")
        .arg(&client_tls)
        .output()
        .unwrap();
    let why = String::from_utf8_lossy(&untokened.stderr);
    assert!(
        !untokened.status.success(),
        "a write without the token is refused"
    );
    assert!(why.contains("needs `authorization: Bearer"), "{why}");
    let status = wait_for(Duration::from_secs(300), "the run to finish", || {
        up.try_wait().unwrap()
    });
    assert!(status.success());
    let mut sent = Vec::new();
    for actor in actors {
        kill(actor.id(), "TERM");
        let out = actor.wait_with_output().unwrap();
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        let n: u64 = text
            .split_whitespace()
            .skip_while(|w| !w.ends_with(':'))
            .nth(1)
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no chunk count in {text:?}"));
        sent.push(n);
    }
    assert!(
        sent.iter().all(|&n| n > 10),
        "chunks each gRPC actor sent: {sent:?}"
    );
    assert!(services_of(&run).is_empty());
    assert_a_policy_learned(
        &out,
        &format!("1 shm actor + 2 gRPC actors (chunks {sent:?}), cartpole-sparse"),
    );
    std::fs::remove_dir_all(&dir).ok();
}
