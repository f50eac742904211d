//! The learner: chunks in, policy updates out.
//!
//! Each [`Learner::update`] is one iteration of the paper's Algorithm 1 on the chunks of one
//! rollout, as named steps: gather the batch, judge it with D (update D on the batch's
//! (s, a) pairs against the demonstration's, then the updated D's logits on every
//! (s_t, a_t)), the training reward of every step ([`crate::reward`]), advantages by GAE per
//! chunk, the policy update (PPO or TRPO), then commit: the chunks' observation statistics
//! folded into the normaliser, a new inference policy and version.

use std::collections::VecDeque;
use std::time::Instant;

use burn::tensor::Device;
use pofd_core::chunk::{Chunk, EpisodeStats};
use pofd_core::demo::Demonstration;
use pofd_core::normalizer::ObsNormalizer;
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use pofd_core::subnormal::FlushSubnormals;
use pofd_discriminator::{DiscriminatorStats, DiscriminatorTrainer, Judgement, Pairs};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::bc::{self, BcReport};
use crate::config::{Optimizer, TrainParams};
use crate::gae::gae;
use crate::off_policy::OffPolicy;
use crate::off_policy::OffPolicyStats;
use crate::reward::{RewardScaler, Shaping, training_reward};
use crate::update::{Batch, SharedSettings, UpdateStats};
use crate::{ppo, trpo};
use pofd_core::adam::Adam;
use pofd_core::threads::Threads;

/// Recent episodes the reported returns average over.
const RECENT_EPISODES: usize = 100;

/// One row of metrics.jsonl.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationMetrics {
    pub iteration: usize,
    pub env_steps: u64,
    pub policy_version: u64,
    /// Env steps per second of wall time over this iteration (rollout + update).
    pub steps_per_s: f64,
    pub episodes: usize,
    /// Mean dense return of the last 100 finished episodes (None before the first).
    pub mean_return: Option<f64>,
    pub mean_sparse_return: Option<f64>,
    pub mean_length: Option<f64>,
    /// The policy update's losses, entropy, KL, clip fraction, gradient norm (flat in the row).
    #[serde(flatten)]
    pub update: UpdateStats,
    pub lr: f64,
    pub rollout_s: f64,
    pub update_s: f64,
    pub dropped_chunks: usize,
    /// The shaping weight this iteration used (0 for ppo).
    pub lambda1: f64,
    /// The entropy bonus lambda2 this iteration used (`ent_coef` in older files; absent from
    /// runs older than its schedule).
    #[serde(default, alias = "ent_coef")]
    pub lambda2: f64,
    /// The discriminator's update (pofd, gail).
    pub discriminator: Option<DiscriminatorStats>,
    /// The off-policy updates (dqfd, ddpgfd): TD errors, Q-values, margin and actor
    /// losses, priorities.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_policy: Option<OffPolicyStats>,
}

/// The demonstrations as the discriminator and cloning read them.
struct Demos {
    /// Raw observations; normalised with the current normaliser each iteration, as the
    /// policy's own observations are.
    obs: Vec<f64>,
    actions: Vec<f32>,
    /// Episodes that terminated (shorter than the env's limit): each enters the absorbing
    /// state once.
    terminations: usize,
}

pub struct Learner {
    params: TrainParams,
    device: Device,
    /// The actor-critic being trained, which is also the policy actors get.
    net: Agent,
    /// Adam over all of `net` (PPO) or over its critic (TRPO).
    optimizer: Adam,
    normalizer: ObsNormalizer,
    reward_scaler: RewardScaler,
    version: u64,
    iteration: usize,
    env_steps: u64,
    recent: VecDeque<EpisodeStats>,
    rng: rand_pcg::Pcg64,
    demos: Option<Demos>,
    discriminator: Option<DiscriminatorTrainer>,
    pretraining: Option<BcReport>,
    /// What DQfD's pre-training on the demonstration did, when it ran.
    pretrained: Option<OffPolicyStats>,
    /// Kept in checkpoints: the demonstration a resumed run must be given again.
    demos_hash: Option<String>,
    /// The off-policy method's state (dqfd, ddpgfd); `net` is then the acting policy it
    /// publishes.
    off_policy: Option<OffPolicy>,
    /// Where the update's minibatch gradients are computed (`learner_threads`).
    threads: Threads,
}

impl Learner {
    /// A fresh learner. `demos` is required when the config trains a discriminator or clones
    /// (it must be of the config's env); cloning, when configured, runs here.
    pub fn new(params: TrainParams, demos: Option<&Demonstration>) -> Result<Learner, Error> {
        let mut learner = Learner::untrained(params, demos)?;
        if let Some(off) = &mut learner.off_policy {
            let stats = off.pretrain(&learner.params, &mut learner.rng)?;
            if stats.updates > 0 {
                learner.pretrained = Some(stats);
            }
            learner.net = off.acting_agent(&learner.params, 0);
        }
        let bc_config = learner.params.config.bc.clone();
        if bc_config.epochs > 0
            && let Some(demos) = &learner.demos
        {
            if learner.params.config.normalize.obs {
                // Clone in the coordinates the policy will see: start the normaliser on the
                // demonstrations rather than on nothing.
                learner.normalizer.moments.update(&demos.obs);
            }
            let mut obs = Vec::new();
            learner.normalizer.normalize(&demos.obs, &mut obs);
            let (net, report) = bc::pretrain(
                learner.net.to_net(&learner.device),
                learner.net.kind,
                &obs,
                &demos.actions,
                &bc_config,
                &mut learner.rng,
            );
            learner.net = Agent::of(&net, learner.net.kind);
            learner.pretraining = Some(report);
        }
        Ok(learner)
    }

