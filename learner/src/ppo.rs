//! The PPO update: several epochs of shuffled minibatches over a batch of steps, clipped
//! surrogate + value loss - entropy bonus, advantage normalisation per minibatch, and global
//! gradient-norm clipping, ended early once a minibatch's approximate KL passes
//! `ppo.target_kl`'s bound (when set). Each minibatch step is hand-written over the agent's
//! flat parameters ([`pofd_core::policy::dense`]): forward, the loss's gradient at the
//! networks' outputs in closed form, backward, Adam. The same loss in burn is this module's
//! test oracle.

use burn::tensor::Tensor;
use pofd_core::policy::{ActionKind, ActorCritic, Agent};
use rand::seq::SliceRandom;

use crate::config::PpoConfig;
use crate::update::{
    Batch, Minibatch, Shard, Shards, SharedSettings, UpdateStats, Workspace, log_prob_entropy,
    value_loss,
};
use pofd_core::adam::Adam;
use pofd_core::threads::Threads;

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// PPO's loss of one minibatch in burn, by autodiff: the oracle the hand-written gradient is
/// tested against, and the baseline `pofd bench backends` times it against.
pub fn reference_loss(
    net: &ActorCritic,
    kind: ActionKind,
    mb: &Minibatch,
    cfg: &PpoConfig,
    lambda2: f64,
) -> Tensor<1> {
    let (out, values) = net.forward(mb.obs.clone(), mb.critic_obs.clone());
    let (log_probs, entropy) = log_prob_entropy(net, kind, out, mb.actions.clone());
    let ratio = (log_probs - mb.old_log_probs.clone()).exp();
    let surrogate = ratio.clone() * mb.advantages.clone();
    let clipped = ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * mb.advantages.clone();
    let policy_loss = surrogate.min_pair(clipped).mean().neg();
    let value_loss = (values - mb.returns.clone()).square().mean();
    policy_loss + value_loss.mul_scalar(cfg.vf_coef) - entropy.mean().mul_scalar(lambda2)
}

/// PPO's loss on `ws.rows`, a shard of a minibatch: adds its part of the gradient to
/// `ws.grads` (zeros) and returns its part of (policy loss, value loss, entropy), with the
/// probability ratios in `ws.ratios`.
fn loss_and_gradient(
    agent: &Agent,
    cfg: &PpoConfig,
    lambda2: f64,
    ws: &mut Workspace,
    shard: Shard,
) -> [f64; 3] {
    let mut grads = std::mem::take(&mut ws.grads);
    let g_value = agent.layout.split_mut(&mut grads).2;
    let value_loss = value_loss(agent, ws, cfg.vf_coef, g_value, shard.rows);
    let [policy_loss, entropy] =
        surrogate_and_gradient(agent, cfg.clip, lambda2, ws, shard, Some(&mut grads));
    ws.grads = grads;
    [policy_loss, value_loss, entropy]
}

/// The log-probabilities of logits `z`, into `log_p` (as long as `z`).
pub(crate) fn log_softmax(z: &[f32], log_p: &mut [f64]) {
    let max = z.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
    let log_z = max
        + z.iter()
            .map(|&x| (f64::from(x) - max).exp())
            .sum::<f64>()
            .ln();
    for (lp, &x) in log_p.iter_mut().zip(z) {
        *lp = f64::from(x) - log_z;
    }
}

