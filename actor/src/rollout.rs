//! Collecting chunks: the policy acts in a [`VecEnv`] for T steps and everything the learner
//! needs (normalised obs, actions, log-probs, values, rewards, episode ends, bootstrap values,
//! raw-observation statistics, finished episodes, and the sparse reward's states when the
//! critic reads them) goes into one [`Chunk`].

use pofd_core::chunk::{Chunk, EpisodeStats};
use pofd_core::normalizer::{ObsNormalizer, RunningMoments};
use pofd_core::policy::Agent;
use pofd_core::policy::agent::{Decision, critic_input};
use rand::SeedableRng;

use crate::{Error, VecEnv};

pub struct Rollout {
    venv: VecEnv,
    rng: rand_pcg::Pcg64,
    actor_id: u32,
    sequence: u64,
    normalized: Vec<f32>,
    /// The critic's rows (observation, then reward state), when it reads the state.
    critic: Vec<f32>,
    decision: Decision,
}

impl Rollout {
    /// Resets the envs (env i with `seed + i`); the policy's sampling generator is seeded from
    /// `seed` too.
    pub fn new(mut venv: VecEnv, seed: u64, actor_id: u32) -> Result<Rollout, Error> {
        venv.reset(seed)?;
        Ok(Rollout {
            venv,
            rng: rand_pcg::Pcg64::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15),
            actor_id,
            sequence: 0,
            normalized: Vec::new(),
            critic: Vec::new(),
            decision: Decision::default(),
        })
    }

    pub fn venv(&self) -> &VecEnv {
        &self.venv
    }

    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }

    /// The sequence number the next chunk will carry.
    pub fn next_sequence(&self) -> u64 {
        self.sequence
    }

    /// Steps every env `steps` times with `agent` (observations normalised by `normalizer`).
    pub fn collect(
        &mut self,
        agent: &Agent,
        normalizer: &ObsNormalizer,
        policy_version: u64,
        steps: usize,
    ) -> Result<Chunk, Error> {
        let spec = self.venv.spec();
        let (e, d, a) = (self.venv.num_envs(), spec.obs_dim, spec.action_dim());
        let k = agent.reward_state_dim();
        if k > 0 && k != self.venv.reward_state_dim() {
            return Err(Error::RewardStateMismatch {
                critic: k,
                envs: self.venv.reward_state_dim(),
            });
        }
        let n = steps * e;
        let sparse = self.venv.sparse_rewards().is_some();
        let mut chunk = Chunk {
            actor_id: self.actor_id,
            sequence: self.sequence,
            policy_version,
            steps,
            num_envs: e,
            obs_dim: d,
            action_dim: a,
            obs: Vec::with_capacity(n * d),
            actions: Vec::with_capacity(n * a),
            log_probs: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            dense_rewards: Vec::with_capacity(n),
            sparse_rewards: sparse.then(|| Vec::with_capacity(n)),
            reward_state_dim: k,
            reward_states: Vec::with_capacity(n * k),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            bootstrap_values: Vec::with_capacity(n),
            final_obs: Vec::new(),
            last_values: Vec::with_capacity(e),
            obs_moments: RunningMoments::new(d),
            episodes: Vec::new(),
        };
        self.sequence += 1;
        let mut ended_obs = Vec::new();
        for _ in 0..steps {
            chunk.obs_moments.update(self.venv.obs());
            normalizer.normalize(self.venv.obs(), &mut self.normalized);
            chunk.obs.extend_from_slice(&self.normalized);
            agent.decide(&self.normalized, false, &mut self.rng, &mut self.decision);
            let start = chunk.reward_states.len();
            if k > 0 {
                chunk
                    .reward_states
                    .extend(self.venv.reward_states().iter().map(|&s| s as f32));
            }
            let states = &chunk.reward_states[start..];
            let critic = critic_input(&self.normalized, d, states, k, &mut self.critic);
            agent.value_into(critic, &mut self.decision);
            self.venv.step(&self.decision.env_actions)?;
            chunk
                .actions
                .extend(self.decision.actions.iter().map(|&x| x as f32));
            chunk
                .log_probs
                .extend(self.decision.log_probs.iter().map(|&x| x as f32));
            chunk
                .values
                .extend(self.decision.values.iter().map(|&x| x as f32));
            chunk
                .dense_rewards
                .extend(self.venv.rewards().iter().map(|&x| x as f32));
            if let (Some(col), Some(r)) =
                (chunk.sparse_rewards.as_mut(), self.venv.sparse_rewards())
            {
                col.extend(r.iter().map(|&x| x as f32));
            }
            chunk.terminated.extend_from_slice(self.venv.terminated());
            chunk.truncated.extend_from_slice(self.venv.truncated());
            // Truncated episodes bootstrap from V(final obs); terminated ones do not.
            let first = chunk.bootstrap_values.len();
            chunk.bootstrap_values.extend(std::iter::repeat_n(0.0, e));
            let mut truncated_rows = Vec::new();
            ended_obs.clear();
            for i in 0..e {
                if let Some(last) = self.venv.final_obs(i) {
                    normalizer.normalize(last, &mut self.normalized);
                    chunk.final_obs.extend_from_slice(&self.normalized);
                    if self.venv.truncated()[i] && !self.venv.terminated()[i] {
                        ended_obs.extend_from_slice(&self.normalized);
                        if let Some(s) = self.venv.final_reward_state(i).filter(|_| k > 0) {
                            ended_obs.extend(s.iter().map(|&x| x as f32));
                        }
                        truncated_rows.push(i);
                    }
                }
            }
            for (i, v) in truncated_rows.into_iter().zip(agent.values(&ended_obs)) {
                chunk.bootstrap_values[first + i] = v as f32;
            }
            chunk.episodes.extend(
                self.venv
                    .take_finished()
                    .into_iter()
                    .map(|ep| EpisodeStats {
                        dense_return: ep.dense_return,
                        sparse_return: ep.sparse_return,
                        length: ep.length,
                    }),
            );
        }
        normalizer.normalize(self.venv.obs(), &mut self.normalized);
        let states: Vec<f32> = match k {
            0 => Vec::new(),
            _ => self
                .venv
                .reward_states()
                .iter()
                .map(|&s| s as f32)
                .collect(),
        };
        let last = critic_input(&self.normalized, d, &states, k, &mut self.critic);
        chunk.last_values = agent.values(last).into_iter().map(|v| v as f32).collect();
        Ok(chunk)
    }
}
