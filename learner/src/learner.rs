//! The learner: chunks in, policy updates out.
//!
//! Each [`Learner::update`] is one iteration of the paper's Algorithm 1 on the chunks of one
//! rollout: the discriminator's update on the chunks' (s, a) pairs against the
//! demonstrations (pofd, gail), the training reward of every step from the *updated* D on
//! (s_t, a_t) (see [`training_reward`]; optionally scaled by the running std of the
//! discounted return), advantages by GAE per chunk, the PPO update, the chunks' observation
//! statistics folded into the normaliser, and a new inference policy and version.

use std::collections::{HashMap, VecDeque};
use std::time::Instant;

use burn::tensor::Device;
use pofd_core::chunk::{Chunk, EpisodeStats};
use pofd_core::demo::Demonstration;
use pofd_core::normalizer::{ObsNormalizer, RunningMoments};
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use pofd_core::subnormal::FlushSubnormals;
use pofd_discriminator::{DiscriminatorStats, DiscriminatorTrainer, Pairs, shaped_reward};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::adam::Adam;
use crate::bc::{self, BcReport};
use crate::config::{Algo, Optimizer, TrainParams};
use crate::gae::gae;
use crate::ppo::{self, Batch};
use crate::trpo;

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
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub grad_norm: f64,
    /// Minibatch steps the update took (absent from runs older than `ppo.target_kl`).
    #[serde(default)]
    pub minibatches: usize,
    pub lr: f64,
    pub rollout_s: f64,
    pub update_s: f64,
    pub dropped_chunks: usize,
    /// The shaping weight this iteration used (0 for ppo).
    pub lambda1: f64,
    /// The entropy bonus this iteration used (absent from runs older than its schedule).
    #[serde(default)]
    pub ent_coef: f64,
    /// The discriminator's update (pofd, gail).
    pub discriminator: Option<DiscriminatorStats>,
}

/// The reward the policy is trained on for one step, before scaling: `ppo` reads only the
/// environment reward, `gail` only the discriminator, `pofd` both (METHOD.md, baselines).
pub fn training_reward(algo: Algo, env_reward: f64, logit: Option<f64>, lambda1: f64) -> f64 {
    by_algo(
        algo,
        env_reward,
        logit.map(|z| shaped_reward(0.0, z, lambda1)),
    )
}

/// [`training_reward`] with the shaping term `log((1 - D) / D) = -logit` in place of
/// `-log D`: the reward of Kostrikov et al. (2019) beside the absorbing state, zero where D
/// cannot tell the policy from the demonstration, so neither living nor ending is paid for
/// by itself.
pub fn training_reward_log_ratio(
    algo: Algo,
    env_reward: f64,
    logit: Option<f64>,
    lambda1: f64,
) -> f64 {
    by_algo(algo, env_reward, logit.map(|z| -lambda1 * z))
}

/// What each algo reads of the environment reward and of D's shaping term (none without D).
fn by_algo(algo: Algo, env_reward: f64, shaping: Option<f64>) -> f64 {
    match algo {
        Algo::Ppo => env_reward,
        Algo::Pofd => shaping.map_or(env_reward, |s| env_reward + s),
        Algo::Gail => shaping.unwrap_or(0.0),
    }
}

fn pairs((obs, actions): &(Vec<f32>, Vec<f32>)) -> Pairs<'_> {
    Pairs { obs, actions }
}

/// D's logits on the batch's pairs, on the absorbing state (when D judges it), and its
/// update's statistics.
type Discriminated = (Vec<f64>, Option<f64>, DiscriminatorStats);

/// The demonstrations as the discriminator and cloning read them.
struct Expert {
    /// Raw observations; normalised with the current normaliser each iteration, as the
    /// policy's own observations are.
    obs: Vec<f64>,
    actions: Vec<f32>,
    /// Episodes that terminated (shorter than the env's limit): each enters the absorbing
    /// state once.
    terminations: usize,
}

/// D's pairs with the absorbing-state column (`discriminator.absorbing`): 0 after every
/// observation, then `terminations` rows of the absorbing state (zero observation and action,
/// the column 1).
fn with_absorbing(
    obs: &[f32],
    actions: &[f32],
    obs_dim: usize,
    action_dim: usize,
    terminations: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut marked = Vec::with_capacity(obs.len() + obs.len() / obs_dim.max(1));
    for o in obs.chunks(obs_dim) {
        marked.extend_from_slice(o);
        marked.push(0.0);
    }
    let mut absorbing = vec![0.0; obs_dim + 1];
    absorbing[obs_dim] = 1.0;
    let mut actions = actions.to_vec();
    for _ in 0..terminations {
        marked.extend_from_slice(&absorbing);
        actions.extend(std::iter::repeat_n(0.0, action_dim));
    }
    (marked, actions)
}