/// The policy's part of PPO's loss on `ws.rows`, a shard of a minibatch: minus the clipped
/// surrogate, averaged (an infinite `clip` leaves TRPO's plain surrogate), less `lambda2`
/// times the entropy; returns its part of (that policy loss without the entropy term, the
/// entropy), with the probability ratios in `ws.ratios`. With `grads` (the agent's
/// parameters') it adds its part of the gradient there; without, it is the forward pass
/// alone, its outputs left in `ws.policy_tape`.
pub(crate) fn surrogate_and_gradient(
    agent: &Agent,
    clip: f64,
    lambda2: f64,
    ws: &mut Workspace,
    shard: Shard,
    grads: Option<&mut [f32]>,
) -> [f64; 2] {
    let layout = &agent.layout;
    let (policy, log_std, _) = layout.split(&agent.params);
    let m = ws.rows.returns.len();
    let mf = shard.rows as f64;
    // Without a gradient the log-stds' parts still accumulate, into a buffer nobody reads.
    let mut unread = Vec::new();
    let (g_policy, g_log_std) = match grads {
        Some(grads) => {
            let (g_policy, g_log_std, _) = layout.split_mut(grads);
            (Some(g_policy), g_log_std)
        }
        None => {
            unread.resize(log_std.len(), 0.0);
            (None, unread.as_mut_slice())
        }
    };

    layout
        .policy
        .forward(policy, &ws.rows.obs, m, &mut ws.policy_tape);
    let out = ws.policy_tape.output();
    let k = layout.policy.output();
    ws.d_policy.clear();
    ws.d_policy.resize(m * k, 0.0);
    let ratios = &mut ws.ratios;
    let (mut policy_loss, mut entropy) = (0.0, 0.0);
    // d(loss)/d(log-prob) of row i, from the clipped surrogate.
    let mut surrogate = |i: usize, log_prob: f64| {
        let adv = f64::from(ws.rows.advantages[i]);
        let ratio = (log_prob - f64::from(ws.rows.log_probs[i])).exp();
        ratios.push(ratio);
        let unclipped = ratio * adv;
        let clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * adv;
        policy_loss -= unclipped.min(clipped) / mf;
        // Where the clipped term is the smaller one the ratio is outside the clip range and
        // the objective is flat in it.
        if unclipped <= clipped {
            -adv * ratio / mf
        } else {
            0.0
        }
    };
    match agent.kind {
        ActionKind::Gaussian { .. } => {
            let a = k;
            let sum_log_std: f64 = log_std.iter().map(|&l| f64::from(l)).sum();
            let inv_std: Vec<f64> = log_std.iter().map(|&l| (-f64::from(l)).exp()).collect();
            for i in 0..m {
                let mut quad = 0.0;
                for j in 0..a {
                    let z = (f64::from(ws.rows.actions[i * a + j]) - f64::from(out[i * a + j]))
                        * inv_std[j];
                    quad += z * z;
                }
                let log_prob = -0.5 * quad - sum_log_std - 0.5 * a as f64 * LN_2PI;
                let d_lp = surrogate(i, log_prob);
                for j in 0..a {
                    let z = (f64::from(ws.rows.actions[i * a + j]) - f64::from(out[i * a + j]))
                        * inv_std[j];
                    ws.d_policy[i * a + j] = (d_lp * z * inv_std[j]) as f32;
                    g_log_std[j] += (d_lp * (z * z - 1.0)) as f32;
                }
            }
            // The entropy depends on the log-stds alone (its gradient in each is 1).
            if shard.first {
                entropy = sum_log_std + 0.5 * a as f64 * (1.0 + LN_2PI);
                g_log_std.iter_mut().for_each(|g| *g -= lambda2 as f32);
            }
        }
        ActionKind::Discrete { .. } => {
            let mut log_p = vec![0f64; k];
            for i in 0..m {
                log_softmax(&out[i * k..(i + 1) * k], &mut log_p);
                let h: f64 = -log_p.iter().map(|lp| lp.exp() * lp).sum::<f64>();
                entropy += h / mf;
                let chosen = ws.rows.actions[i] as usize;
                let d_lp = surrogate(i, log_p[chosen]);
                for (c, lp) in log_p.iter().enumerate() {
                    let p = lp.exp();
                    let indicator = if c == chosen { 1.0 } else { 0.0 };
                    // d log p_chosen / d logit_c = 1[c = chosen] - p_c;
                    // d H / d logit_c = -p_c (log p_c + H).
                    ws.d_policy[i * k + c] =
                        (d_lp * (indicator - p) + lambda2 / mf * p * (lp + h)) as f32;
                }
            }
        }
    }
    if let Some(g_policy) = g_policy {
        layout.policy.backward(
            policy,
            &ws.policy_tape,
            &mut ws.d_policy,
            g_policy,
            &mut ws.scratch,
        );
    }
    [policy_loss, entropy]
}

