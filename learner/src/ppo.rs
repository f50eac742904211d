//! The PPO update: several epochs of shuffled minibatches over a batch of steps, clipped
//! surrogate + value loss - entropy bonus, advantage normalisation per minibatch, and global
//! gradient-norm clipping (written here: burn's clipping is per tensor).

use burn::module::ParamId;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::distribution::{categorical_log_prob_entropy, gaussian_log_prob_entropy};
use pofd_core::policy::{ActionKind, ActorCritic};
use rand::seq::SliceRandom;

use crate::config::PpoConfig;

/// The steps one update reads: all chunks of an iteration, concatenated.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Normalised observations, `N x obs_dim`.
    pub obs: Vec<f32>,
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
}

/// Averages over the minibatches of one update.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    pub minibatches: usize,
}

/// The minibatch tensors.
pub(crate) struct Minibatch {
    pub obs: Tensor<2>,
    /// Gaussian: the actions; categorical: one-hot rows.
    pub actions: Tensor<2>,
    pub old_log_probs: Tensor<1>,
    pub advantages: Tensor<1>,
    pub returns: Tensor<1>,
}

/// The steps `idx` of `batch` as tensors (advantages normalised over them when asked).
pub(crate) fn gather(
    batch: &Batch,
    kind: ActionKind,
    idx: &[usize],
    normalize: bool,
    device: &Device,
) -> Minibatch {
    let (d, a, m) = (batch.obs_dim, batch.action_dim, idx.len());
    let mut obs = Vec::with_capacity(m * d);
    let mut actions;
    let mut old = Vec::with_capacity(m);
    let mut adv = Vec::with_capacity(m);
    let mut ret = Vec::with_capacity(m);
    for &i in idx {
        obs.extend_from_slice(&batch.obs[i * d..(i + 1) * d]);
        old.push(batch.log_probs[i]);
        adv.push(batch.advantages[i]);
        ret.push(batch.returns[i]);
    }
    let action_width = match kind {
        ActionKind::Discrete { n } => {
            actions = vec![0f32; m * n];
            for (row, &i) in idx.iter().enumerate() {
                actions[row * n + batch.actions[i] as usize] = 1.0;
            }
            n
        }
        ActionKind::Gaussian { .. } => {
            actions = Vec::with_capacity(m * a);
            for &i in idx {
                actions.extend_from_slice(&batch.actions[i * a..(i + 1) * a]);
            }
            a
        }
    };
    if normalize && m > 1 {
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
    Minibatch {
        obs: Tensor::from_data(TensorData::new(obs, [m, d]), device),
        actions: Tensor::from_data(TensorData::new(actions, [m, action_width]), device),
        old_log_probs: Tensor::from_data(TensorData::new(old, [m]), device),
        advantages: Tensor::from_data(TensorData::new(adv, [m]), device),
        returns: Tensor::from_data(TensorData::new(ret, [m]), device),
    }
}

/// Every parameter of the net with its tensor rank, for global gradient clipping.
pub(crate) fn parameters(net: &ActorCritic) -> Vec<(ParamId, usize)> {
    let mut ids = Vec::new();
    for mlp in [&net.policy, &net.value] {
        for layer in &mlp.layers {
            ids.push((layer.weight.id, 2));
            if let Some(b) = &layer.bias {
                ids.push((b.id, 1));
            }
        }
    }
    if let Some(ls) = &net.log_std {
        ids.push((ls.id, 1));
    }
    ids
}

pub(crate) fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_scalar::<f32>())
}

/// Scales the gradients so that their global L2 norm is at most `max_norm`; returns the norm
/// before scaling.
pub fn clip_global_norm(
    grads: &mut GradientsParams,
    params: &[(ParamId, usize)],
    max_norm: f64,
) -> f64 {
    let mut sum_sq = 0.0;
    for &(id, rank) in params {
        sum_sq += match rank {
            1 => grads.get::<1>(id).map_or(0.0, |g| scalar(g.square().sum())),
            _ => grads.get::<2>(id).map_or(0.0, |g| scalar(g.square().sum())),
        };
    }
    let norm = sum_sq.sqrt();
    if norm > max_norm {
        let scale = max_norm / (norm + 1e-6);
        for &(id, rank) in params {
            match rank {
                1 => {
                    if let Some(g) = grads.remove::<1>(id) {
                        grads.register(id, g.mul_scalar(scale));
                    }
                }
                _ => {
                    if let Some(g) = grads.remove::<2>(id) {
                        grads.register(id, g.mul_scalar(scale));
                    }
                }
            }
        }
    }
    norm
}