    fn untrained(params: TrainParams, demos: Option<&Demonstration>) -> Result<Learner, Error> {
        let cfg = &params.config;
        let demo_pairs = match demos {
            Some(d) => {
                let spec = d.validate()?;
                if spec.id != params.spec.id {
                    return Err(Error::Config(format!(
                        "the demonstrations are of {} but the run trains {}",
                        spec.id, params.spec.id
                    )));
                }
                Some(Demos {
                    obs: d.obs.iter().map(|&x| f64::from(x)).collect(),
                    actions: d.actions.clone(),
                    terminations: d
                        .episode_lengths
                        .iter()
                        .filter(|&&n| n < params.spec.max_episode_steps)
                        .count(),
                })
            }
            None if cfg.needs_demos() => {
                return Err(Error::Config(format!(
                    "algo {:?} with bc.epochs = {} needs demonstrations (`--demos FILE` or \
                     `demos` in the config)",
                    cfg.algo, cfg.bc.epochs
                )));
            }
            None => None,
        };
        let inference_device = cfg.backend.device();
        inference_device.seed(cfg.seed);
        let device = cfg.backend.autodiff_device();
        let kind = ActionKind::of(params.spec);
        let (obs_dim, k) = (params.spec.obs_dim, params.reward_state_dim);
        let net = Agent::of(
            &ActorCritic::new(obs_dim, k, kind, &cfg.policy, &device),
            kind,
        );
        let threads = Threads::new(cfg.learner_threads)?;
        let discriminator = cfg.algo.uses_discriminator().then(|| {
            DiscriminatorTrainer::new(
                params.spec.obs_dim + usize::from(cfg.discriminator.absorbing),
                kind,
                cfg.discriminator.clone(),
                &device,
            )
            .with_threads(threads.clone())
        });
        let normalizer = ObsNormalizer::new(params.spec.obs_dim, cfg.normalize.obs_clip);
        let off_policy = match cfg.algo.is_off_policy() {
            true => Some(OffPolicy::new(&params, demos, &device)?),
            false => None,
        };
        let net = match &off_policy {
            Some(off) => off.acting_agent(&params, 0),
            None => net,
        };
        Ok(Learner {
            rng: rand_pcg::Pcg64::seed_from_u64(cfg.seed.wrapping_add(1)),
            params,
            device,
            net,
            optimizer: Adam::default(),
            normalizer,
            reward_scaler: RewardScaler::default(),
            version: 0,
            iteration: 0,
            env_steps: 0,
            recent: VecDeque::new(),
            demos: demo_pairs,
            discriminator,
            pretraining: None,
            pretrained: None,
            demos_hash: demos.map(pofd_proto::convert::episodes_hash),
            off_policy,
            threads,
        })
    }

    /// What behavioural cloning did, when it ran.
    pub fn pretraining(&self) -> Option<BcReport> {
        self.pretraining
    }

    /// What the off-policy pre-training on the demonstration did, when it ran.
    pub fn pretrained(&self) -> Option<OffPolicyStats> {
        self.pretrained
    }

    pub fn params(&self) -> &TrainParams {
        &self.params
    }

    /// The policy actors should use now.
    pub fn policy(&self) -> &Agent {
        &self.net
    }

    /// The normaliser that goes with [`Learner::policy`].
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.normalizer
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn iteration(&self) -> usize {
        self.iteration
    }

    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Dense returns of the most recent training episodes.
    pub fn recent_returns(&self) -> Vec<f64> {
        self.recent.iter().map(|e| e.dense_return).collect()
    }

    pub fn is_done(&self) -> bool {
        self.params.is_spent(self.env_steps)
    }

    pub fn weights(&self) -> PolicyWeights {
        PolicyWeights::from_agent(&self.net, &self.normalizer, self.version)
    }

    /// Parameters Adam steps: the whole actor-critic under PPO, the critic under TRPO (whose
    /// policy step is the natural gradient's).
    fn optimized_len(&self) -> usize {
        match self.params.config.optimizer {
            Optimizer::Ppo => self.net.params.len(),
            Optimizer::Trpo => self.net.layout.value.param_count(),
        }
    }

    /// PPO's learning rate for this iteration, or TRPO's critic learning rate (its policy
    /// step is set by the KL radius, not a rate).
    pub fn lr(&self) -> f64 {
        if self.params.config.optimizer == Optimizer::Trpo {
            self.params.config.trpo.value_lr
        } else {
            self.params.lr(self.env_steps)
        }
    }

