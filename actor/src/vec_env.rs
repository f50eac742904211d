//! Vectorised stepping: E envs in one thread, auto-reset, final observations kept for
//! bootstrapping.
//!
//! Buffers are flat and row-major (`E x obs_dim`, `E x action_dim`) so they can be copied into
//! a chunk as they are. After a step on which env i ended (terminated or truncated),
//! `obs()` row i already holds the first observation of its next episode, and
//! `final_obs(i)` the last observation of the episode that ended; the same for the sparse
//! reward's state (`reward_states()`, `final_reward_state(i)`), where it has one.

use pofd_core::{Env, EnvSpec};

use crate::Error;
use crate::envs;
use crate::sparse::{Sparse, SparseSpec};

/// One episode that finished during a step.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    pub env_index: usize,
    pub dense_return: f64,
    pub sparse_return: Option<f64>,
    pub length: usize,
    pub terminated: bool,
    /// Ended by a simulator warning rather than by the task.
    pub warning: bool,
}

pub struct VecEnv {
    spec: &'static EnvSpec,
    envs: Vec<Box<dyn Env>>,
    sparse: bool,
    obs: Vec<f64>,
    final_obs: Vec<f64>,
    /// Entries of the sparse reward's state per env (0 or 1), and those states.
    reward_state_dim: usize,
    reward_states: Vec<f64>,
    final_reward_states: Vec<f64>,
    rewards: Vec<f64>,
    sparse_rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    dense_returns: Vec<f64>,
    sparse_returns: Vec<f64>,
    finished: Vec<EpisodeSummary>,
    warnings: u64,
}

impl VecEnv {
    /// `n` envs of one id, optionally with a sparse reward.
    pub fn new(id: &str, sparse: Option<&SparseSpec>, n: usize) -> Result<VecEnv, Error> {
        let envs = (0..n)
            .map(|_| -> Result<Box<dyn Env>, Error> {
                let env = envs::make(id)?;
                Ok(match sparse {
                    Some(s) => Box::new(Sparse::new(env, s.clone())?),
                    None => env,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_envs(envs, sparse.is_some())
    }

    /// Envs built elsewhere; all must share one id. `sparse` says whether they carry a
    /// sparse reward.
    pub fn from_envs(envs: Vec<Box<dyn Env>>, sparse: bool) -> Result<VecEnv, Error> {
        let spec = envs.first().ok_or(Error::NoEnvs)?.spec();
        let n = envs.len();
        let d = spec.obs_dim;
        let k = usize::from(envs[0].reward_state().is_some());
        Ok(VecEnv {
            spec,
            envs,
            sparse,
            obs: vec![0.0; n * d],
            final_obs: vec![0.0; n * d],
            reward_state_dim: k,
            reward_states: vec![0.0; n * k],
            final_reward_states: vec![0.0; n * k],
            rewards: vec![0.0; n],
            sparse_rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            dense_returns: vec![0.0; n],
            sparse_returns: vec![0.0; n],
            finished: Vec::new(),
            warnings: 0,
        })
    }

    pub fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Resets every env, env i with seed `seed + i`; later auto-resets continue each env's
    /// own generator.
    pub fn reset(&mut self, seed: u64) -> Result<&[f64], Error> {
        let d = self.spec.obs_dim;
        for (i, (env, obs)) in self
            .envs
            .iter_mut()
            .zip(self.obs.chunks_exact_mut(d))
            .enumerate()
        {
            env.reset(Some(seed.wrapping_add(i as u64)), obs)?;
        }
        self.read_reward_states();
        self.dense_returns.fill(0.0);
        self.sparse_returns.fill(0.0);
        self.finished.clear();
        Ok(&self.obs)
    }

    /// Steps every env with its row of `actions` (`E x action_dim`); ended episodes are
    /// recorded and their envs reset.
    pub fn step(&mut self, actions: &[f64]) -> Result<(), Error> {
        let (d, a) = (self.spec.obs_dim, self.spec.action_dim());
        let n = self.envs.len();
        if actions.len() != n * a {
            return Err(pofd_core::Error::ActionLength {
                env: self.spec.id,
                space: format!("{} x {}", n, self.spec.action_space()),
                expected: n * a,
                got: actions.len(),
            }
            .into());
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            let obs = &mut self.obs[i * d..(i + 1) * d];
            let step = env.step(&actions[i * a..(i + 1) * a], obs)?;
            let sparse = step.sparse_reward.unwrap_or(0.0);
            self.rewards[i] = step.reward;
            self.sparse_rewards[i] = sparse;
            self.terminated[i] = step.terminated;
            self.truncated[i] = step.truncated;
            self.dense_returns[i] += step.reward;
            self.sparse_returns[i] += sparse;
            if step.warning.is_some() {
                self.warnings += 1;
            }
            if step.terminated || step.truncated {
                self.finished.push(EpisodeSummary {
                    env_index: i,
                    dense_return: self.dense_returns[i],
                    sparse_return: self.sparse.then_some(self.sparse_returns[i]),
                    length: env.elapsed_steps(),
                    terminated: step.terminated,
                    warning: step.warning.is_some(),
                });
                self.final_obs[i * d..(i + 1) * d].copy_from_slice(obs);
                if let Some(s) = env.reward_state() {
                    self.final_reward_states[i] = s;
                }
                env.reset(None, obs)?;
                self.dense_returns[i] = 0.0;
                self.sparse_returns[i] = 0.0;
            }
        }
        self.read_reward_states();
        Ok(())
    }

    /// Reads every env's sparse-reward state into `reward_states`.
    fn read_reward_states(&mut self) {
        if self.reward_state_dim == 0 {
            return;
        }
        for (s, env) in self.reward_states.iter_mut().zip(&self.envs) {
            *s = env.reward_state().unwrap_or(0.0);
        }
    }

    /// Entries of the sparse reward's state per env: 1 where the envs' sparse reward has a
    /// state the observation does not show, else 0.
    pub fn reward_state_dim(&self) -> usize {
        self.reward_state_dim
    }

    /// The sparse reward's states now, `E x reward_state_dim`.
    pub fn reward_states(&self) -> &[f64] {
        &self.reward_states
    }

    /// The sparse reward's state at the end of env i's episode, if it ended on the last step.
    pub fn final_reward_state(&self, i: usize) -> Option<&[f64]> {
        let k = self.reward_state_dim;
        (self.terminated[i] || self.truncated[i])
            .then(|| &self.final_reward_states[i * k..(i + 1) * k])
    }

    /// Current observations, `E x obs_dim`.
    pub fn obs(&self) -> &[f64] {
        &self.obs
    }

    /// The last observation of env i's episode, if it ended on the last step.
    pub fn final_obs(&self, i: usize) -> Option<&[f64]> {
        let d = self.spec.obs_dim;
        (self.terminated[i] || self.truncated[i]).then(|| &self.final_obs[i * d..(i + 1) * d])
    }

    /// Dense rewards of the last step.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// Sparse rewards of the last step, when the envs carry a sparse reward.
    pub fn sparse_rewards(&self) -> Option<&[f64]> {
        self.sparse.then_some(&self.sparse_rewards[..])
    }

    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// Episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<EpisodeSummary> {
        std::mem::take(&mut self.finished)
    }

    /// Steps ended by a simulator warning, in all.
    pub fn warnings(&self) -> u64 {
        self.warnings
    }
}