/// Scales rewards by the running std of each env's discounted return (VecNormalize).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub moments: Option<RunningMoments>,
    #[serde(skip)]
    returns: HashMap<(u32, usize), f64>,
}

impl RewardScaler {
    fn scale(&mut self, chunk: &Chunk, rewards: &mut [f64], gamma: f64, clip: f64) {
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
    expert: Option<Expert>,
    discriminator: Option<DiscriminatorTrainer>,
    pretraining: Option<BcReport>,
    /// Kept in checkpoints: the demonstration a resumed run must be given again.
    demos_hash: Option<String>,
}

impl Learner {
    /// A fresh learner. `demos` is required when the config trains a discriminator or clones
    /// (it must be of the config's env); cloning, when configured, runs here.
    pub fn new(params: TrainParams, demos: Option<&Demonstration>) -> Result<Learner, Error> {
        let mut learner = Learner::untrained(params, demos)?;
        let bc_config = learner.params.config.bc.clone();
        if bc_config.epochs > 0
            && let Some(expert) = &learner.expert
        {
            if learner.params.config.normalize.obs {
                // Clone in the coordinates the policy will see: start the normaliser on the
                // demonstrations rather than on nothing.
                learner.normalizer.moments.update(&expert.obs);
            }
            let mut obs = Vec::new();
            learner.normalizer.normalize(&expert.obs, &mut obs);
            let (net, report) = bc::pretrain(
                learner.net.to_net(&learner.device),
                learner.net.kind,
                &obs,
                &expert.actions,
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
        let expert = match demos {
            Some(d) => {
                let spec = d.validate()?;
                if spec.id != params.spec.id {
                    return Err(Error::Config(format!(
                        "the demonstrations are of {} but the run trains {}",
                        spec.id, params.spec.id
                    )));
                }
                Some(Expert {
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
        let discriminator = cfg.algo.uses_discriminator().then(|| {
            DiscriminatorTrainer::new(
                params.spec.obs_dim + usize::from(cfg.discriminator.absorbing),
                kind,
                cfg.discriminator.clone(),
                device.clone(),
            )
        });
        let normalizer = ObsNormalizer::new(params.spec.obs_dim, cfg.normalize.obs_clip);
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
            expert,
            discriminator,
            pretraining: None,
            demos_hash: demos.map(pofd_demo_store::convert::episodes_hash),
        })
    }

    /// What behavioural cloning did, when it ran.
    pub fn pretraining(&self) -> Option<BcReport> {
        self.pretraining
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

    /// The environment reward column the run trains on: sparse when configured, else dense.
    fn env_rewards<'c>(&self, chunk: &'c Chunk) -> &'c [f32] {
        match (&self.params.config.sparse, &chunk.sparse_rewards) {
            (Some(_), Some(sparse)) => sparse,
            _ => &chunk.dense_rewards,
        }
    }

    /// Updates D on the batch's pairs (the batch ended `terminations` episodes) against the
    /// demonstrations and returns the updated D's logits on every (s_t, a_t) of the batch,
    /// and on the absorbing state when D judges it.
    fn discriminate(&mut self, batch: &Batch, terminations: usize) -> Option<Discriminated> {
        let (d, expert) = (self.discriminator.as_mut()?, self.expert.as_ref()?);
        let mut expert_obs = Vec::new();
        self.normalizer.normalize(&expert.obs, &mut expert_obs);
        if !d.config.absorbing {
            let policy = Pairs {
                obs: &batch.obs,
                actions: &batch.actions,
            };
            let expert = Pairs {
                obs: &expert_obs,
                actions: &expert.actions,
            };
            let stats = d.update(policy, expert, &mut self.rng);
            return Some((d.logits(policy), None, stats));
        }
        let (obs_dim, action_dim) = (batch.obs_dim, batch.action_dim);
        let policy = with_absorbing(
            &batch.obs,
            &batch.actions,
            obs_dim,
            action_dim,
            terminations,
        );
        let expert = with_absorbing(
            &expert_obs,
            &expert.actions,
            obs_dim,
            action_dim,
            expert.terminations,
        );
        let stats = d.update(pairs(&policy), pairs(&expert), &mut self.rng);
        let absorbing = with_absorbing(&[], &[], obs_dim, action_dim, 1);
        let steps = batch.obs.len() / obs_dim;
        let mut logits = d.logits(pairs(&policy));
        logits.truncate(steps);
        Some((logits, d.logits(pairs(&absorbing)).first().copied(), stats))
    }

    /// One iteration of Algorithm 1 on the chunks, then a new policy version.
    pub fn update(&mut self, chunks: &[Chunk]) -> Result<IterationMetrics, Error> {
        let start = Instant::now();
        // Rewards that are all zero drive gradients and Adam's moments into subnormals.
        let _flush = FlushSubnormals::new();
        let mut ppo_cfg = self.params.config.ppo.clone();
        ppo_cfg.ent_coef = self.params.ent_coef(self.env_steps);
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
            batch.obs.extend_from_slice(&chunk.obs);
            batch.reward_states.extend_from_slice(&chunk.reward_states);
            batch.actions.extend_from_slice(&chunk.actions);
            batch.log_probs.extend_from_slice(&chunk.log_probs);
        }
        let lambda1 = self.params.lambda1(self.env_steps);
        let algo = self.params.config.algo;
        let terminations = chunks
            .iter()
            .map(|c| c.terminated.iter().filter(|&&t| t).count())
            .sum();
        let (logits, absorbing, d_stats) = match self.discriminate(&batch, terminations) {
            Some((l, a, s)) => (Some(l), a, Some(s)),
            None => (None, None, None),
        };
        let gamma = self.params.config.ppo.gamma;
        // The absorbing state's reward on every step after the end, discounted to the end.
        let reward = if absorbing.is_some() {
            training_reward_log_ratio
        } else {
            training_reward
        };
        let absorbed =
            absorbing.map(|z| gamma / (1.0 - gamma) * reward(algo, 0.0, Some(z), lambda1));
        let mut episodes = 0;
        let mut offset = 0;
        for chunk in chunks {
            let env = self.env_rewards(chunk);
            let mut rewards: Vec<f64> = (0..chunk.len())
                .map(|i| {
                    let logit = logits.as_ref().map(|l| l[offset + i]);
                    let ended = absorbed.filter(|_| chunk.terminated[i]);
                    reward(algo, f64::from(env[i]), logit, lambda1) + ended.unwrap_or(0.0)
                })
                .collect();
            offset += chunk.len();
            let cfg = &self.params.config;
            if cfg.normalize.reward {
                self.reward_scaler.scale(
                    chunk,
                    &mut rewards,
                    cfg.ppo.gamma,
                    cfg.normalize.reward_clip,
                );
            }
            let (adv, ret) = gae(
                chunk.num_envs,
                &rewards,
                &chunk.values,
                &chunk.terminated,
                &chunk.truncated,
                &chunk.bootstrap_values,
                &chunk.last_values,
                ppo_cfg.gamma,
                ppo_cfg.gae_lambda,
            );
            batch.advantages.extend(adv.iter().map(|&x| x as f32));
            batch.returns.extend(ret.iter().map(|&x| x as f32));
            for ep in &chunk.episodes {
                if self.recent.len() == RECENT_EPISODES {
                    self.recent.pop_front();
                }
                self.recent.push_back(ep.clone());
            }
            episodes += chunk.episodes.len();
        }
        let lr = self.lr();
        // The update works on a copy: a diverged one leaves the last good network.
        let mut net = self.net.clone();
        let stats = match self.params.config.optimizer {
            Optimizer::Ppo => ppo::update(
                &mut net,
                &mut self.optimizer,
                &batch,
                &ppo_cfg,
                lr,
                &mut self.rng,
            ),
            Optimizer::Trpo => trpo::update(
                &mut net,
                &mut self.optimizer,
                &batch,
                &ppo_cfg,
                &self.params.config.trpo,
                &mut self.rng,
                &self.device,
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
        if self.params.config.normalize.obs {
            for chunk in chunks {
                self.normalizer.moments.merge(&chunk.obs_moments);
            }
        }
        self.version += 1;
        self.iteration += 1;
        self.env_steps += batch.len() as u64;
        let mean = |f: &dyn Fn(&EpisodeStats) -> Option<f64>| {
            let v: Vec<f64> = self.recent.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        Ok(IterationMetrics {
            iteration: self.iteration,
            env_steps: self.env_steps,
            policy_version: self.version,
            steps_per_s: 0.0,
            episodes,
            mean_return: mean(&|e| Some(e.dense_return)),
            mean_sparse_return: mean(&|e| e.sparse_return),
            mean_length: mean(&|e| Some(e.length as f64)),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
            grad_norm: stats.grad_norm,
            minibatches: stats.minibatches,
            lr,
            rollout_s: 0.0,
            update_s: start.elapsed().as_secs_f64(),
            dropped_chunks: 0,
            lambda1,
            ent_coef: ppo_cfg.ent_coef,
            discriminator: d_stats,
        })
    }

    /// Everything needed to resume.
    pub fn checkpoint(&self) -> Result<crate::checkpoint::Checkpoint, Error> {
        let discriminator = match &self.discriminator {
            Some(d) => Some(d.to_bytes()?),
            None => None,
        };
        Ok(crate::checkpoint::Checkpoint {
            meta: crate::checkpoint::CheckpointMeta {
                config: self.params.config.clone(),
                iteration: self.iteration,
                env_steps: self.env_steps,
                policy_version: self.version,
                recent_returns: self.recent_returns(),
                recent_episodes: self.recent.iter().cloned().collect(),
                reward_moments: self.reward_scaler.moments.clone(),
                demos_hash: self.demos_hash.clone(),
            },
            weights: self.weights().to_bytes(),
            optimizer: self.optimizer.to_bytes(),
            discriminator,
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
        learner.recent = ckpt.meta.recent_episodes.iter().cloned().collect();
        Ok(learner)
    }
}

#[cfg(test)]
mod tests {
    use pofd_core::chunk::Chunk;
    use pofd_core::normalizer::RunningMoments;

    use super::*;
    use crate::TrainConfig;

    #[test]
    fn gail_ignores_the_environment_reward_and_ppo_ignores_d() {
        for logit in [-3.0, 0.0, 4.0] {
            for env in [0.0, 1.0, -5.0] {
                assert_eq!(training_reward(Algo::Ppo, env, Some(logit), 0.5), env);
                assert_eq!(
                    training_reward(Algo::Gail, env, Some(logit), 0.5),
                    training_reward(Algo::Gail, 0.0, Some(logit), 0.5)
                );
                let pofd = training_reward(Algo::Pofd, env, Some(logit), 0.5);
                let gail = training_reward(Algo::Gail, env, Some(logit), 0.5);
                assert!((pofd - (env + gail)).abs() < 1e-12, "pofd = env + shaping");
            }
        }
        // Expert-like pairs (negative logit: D near 0) earn more than policy-like ones.
        assert!(
            training_reward(Algo::Pofd, 0.0, Some(-3.0), 0.5)
                > training_reward(Algo::Pofd, 0.0, Some(3.0), 0.5)
        );
    }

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
             [ppo]\nrollout_steps = 64\nminibatch = 32\nepochs = 2\n"
        ))
        .unwrap()
        .check()
        .unwrap()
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
    fn d_judges_the_absorbing_state_by_who_ends_more_often_and_its_reward_is_a_log_ratio() {
        let (obs, actions) = with_absorbing(&[1.0, 2.0, 3.0, 4.0], &[1.0, 0.5], 2, 1, 2);
        assert_eq!(
            obs,
            [1.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(actions, [1.0, 0.5, 0.0, 0.0]);
        // Zero where D cannot tell; gail reads no environment reward.
        assert_eq!(
            training_reward_log_ratio(Algo::Gail, 5.0, Some(0.0), 0.5),
            0.0
        );
        assert_eq!(
            training_reward_log_ratio(Algo::Gail, 0.0, Some(-2.0), 0.5),
            1.0
        );
        assert_eq!(
            training_reward_log_ratio(Algo::Pofd, 1.0, Some(2.0), 0.5),
            0.0
        );
        assert_eq!(
            training_reward_log_ratio(Algo::Ppo, 1.0, Some(2.0), 0.5),
            1.0
        );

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
            d.logits(pairs(&with_absorbing(&[], &[], 4, 1, 1)))[0]
        };
        let (never, often) = (absorbing_logit(None), absorbing_logit(Some(8)));
        assert!(never < 0.0 && often > 0.0, "{never} {often}");
    }

    #[test]
    fn the_entropy_bonus_follows_its_schedule_over_the_iterations() {
        let mut config = params("ppo").config;
        config.ppo.ent_coef = 0.01;
        config.ppo.ent_schedule = crate::config::Schedule::Linear;
        let mut learner = Learner::new(config.check().unwrap(), None).unwrap();
        let first = learner.update(&[chunk(64, 1.0)]).unwrap();
        let second = learner.update(&[chunk(64, 1.0)]).unwrap();
        assert_eq!(first.ent_coef, 0.01);
        assert!((second.ent_coef - 0.009).abs() < 1e-12, "{second:?}");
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
}
