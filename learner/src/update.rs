//! What the policy optimisers share (PPO's clipped surrogate and TRPO's natural-gradient
//! step): the batch of one iteration and its minibatches, the statistics of an update, the
//! reusable buffers of the hand-written steps, the value loss, gradient clipping.

use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::agent::critic_input;
use pofd_core::policy::dense::Tape;
use pofd_core::policy::distribution::{categorical_log_prob_entropy, gaussian_log_prob_entropy};
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use serde::{Deserialize, Serialize};

/// The steps one update reads: all chunks of an iteration, concatenated.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Normalised observations, `N x obs_dim`.
    pub obs: Vec<f32>,
    /// Entries of the sparse reward's state the critic reads (0: the observation alone).
    pub reward_state_dim: usize,
    /// The sparse reward's states, `N x reward_state_dim`.
    pub reward_states: Vec<f32>,
    /// The critic's rows, observation then reward state (a minibatch's, built by
    /// [`Batch::gather`]; empty when `reward_state_dim` is 0).
    pub critic_obs: Vec<f32>,
    /// Actions as sampled, `N x action_dim`.
    pub actions: Vec<f32>,
    /// Behaviour log-probabilities.
    pub log_probs: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.log_probs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.log_probs.is_empty()
    }

    /// The critic's input rows of a gathered minibatch: the observations, with the reward
    /// states after them when the critic reads those.
    pub fn critic_input(&self) -> &[f32] {
        if self.reward_state_dim == 0 {
            &self.obs
        } else {
            &self.critic_obs
        }
    }
}

/// What both optimisers read besides their own settings, as it stands this iteration: the
/// entropy bonus lambda2 (`entropy`), advantage normalisation (`gae.normalize`), and the
/// gradient-norm clip (`ppo.max_grad_norm`: PPO's whole step, TRPO's critic steps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SharedSettings {
    pub lambda2: f64,
    pub normalize_advantages: bool,
    pub max_grad_norm: f64,
}

/// Averages over the minibatches of one update (a part of every metrics row).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Minibatch steps taken (PPO: fewer than epochs x minibatches when `ppo.target_kl`
    /// stopped the update; TRPO: the critic's). Absent from runs older than
    /// `ppo.target_kl`.
    #[serde(default)]
    pub minibatches: usize,
}

impl Batch {
    /// Becomes the steps `idx` of `batch`, row after row (advantages normalised over them
    /// when asked): a minibatch, in buffers reused from one to the next.
    pub(crate) fn gather(&mut self, batch: &Batch, idx: &[usize], normalize: bool) {
        let (d, a, m) = (batch.obs_dim, batch.action_dim, idx.len());
        let k = batch.reward_state_dim;
        (self.obs_dim, self.action_dim, self.reward_state_dim) = (d, a, k);
        for v in [
            &mut self.obs,
            &mut self.reward_states,
            &mut self.actions,
            &mut self.log_probs,
            &mut self.advantages,
            &mut self.returns,
        ] {
            v.clear();
        }
        for &i in idx {
            self.obs.extend_from_slice(&batch.obs[i * d..(i + 1) * d]);
            self.reward_states
                .extend_from_slice(&batch.reward_states[i * k..(i + 1) * k]);
            self.actions
                .extend_from_slice(&batch.actions[i * a..(i + 1) * a]);
            self.log_probs.push(batch.log_probs[i]);
            self.advantages.push(batch.advantages[i]);
            self.returns.push(batch.returns[i]);
        }
        critic_input(&self.obs, d, &self.reward_states, k, &mut self.critic_obs);
        if normalize && m > 1 {
            let adv = &mut self.advantages;
            let mean = adv.iter().map(|&x| f64::from(x)).sum::<f64>() / m as f64;
            let var = adv
                .iter()
                .map(|&x| (f64::from(x) - mean).powi(2))
                .sum::<f64>()
                / (m - 1) as f64;
            let std = var.sqrt() + 1e-8;
            adv.iter_mut()
                .for_each(|x| *x = ((f64::from(*x) - mean) / std) as f32);
        }
    }
}

