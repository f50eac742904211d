//! What the policy optimisers share (PPO's clipped surrogate and TRPO's natural-gradient
//! step): the batch of one iteration and its minibatches, the statistics of an update, the
//! reusable buffers of the hand-written steps, the value loss, gradient clipping.

use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::agent::critic_input;
use pofd_core::policy::dense::Tape;
use pofd_core::policy::distribution::{categorical_log_prob_entropy, gaussian_log_prob_entropy};
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use serde::{Deserialize, Serialize};

use pofd_core::adam::Adam;

use pofd_core::threads::Threads;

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

impl UpdateStats {
    /// The sums over the minibatches as their means.
    pub(crate) fn average(mut self) -> UpdateStats {
        let k = self.minibatches.max(1) as f64;
        for x in [
            &mut self.policy_loss,
            &mut self.value_loss,
            &mut self.entropy,
            &mut self.approx_kl,
            &mut self.clip_fraction,
            &mut self.grad_norm,
        ] {
            *x /= k;
        }
        self
    }
}

/// The mean and standard deviation a minibatch's advantages are normalised with.
#[derive(Debug, Clone, Copy)]
pub(crate) struct AdvantageScale {
    mean: f64,
    std: f64,
}

impl AdvantageScale {
    /// Over the advantages of the steps `idx` of `batch`; none for fewer than two steps.
    fn of(batch: &Batch, idx: &[usize]) -> Option<AdvantageScale> {
        let m = idx.len();
        if m < 2 {
            return None;
        }
        let adv = || idx.iter().map(|&i| f64::from(batch.advantages[i]));
        let mean = adv().sum::<f64>() / m as f64;
        let var = adv().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
        Some(AdvantageScale {
            mean,
            std: var.sqrt() + 1e-8,
        })
    }
}

impl Batch {
    /// Becomes the steps `idx` of `batch`, row after row (advantages normalised over them
    /// when asked): a minibatch, in buffers reused from one to the next.
    pub(crate) fn gather(&mut self, batch: &Batch, idx: &[usize], normalize: bool) {
        let scale = normalize.then(|| AdvantageScale::of(batch, idx)).flatten();
        self.gather_scaled(batch, idx, scale);
    }

    /// Becomes the steps `idx` of `batch`, their advantages normalised by `scale` (a whole
    /// minibatch's, when these rows are one shard of it).
    fn gather_scaled(&mut self, batch: &Batch, idx: &[usize], scale: Option<AdvantageScale>) {
        let (d, a) = (batch.obs_dim, batch.action_dim);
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
        if let Some(AdvantageScale { mean, std }) = scale {
            self.advantages
                .iter_mut()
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

#[cfg(test)]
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

/// The buffers one shard of a minibatch step reuses (its rows, activations, gradient).
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    pub rows: Batch,
    pub policy_tape: Tape,
    pub value_tape: Tape,
    pub d_policy: Vec<f32>,
    pub d_value: Vec<f32>,
    pub grads: Vec<f32>,
    pub scratch: Vec<f32>,
    /// PPO's probability ratios of the rows.
    pub ratios: Vec<f64>,
    /// The shard's part of the loss's statistics.
    stats: [f64; 3],
}

/// Which part of a minibatch a shard's loss computes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shard {
    /// Rows in the whole minibatch: every mean divides by it.
    pub rows: usize,
    /// The first shard adds the terms that do not depend on the rows, once a minibatch.
    pub first: bool,
}

/// A minibatch in contiguous shards of its rows, a workspace each, for the learner's
/// threads; one shard is the minibatch itself. What an update's minibatch steps reuse.
#[derive(Debug)]
pub(crate) struct Shards {
    work: Vec<Workspace>,
    /// The shards' gradients summed, when there are several.
    sum: Vec<f32>,
}

impl Shards {
    pub fn new(threads: &Threads) -> Shards {
        Shards {
            work: (0..threads.count()).map(|_| Workspace::default()).collect(),
            sum: Vec::new(),
        }
    }

