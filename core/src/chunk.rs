//! A chunk: T steps of E envs from one actor, the unit that moves from actors to the learner
//! (in memory now; over shared memory and gRPC later). Columns are step-major: entry
//! `t * E + e` is env e at step t.

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::normalizer::RunningMoments;

/// One finished episode, reported with the chunk in which it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    pub dense_return: f64,
    pub sparse_return: Option<f64>,
    pub length: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    pub actor_id: u32,
    pub sequence: u64,
    /// The policy version that acted.
    pub policy_version: u64,
    pub steps: usize,
    pub num_envs: usize,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Observations as the policy saw them (normalised), `T*E x obs_dim`.
    pub obs: Vec<f32>,
    /// Actions as sampled (unclipped; an index for discrete), `T*E x action_dim`.
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    pub dense_rewards: Vec<f32>,
    /// Sparse rewards, when the envs carry a sparse wrapper.
    pub sparse_rewards: Option<Vec<f32>>,
    /// Entries of the sparse reward's state per step (0 or 1): what the critic sees beside
    /// the observation when the policy config asks for it.
    #[serde(default)]
    pub reward_state_dim: usize,
    /// The sparse reward's state before each step, `T*E x reward_state_dim`.
    #[serde(default)]
    pub reward_states: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// V(final observation) on truncated steps (0 elsewhere), for bootstrapping.
    pub bootstrap_values: Vec<f32>,
    /// Final observations (normalised) of the steps that ended an episode, in step order.
    pub final_obs: Vec<f32>,
    /// V(observation after the last step), one per env, to bootstrap the chunk's tail.
    pub last_values: Vec<f32>,
    /// Raw-observation statistics of this chunk, merged into the learner's normaliser.
    pub obs_moments: RunningMoments,
    pub episodes: Vec<EpisodeStats>,
}

impl Chunk {
    pub fn len(&self) -> usize {
        self.steps * self.num_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks that every column has the length the header says and holds finite values.
    pub fn validate(&self) -> Result<(), Error> {
        let n = self.len();
        let ended = self
            .terminated
            .iter()
            .zip(&self.truncated)
            .filter(|(a, b)| **a || **b)
            .count();
        let columns: [(&str, usize, usize); 11] = [
            ("obs", self.obs.len(), n * self.obs_dim),
            ("actions", self.actions.len(), n * self.action_dim),
            ("log_probs", self.log_probs.len(), n),
            ("values", self.values.len(), n),
            ("dense_rewards", self.dense_rewards.len(), n),
            (
                "reward_states",
                self.reward_states.len(),
                n * self.reward_state_dim,
            ),
            ("terminated", self.terminated.len(), n),
            ("truncated", self.truncated.len(), n),
            ("bootstrap_values", self.bootstrap_values.len(), n),
            ("last_values", self.last_values.len(), self.num_envs),
            ("final_obs", self.final_obs.len(), ended * self.obs_dim),
        ];
        for (name, got, expected) in columns {
            if got != expected {
                return Err(Error::Chunk(format!(
                    "column {name} has {got} entries, the header ({} steps x {} envs) needs {expected}",
                    self.steps, self.num_envs
                )));
            }
        }
        if let Some(s) = &self.sparse_rewards
            && s.len() != n
        {
            return Err(Error::Chunk(format!(
                "column sparse_rewards has {} entries, expected {n}",
                s.len()
            )));
        }
        if self.obs_moments.dim() != self.obs_dim {
            return Err(Error::Chunk(
                "obs_moments dimension differs from obs_dim".into(),
            ));
        }
        let finite = |name: &str, v: &[f32]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(Error::Chunk(format!(
                    "column {name} holds a non-finite value"
                )))
            }
        };
        finite("obs", &self.obs)?;
        finite("actions", &self.actions)?;
        finite("log_probs", &self.log_probs)?;
        finite("values", &self.values)?;
        finite("dense_rewards", &self.dense_rewards)?;
        finite("reward_states", &self.reward_states)?;
        finite("bootstrap_values", &self.bootstrap_values)?;
        finite("last_values", &self.last_values)?;
        if let Some(s) = &self.sparse_rewards {
            finite("sparse_rewards", s)?;
        }
        Ok(())
    }
}