/// One PPO update of `agent` on `batch` at learning rate `lr`, each minibatch's gradient
/// over `threads`.
#[allow(clippy::too_many_arguments)]
pub fn update(
    agent: &mut Agent,
    optimizer: &mut Adam,
    batch: &Batch,
    cfg: &PpoConfig,
    shared: SharedSettings,
    lr: f64,
    rng: &mut (impl rand::Rng + Send),
    threads: &Threads,
) -> UpdateStats {
    threads.install(|| {
        let mut stats = UpdateStats::default();
        let mut shards = Shards::new(threads);
        let len = agent.layout.param_count();
        let mut order: Vec<usize> = (0..batch.len()).collect();
        'epochs: for _ in 0..cfg.epochs {
            order.shuffle(rng);
            for idx in order.chunks(cfg.minibatch) {
                shards.gather(batch, idx, shared.normalize_advantages);
                let agent_now = &*agent;
                let [pl, vl, ent] = shards.gradient(threads, len, |ws, shard| {
                    loss_and_gradient(agent_now, cfg, shared.lambda2, ws, shard)
                });
                let m = idx.len() as f64;
                let kl = shards.ratios().map(|r| r - 1.0 - r.ln()).sum::<f64>() / m;
                // SB3's early stop: the policy has left the trust region the clip stands for,
                // so this step and the rest of the update are skipped.
                if cfg.target_kl > 0.0 && kl > 1.5 * cfg.target_kl {
                    break 'epochs;
                }
                let clipped = shards.ratios().filter(|&r| (r - 1.0).abs() > cfg.clip);
                stats.clip_fraction += clipped.count() as f64 / m;
                stats.grad_norm += shards.step(
                    threads,
                    &mut agent.params,
                    optimizer,
                    lr,
                    shared.max_grad_norm,
                );
                stats.approx_kl += kl;
                stats.policy_loss += pl;
                stats.value_loss += vl;
                stats.entropy += ent;
                stats.minibatches += 1;
            }
        }
        stats.average()
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use burn::tensor::Device;
    use pofd_core::policy::PolicyConfig;
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::update::{gather, scalar};
    use pofd_core::adam::clip_global_norm;

    /// One policy of each action kind, for the update tests here and in trpo.
    pub(crate) fn kinds() -> [ActionKind; 2] {
        [
            ActionKind::Discrete { n: 3 },
            ActionKind::Gaussian {
                dim: 2,
                low: -1.0,
                high: 1.0,
            },
        ]
    }

    /// A fresh agent whose critic reads `k` reward-state entries past the observation.
    fn agent(kind: ActionKind, obs_dim: usize, k: usize) -> Agent {
        let device = Device::flex().autodiff();
        let net = ActorCritic::new(obs_dim, k, kind, &PolicyConfig::default(), &device);
        Agent::of(&net, kind)
    }

    /// Log-probabilities of the batch's actions under the agent, by burn.
    fn log_probs(agent: &Agent, batch: &Batch) -> Vec<f32> {
        let device = Device::flex();
        let net = agent.to_net(&device);
        let all: Vec<usize> = (0..batch.len()).collect();
        let mb = gather(batch, agent.kind, &all, false, &device);
        let (out, _) = net.forward(mb.obs, mb.critic_obs);
        let (lp, _) = log_prob_entropy(&net, agent.kind, out, mb.actions);
        lp.into_data().try_to_vec::<f32>().unwrap()
    }

    /// A batch of `n` random steps whose behaviour log-probabilities are the agent's own,
    /// shifted by up to +-0.5 so that some ratios fall outside the clip range.
    fn batch(agent: &Agent, n: usize, rng: &mut impl Rng) -> Batch {
        let (d, k) = (agent.obs_dim, agent.reward_state_dim());
        let a = agent.kind.action_dim();
        let actions = (0..n * a)
            .map(|_| match agent.kind {
                ActionKind::Discrete { n } => rng.random_range(0..n) as f32,
                ActionKind::Gaussian { .. } => rng.random_range(-1.5..1.5),
            })
            .collect();
        let mut b = Batch {
            obs_dim: d,
            action_dim: a,
            obs: (0..n * d).map(|_| rng.random_range(-2.0..2.0)).collect(),
            reward_state_dim: k,
            reward_states: (0..n * k).map(|_| rng.random_range(0.0..1.5)).collect(),
            actions,
            log_probs: vec![0.0; n],
            advantages: (0..n).map(|_| rng.random_range(-2.0..2.0)).collect(),
            returns: (0..n).map(|_| rng.random_range(-1.0..3.0)).collect(),
            ..Batch::default()
        };
        b.log_probs = log_probs(agent, &b)
            .iter()
            .map(|lp| lp + rng.random_range(-0.5..0.5))
            .collect();
        b
    }

    /// Also with a critic that reads the reward state past the observation. Each parameter
    /// block (a layer's weight, its bias, the log-std) is compared relative to its own
    /// largest gradient, on a policy whose output layer is scaled up as a trained one is:
    /// the init's gain of 0.01 would shrink the hidden layers' gradients a hundredfold, and
    /// a tolerance relative to the whole gradient would then let a 1% error there pass.
    #[test]
    fn the_hand_written_gradient_is_burns() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let cfg = PpoConfig::default();
        let lambda2 = 0.05;
        let cases = kinds().into_iter().flat_map(|kind| [(kind, 0), (kind, 1)]);
        for (kind, k) in cases {
            let mut agent = agent(kind, 4, k);
            let sizes = agent.layout.policy.0.clone();
            let layers: Vec<&[usize]> = sizes.windows(2).collect();
            let (hidden_layers, last) = layers.split_at(layers.len() - 1);
            let start: usize = hidden_layers.iter().map(|w| w[0] * w[1] + w[1]).sum();
            agent.params[start..start + last[0][0] * last[0][1]]
                .iter_mut()
                .for_each(|w| *w *= 50.0);
            let b = batch(&agent, 32, &mut rng);
            let idx: Vec<usize> = (0..32).collect();
            // The minibatch whole, and in 2 and 3 shards (of 16 and 10-11 rows).
            let mut by_threads = [1, 2, 3].map(|count| {
                let threads = Threads::new(count).unwrap();
                let mut shards = Shards::new(&threads);
                shards.gather(&b, &idx, true);
                let stats = shards.gradient(&threads, agent.layout.param_count(), |ws, shard| {
                    loss_and_gradient(&agent, &cfg, lambda2, ws, shard)
                });
                let ratios: Vec<f64> = shards.ratios().collect();
                (stats, shards.summed_gradient(), ratios)
            });
            let ([pl, vl, ent], whole, ratios) = by_threads[0].clone();
            let clipped = ratios
                .iter()
                .filter(|r| (*r - 1.0).abs() > cfg.clip)
                .count();
            assert!(clipped > 0 && clipped < 32, "{kind:?}: {clipped} clipped");
            for (count, (stats, grads, shard_ratios)) in [2, 3].iter().zip(&mut by_threads[1..]) {
                assert_eq!(shard_ratios, &ratios, "{kind:?}, {count} threads: ratios");
                for (a, b) in stats.iter().zip([pl, vl, ent]) {
                    assert!(
                        (a - b).abs() < 1e-9 * b.abs().max(1.0),
                        "{count}: {a} vs {b}"
                    );
                }
                let largest = whole.iter().fold(0f32, |m, g| m.max(g.abs()));
                for (a, b) in grads.iter().zip(&whole) {
                    assert!(
                        (a - b).abs() <= 1e-5 * largest,
                        "{count} threads: {a} vs {b}"
                    );
                }
            }

            let device = Device::flex().autodiff();
            let net = agent.to_net(&device);
            let mb = gather(&b, kind, &idx, true, &device);
            let loss = reference_loss(&net, kind, &mb, &cfg, lambda2);
            let expected_loss = scalar(loss.clone());
            let total = pl + cfg.vf_coef * vl - lambda2 * ent;
            assert!(
                (total - expected_loss).abs() < 1e-4 * expected_loss.abs().max(1.0),
                "{kind:?}: loss {total} vs {expected_loss}"
            );
            let grads = loss.backward();
            // burn's gradient of each block, named, in the agent's parameter order.
            let mut blocks: Vec<(String, Vec<f32>)> = Vec::new();
            let mut push = |name: String, p: Vec<f32>| blocks.push((name, p));
            for (net_name, mlp) in [("policy", &net.policy), ("value", &net.value)] {
                for (l, layer) in mlp.layers.iter().enumerate() {
                    let w = layer.weight.grad(&grads).unwrap().into_data();
                    push(
                        format!("{net_name} layer {l} weight"),
                        w.try_to_vec().unwrap(),
                    );
                    let b = layer.bias.as_ref().unwrap().grad(&grads).unwrap();
                    push(
                        format!("{net_name} layer {l} bias"),
                        b.into_data().try_to_vec().unwrap(),
                    );
                }
                if let (Some(ls), "policy") = (&net.log_std, net_name) {
                    let g = ls.grad(&grads).unwrap().into_data();
                    push("log_std".to_string(), g.try_to_vec().unwrap());
                }
            }
            let total_len: usize = blocks.iter().map(|(_, g)| g.len()).sum();
            assert_eq!(total_len, whole.len());
            let mut ours = whole.as_slice();
            for (name, expected) in &blocks {
                let (block, rest) = ours.split_at(expected.len());
                ours = rest;
                let scale = expected.iter().fold(0f32, |m, g| m.max(g.abs()));
                assert!(scale > 0.0, "{kind:?}, {name}: burn's gradient is zero");
                for (i, (a, e)) in block.iter().zip(expected).enumerate() {
                    assert!(
                        (a - e).abs() <= 1e-4 * scale,
                        "{kind:?}, {name}[{i}]: {a} vs {e} (block's largest {scale})"
                    );
                }
            }
        }
    }

    #[test]
    fn the_update_moves_probability_towards_positive_advantages() {
        for kind in kinds() {
            let mut agent = agent(kind, 2, 0);
            let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
            let mut b = batch(&agent, 4, &mut rng);
            b.advantages = vec![1.0, -1.0, 1.0, -1.0];
            b.log_probs = log_probs(&agent, &b);
            let before = b.log_probs.clone();
            let cfg = PpoConfig {
                epochs: 4,
                minibatch: 4,
                ..PpoConfig::default()
            };
            let raw = SharedSettings {
                lambda2: 0.0,
                normalize_advantages: false,
                max_grad_norm: 0.5,
            };
            let mut optim = Adam::default();
            let one = Threads::new(1).unwrap();
            let stats = update(&mut agent, &mut optim, &b, &cfg, raw, 1e-2, &mut rng, &one);
            let after = log_probs(&agent, &b);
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
    fn a_target_kl_stops_the_update_once_the_policy_has_moved_past_it() {
        for kind in kinds() {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
            let template = agent(kind, 2, 0);
            let mut b = batch(&template, 8, &mut rng);
            b.advantages = vec![1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0];
            b.log_probs = log_probs(&template, &b);
            let run = |target_kl: f64| {
                let mut agent = template.clone();
                let cfg = PpoConfig {
                    epochs: 4,
                    minibatch: 4,
                    target_kl,
                    ..PpoConfig::default()
                };
                let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
                let objective = SharedSettings {
                    lambda2: 0.0,
                    normalize_advantages: true,
                    max_grad_norm: 0.5,
                };
                let stats = update(
                    &mut agent,
                    &mut Adam::default(),
                    &b,
                    &cfg,
                    objective,
                    1e-2,
                    &mut rng,
                    &Threads::new(1).unwrap(),
                );
                (stats.minibatches, log_probs(&agent, &b))
            };
            let (all, _) = run(0.0);
            // The first step starts at the rollout's policy (KL 0); every later one sees
            // the KL that step made, far past 1.5e-9.
            let (stopped, moved) = run(1e-9);
            let (loose, _) = run(1e3);
            assert_eq!((all, stopped, loose), (8, 1, 8), "{kind:?}");
            assert_ne!(moved, b.log_probs, "{kind:?}: the first step was taken");
        }
    }

    #[test]
    fn global_clipping_bounds_the_norm() {
        let mut grads = vec![3.0f32, -4.0];
        assert_eq!(clip_global_norm(&mut grads, 10.0), 5.0);
        assert_eq!(grads, vec![3.0, -4.0]);
        assert_eq!(clip_global_norm(&mut grads, 0.5), 5.0);
        let norm = clip_global_norm(&mut grads, 1e9);
        assert!((norm - 0.5).abs() < 1e-6, "{norm}");
    }
}
