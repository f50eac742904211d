//! The off-policy methods' settings: the replay memory (`[replay]`) and DQfD's (`[dqfd]`).
//! The discount is `gae.gamma`, shared with the on-policy methods; an iteration is one
//! rollout (`envs` x `rollout.steps` env steps, SB3's `train_freq`), after which the learner
//! takes `updates_per_step` gradient steps per env step collected.

use serde::{Deserialize, Serialize};

use crate::Error;

/// The replay memory, prioritised as Schaul et al. (2016, proportional variant) and DQfD
/// keep it: the demonstration's transitions stay for the whole run, the agent's own fill the
/// rest of `capacity` first in, first out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Transitions held, the demonstration's included.
    pub capacity: usize,
    /// Priority exponent: 0 samples uniformly.
    pub alpha: f64,
    /// Importance-sampling exponent at the start, annealed linearly to 1 at the end.
    pub beta: f64,
    /// Added to every priority, so that no transition is never drawn again.
    pub epsilon: f64,
    /// Added to the priorities of the demonstration's transitions (DQfD's epsilon_d).
    pub demo_bonus: f64,
    /// Steps of the n-step return kept beside the 1-step one.
    pub n: usize,
}

impl Default for ReplayConfig {
    /// DQfD's (Hester et al. 2018, table 1 and section 3): alpha 0.4, beta 0.6, epsilon
    /// 0.001, demonstration bonus 1.0, n = 10; a memory of 100k transitions (CartPole's).
    fn default() -> Self {
        ReplayConfig {
            capacity: 100_000,
            alpha: 0.4,
            beta: 0.6,
            epsilon: 1e-3,
            demo_bonus: 1.0,
            n: 10,
        }
    }
}

/// DQfD (Hester et al. 2018): double DQN with a dueling head and a target network on
/// 1-step and n-step TD losses, a large-margin loss on the demonstration's actions, L2, and
/// a pre-training phase on the demonstration alone. Without a demonstration it is that DQN
/// (double, dueling, prioritised n-step replay) and nothing else.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqfdConfig {
    pub lr: f64,
    /// Transitions per gradient step.
    pub minibatch: usize,
    /// Gradient steps per env step collected.
    pub updates_per_step: f64,
    /// No gradient step before the memory holds this many transitions.
    pub learning_starts: usize,
    /// The target network is the online one, copied every this many gradient steps.
    pub target_every: usize,
    /// Weight of the n-step TD loss (lambda_1 in Hester et al.; named so here because the
    /// paper's lambda1 is POfD's shaping weight).
    pub lambda_n: f64,
    /// Weight of the large-margin loss on demonstration transitions (lambda_2 there).
    pub lambda_e: f64,
    /// The margin l(a_E, a) for actions other than the demonstrated one.
    pub margin: f64,
    /// Weight of the L2 penalty on the parameters (lambda_3 there).
    pub l2: f64,
    /// Gradient steps on the demonstration alone before any interaction.
    pub pretrain_steps: usize,
    /// Epsilon-greedy exploration: from `epsilon_start` down to `epsilon_end`, linearly over
    /// the first `epsilon_fraction` of the run's env steps.
    pub epsilon_start: f64,
    pub epsilon_end: f64,
    pub epsilon_fraction: f64,
    /// Gradients are clipped to this global norm.
    pub max_grad_norm: f64,
}

impl Default for DqfdConfig {
    /// DQfD's loss weights (lambda_n 1, lambda_e 1, margin 0.8, L2 1e-5); the rest as
    /// rl-baselines3-zoo tunes DQN for CartPole-v1 (minibatch 64, 128 gradient steps per 256
    /// env steps, 1000 steps before learning, epsilon 1 -> 0.04 over 16% of the run,
    /// gradients clipped at 10) but for the learning rate: the zoo's 2.3e-3 left 2 of 6
    /// tuning seeds (10-15, 100k steps) below 450 at the end, 1e-3 none.
    fn default() -> Self {
        DqfdConfig {
            lr: 1e-3,
            minibatch: 64,
            updates_per_step: 0.5,
            learning_starts: 1000,
            target_every: 128,
            lambda_n: 1.0,
            lambda_e: 1.0,
            margin: 0.8,
            l2: 1e-5,
            pretrain_steps: 10_000,
            epsilon_start: 1.0,
            epsilon_end: 0.04,
            epsilon_fraction: 0.16,
            max_grad_norm: 10.0,
        }
    }
}

impl DqfdConfig {
    /// Exploration after `env_steps` of a run of `steps`.
    pub fn epsilon(&self, env_steps: u64, steps: u64) -> f64 {
        let span = self.epsilon_fraction * steps as f64;
        let done = if span > 0.0 {
            (env_steps as f64 / span).min(1.0)
        } else {
            1.0
        };
        self.epsilon_start + done * (self.epsilon_end - self.epsilon_start)
    }

    /// The first bad setting of `[dqfd]` or `[replay]`, named.
    pub fn check(&self, replay: &ReplayConfig) -> Result<(), Error> {
        let bad = |msg: String| Err(Error::Config(msg));
        for (name, v) in [
            ("dqfd.lr", self.lr),
            ("dqfd.updates_per_step", self.updates_per_step),
            ("dqfd.max_grad_norm", self.max_grad_norm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be a positive number, got {v}"));
            }
        }
        for (name, v) in [
            ("dqfd.lambda_n", self.lambda_n),
            ("dqfd.lambda_e", self.lambda_e),
            ("dqfd.margin", self.margin),
            ("dqfd.l2", self.l2),
            ("replay.alpha", replay.alpha),
            ("replay.demo_bonus", replay.demo_bonus),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a non-negative number, got {v}"));
            }
        }
        for (name, v) in [
            ("dqfd.epsilon_start", self.epsilon_start),
            ("dqfd.epsilon_end", self.epsilon_end),
            ("dqfd.epsilon_fraction", self.epsilon_fraction),
            ("replay.beta", replay.beta),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        if !(replay.epsilon.is_finite() && replay.epsilon > 0.0) {
            return bad(format!(
                "replay.epsilon must be a positive number, got {}",
                replay.epsilon
            ));
        }
        if self.minibatch == 0 || self.target_every == 0 {
            return bad("dqfd.minibatch and dqfd.target_every must be positive".into());
        }
        if !(1..=100).contains(&replay.n) {
            return bad(format!("replay.n must be in 1..=100, got {}", replay.n));
        }
        if replay.capacity < self.minibatch || replay.capacity > 100_000_000 {
            return bad(format!(
                "replay.capacity must be in dqfd.minibatch ({})..=100000000, got {}",
                self.minibatch, replay.capacity
            ));
        }
        Ok(())
    }
}
