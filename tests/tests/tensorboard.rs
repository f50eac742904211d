//! A run's TensorBoard event files, read back by TensorBoard's own reader (the `tensorboard`
//! package, which scripts/setup.sh installs): the metrics' tags, stepped by env steps, and a
//! run killed mid-way and resumed writes no step twice and never steps back.

use std::time::Duration;

use pofd_e2e::{last_iteration, metrics, pofd, pofd_ok, scratch, wait_for};

/// Prints `{tag: [steps]}` of every scalar in the run directory, as TensorBoard loads it.
const READ_EVENTS: &str = r#"
import json, sys
from tensorboard.backend.event_processing import event_accumulator
acc = event_accumulator.EventAccumulator(sys.argv[1], size_guidance={"scalars": 0})
acc.Reload()
print(json.dumps({t: [e.step for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}))
"#;

fn tensorboard_steps(dir: &std::path::Path) -> serde_json::Map<String, serde_json::Value> {
    let out = std::process::Command::new("python3")
        .args(["-c", READ_EVENTS])
        .arg(dir)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "TensorBoard's reader failed (scripts/setup.sh installs the tensorboard package): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("a JSON object of tags")
}

#[test]
fn a_killed_and_resumed_run_continues_its_tensorboard_curves() {
    let dir = scratch("tensorboard");
    let out = dir.to_str().unwrap();
    // A checkpoint every 2 iterations; 200 iterations of 256 steps (8 envs x 32).
    let args = [
        "train",
        "--preset",
        "cartpole-sparse",
        "--steps",
        "51200",
        "--checkpoint-every",
        "2",
        "--quiet",
        "--resume",
        "--out",
        out,
    ];
    let batch = 256u64;
    let mut first = pofd().args(args).spawn().unwrap();
    // Kill it between checkpoints, with rows written after the last one.
    wait_for(Duration::from_secs(120), "iteration 7", || {
        (last_iteration(&dir) >= 7).then_some(())
    });
    first.kill().unwrap();
    first.wait().unwrap();
    let killed_at = last_iteration(&dir);
    assert!(killed_at < 200, "the run ended before the kill");
    pofd_ok(&args);

    let rows = metrics(&dir);
    let tags = tensorboard_steps(&dir);
    for tag in [
        "train/mean_return",
        "train/mean_sparse_return",
        "train/policy_loss",
        "train/value_loss",
        "train/entropy",
        "train/approx_kl",
        "train/clip_fraction",
        "train/lambda1",
        "train/steps_per_s",
        "discriminator/loss",
        "discriminator/mean_d_policy",
        "discriminator/mean_d_expert",
    ] {
        assert!(tags.contains_key(tag), "no {tag} among {:?}", tags.keys());
    }
    let steps: Vec<u64> = tags["train/policy_loss"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect();
    let expected: Vec<u64> = (1..=rows.len() as u64).map(|i| i * batch).collect();
    assert_eq!(
        steps, expected,
        "one event per iteration, in env steps, across the kill"
    );
    assert_eq!(rows.len(), 200);
    let event_files = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("tfevents"))
        .count();
    assert_eq!(
        event_files, 1,
        "the resumed run's file replaces the killed one's"
    );
    std::fs::remove_dir_all(&dir).ok();
}
