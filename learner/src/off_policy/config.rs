//! The off-policy methods' settings: the replay memory (`[replay]`), DQfD's (`[dqfd]`),
//! DDPGfD's (`[ddpgfd]`), SAC's (`[sac]`) and RLPD's changes to it (`[rlpd]`).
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

/// A linear schedule from `start` to `end` over the first `fraction` of a run of `steps`.
fn linear(start: f64, end: f64, fraction: f64, env_steps: u64, steps: u64) -> f64 {
    let span = fraction * steps as f64;
    let done = if span > 0.0 {
        (env_steps as f64 / span).min(1.0)
    } else {
        1.0
    };
    start + done * (end - start)
}

fn bad(msg: String) -> Result<(), Error> {
    Err(fail(msg))
}

fn fail(msg: String) -> Error {
    Error::Config(msg)
}

fn positive(settings: &[(&str, f64)]) -> Result<(), Error> {
    for &(name, v) in settings {
        if !(v.is_finite() && v > 0.0) {
            return bad(format!("{name} must be a positive number, got {v}"));
        }
    }
    Ok(())
}

fn non_negative(settings: &[(&str, f64)]) -> Result<(), Error> {
    for &(name, v) in settings {
        if !(v.is_finite() && v >= 0.0) {
            return bad(format!("{name} must be a non-negative number, got {v}"));
        }
    }
    Ok(())
}

fn fraction(settings: &[(&str, f64)]) -> Result<(), Error> {
    for &(name, v) in settings {
        if !(0.0..=1.0).contains(&v) {
            return bad(format!("{name} must be in [0, 1], got {v}"));
        }
    }
    Ok(())
}

impl ReplayConfig {
    /// The first bad setting of `[replay]`, named; `minibatch` is the method's draw.
    pub fn check(&self, minibatch: (&str, usize)) -> Result<(), Error> {
        non_negative(&[
            ("replay.alpha", self.alpha),
            ("replay.demo_bonus", self.demo_bonus),
        ])?;
        fraction(&[("replay.beta", self.beta)])?;
        positive(&[("replay.epsilon", self.epsilon)])?;
        if !(1..=100).contains(&self.n) {
            return bad(format!("replay.n must be in 1..=100, got {}", self.n));
        }
        let (name, minibatch) = minibatch;
        if self.capacity < minibatch || self.capacity > 100_000_000 {
            return bad(format!(
                "replay.capacity must be in {name} ({minibatch})..=100000000, got {}",
                self.capacity
            ));
        }
        Ok(())
    }
}

impl DqfdConfig {
    /// Exploration after `env_steps` of a run of `steps`.
    pub fn epsilon(&self, env_steps: u64, steps: u64) -> f64 {
        linear(
            self.epsilon_start,
            self.epsilon_end,
            self.epsilon_fraction,
            env_steps,
            steps,
        )
    }

    /// The first bad setting of `[dqfd]` or `[replay]`, named.
    pub fn check(&self, replay: &ReplayConfig) -> Result<(), Error> {
        positive(&[
            ("dqfd.lr", self.lr),
            ("dqfd.updates_per_step", self.updates_per_step),
            ("dqfd.max_grad_norm", self.max_grad_norm),
        ])?;
        non_negative(&[
            ("dqfd.lambda_n", self.lambda_n),
            ("dqfd.lambda_e", self.lambda_e),
            ("dqfd.margin", self.margin),
            ("dqfd.l2", self.l2),
        ])?;
        fraction(&[
            ("dqfd.epsilon_start", self.epsilon_start),
            ("dqfd.epsilon_end", self.epsilon_end),
            ("dqfd.epsilon_fraction", self.epsilon_fraction),
        ])?;
        if self.minibatch == 0 || self.target_every == 0 {
            return bad("dqfd.minibatch and dqfd.target_every must be positive".into());
        }
        replay.check(("dqfd.minibatch", self.minibatch))
    }
}

/// DDPGfD (Vecerik et al. 2017): DDPG's deterministic actor and critic with soft target
/// updates, on 1-step and n-step critic losses with L2 on both networks, fed from the
/// prioritised memory that keeps the demonstration. Without a demonstration and with
/// `lambda_n = 0` it is plain DDPG; `twin`, `policy_delay = 2` and `target_noise = 0.2` make
/// it TD3 (Fujimoto et al. 2018).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgfdConfig {
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Transitions per gradient step.
    pub minibatch: usize,
    /// Gradient steps per env step collected.
    pub updates_per_step: f64,
    /// No gradient step before the memory holds this many transitions.
    pub learning_starts: usize,
    /// Soft target updates: theta' <- tau theta + (1 - tau) theta'.
    pub tau: f64,
    /// Weight of the n-step critic loss (lambda_1 in Vecerik et al.).
    pub lambda_n: f64,
    /// Weight of the L2 penalty on the actor's and the critic's parameters.
    pub l2: f64,
    /// Exploration: Gaussian noise on the deterministic action, its standard deviation in
    /// units of half the action range, from `noise_start` to `noise_end` linearly over the
    /// first `noise_fraction` of the run.
    pub noise_start: f64,
    pub noise_end: f64,
    pub noise_fraction: f64,
    /// Two critics, the smaller target value bootstrapped (TD3's clipped double Q).
    pub twin: bool,
    /// The actor and the targets step every this many critic steps.
    pub policy_delay: usize,
    /// TD3's target smoothing: noise of this standard deviation (in [-1, 1] action units),
    /// clipped to `target_noise_clip`, on the target actor's action; 0 is DDPG's none.
    pub target_noise: f64,
    pub target_noise_clip: f64,
    /// Gradient steps on the demonstration alone before any interaction (DDPGfD has none).
    pub pretrain_steps: usize,
}

