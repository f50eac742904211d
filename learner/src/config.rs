//! The training configuration. Every field has a default close to Stable-Baselines3's PPO;
//! presets and `--config` files are TOML with the same keys, and an unknown key is an error
//! that names it. [`TrainConfig::check`] validates everything once into [`TrainParams`].

use pofd_core::policy::PolicyConfig;
use pofd_core::{Backend, EnvSpec};
use serde::{Deserialize, Serialize};

use crate::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    #[default]
    Ppo,
}

/// PPO hyperparameters (SB3 defaults, plus learning-rate annealing on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Steps per env per iteration (SB3's n_steps); the batch is this times the env count.
    pub rollout_steps: usize,
    pub epochs: usize,
    pub minibatch: usize,
    pub clip: f64,
    pub lr: f64,
    /// Linear decay of the learning rate to 0 over the run.
    pub anneal_lr: bool,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// Entropy bonus weight (the paper's lambda2).
    pub ent_coef: f64,
    pub vf_coef: f64,
    /// Global gradient-norm clip.
    pub max_grad_norm: f64,
    pub normalize_advantage: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            rollout_steps: 2048,
            epochs: 10,
            minibatch: 64,
            clip: 0.2,
            lr: 3e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantage: true,
        }
    }
}

/// Observation and reward normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NormalizeConfig {
    pub obs: bool,
    pub obs_clip: f64,
    /// Scale rewards by the running std of the discounted return (VecNormalize's reward).
    pub reward: bool,
    pub reward_clip: f64,
}

impl Default for NormalizeConfig {
    fn default() -> Self {
        NormalizeConfig {
            obs: true,
            obs_clip: 10.0,
            reward: true,
            reward_clip: 10.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub env: String,
    /// A sparse reward spec (`pofd_actor::SparseSpec` syntax); trains on it when set.
    pub sparse: Option<String>,
    pub algo: Algo,
    /// Total env steps.
    pub steps: u64,
    pub seed: u64,
    /// Envs stepped together in one thread.
    pub envs: usize,
    pub backend: Backend,
    /// Checkpoint every K iterations (0: only at the end).
    pub checkpoint_every: usize,
    pub policy: PolicyConfig,
    pub ppo: PpoConfig,
    pub normalize: NormalizeConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            env: "CartPole-v1".into(),
            sparse: None,
            algo: Algo::Ppo,
            steps: 1_000_000,
            seed: 0,
            envs: 1,
            backend: Backend::Flex,
            checkpoint_every: 0,
            policy: PolicyConfig::default(),
            ppo: PpoConfig::default(),
            normalize: NormalizeConfig::default(),
        }
    }
}

/// A [`TrainConfig`] that passed [`TrainConfig::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainParams {
    pub config: TrainConfig,
    pub spec: &'static EnvSpec,
    /// Env steps per iteration.
    pub batch: usize,
    pub iterations: usize,
}

impl TrainConfig {
    /// Parses TOML, refusing unknown keys and wrong types with the key named.
    pub fn from_toml(text: &str) -> Result<TrainConfig, Error> {
        toml::from_str(text).map_err(|e| Error::Config(e.to_string()))
    }

    pub fn check(self) -> Result<TrainParams, Error> {
        let spec = pofd_core::env::spec(&self.env)?;
        let bad = |msg: String| Err(Error::Config(msg));
        self.policy.check()?;
        let p = &self.ppo;
        if self.envs == 0 || self.envs > 4096 {
            return bad(format!("envs must be in 1..=4096, got {}", self.envs));
        }
        if p.rollout_steps == 0 || p.epochs == 0 || p.minibatch == 0 {
            return bad("ppo.rollout_steps, ppo.epochs and ppo.minibatch must be positive".into());
        }
        let batch = p.rollout_steps * self.envs;
        if p.minibatch > batch {
            return bad(format!(
                "ppo.minibatch ({}) is larger than a batch ({} steps x {} envs)",
                p.minibatch, p.rollout_steps, self.envs
            ));
        }
        let positive = [
            ("ppo.clip", p.clip),
            ("ppo.lr", p.lr),
            ("ppo.max_grad_norm", p.max_grad_norm),
            ("normalize.obs_clip", self.normalize.obs_clip),
            ("normalize.reward_clip", self.normalize.reward_clip),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number, got {v}"));
            }
        }
        for (name, v) in [("ppo.gamma", p.gamma), ("ppo.gae_lambda", p.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        for (name, v) in [("ppo.ent_coef", p.ent_coef), ("ppo.vf_coef", p.vf_coef)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a non-negative number, got {v}"));
            }
        }
        if self.steps < batch as u64 {
            return bad(format!(
                "steps ({}) is less than one iteration ({batch} env steps)",
                self.steps
            ));
        }
        let iterations = (self.steps / batch as u64) as usize;
        Ok(TrainParams {
            config: self,
            spec,
            batch,
            iterations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_overrides_defaults_and_refuses_unknown_keys() {
        let c = TrainConfig::from_toml("env = 'Hopper-v4'\n[ppo]\nlr = 1e-3\n").unwrap();
        assert_eq!(c.env, "Hopper-v4");
        assert_eq!(c.ppo.lr, 1e-3);
        assert_eq!(c.ppo.epochs, 10);
        let err = TrainConfig::from_toml("[ppo]\nlearning_rate = 1e-3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("learning_rate"), "{err}");
        let err = TrainConfig::from_toml("envs = 'four'\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("envs"), "{err}");
    }

    #[test]
    fn check_names_the_bad_value() {
        let mut c = TrainConfig::default();
        c.ppo.gamma = 1.5;
        assert!(c.check().unwrap_err().to_string().contains("ppo.gamma"));
        let c = TrainConfig {
            env: "Nope-v1".into(),
            ..TrainConfig::default()
        };
        assert!(c.check().unwrap_err().to_string().contains("Nope-v1"));
        let mut c = TrainConfig::default();
        c.ppo.minibatch = 5000;
        assert!(c.check().unwrap_err().to_string().contains("minibatch"));
        let p = TrainConfig {
            steps: 10_000,
            envs: 2,
            ..TrainConfig::default()
        }
        .check()
        .unwrap();
        assert_eq!((p.batch, p.iterations), (4096, 2));
    }
}
