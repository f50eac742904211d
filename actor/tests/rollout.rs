//! Collecting chunks with a real policy in real envs.

use pofd_actor::rollout::Rollout;
use pofd_actor::{SparseSpec, VecEnv};
use pofd_core::normalizer::ObsNormalizer;
use pofd_core::policy::agent::critic_input;
use pofd_core::policy::{Agent, PolicyConfig};

fn agent(id: &str) -> Agent {
    agent_reading(id, 0)
}

/// An agent whose critic reads `k` entries of the sparse reward's state.
fn agent_reading(id: &str, k: usize) -> Agent {
    let spec = pofd_core::env::spec(id).unwrap();
    Agent::new(
        spec,
        k,
        &PolicyConfig::default(),
        &burn::tensor::Device::flex(),
    )
}

#[test]
fn a_critic_that_reads_the_reward_state_gets_it_with_every_step() {
    let venv = VecEnv::new("Hopper-v4", Some(&SparseSpec::Progress { unit: 1.0 }), 2).unwrap();
    let mut rollout = Rollout::new(venv, 1, 0).unwrap();
    let agent = agent_reading("Hopper-v4", 1);
    let norm = ObsNormalizer::new(11, 10.0);
    let chunk = rollout.collect(&agent, &norm, 0, 64).unwrap();
    chunk.validate().unwrap();
    assert_eq!(
        (chunk.reward_state_dim, chunk.reward_states.len()),
        (1, 128)
    );
    // Both envs start a whole unit from their first milestone, then move.
    assert_eq!(chunk.reward_states[..2], [1.0, 1.0]);
    assert!(chunk.reward_states.iter().any(|&s| s != 1.0));
    // The chunk's values are the critic's on the observation and the state together.
    let mut rows = Vec::new();
    let rows = critic_input(&chunk.obs, 11, &chunk.reward_states, 1, &mut rows);
    for (v, w) in agent.values(rows).iter().zip(&chunk.values) {
        assert!((*v as f32 - w).abs() < 1e-6, "{v} vs {w}");
    }
    // A critic reading a state the envs do not report is refused, not fed zeros.
    let venv = VecEnv::new("MountainCar-v0", Some(&SparseSpec::Goal), 1).unwrap();
    let err = Rollout::new(venv, 0, 0)
        .unwrap()
        .collect(
            &agent_reading("MountainCar-v0", 1),
            &ObsNormalizer::new(2, 10.0),
            0,
            4,
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("critic_reward_state"), "{err}");
}

#[test]
fn a_chunk_holds_every_column_and_bootstraps_truncated_steps() {
    // Reacher truncates every 50 steps: 120 steps of 2 envs cross two time limits each.
    let venv = VecEnv::new(
        "Reacher-v4",
        Some(&SparseSpec::Reach { eps: 0.01, hold: 5 }),
        2,
    )
    .unwrap();
    let mut rollout = Rollout::new(venv, 3, 7).unwrap();
    let agent = agent("Reacher-v4");
    let norm = ObsNormalizer::new(11, 10.0);
    let chunk = rollout.collect(&agent, &norm, 5, 120).unwrap();
    chunk.validate().unwrap();
    assert_eq!(
        (chunk.actor_id, chunk.policy_version, chunk.sequence),
        (7, 5, 0)
    );
    assert_eq!(chunk.len(), 240);
    let truncated: Vec<usize> = (0..240).filter(|&i| chunk.truncated[i]).collect();
    assert_eq!(
        truncated,
        [98, 99, 198, 199],
        "steps 49 and 99 of both envs"
    );
    for i in 0..240 {
        assert_eq!(
            chunk.bootstrap_values[i] != 0.0,
            chunk.truncated[i],
            "step {i}"
        );
    }
    assert_eq!(chunk.final_obs.len(), 4 * 11);
    assert_eq!(chunk.episodes.len(), 4);
    assert!(
        chunk
            .episodes
            .iter()
            .all(|e| e.length == 50 && e.sparse_return.is_some())
    );
    assert!(chunk.sparse_rewards.is_some());
    assert_eq!(chunk.obs_moments.count, 240.0);
    // Actions are Gaussian samples; the env saw them clipped, the chunk keeps them raw.
    assert!(
        chunk.actions.iter().any(|a| a.abs() > 1.0),
        "std 1 samples leave [-1, 1]"
    );
    let next = rollout.collect(&agent, &norm, 6, 10).unwrap();
    assert_eq!(next.sequence, 1);
}

#[test]
fn a_corrupt_chunk_is_refused_with_the_column_named() {
    let venv = VecEnv::new("CartPole-v1", None, 2).unwrap();
    let mut rollout = Rollout::new(venv, 0, 0).unwrap();
    let chunk = rollout
        .collect(&agent("CartPole-v1"), &ObsNormalizer::new(4, 10.0), 0, 16)
        .unwrap();
    chunk.validate().unwrap();
    let mut short = chunk.clone();
    short.values.pop();
    assert!(short.validate().unwrap_err().to_string().contains("values"));
    let mut nan = chunk.clone();
    nan.obs[3] = f32::NAN;
    assert!(nan.validate().unwrap_err().to_string().contains("obs"));
    let mut header = chunk;
    header.steps = 17;
    assert!(header.validate().is_err());
}
