//! `pofd export --onnx`: the exported policy, run by onnxruntime (PyPI; scripts/setup.sh
//! installs it), acts as the PolicyService does (`pofd policy act`) on the same observations.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;

use pofd_e2e::{pofd, pofd_ok, scratch};

/// Prints onnxruntime's `action` for the observations (a JSON list of rows) on stdin.
const RUN_MODEL: &str = r#"
import json, sys
import numpy as np
import onnxruntime as ort
session = ort.InferenceSession(sys.argv[1], providers=["CPUExecutionProvider"])
obs = np.array(json.load(sys.stdin), dtype=np.float64)
action = session.run(["action"], {"obs": obs})[0]
print(json.dumps(action.tolist()))
"#;

fn onnxruntime_actions(model: &Path, obs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut child = std::process::Command::new("python3")
        .args(["-c", RUN_MODEL])
        .arg(model)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    serde_json::to_writer(child.stdin.take().unwrap(), obs).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "onnxruntime failed (scripts/setup.sh installs it): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let actions: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    actions
        .as_array()
        .unwrap()
        .iter()
        .map(|row| match row.as_array() {
            Some(cells) => cells.iter().map(|c| c.as_f64().unwrap()).collect(),
            None => vec![row.as_f64().unwrap()],
        })
        .collect()
}

/// `pofd policy act` on a `pofd serve` of the checkpoint.
fn served_actions(ckpt: &Path, obs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut serve = pofd()
        .args(["serve", "--listen", "127.0.0.1:0", "--checkpoint"])
        .arg(ckpt)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(serve.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.rsplit(' ').next().unwrap().trim().to_string();
    let mut args = vec![
        "policy".to_string(),
        "--learner".into(),
        url,
        "--json".into(),
        "act".into(),
    ];
    for row in obs {
        let cells: Vec<String> = row.iter().map(|x| x.to_string()).collect();
        args.extend(["--obs".into(), cells.join(",")]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = pofd_ok(&args);
    serve.kill().unwrap();
    serve.wait().unwrap();
    let reply: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    reply["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn an_exported_policy_acts_in_onnxruntime_as_the_policy_service_does() {
    let dir = scratch("onnx");
    // DDPGfD's deterministic actor, squashed into Humanoid's bounds of +-0.4, trained for
    // 5k gradient steps so that it has moved from its initialisation.
    let ddpgfd = dir.join("ddpgfd.toml");
    std::fs::write(
        &ddpgfd,
        "algo = 'ddpgfd'\n[rollout]\nsteps = 512\n[ddpgfd]\nminibatch = 32\nlearning_starts = 1000\n",
    )
    .unwrap();
    // SAC's squashed Gaussian: the served and the exported action are tanh of its means
    // (the first half of the network's outputs), in HalfCheetah's bounds of +-1.
    let sac = dir.join("sac.toml");
    std::fs::write(
        &sac,
        "algo = 'sac'\n[rollout]\nsteps = 512\n[sac]\nminibatch = 32\nlearning_starts = 1000\n",
    )
    .unwrap();
    let cases = [
        ("Hopper-v4", 11, None),
        ("CartPole-v1", 4, None),
        ("Humanoid-v4", 376, Some(ddpgfd.to_str().unwrap())),
        ("HalfCheetah-v4", 17, Some(sac.to_str().unwrap())),
    ];
    for (env, obs_dim, config) in cases {
        let run = dir.join(env);
        let out = run.to_str().unwrap();
        // Three iterations: the normaliser has statistics, the policy has moved.
        let mut train = vec![
            "train", "--env", env, "--steps", "6144", "--quiet", "--out", out,
        ];
        if let Some(c) = config {
            train.extend(["--config", c]);
        }
        pofd_ok(&train);
        let ckpt = run.join("final.ckpt");
        let model = run.join("policy.onnx");
        pofd_ok(&[
            "export",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--onnx",
            model.to_str().unwrap(),
        ]);
        // Observations across the range the normaliser sees, and beyond its clip.
        let obs: Vec<Vec<f64>> = (0..16)
            .map(|r| {
                (0..obs_dim)
                    .map(|c| {
                        ((r * 7 + c * 3) % 11) as f64 * 0.4 - 2.0 + if r == 15 { 50.0 } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        let served = served_actions(&ckpt, &obs);
        let exported = onnxruntime_actions(&model, &obs);
        assert_eq!(served.len(), obs.len(), "{env}");
        for (s, e) in served.iter().zip(&exported) {
            assert_eq!(s.len(), e.len(), "{env}");
            for (a, b) in s.iter().zip(e) {
                assert!(
                    (a - b).abs() <= 1e-5,
                    "{env}: served {s:?}, onnxruntime {e:?}"
                );
            }
        }
        // A policy that acts the same everywhere would pass the comparison trivially.
        assert!(served.iter().any(|a| a != &served[0]), "{env}: {served:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