    /// The environment reward column the run trains on: the sparse one in a sparse run
    /// (`gather` refused chunks without one), else the dense one.
    fn env_rewards<'c>(&self, chunk: &'c Chunk) -> &'c [f32] {
        chunk
            .sparse_rewards
            .as_deref()
            .unwrap_or(&chunk.dense_rewards)
    }

    /// One iteration of Algorithm 1 on the chunks, then a new policy version.
    pub fn update(&mut self, chunks: &[Chunk]) -> Result<IterationMetrics, Error> {
        let start = Instant::now();
        // Rewards that are all zero drive gradients and Adam's moments into subnormals.
        let _flush = FlushSubnormals::new();
        let mut batch = self.gather(chunks)?;
        if self.off_policy.is_some() {
            return self.update_off_policy(chunks, batch.len(), start);
        }
        let judgement = self.judge(&batch, chunks);
        let lambda1 = self.params.lambda1(self.env_steps);
        let rewards = self.training_rewards(chunks, judgement.as_ref(), lambda1);
        self.advantages(&mut batch, chunks, &rewards);
        let episodes = self.note_episodes(chunks);
        let shared = SharedSettings {
            lambda2: self.params.lambda2(self.env_steps),
            normalize_advantages: self.params.config.gae.normalize,
            max_grad_norm: self.params.config.ppo.max_grad_norm,
        };
        let lr = self.lr();
        let stats = self.optimise(&batch, shared, lr)?;
        self.commit(chunks, batch.len());
        Ok(self.metrics(IterationMetrics {
            episodes,
            update: stats,
            lr,
            update_s: start.elapsed().as_secs_f64(),
            lambda1,
            lambda2: shared.lambda2,
            discriminator: judgement.map(|j| j.stats),
            ..IterationMetrics::default()
        }))
    }

    /// An off-policy iteration: the chunks' steps, paid the environment's reward, into the
    /// replay memory; the gradient steps they earn; the acting policy at the new exploration.
    fn update_off_policy(
        &mut self,
        chunks: &[Chunk],
        steps: usize,
        start: Instant,
    ) -> Result<IterationMetrics, Error> {
        let rewards: Vec<Vec<f32>> = chunks
            .iter()
            .map(|c| self.env_rewards(c).to_vec())
            .collect();
        let episodes = self.note_episodes(chunks);
        let env_steps = self.env_steps + steps as u64;
        let off = self.off_policy.as_mut().expect("an off-policy learner");
        let stats = off.iterate(&self.params, chunks, &rewards, env_steps, &mut self.rng)?;
        self.net = off.acting_agent(&self.params, env_steps);
        let lr = off.method.cadence().lr;
        self.version += 1;
        self.iteration += 1;
        self.env_steps = env_steps;
        Ok(self.metrics(IterationMetrics {
            episodes,
            update: UpdateStats {
                value_loss: stats.loss,
                minibatches: stats.updates,
                ..UpdateStats::default()
            },
            lr,
            update_s: start.elapsed().as_secs_f64(),
            off_policy: Some(stats),
            ..IterationMetrics::default()
        }))
    }

    /// Algorithm 1, step 1: the rollout's steps as one batch, each chunk checked against the
    /// run's dimensions.
    fn gather(&self, chunks: &[Chunk]) -> Result<Batch, Error> {
        let mut batch = Batch {
            obs_dim: self.params.spec.obs_dim,
            action_dim: self.net.kind.action_dim(),
            reward_state_dim: self.params.reward_state_dim,
            ..Batch::default()
        };
        for chunk in chunks {
            chunk.validate()?;
            if chunk.obs_dim != batch.obs_dim
                || chunk.action_dim != batch.action_dim
                || chunk.reward_state_dim != batch.reward_state_dim
            {
                return Err(pofd_core::Error::Chunk(format!(
                    "chunk of obs {} / actions {} / reward state {} for a run of {} / {} / {}",
                    chunk.obs_dim,
                    chunk.action_dim,
                    chunk.reward_state_dim,
                    batch.obs_dim,
                    batch.action_dim,
                    batch.reward_state_dim
                ))
                .into());
            }
            // What the actors were paid must be what this run trains on (the gatherer refuses
            // such chunks first; this guards every other caller).
            let sparse_run = self.params.config.sparse.is_some();
            if chunk.sparse_rewards.is_some() != sparse_run {
                return Err(pofd_core::Error::Chunk(format!(
                    "a chunk {} a sparse column in a run on the {} reward",
                    if sparse_run { "without" } else { "with" },
                    if sparse_run { "sparse" } else { "dense" },
                ))
                .into());
            }
            batch.obs.extend_from_slice(&chunk.obs);
            batch.reward_states.extend_from_slice(&chunk.reward_states);
            batch.actions.extend_from_slice(&chunk.actions);
            batch.log_probs.extend_from_slice(&chunk.log_probs);
        }
        Ok(batch)
    }

    /// Algorithm 1, steps 2-3 (pofd, gail): D's update on the batch's pairs against the
    /// demonstrations, in the current normaliser's coordinates, and the updated D's logits.
    fn judge(&mut self, batch: &Batch, chunks: &[Chunk]) -> Option<Judgement> {
        let (d, demos) = (self.discriminator.as_mut()?, self.demos.as_ref()?);
        let mut demo_obs = Vec::new();
        self.normalizer.normalize(&demos.obs, &mut demo_obs);
        let terminations = chunks
            .iter()
            .map(|c| c.terminated.iter().filter(|&&t| t).count())
            .sum();
        let policy = Pairs {
            obs: &batch.obs,
            actions: &batch.actions,
        };
        let demo = Pairs {
            obs: &demo_obs,
            actions: &demos.actions,
        };
        Some(d.judge(
            policy,
            terminations,
            demo,
            demos.terminations,
            &mut self.rng,
        ))
    }

    /// Algorithm 1, step 4: every step's training reward from the *updated* D on (s_t, a_t),
    /// per chunk, scaled when `normalize.reward`. With the absorbing state, a terminated
    /// step also earns the absorbing state's reward of every step after the end, discounted.
    fn training_rewards(
        &mut self,
        chunks: &[Chunk],
        judgement: Option<&Judgement>,
        lambda1: f64,
    ) -> Vec<Vec<f64>> {
        let algo = self.params.config.algo;
        let gamma = self.params.config.gae.gamma;
        let absorbing = judgement.and_then(|j| j.absorbing_logit);
        let shaping = match absorbing {
            Some(_) => Shaping::LogRatio,
            None => Shaping::MinusLogD,
        };
        let absorbed = absorbing
            .map(|z| gamma / (1.0 - gamma) * training_reward(algo, shaping, 0.0, Some(z), lambda1));
        let mut offset = 0;
        let mut all = Vec::with_capacity(chunks.len());
        for chunk in chunks {
            let env = self.env_rewards(chunk);
            let mut rewards: Vec<f64> = (0..chunk.len())
                .map(|i| {
                    let logit = judgement.map(|j| j.logits[offset + i]);
                    let ended = absorbed.filter(|_| chunk.terminated[i]);
                    training_reward(algo, shaping, f64::from(env[i]), logit, lambda1)
                        + ended.unwrap_or(0.0)
                })
                .collect();
            offset += chunk.len();
            let cfg = &self.params.config;
            if cfg.normalize.reward {
                self.reward_scaler
                    .scale(chunk, &mut rewards, gamma, cfg.normalize.reward_clip);
            }
            all.push(rewards);
        }
        all
    }

    /// Algorithm 1, step 5 (first half): advantages and returns by GAE, chunk by chunk
    /// (bootstrapping on truncation, not on termination).
    fn advantages(&self, batch: &mut Batch, chunks: &[Chunk], rewards: &[Vec<f64>]) {
        let gae_cfg = &self.params.config.gae;
        for (chunk, rewards) in chunks.iter().zip(rewards) {
            let (adv, ret) = gae(
                chunk.num_envs,
                rewards,
                &chunk.values,
                &chunk.terminated,
                &chunk.truncated,
                &chunk.bootstrap_values,
                &chunk.last_values,
                gae_cfg.gamma,
                gae_cfg.lambda,
            );
            batch.advantages.extend(adv.iter().map(|&x| x as f32));
            batch.returns.extend(ret.iter().map(|&x| x as f32));
        }
    }

    /// The chunks' finished episodes join the window the reported returns average over.
    fn note_episodes(&mut self, chunks: &[Chunk]) -> usize {
        let mut episodes = 0;
        for chunk in chunks {
            for ep in &chunk.episodes {
                if self.recent.len() == RECENT_EPISODES {
                    self.recent.pop_front();
                }
                self.recent.push_back(ep.clone());
            }
            episodes += chunk.episodes.len();
        }
        episodes
    }

    /// Algorithm 1, step 5 (second half): the policy update, with the entropy bonus lambda2
    /// in `shared`. It works on a copy: a diverged update leaves the last good network and
    /// is an error.
    fn optimise(
        &mut self,
        batch: &Batch,
        shared: SharedSettings,
        lr: f64,
    ) -> Result<UpdateStats, Error> {
        let mut net = self.net.clone();
        let config = &self.params.config;
        let stats = match config.optimizer {
            Optimizer::Ppo => ppo::update(
                &mut net,
                &mut self.optimizer,
                batch,
                &config.ppo,
                shared,
                lr,
                &mut self.rng,
                &self.threads,
            ),
            Optimizer::Trpo => trpo::update(
                &mut net,
                &mut self.optimizer,
                batch,
                shared,
                &config.trpo,
                &mut self.rng,
                &self.threads,
            ),
        };
        // A non-finite loss means non-finite weights: the rollouts they would act in are
        // refused as invalid, so stop here, loudly, with the network of the last iteration.
        if !(stats.policy_loss.is_finite() && stats.value_loss.is_finite()) {
            return Err(Error::Diverged(format!(
                "iteration {}: policy loss {}, value loss {}; the learner keeps the previous \
                 weights (a lower learning rate or max_kl may help)",
                self.iteration + 1,
                stats.policy_loss,
                stats.value_loss
            )));
        }
        self.net = net;
        Ok(stats)
    }

    /// The iteration is done: observation statistics merged, a new version.
    fn commit(&mut self, chunks: &[Chunk], steps: usize) {
        if self.params.config.normalize.obs {
            for chunk in chunks {
                self.normalizer.moments.merge(&chunk.obs_moments);
            }
        }
        self.version += 1;
        self.iteration += 1;
        self.env_steps += steps as u64;
    }

    /// `m` with where the run stands: iteration, steps, version, the recent episodes' means.
    fn metrics(&self, m: IterationMetrics) -> IterationMetrics {
        let mean = |f: &dyn Fn(&EpisodeStats) -> Option<f64>| {
            let v: Vec<f64> = self.recent.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        IterationMetrics {
            iteration: self.iteration,
            env_steps: self.env_steps,
            policy_version: self.version,
            mean_return: mean(&|e| Some(e.dense_return)),
            mean_sparse_return: mean(&|e| e.sparse_return),
            mean_length: mean(&|e| Some(e.length as f64)),
            ..m
        }
    }

    /// Everything needed to resume.
    pub fn checkpoint(&self) -> Result<crate::checkpoint::Checkpoint, Error> {
        let discriminator = self.discriminator.as_ref().map(|d| d.to_bytes());
        Ok(crate::checkpoint::Checkpoint {
            meta: crate::checkpoint::CheckpointMeta {
                config: self.params.config.clone(),
                iteration: self.iteration,
                env_steps: self.env_steps,
                policy_version: self.version,
                recent_returns: self.recent_returns(),
                recent_episodes: self.recent.iter().cloned().collect(),
                reward_moments: self.reward_scaler.moments.clone(),
                reward_returns: self.reward_scaler.running_returns(),
                demos_hash: self.demos_hash.clone(),
                learner_rng: Some(self.rng.clone()),
            },
            weights: self.weights().to_bytes(),
            optimizer: self.optimizer.to_bytes(),
            discriminator,
            off_policy: self.off_policy.as_ref().map(OffPolicy::to_bytes),
        })
    }

    /// A learner continuing from a checkpoint (no cloning: that happened before it).
    pub fn resume(
        params: TrainParams,
        ckpt: &crate::checkpoint::Checkpoint,
        demos: Option<&Demonstration>,
    ) -> Result<Learner, Error> {
        let mut learner = Learner::untrained(params, demos)?;
        match (&mut learner.discriminator, &ckpt.discriminator) {
            (Some(d), Some((model, optimizer))) => {
                // Named here: burn's own error on another shape is a list of tensor shapes.
                let trained = &ckpt.meta.config.discriminator;
                if (&trained.hidden, trained.absorbing) != (&d.config.hidden, d.config.absorbing) {
                    return Err(Error::Config(format!(
                        "the checkpoint's discriminator has hidden layers {:?} and absorbing = \
                         {}, the config's {:?} and {} (discriminator.hidden and \
                         discriminator.absorbing must be as they were)",
                        trained.hidden, trained.absorbing, d.config.hidden, d.config.absorbing
                    )));
                }
                d.restore(model, optimizer)?
            }
            (Some(_), None) => {
                return Err(Error::Config(
                    "the checkpoint holds no discriminator, the config trains one".into(),
                ));
            }
            _ => {}
        }
        let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
        weights.check_env(learner.params.spec)?;
        if weights.agent.hidden() != learner.params.config.policy.hidden {
            return Err(Error::Config(format!(
                "the checkpoint's policy has hidden layers {:?}, the config {:?}",
                weights.agent.hidden(),
                learner.params.config.policy.hidden
            )));
        }
        if weights.agent.reward_state_dim() != learner.params.reward_state_dim {
            return Err(Error::Config(format!(
                "the checkpoint's critic reads {} entries of the sparse reward's state, the \
                 config's {} (policy.critic_reward_state must be as it was)",
                weights.agent.reward_state_dim(),
                learner.params.reward_state_dim
            )));
        }
        match (&mut learner.off_policy, &ckpt.off_policy) {
            (Some(off), Some(bytes)) => off.restore(bytes)?,
            (Some(_), None) => {
                return Err(Error::Config(format!(
                    "the checkpoint holds no off-policy state, the config trains {}",
                    learner.params.config.algo
                )));
            }
            _ => {}
        }
        learner.net = weights.agent;
        // Files older than format 3 hold no Adam state this learner can read.
        if !ckpt.optimizer.is_empty() {
            learner.optimizer = Adam::from_bytes(&ckpt.optimizer, learner.optimized_len())?;
        }
        learner.normalizer = weights.normalizer;
        learner.version = ckpt.meta.policy_version;
        learner.iteration = ckpt.meta.iteration;
        learner.env_steps = ckpt.meta.env_steps;
        learner.reward_scaler.moments = ckpt.meta.reward_moments.clone();
        learner
            .reward_scaler
            .restore_running_returns(&ckpt.meta.reward_returns);
        learner.recent = ckpt.meta.recent_episodes.iter().cloned().collect();
        if let Some(rng) = &ckpt.meta.learner_rng {
            learner.rng = rng.clone();
        }
        Ok(learner)
    }
}