/// The minibatch tensors (TRPO's whole-batch step differentiates in burn).
pub struct Minibatch {
    pub obs: Tensor<2>,
    /// The critic's rows (the observations when it reads no reward state).
    pub critic_obs: Tensor<2>,
    /// Gaussian: the actions; categorical: one-hot rows.
    pub actions: Tensor<2>,
    pub old_log_probs: Tensor<1>,
    pub advantages: Tensor<1>,
    pub returns: Tensor<1>,
}

/// The steps `idx` of `batch` as tensors (advantages normalised over them when asked).
pub fn gather(
    batch: &Batch,
    kind: ActionKind,
    idx: &[usize],
    normalize: bool,
    device: &Device,
) -> Minibatch {
    let mut rows = Batch::default();
    rows.gather(batch, idx, normalize);
    let m = idx.len();
    let obs = Tensor::from_data(TensorData::new(rows.obs, [m, batch.obs_dim]), device);
    // The observations themselves when the critic reads no reward state (no second copy).
    let critic_obs = match batch.reward_state_dim {
        0 => obs.clone(),
        k => Tensor::from_data(
            TensorData::new(rows.critic_obs, [m, batch.obs_dim + k]),
            device,
        ),
    };
    let (actions, width) = match kind {
        ActionKind::Discrete { n } => {
            let mut one_hot = vec![0f32; m * n];
            for (row, &a) in rows.actions.iter().enumerate() {
                one_hot[row * n + a as usize] = 1.0;
            }
            (one_hot, n)
        }
        ActionKind::Gaussian { .. } => (rows.actions, batch.action_dim),
    };
    let t1 = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, [m]), device);
    Minibatch {
        obs,
        critic_obs,
        actions: Tensor::from_data(TensorData::new(actions, [m, width]), device),
        old_log_probs: t1(rows.log_probs),
        advantages: t1(rows.advantages),
        returns: t1(rows.returns),
    }
}

pub(crate) fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_scalar::<f32>())
}

/// Per-row log-probabilities of `actions` (one-hot rows for categorical policies) and
/// entropies of the policy whose outputs are `out`.
pub fn log_prob_entropy(
    net: &ActorCritic,
    kind: ActionKind,
    out: Tensor<2>,
    actions: Tensor<2>,
) -> (Tensor<1>, Tensor<1>) {
    match kind {
        ActionKind::Gaussian { .. } => gaussian_log_prob_entropy(
            out,
            net.log_std.as_ref().expect("Gaussian policy").val(),
            actions,
        ),
        ActionKind::Discrete { .. } => categorical_log_prob_entropy(out, actions),
    }
}

/// The buffers one update's minibatch steps reuse (activations, gradients, rows).
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    pub rows: Batch,
    pub policy_tape: Tape,
    pub value_tape: Tape,
    pub d_policy: Vec<f32>,
    pub d_value: Vec<f32>,
    pub grads: Vec<f32>,
    pub scratch: Vec<f32>,
}

/// Scales `grads` so that their global L2 norm is at most `max_norm`; returns the norm
/// before scaling.
pub fn clip_global_norm(grads: &mut [f32], max_norm: f64) -> f64 {
    let norm = grads
        .iter()
        .map(|&g| f64::from(g) * f64::from(g))
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        let scale = (max_norm / (norm + 1e-6)) as f32;
        grads.iter_mut().for_each(|g| *g *= scale);
    }
    norm
}

/// The mean squared error of the value network on `ws.rows` (their returns); adds its
/// gradient times `coef` to `grads` (the value network's part).
pub(crate) fn value_loss(agent: &Agent, ws: &mut Workspace, coef: f64, grads: &mut [f32]) -> f64 {
    let layout = &agent.layout;
    let params = layout.split(&agent.params).2;
    let m = ws.rows.returns.len();
    layout
        .value
        .forward(params, ws.rows.critic_input(), m, &mut ws.value_tape);
    ws.d_value.clear();
    let mut loss = 0.0;
    for (&v, &r) in ws.value_tape.output().iter().zip(&ws.rows.returns) {
        let e = f64::from(v) - f64::from(r);
        loss += e * e;
        ws.d_value.push((coef * 2.0 * e / m as f64) as f32);
    }
    layout.value.backward(
        params,
        &ws.value_tape,
        &mut ws.d_value,
        grads,
        &mut ws.scratch,
    );
    loss / m as f64
}