    /// The steps `idx` of `batch` (advantages normalised over all of them when asked), split.
    pub fn gather(&mut self, batch: &Batch, idx: &[usize], normalize: bool) {
        let scale = normalize.then(|| AdvantageScale::of(batch, idx)).flatten();
        let (m, count) = (idx.len(), self.work.len());
        for (s, ws) in self.work.iter_mut().enumerate() {
            ws.rows
                .gather_scaled(batch, &idx[s * m / count..(s + 1) * m / count], scale);
        }
    }

    /// The gradient of the minibatch's loss over `len` parameters, every shard's part at
    /// once on `threads`: `loss(ws, shard)` adds its shard's part to `ws.grads` (zeros) and
    /// returns its part of the statistics, which are summed and returned. The parts of the
    /// gradient are summed by [`Shards::step`].
    pub fn gradient(
        &mut self,
        threads: &Threads,
        len: usize,
        loss: impl Fn(&mut Workspace, Shard) -> [f64; 3] + Sync,
    ) -> [f64; 3] {
        let rows = self.work.iter().map(|ws| ws.rows.len()).sum();
        threads.each(&mut self.work, |s, ws| {
            ws.grads.clear();
            ws.grads.resize(len, 0.0);
            ws.ratios.clear();
            let shard = Shard {
                rows,
                first: s == 0,
            };
            ws.stats = match ws.rows.is_empty() {
                true => [0.0; 3],
                false => loss(ws, shard),
            };
        });
        let mut stats = [0.0; 3];
        for ws in &self.work {
            stats.iter_mut().zip(ws.stats).for_each(|(a, b)| *a += b);
        }
        stats
    }

    /// Adam's step of `params` at `lr` down the minibatch's gradient, its global norm
    /// clipped to `max_norm` ([`Adam::step_sharded`]); returns the norm before clipping.
    pub fn step(
        &mut self,
        threads: &Threads,
        params: &mut [f32],
        adam: &mut Adam,
        lr: f64,
        max_norm: f64,
    ) -> f64 {
        let shards: Vec<&[f32]> = self.work.iter().map(|ws| ws.grads.as_slice()).collect();
        adam.step_sharded(threads, params, &shards, &mut self.sum, lr, Some(max_norm))
            .expect("a norm when clipping")
    }

    /// The minibatch's gradient, its shards' parts summed in shard order.
    pub fn summed_gradient(&self) -> Vec<f32> {
        let mut sum = self.work[0].grads.clone();
        for ws in &self.work[1..] {
            sum.iter_mut().zip(&ws.grads).for_each(|(g, &x)| *g += x);
        }
        sum
    }

    /// The policy's outputs on each shard's rows at the last [`Shards::gradient`], in shard
    /// order (none for an empty shard).
    pub fn outputs(&self) -> impl Iterator<Item = &[f32]> + '_ {
        self.work.iter().map(|ws| match ws.rows.is_empty() {
            true => &[][..],
            false => ws.policy_tape.output(),
        })
    }

    /// PPO's probability ratios of the minibatch's rows, in row order.
    pub fn ratios(&self) -> impl Iterator<Item = f64> + '_ {
        self.work.iter().flat_map(|ws| ws.ratios.iter().copied())
    }
}

/// The mean squared error of the value network on `ws.rows` (their returns), a shard of a
/// minibatch of `rows` rows (its part of the mean); adds its gradient times `coef` to `grads`
/// (the value network's part).
pub(crate) fn value_loss(
    agent: &Agent,
    ws: &mut Workspace,
    coef: f64,
    grads: &mut [f32],
    rows: usize,
) -> f64 {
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
        ws.d_value.push((coef * 2.0 * e / rows as f64) as f32);
    }
    layout.value.backward(
        params,
        &ws.value_tape,
        &mut ws.d_value,
        grads,
        &mut ws.scratch,
    );
    loss / rows as f64
}
