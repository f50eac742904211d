//! The off-policy methods, beside the on-policy ones in the same [`Learner`](crate::Learner):
//! actors are unchanged but for how they act (the weights they get say so:
//! [`Acting::Greedy`](pofd_core::policy::Acting) with the current epsilon, or
//! `Acting::Deterministic` with the current noise, or `Acting::Squashed`), and each
//! iteration's chunks become replay transitions instead of one on-policy batch.
//!
//! - [`config`]: `[replay]`, `[dqfd]` and `[ddpgfd]`.
//! - [`replay`]: the prioritised memory, the demonstration's transitions held for good.
//! - [`nstep`]: chunks and demonstrations into transitions with n-step returns.
//! - [`dqfd`]: DQfD's network, objective and gradient step.
//! - [`ddpgfd`]: DDPGfD's actor and critic(s), objectives and gradient step.
//! - [`sac`]: SAC's and RLPD's squashed-Gaussian actor, critic ensemble and temperature.
//! - [`state`]: the learner's off-policy state as checkpoint bytes.

pub mod config;
pub mod ddpgfd;
pub mod dqfd;
pub mod nstep;
pub mod replay;
pub mod sac;
pub mod state;

use burn::tensor::Device;
use pofd_core::chunk::Chunk;
use pofd_core::demo::Demonstration;
use pofd_core::policy::{ActionKind, Agent};

use crate::config::Algo;
use crate::{Error, TrainParams};
use ddpgfd::Ddpgfd;
use dqfd::Dqfd;
use nstep::{NStep, Streams};
use pofd_core::adam::Adam;
use replay::{Replay, Transitions};
use sac::Sac;

/// What the updates of one iteration did (means over its gradient steps).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OffPolicyStats {
    pub updates: usize,
    /// The Q-function's whole objective (DQfD's J(Q), DDPGfD's critic loss).
    pub loss: f64,
    /// |y_1 - Q(s, a)|: what the priorities are made of.
    pub td_error: f64,
    /// |y_n - Q(s, a)|; 0 where the n-step loss is off (`lambda_n` 0: no target is made).
    pub n_step_td_error: f64,
    /// Q(s, a) of the drawn transitions.
    pub q: f64,
    /// DQfD: the large-margin loss J_E over the demonstration's transitions drawn.
    pub margin_loss: f64,
    /// DDPGfD: the actor's loss, -Q(s, pi(s)) (plus its L2), over its steps; SAC's
    /// alpha log pi - Q.
    pub actor_loss: f64,
    /// SAC: the policy's entropy estimate, -log pi of its draws.
    pub entropy: f64,
    /// The share of drawn transitions that were the demonstration's.
    pub demo_drawn: f64,
    /// The share of the total priority the demonstration holds (after the updates).
    pub demo_priority: f64,
    /// The actors' exploration: DQfD's epsilon, DDPGfD's noise scale, SAC's temperature.
    pub exploration: f64,
    pub beta: f64,
    /// Transitions in the memory, the demonstration's included.
    pub replay: usize,
}

impl std::ops::AddAssign for OffPolicyStats {
    /// Sums the per-step parts (the means' numerators); the rest is the caller's.
    fn add_assign(&mut self, s: OffPolicyStats) {
        self.loss += s.loss;
        self.td_error += s.td_error;
        self.n_step_td_error += s.n_step_td_error;
        self.q += s.q;
        self.margin_loss += s.margin_loss;
        self.actor_loss += s.actor_loss;
        self.entropy += s.entropy;
        self.demo_drawn += s.demo_drawn;
    }
}

impl OffPolicyStats {
    fn mean(mut self, count: usize) -> OffPolicyStats {
        let k = count.max(1) as f64;
        for x in [
            &mut self.loss,
            &mut self.td_error,
            &mut self.n_step_td_error,
            &mut self.q,
            &mut self.margin_loss,
            &mut self.actor_loss,
            &mut self.entropy,
            &mut self.demo_drawn,
        ] {
            *x /= k;
        }
        self.updates = count;
        self
    }
}

