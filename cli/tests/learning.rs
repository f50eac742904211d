//! Learning quality, through the binary: PPO on CartPole-v1 (dense) reaches a mean evaluation
//! return of 475 within 100k env steps for each of three seeds. Fast in release builds
//! (the test command builds release); the threshold sits well inside the spread of seeds,
//! which all reach 500.

use std::process::Command;

fn pofd(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_pofd"))
        .args(args)
        .output()
        .expect("pofd runs");
    assert!(
        out.status.success(),
        "pofd {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn ppo_solves_cartpole_within_100k_steps_for_three_seeds() {
    let dir = std::env::temp_dir().join(format!("pofd-cartpole-{}", std::process::id()));
    let runs: Vec<_> = (0..3u64)
        .map(|seed| {
            let out = dir.join(format!("seed{seed}"));
            let out_s = out.to_str().unwrap().to_string();
            std::thread::spawn(move || {
                pofd(&[
                    "train",
                    "--preset",
                    "cartpole",
                    "--steps",
                    "100000",
                    "--seed",
                    &seed.to_string(),
                    "--out",
                    &out_s,
                    "--quiet",
                ]);
                let ckpt = format!("{out_s}/final.ckpt");
                let eval = pofd(&["eval", "--checkpoint", &ckpt, "--episodes", "100", "--json"]);
                let e: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
                (seed, e["mean_return"].as_f64().unwrap())
            })
        })
        .collect();
    let results: Vec<(u64, f64)> = runs.into_iter().map(|h| h.join().unwrap()).collect();
    println!("CartPole-v1 PPO, 100k steps, 100-episode eval: {results:?}");
    std::fs::remove_dir_all(&dir).ok();
    for (seed, ret) in results {
        assert!(ret >= 475.0, "seed {seed}: mean return {ret}");
    }
}