impl Default for DdpgfdConfig {
    /// DDPG as rl-baselines3-zoo runs it on MuJoCo (minibatch 256, one gradient step per
    /// env step, 10k steps before learning, Gaussian noise 0.1, tau 0.005, Adam 1e-3), with
    /// DDPGfD's n-step loss (lambda_n 1) and L2 (1e-5). The actor and the critic have
    /// `policy.hidden`'s widths (64x64 by default, where SB3 runs 400x300: a gradient step
    /// of 256 rows costs 0.8 ms at 64x64 against 7.5 ms at 256x256 on one core).
    fn default() -> Self {
        DdpgfdConfig {
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            minibatch: 256,
            updates_per_step: 1.0,
            learning_starts: 10_000,
            tau: 0.005,
            lambda_n: 1.0,
            l2: 1e-5,
            noise_start: 0.1,
            noise_end: 0.1,
            noise_fraction: 1.0,
            twin: false,
            policy_delay: 1,
            target_noise: 0.0,
            target_noise_clip: 0.5,
            pretrain_steps: 0,
        }
    }
}

impl DdpgfdConfig {
    /// The exploration noise after `env_steps` of a run of `steps`.
    pub fn noise(&self, env_steps: u64, steps: u64) -> f64 {
        linear(
            self.noise_start,
            self.noise_end,
            self.noise_fraction,
            env_steps,
            steps,
        )
    }

    /// The first bad setting of `[ddpgfd]` or `[replay]`, named.
    pub fn check(&self, replay: &ReplayConfig) -> Result<(), Error> {
        positive(&[
            ("ddpgfd.actor_lr", self.actor_lr),
            ("ddpgfd.critic_lr", self.critic_lr),
            ("ddpgfd.updates_per_step", self.updates_per_step),
        ])?;
        non_negative(&[
            ("ddpgfd.lambda_n", self.lambda_n),
            ("ddpgfd.l2", self.l2),
            ("ddpgfd.noise_start", self.noise_start),
            ("ddpgfd.noise_end", self.noise_end),
            ("ddpgfd.target_noise", self.target_noise),
            ("ddpgfd.target_noise_clip", self.target_noise_clip),
        ])?;
        fraction(&[
            ("ddpgfd.tau", self.tau),
            ("ddpgfd.noise_fraction", self.noise_fraction),
        ])?;
        if self.tau == 0.0 {
            return bad("ddpgfd.tau must be above 0 (the targets would never move)".into());
        }
        if self.minibatch == 0 || self.policy_delay == 0 {
            return bad("ddpgfd.minibatch and ddpgfd.policy_delay must be positive".into());
        }
        replay.check(("ddpgfd.minibatch", self.minibatch))
    }
}

/// SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", the version
/// that tunes its entropy temperature): a tanh-squashed Gaussian policy, `critics` critics
/// (two: clipped double Q) with soft-updated targets, and the temperature alpha stepped
/// towards a target entropy. It draws uniformly from the memory: `[replay]`'s capacity
/// applies, its priorities do not. Without a demonstration this is plain SAC; with one, the
/// demonstration's transitions sit in the memory and are drawn like the agent's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub temperature_lr: f64,
    /// Transitions per gradient step.
    pub minibatch: usize,
    /// Critic steps per env step collected.
    pub updates_per_step: f64,
    /// No gradient step before the memory holds this many transitions.
    pub learning_starts: usize,
    /// Soft target updates after every critic step: theta' <- tau theta + (1 - tau) theta'.
    pub tau: f64,
    /// alpha before the first step.
    pub init_temperature: f64,
    /// The entropy alpha is tuned towards, per action dimension (so -1 is SB3's -dim).
    pub target_entropy: f64,
    /// Whether the critics' target includes the next action's entropy bonus,
    /// -gamma alpha log pi(a' | s').
    pub backup_entropy: bool,
    /// Critics, each with its target; the target and the actor take their minimum.
    pub critics: usize,
}

impl Default for SacConfig {
    /// SB3's and CleanRL's SAC for MuJoCo (Adam 3e-4 throughout, minibatch 256, one
    /// gradient step per env step, tau 0.005, alpha from 1 towards -dim, twin critics), with
    /// rl-baselines3-zoo's 10k steps before learning. The networks have `policy.hidden`'s
    /// widths with tanh between layers (SB3 runs 256x256 with ReLU).
    fn default() -> Self {
        SacConfig {
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            temperature_lr: 3e-4,
            minibatch: 256,
            updates_per_step: 1.0,
            learning_starts: 10_000,
            tau: 0.005,
            init_temperature: 1.0,
            target_entropy: -1.0,
            backup_entropy: true,
            critics: 2,
        }
    }
}