/// When an off-policy method steps: the parts of its config the shared loop reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cadence {
    pub minibatch: usize,
    pub learning_starts: usize,
    /// Gradient steps per env step collected.
    pub updates_per_step: f64,
    /// Gradient steps on the demonstration alone before any interaction.
    pub pretrain_steps: usize,
    /// The learning rate reported in the metrics (DDPGfD's critic's).
    pub lr: f64,
}

/// What a checkpoint keeps of a method, in a fixed order: its parameter vectors (networks
/// and their targets), its optimisers, and the gradient steps taken.
pub struct Parts<'a> {
    pub networks: Vec<&'a [f32]>,
    pub optimizers: Vec<&'a Adam>,
    pub updates: u64,
}

/// [`Parts`] to restore into, each optimiser with the length of the vector it steps.
pub struct PartsMut<'a> {
    pub networks: Vec<&'a mut Vec<f32>>,
    pub optimizers: Vec<(&'a mut Adam, usize)>,
    pub updates: &'a mut u64,
}

impl<'a> Parts<'a> {
    /// `networks`, then each critic beside its target; `optimizers`, then the critics'.
    pub fn with_critics(
        mut networks: Vec<&'a [f32]>,
        (critics, targets): (&'a [Vec<f32>], &'a [Vec<f32>]),
        mut optimizers: Vec<&'a Adam>,
        critic_adams: &'a [Adam],
        updates: u64,
    ) -> Parts<'a> {
        for (c, t) in critics.iter().zip(targets) {
            networks.push(c);
            networks.push(t);
        }
        optimizers.extend(critic_adams);
        Parts {
            networks,
            optimizers,
            updates,
        }
    }
}

impl<'a> PartsMut<'a> {
    /// [`Parts::with_critics`]'s order, to restore into.
    pub fn with_critics(
        mut networks: Vec<&'a mut Vec<f32>>,
        (critics, targets): (&'a mut [Vec<f32>], &'a mut [Vec<f32>]),
        mut optimizers: Vec<(&'a mut Adam, usize)>,
        critic_adams: &'a mut [Adam],
        updates: &'a mut u64,
    ) -> PartsMut<'a> {
        let critic_len = critics[0].len();
        for (c, t) in critics.iter_mut().zip(targets) {
            networks.push(c);
            networks.push(t);
        }
        optimizers.extend(critic_adams.iter_mut().map(|a| (a, critic_len)));
        PartsMut {
            networks,
            optimizers,
            updates,
        }
    }
}

