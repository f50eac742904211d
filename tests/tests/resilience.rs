//! Runs that survive bad state, on real processes: the demo store of `pofd up` SIGKILLed
//! mid-run while the learner trains on (the same learner process to the end), then a
//! damaged checkpoint planted as the run's newest in the store, skipped with a warning by
//! the learner that carries the run on from the newest good one.

use std::process::Stdio;
use std::time::Duration;

use pofd_e2e::*;
use pofd_proto::remote::Remote;
use pofd_proto::v1 as pb;

#[test]
fn a_store_crash_is_ridden_out_and_a_bad_newest_checkpoint_skipped() {
    let dir = scratch("resilience");
    let run = format!("e2e-resilience-{}", std::process::id());
    let out = dir.join("run");
    let mut up = Reaped(
        up_cartpole_sparse(&run, 1)
            .args(["--steps", "61440", "--out"])
            .arg(&out)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let up_pid = up.id();
    let (log, reader) = collect_lines(up.stderr.take().unwrap());
    let learner = wait_for(Duration::from_secs(60), "the learner", || {
        child_with(up_pid, &["learner"])
    });
    wait_for(Duration::from_secs(60), "iteration 20", || {
        (last_iteration(&out) >= 20).then_some(())
    });
    let store = child_with(up_pid, &["demo-store"]).expect("the store runs");
    kill(store, "KILL");
    let restarted = wait_for(Duration::from_secs(30), "a new store", || {
        child_with(up_pid, &["demo-store"]).filter(|&p| p != store)
    });
    assert_ne!(restarted, store);
    let status = wait_for(Duration::from_secs(300), "pofd up to finish", || {
        up.try_wait().unwrap()
    });
    reader.join().unwrap();
    let lines = log.lock().unwrap().clone();
    let tail = lines[lines.len().saturating_sub(30)..].join("\n");
    assert!(status.success(), "pofd up failed:\n{tail}");
    assert!(
        lines.iter().any(|l| l.contains("demo store exited")),
        "the supervisor saw the store die:\n{tail}"
    );
    assert!(
        !lines.iter().any(|l| l.contains("learner exited")),
        "the learner rode the store's crash out:\n{tail}"
    );
    assert!(!alive(learner));

    // The run's store again, with a planted newest checkpoint that is not one.
    let (store, url) = spawn_store(
        &out.join("store"),
        &["--token-file", out.join("token").to_str().unwrap()],
    );
    let _store = Reaped(store);
    let token = std::fs::read_to_string(out.join("token")).unwrap();
    let planted = 1_000_000_000_000u64;
    tokio::runtime::Runtime::new().unwrap().block_on(async {
        let remote = Remote::new(url.clone()).with_token(Some(token.trim().to_string()));
        let mut c = pofd_demo_store::client::connect(&remote).await.unwrap();
        let info = pb::CheckpointInfo {
            run_id: run.clone(),
            version: planted,
            env_id: "CartPole-v1".into(),
            ..Default::default()
        };
        pofd_demo_store::client::put_checkpoint(&mut c, info, b"POFDCKPT not really".to_vec())
            .await
            .unwrap();
    });
    let again = pofd()
        .args([
            "up",
            "--preset",
            "cartpole-sparse",
            "--actors",
            "1",
            "--run",
            &run,
        ])
        .args([
            "--steps",
            "81920",
            "--policy-listen",
            "127.0.0.1:0",
            "--store",
            &url,
        ])
        .arg("--store-token-file")
        .arg(out.join("token"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "the resumed run failed:\n{said}");
    assert!(
        said.contains(&format!(
            "skipping checkpoint version {planted} in the store"
        )),
        "{said}"
    );
    assert!(
        said.contains(&format!("resumed run {run} at iteration")),
        "{said}"
    );
    let steps = metrics(&out).last().unwrap()["env_steps"].as_u64().unwrap();
    assert!(
        steps >= 81_920,
        "the resumed run went on to its new budget: {steps}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
