//! Determinism is a feature: a seeded run over iceoryx2 with one actor process (policy lag
//! 0) learns exactly what the in-process trainer learns, row for row of the metrics.
//!
//! How: the actor thread of `pofd train` and an actor process run the same loop with the
//! same seed (actor 0's seed is the config's), and with lag 0 each waits for every update,
//! so every chunk acts with the same weights on the same env states; the learner takes the
//! same whole chunks in the same order; nothing random depends on timing.

use pofd_e2e::*;

/// The metrics without wall-clock fields.
fn learning_curve(dir: &std::path::Path) -> Vec<serde_json::Value> {
    metrics(dir)
        .into_iter()
        .map(|mut m| {
            let o = m.as_object_mut().unwrap();
            for timing in ["steps_per_s", "rollout_s", "update_s"] {
                o.remove(timing);
            }
            m
        })
        .collect()
}

/// Trains `args` in process and through `pofd up` with one actor at lag 0; asserts the two
/// metrics files are the same row for row (100 of them: 256 env steps per iteration).
fn same_curve_in_process_and_over_shared_memory(name: &str, args: &[&str]) {
    let dir = scratch(name);
    let (local, shm) = (dir.join("in-process"), dir.join("shm"));
    let common = [args, &["--steps", "25600", "--seed", "7", "--quiet"]].concat();
    pofd_ok(&[&["train"], &common[..], &["--out", local.to_str().unwrap()]].concat());
    let run = format!("e2e-{name}-{}", std::process::id());
    pofd_ok(
        &[
            &["up", "--actors", "1", "--max-lag", "0", "--run", &run][..],
            &ON_FREE_PORTS,
            &common[..],
            &["--out", shm.to_str().unwrap()],
        ]
        .concat(),
    );
    let (a, b) = (learning_curve(&local), learning_curve(&shm));
    assert_eq!(a.len(), 100, "25600 steps at 256 per iteration");
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "iteration {}: in-process vs shared memory", i + 1);
    }
    assert_eq!(a.len(), b.len());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn one_actor_over_shared_memory_learns_the_same_curve_as_the_in_process_trainer() {
    same_curve_in_process_and_over_shared_memory("determinism", &["--preset", "cartpole-sparse"]);
}

/// The same for DQfD: the replay memory fills with the same transitions in the same order
/// and draws the same minibatches.
#[test]
fn dqfd_over_shared_memory_learns_the_same_curve_as_in_process() {
    same_curve_in_process_and_over_shared_memory(
        "determinism-dqfd",
        &["--preset", "cartpole-sparse", "--algo", "dqfd"],
    );
}

/// The same for DDPG on Hopper: continuous actions acted deterministically with seeded
/// noise, soft target updates, the same draws.
#[test]
fn ddpgfd_over_shared_memory_learns_the_same_curve_as_in_process() {
    let dir = scratch("determinism-ddpgfd-config");
    let config = dir.join("ddpg.toml");
    std::fs::write(
        &config,
        "env = 'Hopper-v4'\nalgo = 'ddpgfd'\n[rollout]\nsteps = 256\n\
         [policy]\nhidden = [32, 32]\n[ddpgfd]\nminibatch = 64\nlearning_starts = 1000\n",
    )
    .unwrap();
    same_curve_in_process_and_over_shared_memory(
        "determinism-ddpgfd",
        &["--preset", "none", "--config", config.to_str().unwrap()],
    );
    std::fs::remove_dir_all(&dir).ok();
}
