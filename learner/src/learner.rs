//! The learner: chunks in, policy updates out.
//!
//! Each [`Learner::update`] takes the chunks of one iteration, computes the training reward
//! (sparse when configured, else dense; optionally scaled by the running std of the discounted
//! return), advantages by GAE per chunk, runs the PPO update, folds the chunks' observation
//! statistics into the normaliser, and publishes a new inference policy and version.

use std::collections::{HashMap, VecDeque};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::Device;
use pofd_core::chunk::{Chunk, EpisodeStats};
use pofd_core::normalizer::{ObsNormalizer, RunningMoments};
use pofd_core::policy::weights::PolicyWeights;
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::config::TrainParams;
use crate::gae::gae;
use crate::ppo::{self, Batch};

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
    pub lr: f64,
    pub rollout_s: f64,
    pub update_s: f64,
    pub dropped_chunks: usize,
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
    kind: ActionKind,
    net: ActorCritic,
    optimizer: ModuleOptimizer,
    normalizer: ObsNormalizer,
    reward_scaler: RewardScaler,
    inference: Agent,
    version: u64,
    iteration: usize,
    env_steps: u64,
    recent: VecDeque<EpisodeStats>,
    rng: rand_pcg::Pcg64,
}

fn adam() -> ModuleOptimizer {
    // SB3 / PyTorch's Adam epsilon.
    AdamConfig::new().with_epsilon(1e-5).init()
}

impl Learner {
    pub fn new(params: TrainParams) -> Learner {
        let cfg = &params.config;
        let inference_device = cfg.backend.device();
        inference_device.seed(cfg.seed);
        let device = cfg.backend.autodiff_device();
        let kind = ActionKind::of(params.spec);
        let net = ActorCritic::new(params.spec.obs_dim, kind, &cfg.policy, &device);
        let normalizer = ObsNormalizer::new(params.spec.obs_dim, cfg.normalize.obs_clip);
        let inference = Agent {
            net: net.valid(),
            kind,
            obs_dim: params.spec.obs_dim,
        };
        Learner {
            rng: rand_pcg::Pcg64::seed_from_u64(cfg.seed.wrapping_add(1)),
            params,
            device,
            kind,
            net,
            optimizer: adam(),
            normalizer,
            reward_scaler: RewardScaler::default(),
            inference,
            version: 0,
            iteration: 0,
            env_steps: 0,
            recent: VecDeque::new(),
        }
    }

    pub fn params(&self) -> &TrainParams {
        &self.params
    }

    /// The policy actors should use now.
    pub fn policy(&self) -> &Agent {
        &self.inference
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

    pub fn is_done(&self) -> bool {
        self.iteration >= self.params.iterations
    }

    pub fn weights(&self) -> PolicyWeights {
        PolicyWeights::from_agent(&self.inference, &self.normalizer, self.version)
    }

    /// The learning rate of the next update (linear annealing to 0 when configured).
    pub fn lr(&self) -> f64 {
        let ppo = &self.params.config.ppo;
        if ppo.anneal_lr {
            let frac = 1.0 - self.iteration as f64 / self.params.iterations as f64;
            ppo.lr * frac.max(0.0)
        } else {
            ppo.lr
        }
    }

    fn training_rewards(&mut self, chunk: &Chunk) -> Vec<f64> {
        let cfg = &self.params.config;
        let column = match (&cfg.sparse, &chunk.sparse_rewards) {
            (Some(_), Some(sparse)) => sparse,
            _ => &chunk.dense_rewards,
        };
        let mut rewards: Vec<f64> = column.iter().map(|&r| f64::from(r)).collect();
        if cfg.normalize.reward {
            self.reward_scaler.scale(
                chunk,
                &mut rewards,
                cfg.ppo.gamma,
                cfg.normalize.reward_clip,
            );
        }
        rewards
    }

    /// One iteration: PPO on the chunks, then a new policy version.
    pub fn update(&mut self, chunks: &[Chunk]) -> Result<IterationMetrics, Error> {
        let start = Instant::now();
        let ppo_cfg = self.params.config.ppo.clone();
        let mut batch = Batch {
            obs_dim: self.params.spec.obs_dim,
            action_dim: self.kind.action_dim(),
            ..Batch::default()
        };
        let mut episodes = 0;
        for chunk in chunks {
            chunk.validate()?;
            if chunk.obs_dim != batch.obs_dim || chunk.action_dim != batch.action_dim {
                return Err(pofd_core::Error::Chunk(format!(
                    "chunk of obs {} / actions {} for an env of {} / {}",
                    chunk.obs_dim, chunk.action_dim, batch.obs_dim, batch.action_dim
                ))
                .into());
            }
            let rewards = self.training_rewards(chunk);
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
            batch.obs.extend_from_slice(&chunk.obs);
            batch.actions.extend_from_slice(&chunk.actions);
            batch.log_probs.extend_from_slice(&chunk.log_probs);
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
        let net = self.net.clone();
        let (net, stats) = ppo::update(
            net,
            self.kind,
            &mut self.optimizer,
            &batch,
            &ppo_cfg,
            lr,
            &mut self.rng,
        );
        self.net = net;
        if self.params.config.normalize.obs {
            for chunk in chunks {
                self.normalizer.moments.merge(&chunk.obs_moments);
            }
        }
        self.inference.net = self.net.valid();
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
            lr,
            rollout_s: 0.0,
            update_s: start.elapsed().as_secs_f64(),
            dropped_chunks: 0,
        })
    }

    /// Everything needed to resume.
    pub fn checkpoint(&self) -> Result<crate::checkpoint::Checkpoint, Error> {
        let optimizer = self
            .optimizer
            .into_bytes()
            .map_err(|e| Error::Optimizer(format!("{e:?}")))?;
        Ok(crate::checkpoint::Checkpoint {
            meta: crate::checkpoint::CheckpointMeta {
                config: self.params.config.clone(),
                iteration: self.iteration,
                env_steps: self.env_steps,
                policy_version: self.version,
                recent_returns: self.recent.iter().map(|e| e.dense_return).collect(),
                reward_moments: self.reward_scaler.moments.clone(),
            },
            weights: self.weights().to_bytes(),
            optimizer: optimizer.to_vec(),
        })
    }

    /// A learner continuing from a checkpoint.
    pub fn resume(
        params: TrainParams,
        ckpt: &crate::checkpoint::Checkpoint,
    ) -> Result<Learner, Error> {
        let mut learner = Learner::new(params);
        let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
        weights.check_env(learner.params.spec)?;
        let agent = weights.to_agent(&learner.device);
        learner.net = agent.net;
        learner.optimizer = adam()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(ckpt.optimizer.clone()))
            .map_err(|e| Error::Optimizer(format!("{e:?}")))?;
        learner.normalizer = weights.normalizer;
        learner.inference.net = learner.net.valid();
        learner.version = ckpt.meta.policy_version;
        learner.iteration = ckpt.meta.iteration;
        learner.env_steps = ckpt.meta.env_steps;
        learner.reward_scaler.moments = ckpt.meta.reward_moments.clone();
        Ok(learner)
    }
}