/// Per-row log-probabilities of `actions` (one-hot rows for categorical policies) and
/// entropies of the policy whose outputs are `out`.
pub(crate) fn log_prob_entropy(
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

/// The PPO loss of one minibatch and its parts (policy, value, entropy) and the ratio.
fn loss(
    net: &ActorCritic,
    kind: ActionKind,
    mb: &Minibatch,
    cfg: &PpoConfig,
) -> (Tensor<1>, [Tensor<1>; 3], Tensor<1>) {
    let (out, values) = net.forward(mb.obs.clone());
    let (log_probs, entropy) = log_prob_entropy(net, kind, out, mb.actions.clone());
    let ratio = (log_probs - mb.old_log_probs.clone()).exp();
    let surrogate = ratio.clone() * mb.advantages.clone();
    let clipped = ratio.clone().clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * mb.advantages.clone();
    let policy_loss = surrogate.min_pair(clipped).mean().neg();
    let value_loss = (values - mb.returns.clone()).square().mean();
    let entropy = entropy.mean();
    let total = policy_loss.clone() + value_loss.clone().mul_scalar(cfg.vf_coef)
        - entropy.clone().mul_scalar(cfg.ent_coef);
    (total, [policy_loss, value_loss, entropy], ratio)
}

/// One PPO update of `net` on `batch` at learning rate `lr`.
pub fn update(
    mut net: ActorCritic,
    kind: ActionKind,
    optimizer: &mut ModuleOptimizer,
    batch: &Batch,
    cfg: &PpoConfig,
    lr: f64,
    rng: &mut impl rand::Rng,
) -> (ActorCritic, UpdateStats) {
    let device = net.value.layers[0].weight.device();
    let device = &device;
    let params = parameters(&net);
    let mut stats = UpdateStats::default();
    let mut order: Vec<usize> = (0..batch.len()).collect();
    for _ in 0..cfg.epochs {
        order.shuffle(rng);
        for idx in order.chunks(cfg.minibatch) {
            let mb = gather(batch, kind, idx, cfg.normalize_advantage, device);
            let (total, [pl, vl, ent], ratio) = loss(&net, kind, &mb, cfg);
            let mut grads = GradientsParams::from_grads(total.backward(), &net);
            stats.grad_norm += clip_global_norm(&mut grads, &params, cfg.max_grad_norm);
            net = optimizer.step(lr, net, grads);
            let ratio: Vec<f32> = ratio.into_data().try_to_vec::<f32>().expect("f32");
            let m = ratio.len() as f64;
            stats.approx_kl += ratio
                .iter()
                .map(|&r| f64::from(r) - 1.0 - f64::from(r).ln())
                .sum::<f64>()
                / m;
            stats.clip_fraction += ratio
                .iter()
                .filter(|&&r| (f64::from(r) - 1.0).abs() > cfg.clip)
                .count() as f64
                / m;
            stats.policy_loss += scalar(pl);
            stats.value_loss += scalar(vl);
            stats.entropy += scalar(ent);
            stats.minibatches += 1;
        }
    }
    let k = stats.minibatches.max(1) as f64;
    for x in [
        &mut stats.policy_loss,
        &mut stats.value_loss,
        &mut stats.entropy,
        &mut stats.approx_kl,
        &mut stats.clip_fraction,
        &mut stats.grad_norm,
    ] {
        *x /= k;
    }
    (net, stats)
}

#[cfg(test)]
mod tests {
    use burn::optim::AdamConfig;
    use pofd_core::policy::PolicyConfig;
    use rand::SeedableRng;

    use super::*;

    fn tiny_batch(kind: ActionKind) -> Batch {
        // 4 steps of a 2-d observation; advantages say actions of steps 0 and 2 were good.
        let actions = match kind {
            ActionKind::Discrete { .. } => vec![1.0, 0.0, 1.0, 0.0],
            ActionKind::Gaussian { .. } => vec![0.5, -0.5, 0.5, -0.5],
        };
        Batch {
            obs_dim: 2,
            action_dim: 1,
            obs: vec![0.1, 0.2, -0.3, 0.4, 0.5, -0.6, 0.7, 0.8],
            actions,
            log_probs: vec![0.0; 4],
            advantages: vec![1.0, -1.0, 1.0, -1.0],
            returns: vec![1.0, 1.0, 1.0, 1.0],
        }
    }

    /// Log-probabilities of the batch's actions under the net.
    fn log_probs(net: &ActorCritic, kind: ActionKind, batch: &Batch, device: &Device) -> Vec<f32> {
        let mb = gather(batch, kind, &[0, 1, 2, 3], false, device);
        let (out, _) = net.forward(mb.obs);
        let (lp, _) = log_prob_entropy(net, kind, out, mb.actions);
        lp.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_update_moves_probability_towards_positive_advantages() {
        let device = Device::flex().autodiff();
        for kind in [
            ActionKind::Discrete { n: 2 },
            ActionKind::Gaussian {
                dim: 1,
                low: -1.0,
                high: 1.0,
            },
        ] {
            let net = ActorCritic::new(2, kind, &PolicyConfig::default(), &device);
            let mut batch = tiny_batch(kind);
            batch.log_probs = log_probs(&net, kind, &batch, &device);
            let before = batch.log_probs.clone();
            let cfg = PpoConfig {
                epochs: 4,
                minibatch: 4,
                normalize_advantage: false,
                ..PpoConfig::default()
            };
            let mut optim = AdamConfig::new().with_epsilon(1e-5).init();
            let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
            let (net, stats) = update(net, kind, &mut optim, &batch, &cfg, 1e-2, &mut rng);
            let after = log_probs(&net, kind, &batch, &device);
            assert!(
                after[0] > before[0] && after[2] > before[2],
                "{kind:?}: {before:?} -> {after:?}"
            );
            assert!(
                after[1] < before[1] && after[3] < before[3],
                "{kind:?}: {before:?} -> {after:?}"
            );
            assert!(stats.approx_kl >= 0.0 && stats.minibatches == 4);
        }
    }

    #[test]
    fn the_clipped_objective_has_the_textbook_value_and_gradient_sign() {
        let device = Device::flex().autodiff();
        let kind = ActionKind::Discrete { n: 2 };
        let net = ActorCritic::new(2, kind, &PolicyConfig::default(), &device);
        let mut batch = tiny_batch(kind);
        // Behaviour log-probs of ln(0.5) and fresh net outputs near uniform: ratio ~ 1, so
        // the surrogate is -mean(adv) = 0 and the value loss is mean((V - 1)^2).
        batch.log_probs = log_probs(&net, kind, &batch, &device);
        let mb = gather(&batch, kind, &[0, 1, 2, 3], false, &device);
        let cfg = PpoConfig::default();
        let (_, [pl, vl, ent], ratio) = loss(&net, kind, &mb, &cfg);
        let ratio: Vec<f32> = ratio.into_data().try_to_vec::<f32>().unwrap();
        assert!(ratio.iter().all(|r| (r - 1.0).abs() < 1e-6));
        assert!(scalar(pl).abs() < 1e-6);
        let (_, values) = net.forward(mb.obs.clone());
        let v: Vec<f32> = values.into_data().try_to_vec::<f32>().unwrap();
        let expected = v.iter().map(|x| (f64::from(*x) - 1.0).powi(2)).sum::<f64>() / 4.0;
        assert!((scalar(vl) - expected).abs() < 1e-5);
        assert!(
            (scalar(ent) - std::f64::consts::LN_2).abs() < 1e-3,
            "near-uniform policy"
        );
        // Global clipping bounds the norm.
        let (total, _, _) = loss(&net, kind, &mb, &cfg);
        let mut grads = GradientsParams::from_grads(total.backward(), &net);
        let params = parameters(&net);
        let norm = clip_global_norm(&mut grads, &params, 1e-3);
        assert!(norm > 1e-3);
        let after = clip_global_norm(&mut grads, &params, 1e9);
        assert!((after - 1e-3).abs() < 1e-6, "{after}");
    }
}
