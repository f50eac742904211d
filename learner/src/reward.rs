//! The reward the policy is trained on: the paper's objective, written once
//! ([`shaped_reward`]), what each algorithm reads of it ([`training_reward`]), the lambda1
//! schedule, and the optional scaling by the running std of the discounted return.

use std::collections::HashMap;

use pofd_core::chunk::Chunk;
use pofd_core::normalizer::RunningMoments;
use pofd_discriminator::minus_log_d;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, Decay, TrainParams};

/// POfD's shaped reward (the paper's eq. 9, Algorithm 1 step 4):
/// `r'(s, a) = r(s, a) - lambda1 * log D(s, a)`, with `-log D = softplus(-logit)` so that it
/// is finite for every logit. `r` is the environment's (sparse) reward.
pub fn shaped_reward(env_reward: f64, logit: f64, lambda1: f64) -> f64 {
    env_reward + lambda1 * minus_log_d(logit)
}

/// Which shaping term D's logit becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shaping {
    /// The paper's `-log D`.
    MinusLogD,
    /// `log((1 - D) / D) = -logit`, the reward of Kostrikov et al. (2019) beside the absorbing
    /// state (`discriminator.absorbing`): zero where D cannot tell the policy from the
    /// demonstration, so neither living nor ending is paid for by itself.
    LogRatio,
}

impl Shaping {
    fn reward(self, env_reward: f64, logit: f64, lambda1: f64) -> f64 {
        match self {
            Shaping::MinusLogD => shaped_reward(env_reward, logit, lambda1),
            Shaping::LogRatio => env_reward - lambda1 * logit,
        }
    }
}

/// The reward one step is trained on, before scaling (docs/METHOD.md, baselines): `ppo`
/// reads the environment reward alone, `pofd` the shaped reward, `gail` the shaped reward
/// with the environment reward dropped, the off-policy methods the environment reward as
/// their replay keeps it. `logit` is D's on the step (none without D).
pub fn training_reward(
    algo: Algo,
    shaping: Shaping,
    env_reward: f64,
    logit: Option<f64>,
    lambda1: f64,
) -> f64 {
    let env = match algo {
        Algo::Gail => 0.0,
        _ => env_reward,
    };
    match (algo, logit) {
        (Algo::Pofd | Algo::Gail, Some(z)) => shaping.reward(env, z, lambda1),
        _ => env,
    }
}

impl TrainParams {
    /// The weight of the shaping reward after `env_steps` (0 for `ppo`). `gail` keeps
    /// lambda1 constant: its reward is the shaping term alone, so a decay would only scale it
    /// down to nothing.
    pub fn lambda1(&self, env_steps: u64) -> f64 {
        let c = &self.config;
        let d = &c.pofd;
        match c.algo {
            Algo::Ppo | Algo::Dqfd | Algo::Ddpgfd | Algo::Sac | Algo::Rlpd => 0.0,
            Algo::Gail => d.lambda1,
            Algo::Pofd => d.schedule.at(
                d.lambda1,
                d.lambda1_floor,
                Decay {
                    start: d.decay_start,
                    steps: d.decay_steps,
                },
                c.steps,
                env_steps,
            ),
        }
    }
}

/// Scales rewards by the running std of each env's discounted return (VecNormalize).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub moments: Option<RunningMoments>,
    #[serde(skip)]
    returns: HashMap<(u32, usize), f64>,
}

/// One actor-env's running discounted return, as a checkpoint keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningReturn {
    pub actor: u32,
    pub env: usize,
    pub value: f64,
}

impl RewardScaler {
    /// Each actor-env's running discounted return, in order: a learner restarted under
    /// `pofd up` needs them to scale the next rewards as the killed one would have (the
    /// actors' episodes go on across the restart).
    pub fn running_returns(&self) -> Vec<RunningReturn> {
        let mut all: Vec<RunningReturn> = self
            .returns
            .iter()
            .map(|(&(actor, env), &value)| RunningReturn { actor, env, value })
            .collect();
        all.sort_by_key(|r| (r.actor, r.env));
        all
    }

    pub fn restore_running_returns(&mut self, returns: &[RunningReturn]) {
        self.returns = returns
            .iter()
            .map(|r| ((r.actor, r.env), r.value))
            .collect();
    }

    pub fn scale(&mut self, chunk: &Chunk, rewards: &mut [f64], gamma: f64, clip: f64) {
        let moments = self.moments.get_or_insert_with(|| RunningMoments::new(1));
        let e = chunk.num_envs;
        let mut seen = Vec::with_capacity(rewards.len());
        for (i, r) in rewards.iter().enumerate() {
            let ret = self.returns.entry((chunk.actor_id, i % e)).or_insert(0.0);
            *ret = *ret * gamma + r;
            seen.push(*ret);
            if chunk.terminated[i] || chunk.truncated[i] {
                *ret = 0.0;
            }
        }
        moments.update(&seen);
        let std = (moments.var[0] + 1e-8).sqrt();
        for r in rewards.iter_mut() {
            *r = (*r / std).clamp(-clip, clip);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reward(algo: Algo, env: f64, logit: f64) -> f64 {
        training_reward(algo, Shaping::MinusLogD, env, Some(logit), 0.5)
    }

    #[test]
    fn gail_ignores_the_environment_reward_and_ppo_ignores_d() {
        for logit in [-3.0, 0.0, 4.0] {
            for env in [0.0, 1.0, -5.0] {
                assert_eq!(reward(Algo::Ppo, env, logit), env);
                assert_eq!(
                    reward(Algo::Gail, env, logit),
                    reward(Algo::Gail, 0.0, logit)
                );
                let (pofd, gail) = (
                    reward(Algo::Pofd, env, logit),
                    reward(Algo::Gail, env, logit),
                );
                assert!((pofd - (env + gail)).abs() < 1e-12, "pofd = env + shaping");
                assert_eq!(pofd, shaped_reward(env, logit, 0.5));
            }
        }
        // Expert-like pairs (negative logit: D near 0) earn more than policy-like ones.
        assert!(reward(Algo::Pofd, 0.0, -3.0) > reward(Algo::Pofd, 0.0, 3.0));
        // Without D (no logit), pofd trains on the environment reward, gail on nothing.
        let no_d = |algo| training_reward(algo, Shaping::MinusLogD, 2.0, None, 0.5);
        assert_eq!((no_d(Algo::Pofd), no_d(Algo::Gail)), (2.0, 0.0));
    }

    #[test]
    fn the_log_ratio_is_zero_where_d_cannot_tell() {
        let reward =
            |algo, env, logit| training_reward(algo, Shaping::LogRatio, env, Some(logit), 0.5);
        assert_eq!(reward(Algo::Gail, 5.0, 0.0), 0.0);
        assert_eq!(reward(Algo::Gail, 0.0, -2.0), 1.0);
        assert_eq!(reward(Algo::Pofd, 1.0, 2.0), 0.0);
        assert_eq!(reward(Algo::Ppo, 1.0, 2.0), 1.0);
    }
}