#[cfg(test)]
mod tests {
    use pofd_core::chunk::Chunk;
    use pofd_core::normalizer::RunningMoments;

    use super::*;
    use crate::TrainConfig;

    /// `steps` CartPole-shaped steps of one env, with observations around `centre`.
    fn chunk(steps: usize, centre: f32) -> Chunk {
        let obs: Vec<f32> = (0..steps * 4)
            .map(|i| centre + 0.01 * (i % 7) as f32)
            .collect();
        let mut moments = RunningMoments::new(4);
        moments.update(&obs.iter().map(|&x| f64::from(x)).collect::<Vec<_>>());
        Chunk {
            actor_id: 0,
            sequence: 0,
            policy_version: 0,
            steps,
            num_envs: 1,
            obs_dim: 4,
            action_dim: 1,
            obs,
            actions: (0..steps).map(|i| (i % 2) as f32).collect(),
            log_probs: vec![-std::f32::consts::LN_2; steps],
            values: vec![0.0; steps],
            dense_rewards: vec![1.0; steps],
            sparse_rewards: Some(vec![0.0; steps]),
            reward_state_dim: 0,
            reward_states: Vec::new(),
            terminated: vec![false; steps],
            truncated: vec![false; steps],
            bootstrap_values: vec![0.0; steps],
            final_obs: Vec::new(),
            last_values: vec![0.0],
            obs_moments: moments,
            episodes: Vec::new(),
        }
    }