/// RLPD (Ball, Smith, Kostrikov and Levine 2023): SAC with symmetric sampling (a share of
/// every minibatch from the demonstration, the rest from the agent's own transitions), a
/// LayerNorm in the critics, an ensemble of critics whose target is the minimum of a random
/// subset, and `updates_per_step` (G, the update-to-data ratio) critic steps per env step,
/// the actor and alpha stepping once per env step. The SAC parts are `[sac]`'s but for
/// these, which replace theirs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RlpdConfig {
    /// Critics in the ensemble (RLPD's published setting: 10).
    pub critics: usize,
    /// The target is the minimum over a random subset of this many target critics (2).
    pub target_subset: usize,
    pub layer_norm: bool,
    /// The share of every minibatch drawn from the demonstration (symmetric: 0.5).
    pub demo_share: f64,
    /// G: critic steps per env step (published: 20).
    pub updates_per_step: f64,
    /// Per action dimension (RLPD's code: -dim / 2).
    pub target_entropy: f64,
}

impl Default for RlpdConfig {
    /// RLPD's choices but for the ensemble and G, cut to fit a 2-core machine (the
    /// published 10 critics and G = 20 take 200 critic steps per env step, against SAC's 2):
    /// 4 critics, a subset of 2, G = 2.
    fn default() -> Self {
        RlpdConfig {
            critics: 4,
            target_subset: 2,
            layer_norm: true,
            demo_share: 0.5,
            updates_per_step: 2.0,
            target_entropy: -0.5,
        }
    }
}

/// What the SAC method runs by: `[sac]`, with `[rlpd]`'s changes for RLPD, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct SacSettings {
    pub sac: SacConfig,
    /// The subset of target critics whose minimum is the target (all of them for SAC).
    pub target_subset: usize,
    pub layer_norm: bool,
    /// 0: draw uniformly from the whole memory.
    pub demo_share: f64,
    /// Critic steps per actor and alpha step: 1 for SAC, G for RLPD (once per env step).
    pub policy_delay: usize,
    /// The actor maximises the ensemble's mean (RLPD) rather than its minimum (SAC).
    pub actor_mean_q: bool,
}

impl SacConfig {
    /// The first bad setting of `[sac]` (and `[rlpd]` for RLPD), named; the checked settings.
    pub fn check(
        &self,
        rlpd: Option<&RlpdConfig>,
        replay: &ReplayConfig,
    ) -> Result<SacSettings, Error> {
        positive(&[
            ("sac.actor_lr", self.actor_lr),
            ("sac.critic_lr", self.critic_lr),
            ("sac.temperature_lr", self.temperature_lr),
            ("sac.updates_per_step", self.updates_per_step),
            ("sac.init_temperature", self.init_temperature),
        ])?;
        fraction(&[("sac.tau", self.tau)])?;
        if self.tau == 0.0 {
            return Err(fail(
                "sac.tau must be above 0 (the targets would never move)".into(),
            ));
        }
        if !self.target_entropy.is_finite() {
            return Err(fail(format!(
                "sac.target_entropy must be finite, got {}",
                self.target_entropy
            )));
        }
        if self.minibatch == 0 || !(1..=64).contains(&self.critics) {
            return Err(fail(format!(
                "sac.minibatch must be positive and sac.critics in 1..=64, got {} and {}",
                self.minibatch, self.critics
            )));
        }
        replay.check(("sac.minibatch", self.minibatch))?;
        let Some(r) = rlpd else {
            return Ok(SacSettings {
                target_subset: self.critics,
                layer_norm: false,
                demo_share: 0.0,
                policy_delay: 1,
                actor_mean_q: false,
                sac: self.clone(),
            });
        };
        positive(&[("rlpd.updates_per_step", r.updates_per_step)])?;
        fraction(&[("rlpd.demo_share", r.demo_share)])?;
        if !r.target_entropy.is_finite() {
            return Err(fail(format!(
                "rlpd.target_entropy must be finite, got {}",
                r.target_entropy
            )));
        }
        if !(1..=64).contains(&r.critics) || !(1..=r.critics).contains(&r.target_subset) {
            return Err(fail(format!(
                "rlpd.critics must be in 1..=64 and rlpd.target_subset in 1..=critics, got {} \
                 and {}",
                r.critics, r.target_subset
            )));
        }
        Ok(SacSettings {
            sac: SacConfig {
                critics: r.critics,
                updates_per_step: r.updates_per_step,
                target_entropy: r.target_entropy,
                ..self.clone()
            },
            target_subset: r.target_subset,
            layer_norm: r.layer_norm,
            demo_share: r.demo_share,
            policy_delay: (r.updates_per_step.round() as usize).max(1),
            actor_mean_q: true,
        })
    }
}