/// One off-policy method over the shared replay memory.
pub trait Method: Send {
    fn cadence(&self) -> Cadence;
    /// One gradient step on a draw of `replay` (its priorities updated); its statistics.
    fn train_step(
        &mut self,
        replay: &mut Replay,
        beta: f64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<OffPolicyStats, Error>;
    /// The actors' exploration after `env_steps` of a run of `steps`.
    fn exploration(&self, env_steps: u64, steps: u64) -> f64;
    /// The policy actors run, exploring by `exploration`.
    fn acting_agent(&self, exploration: f64) -> Agent;
    /// What actors run instead until the memory reaches `learning_starts` and learning
    /// starts (SAC's uniformly random actions); `None`: the acting agent from the start.
    fn warmup_agent(&self) -> Option<Agent> {
        None
    }
    fn parts(&self) -> Parts<'_>;
    fn parts_mut(&mut self) -> PartsMut<'_>;
}

/// An off-policy learner's state: the method, its memory, the streams being cut into
/// transitions, and the gradient steps owed (fractional `updates_per_step`).
pub struct OffPolicy {
    pub method: Box<dyn Method>,
    pub replay: Replay,
    nstep: NStep,
    streams: Streams,
    owed: f64,
}

impl OffPolicy {
    /// The method `params` names, its memory holding the demonstration's transitions (paid
    /// the reward the run trains on) when there is one.
    pub fn new(
        params: &TrainParams,
        demos: Option<&Demonstration>,
        device: &Device,
    ) -> Result<OffPolicy, Error> {
        let cfg = &params.config;
        let spec = params.spec;
        let kind = ActionKind::of(spec);
        let nstep = NStep {
            n: cfg.replay.n,
            gamma: cfg.gae.gamma,
        };
        let demo = match demos {
            Some(d) => {
                let rewards = match &params.sparse {
                    Some(sparse) => sparse.demo_rewards(spec, d)?,
                    None => d.rewards.clone().ok_or_else(|| {
                        Error::Config(format!(
                            "the demonstration has no per-step rewards (`rews`), which {} \
                             replays on the dense reward",
                            cfg.algo
                        ))
                    })?,
                };
                nstep.demo(d, &rewards, spec.max_episode_steps)
            }
            None => Transitions::new(spec.obs_dim, kind.action_dim()),
        };
        let r = &cfg.replay;
        let replay = Replay::new(demo, r.capacity, r.alpha, r.epsilon, r.demo_bonus)?;
        let gamma = cfg.gae.gamma;
        let method: Box<dyn Method> = match (cfg.algo, kind) {
            (Algo::Dqfd, ActionKind::Discrete { n }) => Box::new(Dqfd::new(
                spec.obs_dim,
                n,
                &cfg.policy.hidden,
                gamma,
                cfg.dqfd.clone(),
                device,
            )),
            (Algo::Ddpgfd, ActionKind::Gaussian { dim, low, high }) => Box::new(Ddpgfd::new(
                spec.obs_dim,
                (dim, low, high),
                &cfg.policy.hidden,
                gamma,
                cfg.ddpgfd.clone(),
                device,
            )),
            (Algo::Sac | Algo::Rlpd, ActionKind::Gaussian { dim, low, high }) => {
                let rlpd = (cfg.algo == Algo::Rlpd).then_some(&cfg.rlpd);
                let settings = cfg.sac.check(rlpd, &cfg.replay)?;
                Box::new(Sac::new(
                    spec.obs_dim,
                    (dim, low, high),
                    &cfg.policy.hidden,
                    gamma,
                    settings,
                    device,
                ))
            }
            (algo, _) => {
                return Err(Error::Config(format!(
                    "algo {algo} does not fit {}'s {} actions",
                    spec.id,
                    if matches!(kind, ActionKind::Discrete { .. }) {
                        "discrete"
                    } else {
                        "continuous"
                    }
                )));
            }
        };
        Ok(OffPolicy {
            method,
            replay,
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

    /// Pre-training: gradient steps on the demonstration alone, before any interaction
    /// (DQfD's; none without a demonstration). Returns the mean statistics.
    pub fn pretrain(
        &mut self,
        params: &TrainParams,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<OffPolicyStats, Error> {
        let steps = if self.replay.demo_len() > 0 {
            self.method.cadence().pretrain_steps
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
    ) -> Result<OffPolicyStats, Error> {
        let mut sum = OffPolicyStats::default();
        for _ in 0..count {
            sum += self.method.train_step(&mut self.replay, beta, rng)?;
        }
        Ok(OffPolicyStats {
            demo_priority: self.replay.demo_priority_share(),
            beta,
            replay: self.replay.len(),
            ..sum.mean(count)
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
    ) -> Result<OffPolicyStats, Error> {
        let memory = &self.replay.memory;
        let mut new = Transitions::new(memory.obs_dim, memory.action_dim);
        let mut steps = 0;
        for (chunk, r) in chunks.iter().zip(rewards) {
            self.streams.extend(self.nstep, chunk, r, &mut new);
            steps += chunk.len();
        }
        self.replay.extend(&new);
        let cadence = self.method.cadence();
        let ready = self.replay.len() >= cadence.learning_starts.max(cadence.minibatch);
        let count = if ready {
            self.owed += cadence.updates_per_step * steps as f64;
            let whole = self.owed.floor();
            self.owed -= whole;
            whole as usize
        } else {
            0
        };
        let mut stats = self.steps(count, Self::beta(params, env_steps), rng)?;
        stats.exploration = self.method.exploration(env_steps, params.config.steps);
        Ok(stats)
    }

    /// The policy actors get after `env_steps`: the method's, exploring as scheduled.
    pub fn acting_agent(&self, params: &TrainParams, env_steps: u64) -> Agent {
        if self.replay.len() < self.method.cadence().learning_starts
            && let Some(agent) = self.method.warmup_agent()
        {
            return agent;
        }
        let exploration = self.method.exploration(env_steps, params.config.steps);
        self.method.acting_agent(exploration)
    }
}
