//! The actor-critic: a policy network (logits, or Gaussian means with a learnable
//! state-independent log-std) and a separate value network, as Stable-Baselines3's
//! `MlpPolicy` builds them for PPO.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::distribution::{sample_categorical, sample_gaussian};
use super::mlp::Mlp;
use crate::env::{ActionSpec, EnvSpec};

/// What the policy outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionKind {
    /// Categorical over `n` actions; the env gets the index.
    Discrete { n: usize },
    /// Diagonal Gaussian over `dim` entries; samples are clipped to [low, high] before the
    /// env sees them (the log-probability is of the unclipped sample).
    Gaussian { dim: usize, low: f64, high: f64 },
}

impl ActionKind {
    pub fn of(spec: &EnvSpec) -> ActionKind {
        match spec.action {
            ActionSpec::Discrete { n } => ActionKind::Discrete { n },
            ActionSpec::Box { dim, low, high } => ActionKind::Gaussian { dim, low, high },
        }
    }

    /// Width of the policy network's output.
    pub fn out_dim(&self) -> usize {
        match *self {
            ActionKind::Discrete { n } => n,
            ActionKind::Gaussian { dim, .. } => dim,
        }
    }

    /// Entries of one stored action (1 for an index).
    pub fn action_dim(&self) -> usize {
        match *self {
            ActionKind::Discrete { .. } => 1,
            ActionKind::Gaussian { dim, .. } => dim,
        }
    }
}

/// Network shapes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// Hidden layer widths, shared by the policy and the value network.
    pub hidden: Vec<usize>,
    /// Initial log standard deviation of Gaussian policies.
    pub init_log_std: f64,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            hidden: vec![64, 64],
            init_log_std: 0.0,
        }
    }
}

impl PolicyConfig {
    pub fn check(&self) -> Result<(), crate::Error> {
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(crate::Error::Config(format!(
                "policy.hidden must list 1 or more layer widths in 1..=4096, got {:?}",
                self.hidden
            )));
        }
        if !self.init_log_std.is_finite() {
            return Err(crate::Error::Config(
                "policy.init_log_std must be finite".into(),
            ));
        }
        Ok(())
    }
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    pub policy: Mlp,
    pub log_std: Option<Param<Tensor<1>>>,
    pub value: Mlp,
}

impl ActorCritic {
    pub fn new(obs_dim: usize, kind: ActionKind, config: &PolicyConfig, device: &Device) -> Self {
        let sizes = |out: usize| {
            let mut s = vec![obs_dim];
            s.extend(&config.hidden);
            s.push(out);
            s
        };
        let log_std = match kind {
            ActionKind::Gaussian { dim, .. } => Some(Param::from_data(
                TensorData::new(vec![config.init_log_std as f32; dim], [dim]),
                device,
            )),
            ActionKind::Discrete { .. } => None,
        };
        ActorCritic {
            // Small output gain: the initial policy is near-uniform / near-zero-mean.
            policy: Mlp::new(&sizes(kind.out_dim()), 0.01, device),
            log_std,
            value: Mlp::new(&sizes(1), 1.0, device),
        }
    }

    /// Policy outputs `[B, out]` and values `[B]` for normalised observations `[B, obs]`.
    pub fn forward(&self, obs: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let [b, _] = obs.dims();
        let out = self.policy.forward(obs.clone());
        let value = self.value.forward(obs).reshape([b]);
        (out, value)
    }
}

/// What the policy chose for a batch of observations.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decision {
    /// The sampled actions as stored (unclipped; an index for discrete), `B x action_dim`.
    pub actions: Vec<f64>,
    /// The actions as the env gets them (Gaussian samples clipped to the bounds).
    pub env_actions: Vec<f64>,
    pub log_probs: Vec<f64>,
    pub values: Vec<f64>,
}

/// An actor-critic with its action space, for inference.
#[derive(Debug, Clone)]
pub struct Agent {
    pub net: ActorCritic,
    pub kind: ActionKind,
    pub obs_dim: usize,
}

impl Agent {
    pub fn new(spec: &EnvSpec, config: &PolicyConfig, device: &Device) -> Agent {
        let kind = ActionKind::of(spec);
        Agent {
            net: ActorCritic::new(spec.obs_dim, kind, config, device),
            kind,
            obs_dim: spec.obs_dim,
        }
    }

    fn input(&self, obs: &[f32]) -> Tensor<2> {
        let b = obs.len() / self.obs_dim;
        let device = self.net.value.layers[0].weight.device();
        Tensor::from_data(TensorData::new(obs.to_vec(), [b, self.obs_dim]), &device)
    }

    /// Values of normalised observations (`B x obs_dim`).
    pub fn values(&self, obs: &[f32]) -> Vec<f64> {
        if obs.is_empty() {
            return Vec::new();
        }
        let b = obs.len() / self.obs_dim;
        let v: Vec<f32> = self
            .net
            .value
            .forward(self.input(obs))
            .reshape([b])
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 tensor");
        v.into_iter().map(f64::from).collect()
    }

    /// Chooses actions for `obs` (normalised, `B x obs_dim`), sampled or deterministic.
    pub fn decide(&self, obs: &[f32], deterministic: bool, rng: &mut impl Rng, out: &mut Decision) {
        let b = obs.len() / self.obs_dim;
        let (policy_out, value) = self.net.forward(self.input(obs));
        let policy_out: Vec<f32> = policy_out
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 tensor");
        let value: Vec<f32> = value.into_data().try_to_vec::<f32>().expect("f32 tensor");
        let k = self.kind.out_dim();
        let a = self.kind.action_dim();
        out.actions.resize(b * a, 0.0);
        out.env_actions.resize(b * a, 0.0);
        out.log_probs.resize(b, 0.0);
        out.values.clear();
        out.values.extend(value.iter().map(|&v| v as f64));
        match self.kind {
            ActionKind::Discrete { .. } => {
                for i in 0..b {
                    let (index, lp) =
                        sample_categorical(&policy_out[i * k..(i + 1) * k], deterministic, rng);
                    out.actions[i] = index as f64;
                    out.env_actions[i] = index as f64;
                    out.log_probs[i] = lp;
                }
            }
            ActionKind::Gaussian { low, high, .. } => {
                let log_std: Vec<f32> = self
                    .net
                    .log_std
                    .as_ref()
                    .expect("Gaussian policy has a log-std")
                    .val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 tensor");
                for i in 0..b {
                    let row = i * a..(i + 1) * a;
                    out.log_probs[i] = sample_gaussian(
                        &policy_out[row.clone()],
                        &log_std,
                        deterministic,
                        rng,
                        &mut out.actions[row.clone()],
                    );
                    for (e, x) in out.env_actions[row.clone()]
                        .iter_mut()
                        .zip(&out.actions[row])
                    {
                        *e = x.clamp(low, high);
                    }
                }
            }
        }
    }
}
