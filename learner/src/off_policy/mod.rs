//! The off-policy methods, beside the on-policy ones in the same [`Learner`](crate::Learner):
//! actors are unchanged but for how they act (the weights they get say so:
//! [`Acting::Greedy`](pofd_core::policy::Acting) with the current epsilon), and each
//! iteration's chunks become replay transitions instead of one on-policy batch.
//!
//! - [`config`]: `[replay]` and `[dqfd]`.
//! - [`replay`]: the prioritised memory, the demonstration's transitions held for good.
//! - [`nstep`]: chunks and demonstrations into transitions with n-step returns.
//! - [`dqfd`]: DQfD's network, objective and gradient step.
//! - [`state`]: the learner's off-policy state as checkpoint bytes.

pub mod config;
pub mod dqfd;
pub mod nstep;
pub mod replay;
pub mod state;

use burn::tensor::Device;
use pofd_core::chunk::Chunk;
use pofd_core::demo::Demonstration;
use pofd_core::policy::{ActionKind, Agent};

use crate::{Error, TrainParams};
use dqfd::{Dqfd, DqfdStats};
use nstep::{NStep, Streams};
use replay::{Replay, Transitions};

/// An off-policy learner's state: the method, the streams being cut into transitions, and
/// the gradient steps owed (fractional `updates_per_step`).
pub struct OffPolicy {
    pub dqfd: Dqfd,
    nstep: NStep,
    streams: Streams,
    owed: f64,
}

impl OffPolicy {
    /// DQfD for `params`, its memory holding the demonstration's transitions (paid the
    /// reward the run trains on) when there is one.
    pub fn new(
        params: &TrainParams,
        demos: Option<&Demonstration>,
        device: &Device,
    ) -> Result<OffPolicy, Error> {
        let cfg = &params.config;
        let spec = params.spec;
        let ActionKind::Discrete { n } = ActionKind::of(spec) else {
            return Err(Error::Config(format!(
                "algo dqfd needs discrete actions; {} has continuous ones",
                spec.id
            )));
        };
        let nstep = NStep {
            n: cfg.replay.n,
            gamma: cfg.gae.gamma,
        };
        let demo = match demos {
            Some(d) => {
                let rewards = match &params.sparse {
                    Some(sparse) => {
                        sparse.demo_rewards(&d.episode_lengths, spec.max_episode_steps)?
                    }
                    None => d.rewards.clone().ok_or_else(|| {
                        Error::Config(
                            "the demonstration has no per-step rewards (`rews`), which DQfD \
                             replays on the dense reward"
                                .into(),
                        )
                    })?,
                };
                nstep.demo(d, &rewards, spec.max_episode_steps)
            }
            None => Transitions::new(spec.obs_dim, 1),
        };
        let r = &cfg.replay;
        let replay = Replay::new(demo, r.capacity, r.alpha, r.epsilon, r.demo_bonus)?;
        let dqfd = Dqfd::new(
            spec.obs_dim,
            n,
            &cfg.policy.hidden,
            cfg.gae.gamma,
            cfg.dqfd.clone(),
            replay,
            device,
        );
        Ok(OffPolicy {
            dqfd,
            nstep,
            streams: Streams::default(),
            owed: 0.0,
        })
    }

    /// Importance-sampling exponent after `env_steps`: from `replay.beta` to 1 at the end.
    fn beta(params: &TrainParams, env_steps: u64) -> f64 {
        let b0 = params.config.replay.beta;
        b0 + (1.0 - b0) * (env_steps as f64 / params.config.steps as f64).min(1.0)
    }

    /// DQfD's pre-training: gradient steps on the demonstration alone, before any
    /// interaction. Returns the mean statistics.
    pub fn pretrain(
        &mut self,
        params: &TrainParams,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<DqfdStats, Error> {
        let steps = if self.dqfd.replay.demo_len() > 0 {
            self.dqfd.config.pretrain_steps
        } else {
            0
        };
        self.steps(steps, Self::beta(params, 0), rng)
    }

    fn steps(
        &mut self,
        count: usize,
        beta: f64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<DqfdStats, Error> {
        let mut sum = DqfdStats::default();
        for _ in 0..count {
            let s = self.dqfd.train_step(beta, rng)?;
            sum.loss += s.loss;
            sum.td_error += s.td_error;
            sum.n_step_td_error += s.n_step_td_error;
            sum.q += s.q;
            sum.margin_loss += s.margin_loss;
            sum.demo_drawn += s.demo_drawn;
        }
        let k = count.max(1) as f64;
        Ok(DqfdStats {
            updates: count,
            loss: sum.loss / k,
            td_error: sum.td_error / k,
            n_step_td_error: sum.n_step_td_error / k,
            q: sum.q / k,
            margin_loss: sum.margin_loss / k,
            demo_drawn: sum.demo_drawn / k,
            demo_priority: self.dqfd.replay.demo_priority_share(),
            beta,
            replay: self.dqfd.replay.len(),
            epsilon: 0.0,
        })
    }

    /// One iteration: the chunks' steps (paid `rewards`, one column per chunk) into the
    /// memory, then the gradient steps they earn once the memory holds enough.
    pub fn iterate(
        &mut self,
        params: &TrainParams,
        chunks: &[Chunk],
        rewards: &[Vec<f32>],
        env_steps: u64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<DqfdStats, Error> {
        let mut new = Transitions::new(params.spec.obs_dim, 1);
        let mut steps = 0;
        for (chunk, r) in chunks.iter().zip(rewards) {
            self.streams.extend(self.nstep, chunk, r, &mut new);
            steps += chunk.len();
        }
        self.dqfd.replay.extend(&new);
        let cfg = &self.dqfd.config;
        let ready = self.dqfd.replay.len() >= cfg.learning_starts.max(cfg.minibatch);
        let count = if ready {
            self.owed += cfg.updates_per_step * steps as f64;
            let whole = self.owed.floor();
            self.owed -= whole;
            whole as usize
        } else {
            0
        };
        self.steps(count, Self::beta(params, env_steps), rng)
    }

    /// The policy actors get after `env_steps`: greedy with the scheduled epsilon.
    pub fn acting_agent(&self, params: &TrainParams, env_steps: u64) -> Agent {
        let epsilon = self.dqfd.config.epsilon(env_steps, params.config.steps);
        self.dqfd.acting_agent(epsilon)
    }
}