    fn demo() -> Demonstration {
        let c = chunk(64, -1.0);
        Demonstration {
            env_id: "CartPole-v1".into(),
            source: "test".into(),
            obs_dim: 4,
            action_dim: 1,
            discrete: true,
            obs: c.obs,
            actions: c.actions,
            rewards: None,
            episode_lengths: vec![64],
            episode_returns: None,
            sparse_returns: None,
        }
    }

    fn params(algo: &str) -> TrainParams {
        TrainConfig::from_toml(&format!(
            "algo = '{algo}'\nsparse = 'survival:200'\nsteps = 640\n\
             [rollout]\nsteps = 64\n[ppo]\nminibatch = 32\nepochs = 2\n"
        ))
        .unwrap()
        .check()
        .unwrap()
    }

    #[test]
    fn a_seeded_run_repeats_exactly_for_a_thread_count_and_nearly_across_counts() {
        let demo = demo();
        for optimizer in ["ppo", "trpo"] {
            let run = |threads: usize| {
                let params = TrainConfig::from_toml(&format!(
                    "algo = 'pofd'\noptimizer = '{optimizer}'\nsparse = 'survival:200'\n\
                     steps = 640\nlearner_threads = {threads}\n[rollout]\nsteps = 64\n\
                     [ppo]\nminibatch = 32\nepochs = 2\n[trpo]\nvalue_minibatch = 32\n"
                ))
                .unwrap()
                .check()
                .unwrap();
                let mut learner = Learner::new(params, Some(&demo)).unwrap();
                for i in 0..3 {
                    learner.update(&[chunk(64, 0.5 + i as f32)]).unwrap();
                }
                learner.policy().params.clone()
            };
            let (one, two, three) = (run(1), run(2), run(3));
            assert_eq!(one, run(1), "{optimizer}: 1 thread, run again");
            assert_eq!(two, run(2), "{optimizer}: 2 threads, run again");
            for (count, other) in [(2, &two), (3, &three)] {
                let worst = one
                    .iter()
                    .zip(other)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0f32, f32::max);
                // Adam's steps are near lr (3e-4) whatever a gradient's size, so rounding
                // that flips a tiny gradient's sign moves a weight by about 2 lr a step.
                assert!(worst < 1e-2, "{optimizer}: {count} threads off by {worst}");
            }
        }
    }

    #[test]
    fn only_the_demonstration_algorithms_train_d_and_they_need_demos() {
        let err = Learner::new(params("pofd"), None)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("needs demonstrations"), "{err}");
        let mut other = demo();
        other.env_id = "MountainCar-v0".into();
        other.obs_dim = 2;
        other.obs.truncate(128);
        other.actions.iter_mut().for_each(|a| *a = 0.0);
        let err = Learner::new(params("gail"), Some(&other))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("MountainCar-v0"), "{err}");

        let demo = demo();
        let mut ppo = Learner::new(params("ppo"), Some(&demo)).unwrap();
        let m = ppo.update(&[chunk(64, 1.0)]).unwrap();
        assert!(m.discriminator.is_none() && m.lambda1 == 0.0);
        for algo in ["pofd", "gail"] {
            let mut learner = Learner::new(params(algo), Some(&demo)).unwrap();
            let m = learner.update(&[chunk(64, 1.0)]).unwrap();
            let d = m.discriminator.expect("a discriminator update");
            assert!(d.loss.is_finite() && m.lambda1 == 0.1, "{algo}: {m:?}");
        }
    }

    #[test]
    fn d_judges_the_absorbing_state_by_who_ends_more_often() {
        // The demonstration's one episode ends after 64 steps; a policy that never ends makes
        // ending expert-like, one that ends every 8 steps makes it policy-like.
        let absorbing_logit = |ends_every: Option<usize>| {
            let mut config = params("gail").config;
            config.discriminator.absorbing = true;
            config.discriminator.steps = 100;
            config.discriminator.lr = 1e-2;
            let mut learner = Learner::new(config.check().unwrap(), Some(&demo())).unwrap();
            let mut c = chunk(64, 1.0);
            if let Some(n) = ends_every {
                c.terminated = (0..64).map(|i| i % n == n - 1).collect();
                c.final_obs = vec![1.0; 64 / n * 4];
            }
            let m = learner.update(&[c]).unwrap();
            assert!(m.discriminator.unwrap().loss.is_finite());
            let d = learner.discriminator.as_ref().unwrap();
            // The absorbing state: a zero observation and action, the column 1.
            let absorbing = Pairs {
                obs: &[0.0, 0.0, 0.0, 0.0, 1.0],
                actions: &[0.0],
            };
            d.logits(absorbing)[0]
        };
        let (never, often) = (absorbing_logit(None), absorbing_logit(Some(8)));
        assert!(never < 0.0 && often > 0.0, "{never} {often}");
    }

    #[test]
    fn the_entropy_bonus_follows_its_schedule_over_the_iterations() {
        let mut config = params("ppo").config;
        config.entropy.lambda2 = 0.01;
        config.entropy.schedule = crate::config::Schedule::Linear;
        let mut learner = Learner::new(config.check().unwrap(), None).unwrap();
        let first = learner.update(&[chunk(64, 1.0)]).unwrap();
        let second = learner.update(&[chunk(64, 1.0)]).unwrap();
        assert_eq!(first.lambda2, 0.01);
        assert!((second.lambda2 - 0.009).abs() < 1e-12, "{second:?}");
    }

    #[test]
    fn a_resumed_learner_carries_on_with_the_same_discriminator() {
        let demo = demo();
        let mut learner = Learner::new(params("pofd"), Some(&demo)).unwrap();
        let mut ended = chunk(64, 1.0);
        ended.episodes = vec![EpisodeStats {
            dense_return: 7.0,
            sparse_return: Some(1.0),
            length: 64,
        }];
        learner.update(&[ended]).unwrap();
        let ckpt = learner.checkpoint().unwrap();
        let bytes = ckpt.to_bytes();
        let loaded = crate::checkpoint::Checkpoint::from_bytes(&bytes, "mem").unwrap();
        assert_eq!(loaded, ckpt);
        let resumed = Learner::resume(params("pofd"), &loaded, Some(&demo)).unwrap();
        assert_eq!(resumed.iteration(), 1);
        assert!(resumed.checkpoint().unwrap().weights == ckpt.weights);
        assert!(!learner.optimizer.is_empty());
        assert_eq!(
            resumed.optimizer, learner.optimizer,
            "Adam's moments carry on"
        );
        assert!(!learner.reward_scaler.running_returns().is_empty());
        assert_eq!(
            resumed.reward_scaler, learner.reward_scaler,
            "the reward scaler's running returns carry on"
        );
        // The window of recent episodes carries on: the first iteration after the resume,
        // which ends none, reports the episode that ended before it.
        assert_eq!(resumed.recent, learner.recent);
        let mut again = Learner::resume(params("pofd"), &loaded, Some(&demo)).unwrap();
        let m = again.update(&[chunk(64, 1.0)]).unwrap();
        assert_eq!(
            (m.mean_return, m.mean_sparse_return, m.mean_length),
            (Some(7.0), Some(1.0), Some(64.0))
        );
        // A file from before format 3 (burn's optimizer state) resumes with fresh moments,
        // one from before the window was kept with an empty window.
        let mut old = loaded.clone();
        old.optimizer.clear();
        old.meta.recent_episodes.clear();
        let fresh = Learner::resume(params("pofd"), &old, Some(&demo)).unwrap();
        assert!(fresh.optimizer.is_empty() && fresh.recent.is_empty());
        let pairs = Pairs {
            obs: &demo.obs,
            actions: &demo.actions,
        };
        let logits = |l: &Learner| l.discriminator.as_ref().unwrap().logits(pairs);
        assert_eq!(logits(&resumed), logits(&learner));
        // A ppo checkpoint cannot resume a pofd run: there is no D to carry on with.
        let mut ppo = Learner::new(params("ppo"), None).unwrap();
        ppo.update(&[chunk(64, 1.0)]).unwrap();
        let err = Learner::resume(params("pofd"), &ppo.checkpoint().unwrap(), Some(&demo))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("no discriminator"), "{err}");
        // Nor one whose D reads another input: the absorbing state's column.
        let mut absorbing = params("pofd").config;
        absorbing.discriminator.absorbing = true;
        let err = Learner::resume(absorbing.check().unwrap(), &loaded, Some(&demo))
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("absorbing = false, the config's [100, 100] and true"),
            "{err}"
        );
    }

    fn dqfd_params(extra: &str) -> TrainParams {
        TrainConfig::from_toml(&format!(
            "algo = 'dqfd'\nsparse = 'survival:200'\nsteps = 640\n[rollout]\nsteps = 64\n\
             [dqfd]\nminibatch = 16\nlearning_starts = 32\npretrain_steps = 5\n\
             [replay]\ncapacity = 200\nn = 3\n{extra}"
        ))
        .unwrap()
        .check()
        .unwrap()
    }

    /// DQfD pre-trains on the demonstration, fills its memory from chunks, trains, and a
    /// resumed learner carries on with the same networks and memory.
    #[test]
    fn a_resumed_dqfd_learner_carries_on_with_its_replay_memory() {
        let demo = demo();
        let mut learner = Learner::new(dqfd_params(""), Some(&demo)).unwrap();
        assert_eq!(learner.pretrained().unwrap().updates, 5);
        let off = |l: &Learner| l.off_policy.as_ref().unwrap().to_bytes();
        let mut first = chunk(64, 1.0);
        first.sequence = 0;
        let m = learner.update(&[first]).unwrap();
        let stats = m.off_policy.unwrap();
        // 64 demo transitions (its one episode of 64 steps terminated), 61 of the chunk's 64
        // steps complete (3 wait for their windows), 0.5 x 64 gradient steps.
        assert_eq!((stats.replay, stats.updates), (64 + 61, 32), "{stats:?}");
        assert!(stats.td_error.is_finite() && stats.demo_drawn > 0.0);
        assert!(matches!(
            learner.policy().acting,
            pofd_core::policy::Acting::Greedy { epsilon } if epsilon < 1.0
        ));
        let ckpt = learner.checkpoint().unwrap();
        let loaded = crate::checkpoint::Checkpoint::from_bytes(&ckpt.to_bytes(), "mem").unwrap();
        let resumed = Learner::resume(dqfd_params(""), &loaded, Some(&demo)).unwrap();
        assert_eq!(
            off(&resumed),
            off(&learner),
            "networks, Adam and memory carry on"
        );
        assert_eq!(resumed.weights(), learner.weights());
        // A smaller memory cannot take the memory back.
        let mut small = dqfd_params("").config;
        small.replay.capacity = 100;
        let err = Learner::resume(small.check().unwrap(), &loaded, Some(&demo))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("rows 125 is more than the 100"), "{err}");
        // A memory that the demonstration fills is refused.
        let mut tiny = dqfd_params("").config;
        tiny.replay.capacity = 64;
        tiny.dqfd.minibatch = 16;
        let err = Learner::new(tiny.check().unwrap(), Some(&demo))
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("must exceed the demonstration's 64 transitions"),
            "{err}"
        );
    }

    /// A Hopper-shaped chunk (obs 11, actions 3 in the bounds) of `steps` steps.
    fn hopper_chunk(steps: usize, sequence: u64) -> Chunk {
        let c = chunk(steps, 0.5);
        let obs: Vec<f32> = (0..steps * 11).map(|i| 0.01 * (i % 13) as f32).collect();
        let mut moments = RunningMoments::new(11);
        moments.update(&obs.iter().map(|&x| f64::from(x)).collect::<Vec<_>>());
        Chunk {
            sequence,
            obs_dim: 11,
            action_dim: 3,
            obs,
            actions: (0..steps * 3).map(|i| 0.1 * (i % 5) as f32 - 0.2).collect(),
            sparse_rewards: None,
            obs_moments: moments,
            ..c
        }
    }

    /// DDPG fills its memory from chunks, trains its actor and critic, publishes a
    /// deterministic policy with noise, and a resumed learner carries on with the same
    /// networks, targets, Adam states and memory; a memory of another method is refused.
    #[test]
    fn a_resumed_ddpgfd_learner_carries_on_with_its_networks_and_memory() {
        let config = |twin: bool| {
            TrainConfig::from_toml(&format!(
                "env = 'Hopper-v4'\nalgo = 'ddpgfd'\nsteps = 640\n[rollout]\nsteps = 64\n\
                 [policy]\nhidden = [16, 16]\n\
                 [ddpgfd]\nminibatch = 16\nlearning_starts = 32\n\
                 twin = {twin}\n[replay]\ncapacity = 200\nn = 3\n"
            ))
            .unwrap()
            .check()
            .unwrap()
        };
        let mut learner = Learner::new(config(false), None).unwrap();
        assert!(learner.pretrained().is_none() || learner.pretrained().unwrap().updates == 0);
        let off = |l: &Learner| l.off_policy.as_ref().unwrap().to_bytes();
        let before = learner.weights();
        let m = learner.update(&[hopper_chunk(64, 0)]).unwrap();
        let stats = m.off_policy.unwrap();
        // 61 of 64 steps complete their 3-step windows; one gradient step per env step.
        assert_eq!((stats.replay, stats.updates), (61, 64), "{stats:?}");
        assert!(stats.loss.is_finite() && stats.actor_loss.is_finite());
        assert_eq!(stats.exploration, 0.1);
        assert!(matches!(
            learner.policy().acting,
            pofd_core::policy::Acting::Deterministic { noise } if noise == 0.1
        ));
        assert_ne!(
            learner.weights().agent.params,
            before.agent.params,
            "the actor moved"
        );
        let ckpt = learner.checkpoint().unwrap();
        let loaded = crate::checkpoint::Checkpoint::from_bytes(&ckpt.to_bytes(), "mem").unwrap();
        let mut resumed = Learner::resume(config(false), &loaded, None).unwrap();
        assert_eq!(
            off(&resumed),
            off(&learner),
            "networks, Adam and memory carry on"
        );
        assert_eq!(resumed.weights(), learner.weights());
        // Both take the same next step: the same draws from the same memory. (A chunk of
        // another actor: the 3 steps of actor 0 still waiting for their windows are not in
        // the checkpoint, and restarted actors start new streams anyway.)
        let next = || Chunk {
            actor_id: 1,
            ..hopper_chunk(64, 0)
        };
        let (a, b) = (
            learner.update(&[next()]).unwrap(),
            resumed.update(&[next()]).unwrap(),
        );
        assert_eq!(a.off_policy, b.off_policy);
        assert_eq!(off(&resumed), off(&learner));
        // A twin-critic config cannot take a single critic's state.
        let err = Learner::resume(config(true), &loaded, None)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("4 networks, the config's method has 6"),
            "{err}"
        );
    }

    /// SAC acts uniformly until its memory reaches `learning_starts`, then by its
    /// squashed-Gaussian actor; RLPD draws half of every minibatch from the demonstration
    /// and needs one; both resume with the same networks, temperature, Adam states and
    /// memory.
    #[test]
    fn sac_and_rlpd_learners_warm_up_uniformly_train_and_resume() {
        use pofd_core::policy::Acting;
        for algo in ["sac", "rlpd"] {
            let toml = format!(
                "env = 'Hopper-v4'\nalgo = '{algo}'\nsteps = 640\ndemos = 'builtin:hopper-v4'\n\
                 [rollout]\nsteps = 64\n[policy]\nhidden = [16, 16]\n\
                 [sac]\nminibatch = 16\nlearning_starts = 150\n[replay]\ncapacity = 400\n\
                 [rlpd]\ncritics = 3\n"
            );
            let config = || TrainConfig::from_toml(&toml).unwrap().check().unwrap();
            let c = hopper_chunk(64, 0);
            let demo = Demonstration {
                env_id: "Hopper-v4".into(),
                source: "test".into(),
                obs_dim: 11,
                action_dim: 3,
                discrete: false,
                obs: c.obs.clone(),
                actions: c.actions.clone(),
                rewards: Some(vec![1.0; 64]),
                episode_lengths: vec![64],
                episode_returns: None,
                sparse_returns: None,
            };
            let mut learner = Learner::new(config(), Some(&demo)).unwrap();
            let off = |l: &Learner| l.off_policy.as_ref().unwrap().to_bytes();
            assert_eq!(learner.policy().acting, Acting::Uniform, "{algo}");
            let m = learner.update(&[hopper_chunk(64, 0)]).unwrap();
            assert_eq!(
                m.off_policy.unwrap().updates,
                0,
                "{algo}: learning has not started"
            );
            assert_eq!(learner.policy().acting, Acting::Uniform, "{algo}");
            let m = learner.update(&[hopper_chunk(64, 1)]).unwrap();
            let stats = m.off_policy.unwrap();
            let per_step = if algo == "rlpd" { 2 } else { 1 };
            assert_eq!(stats.updates, 64 * per_step, "{algo}: {stats:?}");
            assert!(stats.loss.is_finite() && stats.actor_loss.is_finite() && stats.entropy != 0.0);
            assert!(stats.exploration > 0.0, "{algo}: the temperature");
            let share = if algo == "rlpd" {
                0.5
            } else {
                stats.demo_drawn
            };
            assert_eq!(stats.demo_drawn, share, "{algo}");
            assert_eq!(learner.policy().acting, Acting::Squashed, "{algo}");
            let ckpt = learner.checkpoint().unwrap();
            let loaded =
                crate::checkpoint::Checkpoint::from_bytes(&ckpt.to_bytes(), "mem").unwrap();
            let mut resumed = Learner::resume(config(), &loaded, Some(&demo)).unwrap();
            assert_eq!(off(&resumed), off(&learner), "{algo}");
            assert_eq!(resumed.weights(), learner.weights(), "{algo}");
            let next = || Chunk {
                actor_id: 1,
                ..hopper_chunk(64, 0)
            };
            let (a, b) = (
                learner.update(&[next()]).unwrap(),
                resumed.update(&[next()]).unwrap(),
            );
            assert_eq!(a.off_policy, b.off_policy, "{algo}");
        }
        let err = TrainConfig::from_toml("env = 'Hopper-v4'\nalgo = 'rlpd'\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("algo rlpd draws half of every minibatch from a demonstration"),
            "{err}"
        );
        for (bad, named) in [
            ("[rlpd]\ntarget_subset = 5", "rlpd.target_subset"),
            ("[sac]\ntau = 0", "sac.tau"),
            ("[rlpd]\ndemo_share = 1.5", "rlpd.demo_share"),
        ] {
            let err = TrainConfig::from_toml(&format!(
                "env = 'Hopper-v4'\nalgo = 'rlpd'\ndemos = 'builtin:hopper-v4'\n{bad}\n"
            ))
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
            assert!(err.contains(named), "{bad}: {err}");
        }
    }

    #[test]
    fn dqfd_needs_discrete_actions() {
        let err = TrainConfig::from_toml("env = 'Hopper-v4'\nalgo = 'dqfd'\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs discrete actions; Hopper-v4"), "{err}");
        let err = TrainConfig::from_toml("env = 'CartPole-v1'\nalgo = 'ddpgfd'\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("algo ddpgfd needs continuous actions; CartPole-v1"),
            "{err}"
        );
    }
}
