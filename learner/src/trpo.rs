//! The TRPO update (Schulman et al. 2015, the optimiser the POfD paper used): the natural
//! gradient of the surrogate (plus the entropy bonus) by conjugate gradient on Fisher-vector
//! products, scaled to the KL radius, then a backtracking line search that keeps a step only
//! when the surrogate improves and the mean KL stays within the bound; the value network is
//! fitted separately by Adam on the returns.
//!
//! Everything is by hand over the agent's flat parameters, in shards of the batch's rows over
//! the learner's threads; burn's autodiff of the same pieces is the tests' oracle. The
//! surrogate's gradient is PPO's unclipped. The Fisher-vector product is computed exactly as
//! `J^T M J v` (burn has no double backward to take the KL's Hessian by): `J v` by forward-mode differentiation of
//! the tanh MLP (written out here), `M` the Fisher of the action distribution in its own
//! parameters (logits: `diag(p) - p p^T`; Gaussian mean: `1 / sigma^2`; log-std: 2), and
//! `J^T u` by one ordinary backward pass. At the old policy that is the KL's Hessian.

use pofd_core::policy::dense::Tape;
use pofd_core::policy::{ActionKind, Agent};
use rand::seq::SliceRandom;

use crate::config::TrpoConfig;
use crate::ppo::{log_softmax, surrogate_and_gradient};
use crate::update::{Batch, Shards, SharedSettings, UpdateStats, value_loss};
use pofd_core::adam::Adam;
use pofd_core::threads::Threads;

/// Solves `A x = b` for a symmetric positive definite `A` given as its product with a
/// vector, by at most `iterations` steps of conjugate gradient from x = 0.
pub fn conjugate_gradient(
    mut product: impl FnMut(&[f64]) -> Vec<f64>,
    b: &[f64],
    iterations: usize,
) -> Vec<f64> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut x = vec![0.0; b.len()];
    let mut r = b.to_vec();
    let mut p = b.to_vec();
    let mut rr = dot(&r, &r);
    for _ in 0..iterations {
        if rr < 1e-20 {
            break;
        }
        let ap = product(&p);
        let alpha = rr / dot(&p, &ap);
        for i in 0..x.len() {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let rr_next = dot(&r, &r);
        let beta = rr_next / rr;
        for i in 0..p.len() {
            p[i] = r[i] + beta * p[i];
        }
        rr = rr_next;
    }
    x
}

/// The old policy as the hand-written Fisher product reads it, made once per update: the
/// forward pass over the batch at the old parameters, and the distribution's Fisher in its
/// own parameters (the softmax probabilities `[N, n]`, or `1 / sigma^2` per action dim), in
/// shards of the batch's rows over the learner's threads.
struct OldTape {
    /// A shard per thread, empty (no Fisher) where the batch has fewer rows than threads.
    shards: Vec<OldShard>,
    /// Rows of the whole batch: the product is a mean over them.
    rows: usize,
    /// The old log-stds (Gaussian policies), for the KL.
    log_std: Vec<f32>,
}

/// One shard of [`OldTape`], with the buffers of its part of a product.
#[derive(Default)]
struct OldShard {
    tape: Tape,
    fisher: Vec<f32>,
    d_out: Vec<f32>,
    scratch: Vec<f32>,
    /// Its part of `J^T M J v`.
    jtu: Vec<f32>,
}

impl OldTape {
    fn of(agent: &Agent, obs: &[f32], threads: &Threads) -> OldTape {
        let layout = &agent.layout;
        let (policy, log_std, _) = layout.split(&agent.params);
        let width = layout.policy.0[0];
        let rows = obs.len() / width;
        let mut shards: Vec<OldShard> = (0..threads.count()).map(|_| OldShard::default()).collect();
        let count = shards.len();
        threads.each(&mut shards, |s, shard| {
            let span = s * rows / count..(s + 1) * rows / count;
            if span.is_empty() {
                return;
            }
            let obs = &obs[span.start * width..span.end * width];
            layout
                .policy
                .forward(policy, obs, span.len(), &mut shard.tape);
            shard.fisher = match agent.kind {
                ActionKind::Discrete { n } => {
                    let mut p = shard.tape.output().to_vec();
                    for row in p.chunks_exact_mut(n) {
                        let max = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
                        row.iter_mut().for_each(|x| *x = (*x - max).exp());
                        let sum: f32 = row.iter().sum();
                        row.iter_mut().for_each(|x| *x /= sum);
                    }
                    p
                }
                ActionKind::Gaussian { .. } => log_std.iter().map(|&l| (-2.0 * l).exp()).collect(),
            };
        });
        OldTape {
            shards,
            rows,
            log_std: log_std.to_vec(),
        }
    }

    /// The mean KL(old || new) over the batch, from the new policy `agent`'s outputs on the
    /// same shards of rows (`outputs`, in shard order).
    fn mean_kl<'a>(&self, agent: &Agent, outputs: impl Iterator<Item = &'a [f32]>) -> f64 {
        let k = agent.layout.policy.output();
        let log_std = agent.layout.split(&agent.params).1;
        let (mut log_old, mut log_new) = (vec![0.0; k], vec![0.0; k]);
        let mut sum = 0.0;
        for (old, new) in self.shards.iter().zip(outputs) {
            if old.fisher.is_empty() {
                continue;
            }
            for (o, n) in old.tape.output().chunks_exact(k).zip(new.chunks_exact(k)) {
                sum += match agent.kind {
                    // sum_c p_old (log p_old - log p)
                    ActionKind::Discrete { .. } => {
                        log_softmax(o, &mut log_old);
                        log_softmax(n, &mut log_new);
                        let pairs = log_old.iter().zip(&log_new);
                        pairs.map(|(a, b)| a.exp() * (a - b)).sum::<f64>()
                    }
                    // sum_j ls_j - ls_old_j + (sigma_old_j^2 + (mu_old_j - mu_j)^2) / (2 sigma_j^2) - 1/2
                    ActionKind::Gaussian { .. } => (0..k)
                        .map(|j| {
                            let (ls, ls_old) = (f64::from(log_std[j]), f64::from(self.log_std[j]));
                            let d = f64::from(o[j]) - f64::from(n[j]);
                            ls - ls_old + ((2.0 * ls_old).exp() + d * d) / (2.0 * (2.0 * ls).exp())
                                - 0.5
                        })
                        .sum(),
                };
            }
        }
        sum / self.rows as f64
    }

    /// The Fisher-vector product at the old policy, plus damping: `(J^T M J + damping) v`
    /// averaged over the batch, in the agent's policy coordinates (the MLP's parameters,
    /// then the log-stds): forward mode for `J v`, the backward pass for `J^T`, each shard's
    /// rows on a thread, their parts summed in shard order.
    fn fisher_product(
        &mut self,
        agent: &Agent,
        damping: f64,
        v: &[f64],
        threads: &Threads,
    ) -> Vec<f64> {
        let layout = &agent.layout;
        let policy = layout.split(&agent.params).0;
        let shape = &layout.policy;
        let (m, k) = (shape.param_count(), shape.output());
        let dir: Vec<f32> = v[..m].iter().map(|&x| x as f32).collect();
        let scale = 1.0 / self.rows as f32;
        threads.each(&mut self.shards, |_, shard| {
            shard.jtu.clear();
            shard.jtu.resize(m, 0.0);
            if shard.fisher.is_empty() {
                return;
            }
            shape.jvp(
                policy,
                &dir,
                &shard.tape,
                &mut shard.d_out,
                &mut shard.scratch,
            );
            match agent.kind {
                ActionKind::Discrete { .. } => {
                    for (d, p) in shard
                        .d_out
                        .chunks_exact_mut(k)
                        .zip(shard.fisher.chunks_exact(k))
                    {
                        let pd: f32 = d.iter().zip(p).map(|(x, y)| x * y).sum();
                        d.iter_mut()
                            .zip(p)
                            .for_each(|(x, y)| *x = y * (*x - pd) * scale);
                    }
                }
                ActionKind::Gaussian { .. } => {
                    for d in shard.d_out.chunks_exact_mut(k) {
                        d.iter_mut()
                            .zip(&shard.fisher)
                            .for_each(|(x, f)| *x *= f * scale);
                    }
                }
            }
            shape.backward(
                policy,
                &shard.tape,
                &mut shard.d_out,
                &mut shard.jtu,
                &mut shard.scratch,
            );
        });
        let mut fv: Vec<f64> = self.shards[0].jtu.iter().map(|&x| f64::from(x)).collect();
        for shard in &self.shards[1..] {
            fv.iter_mut()
                .zip(&shard.jtu)
                .for_each(|(f, &x)| *f += f64::from(x));
        }
        // The log-std block of the Fisher is 2 I (the mean over states of a constant).
        fv.extend(v[m..].iter().map(|x| 2.0 * x));
        for (f, x) in fv.iter_mut().zip(v) {
            *f += damping * x;
        }
        fv
    }
}

/// TRPO's objective, the surrogate `mean(ratio * advantage) + lambda2 * entropy` (to
/// maximise), of `agent` on the rows gathered in `shards`, and the mean entropy; with
/// `gradient`, the gradient of minus the objective is left in the shards.
fn surrogate(
    shards: &mut Shards,
    agent: &Agent,
    lambda2: f64,
    threads: &Threads,
    gradient: bool,
) -> (f64, f64) {
    let [policy_loss, entropy, _] = shards.gradient(threads, agent.params.len(), |ws, shard| {
        let mut grads = std::mem::take(&mut ws.grads);
        let g = gradient.then_some(&mut grads[..]);
        let [policy_loss, entropy] =
            surrogate_and_gradient(agent, f64::INFINITY, lambda2, ws, shard, g);
        ws.grads = grads;
        [policy_loss, entropy, 0.0]
    });
    (-policy_loss + lambda2 * entropy, entropy)
}

/// One TRPO update of `agent` on `batch`: the policy by a natural-gradient step inside the
/// KL trust region, the value network by Adam (`optimizer`, over the value network's
/// parameters alone). Everything is by hand over flat parameters and in shards of the
/// batch's rows over `threads`: the surrogate's gradient (PPO's, unclipped), the Fisher
/// products ([`OldTape`]), the line search's surrogates and KLs, the critic's minibatches.
pub fn update(
    agent: &mut Agent,
    optimizer: &mut Adam,
    batch: &Batch,
    shared: SharedSettings,
    cfg: &TrpoConfig,
    rng: &mut (impl rand::Rng + Send),
    threads: &Threads,
) -> UpdateStats {
    let policy_len = agent.params.len() - agent.layout.value.param_count();
    let all: Vec<usize> = (0..batch.len()).collect();
    let mut shards = Shards::new(threads);
    shards.gather(batch, &all, shared.normalize_advantages);
    let (before, entropy) = surrogate(&mut shards, agent, shared.lambda2, threads, true);
    // The objective's gradient: minus the loss's.
    let g: Vec<f64> = shards.summed_gradient()[..policy_len]
        .iter()
        .map(|&x| -f64::from(x))
        .collect();
    let grad_norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut stats = UpdateStats {
        grad_norm,
        entropy,
        ..UpdateStats::default()
    };
    if grad_norm > 0.0 {
        let mut old_tape = OldTape::of(agent, &batch.obs, threads);
        let mut product = |v: &[f64]| old_tape.fisher_product(agent, cfg.damping, v, threads);
        let direction = conjugate_gradient(&mut product, &g, cfg.cg_iterations);
        let f_dir = product(&direction);
        let curvature: f64 = direction.iter().zip(&f_dir).map(|(a, b)| a * b).sum();
        if curvature > 0.0 {
            let beta = (2.0 * cfg.max_kl / curvature).sqrt();
            let theta_old: Vec<f64> = agent.params[..policy_len]
                .iter()
                .map(|&p| f64::from(p))
                .collect();
            let mut candidate = agent.clone();
            let mut fraction = 1.0;
            for _ in 0..cfg.line_search_steps {
                for (p, (t, d)) in candidate.params[..policy_len]
                    .iter_mut()
                    .zip(theta_old.iter().zip(&direction))
                {
                    *p = (t + fraction * beta * d) as f32;
                }
                let (after, entropy) =
                    surrogate(&mut shards, &candidate, shared.lambda2, threads, false);
                let kl = old_tape.mean_kl(&candidate, shards.outputs());
                if kl.is_finite() && kl <= cfg.max_kl && after > before {
                    agent.params[..policy_len].copy_from_slice(&candidate.params[..policy_len]);
                    stats.approx_kl = kl;
                    stats.entropy = entropy;
                    break;
                }
                fraction *= cfg.backtrack;
            }
        }
    }
    // Reported as a loss (lower is better), like PPO's.
    stats.policy_loss = -before;
    // The critic, separately: epochs of shuffled minibatches of the value loss, each
    // minibatch's gradient over `threads`.
    let value_len = agent.layout.value.param_count();
    let mut order = all;
    threads.install(|| {
        for _ in 0..cfg.value_epochs {
            order.shuffle(rng);
            for idx in order.chunks(cfg.value_minibatch) {
                shards.gather(batch, idx, false);
                let critic = &*agent;
                let [loss, ..] = shards.gradient(threads, value_len, |ws, shard| {
                    let mut grads = std::mem::take(&mut ws.grads);
                    let loss = value_loss(critic, ws, 1.0, &mut grads, shard.rows);
                    ws.grads = grads;
                    [loss, 0.0, 0.0]
                });
                stats.value_loss += loss;
                stats.minibatches += 1;
                shards.step(
                    threads,
                    &mut agent.params[policy_len..],
                    optimizer,
                    cfg.value_lr,
                    shared.max_grad_norm,
                );
            }
        }
    });
    stats.value_loss /= stats.minibatches.max(1) as f64;
    stats
}

#[cfg(test)]
mod tests {
    // burn's forms of TRPO's pieces, the oracles of the hand-written ones.

    /// The policy's parameters in one fixed order (each layer's weight then bias, then the
    /// log-std): the coordinates of TRPO's flat vectors.
    struct PolicyParams {
        shapes: Vec<Vec<usize>>,
    }

    impl PolicyParams {
        fn of(net: &ActorCritic) -> PolicyParams {
            let mut shapes = Vec::new();
            for layer in &net.policy.layers {
                shapes.push(layer.weight.dims().to_vec());
                shapes.push(vec![layer.weight.dims()[1]]);
            }
            if let Some(ls) = &net.log_std {
                shapes.push(ls.dims().to_vec());
            }
            PolicyParams { shapes }
        }

        fn len(&self) -> usize {
            self.shapes
                .iter()
                .map(|s| s.iter().product::<usize>())
                .sum()
        }

        /// A flat vector as one f32 tensor's data per parameter.
        fn pieces(&self, flat: &[f64]) -> Vec<TensorData> {
            let mut at = 0;
            self.shapes
                .iter()
                .map(|s| {
                    let n: usize = s.iter().product();
                    let data: Vec<f32> = flat[at..at + n].iter().map(|&x| x as f32).collect();
                    at += n;
                    TensorData::new(data, s.clone())
                })
                .collect()
        }

        fn values(net: &ActorCritic) -> Vec<f64> {
            let mut flat = Vec::new();
            let mut push = |data: TensorData| {
                flat.extend(data.iter::<f32>().map(f64::from));
            };
            for layer in &net.policy.layers {
                push(layer.weight.val().into_data());
                push(layer.bias.as_ref().expect("bias").val().into_data());
            }
            if let Some(ls) = &net.log_std {
                push(ls.val().into_data());
            }
            flat
        }

        /// The gradient of `objective` in these coordinates.
        fn gradient(&self, net: &ActorCritic, objective: Tensor<1>) -> Vec<f64> {
            let grads = GradientsParams::from_grads(objective.backward(), net);
            let mut flat = Vec::with_capacity(self.len());
            let mut push = |g: Option<TensorData>, n: usize| match g {
                Some(d) => flat.extend(d.iter::<f32>().map(f64::from)),
                None => flat.extend(std::iter::repeat_n(0.0, n)),
            };
            for (layer, s) in net.policy.layers.iter().zip(self.shapes.chunks(2)) {
                push(
                    grads.get::<2>(layer.weight.id).map(|g| g.into_data()),
                    s[0].iter().product(),
                );
                let bias = layer.bias.as_ref().expect("bias");
                push(grads.get::<1>(bias.id).map(|g| g.into_data()), s[1][0]);
            }
            if let Some(ls) = &net.log_std {
                push(grads.get::<1>(ls.id).map(|g| g.into_data()), ls.dims()[0]);
            }
            flat
        }

        /// The net with its policy parameters replaced by `flat` (ids kept: the value network
        /// and the optimiser's state are untouched).
        fn with_values(&self, mut net: ActorCritic, flat: &[f64]) -> ActorCritic {
            let device = net.value.layers[0].weight.device();
            let mut pieces = self.pieces(flat).into_iter();
            let set2 = |p: Param<Tensor<2>>, d: TensorData| {
                p.map(|_| Tensor::from_data(d, &device).require_grad())
            };
            let set1 = |p: Param<Tensor<1>>, d: TensorData| {
                p.map(|_| Tensor::from_data(d, &device).require_grad())
            };
            // Pieces come in the coordinates' order: each layer's weight and bias, then log-std.
            for layer in net.policy.layers.iter_mut() {
                layer.weight = set2(layer.weight.clone(), pieces.next().expect("weight"));
                let bias = layer.bias.take().expect("bias");
                layer.bias = Some(set1(bias, pieces.next().expect("bias")));
            }
            if let Some(ls) = net.log_std.take() {
                net.log_std = Some(set1(ls, pieces.next().expect("log-std")));
            }
            net
        }
    }

    /// What the line search's KL needs of the policy at the old parameters, computed once per
    /// update.
    struct OldPolicy {
        /// Logits or Gaussian means, `[N, k]`, detached.
        out: Tensor<2>,
        log_std: Option<Tensor<1>>,
    }

    impl OldPolicy {
        fn of(net: &ActorCritic, obs: &Tensor<2>) -> OldPolicy {
            OldPolicy {
                out: net.policy.forward(obs.clone()).detach(),
                log_std: net.log_std.as_ref().map(|ls| ls.val().detach()),
            }
        }
    }

    /// The surrogate objective `mean(ratio * advantage) + lambda2 * entropy` (to maximise).
    fn burn_surrogate(
        net: &ActorCritic,
        kind: ActionKind,
        mb: &Minibatch,
        lambda2: f64,
    ) -> Tensor<1> {
        let out = net.policy.forward(mb.obs.clone());
        let (log_probs, entropy) = log_prob_entropy(net, kind, out, mb.actions.clone());
        let ratio = (log_probs - mb.old_log_probs.clone()).exp();
        (ratio * mb.advantages.clone()).mean() + entropy.mean().mul_scalar(lambda2)
    }

    /// Mean KL(old || net) over the batch's observations.
    fn burn_mean_kl(net: &ActorCritic, kind: ActionKind, obs: Tensor<2>, old: &OldPolicy) -> f64 {
        let out = net.policy.forward(obs);
        let [n, _] = out.dims();
        let kl = match kind {
            ActionKind::Discrete { .. } => {
                let p_old = softmax(old.out.clone(), 1);
                let log_p_old = burn::tensor::activation::log_softmax(old.out.clone(), 1);
                let log_p = burn::tensor::activation::log_softmax(out, 1);
                (p_old * (log_p_old - log_p)).sum()
            }
            ActionKind::Gaussian { dim, .. } => {
                let ls_old = old.log_std.clone().expect("Gaussian policy");
                let ls = net.log_std.as_ref().expect("Gaussian policy").val();
                // sum_i ls_i - ls_old_i + (sigma_old_i^2 + (mu_old - mu)^2) / (2 sigma_i^2) - 1/2
                let per_dim = (ls.clone() - ls_old.clone()).sum().mul_scalar(n as f64);
                let inv_var: Tensor<2> = ls.clone().mul_scalar(-2.0).exp().reshape([1, dim]);
                let var_old: Tensor<2> = ls_old.mul_scalar(2.0).exp().reshape([1, dim]);
                let quad = ((old.out.clone() - out).square() + var_old.expand([n, dim]))
                    * inv_var.expand([n, dim]);
                per_dim + quad.sum().mul_scalar(0.5) - (0.5 * (n * dim) as f64)
            }
        };
        scalar(kl) / n as f64
    }

    use burn::module::{Module, Param};
    use burn::optim::GradientsParams;
    use burn::tensor::activation::softmax;
    use burn::tensor::{Device, Tensor, TensorData};
    use pofd_core::policy::mlp::Mlp;
    use pofd_core::policy::{ActorCritic, PolicyConfig};
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::ppo::tests::kinds;
    use crate::update::{Minibatch, gather, log_prob_entropy, scalar};

    /// The policy's output and its Fisher at the old parameters in burn, for the oracle.
    struct BurnFisher {
        /// The policy network without autodiff, for forward-mode products.
        plain: Mlp,
        /// The softmax probabilities `[N, n]` (M = diag(p) - p p^T), or `1 / sigma^2` as a
        /// `[1, dim]` row.
        fisher: Tensor<2>,
    }

    impl BurnFisher {
        fn of(net: &ActorCritic, kind: ActionKind, old: &OldPolicy) -> BurnFisher {
            let fisher = match kind {
                ActionKind::Discrete { .. } => softmax(old.out.clone().inner(), 1),
                ActionKind::Gaussian { dim, .. } => {
                    let ls = old.log_std.clone().expect("Gaussian policy").inner();
                    ls.mul_scalar(-2.0).exp().reshape([1, dim])
                }
            };
            BurnFisher {
                plain: net.policy.valid(),
                fisher,
            }
        }
    }

    /// The direction `flat` as per-layer (weight, bias) tangents on `device`.
    fn tangents(
        params: &PolicyParams,
        flat: &[f64],
        layers: usize,
        device: &Device,
    ) -> Vec<(Tensor<2>, Tensor<1>)> {
        let mut pieces = params.pieces(flat).into_iter();
        (0..layers)
            .map(|_| {
                let w = pieces.next().expect("weight");
                let b = pieces.next().expect("bias");
                (Tensor::from_data(w, device), Tensor::from_data(b, device))
            })
            .collect()
    }

    /// The MLP's output and its directional derivative along per-layer (weight, bias) tangents:
    /// forward-mode differentiation through `x W + b` and tanh.
    fn mlp_jvp(mlp: &Mlp, x: Tensor<2>, tangents: &[(Tensor<2>, Tensor<1>)]) -> Tensor<2> {
        let last = mlp.layers.len() - 1;
        let mut h = x;
        let mut dh: Option<Tensor<2>> = None;
        for (i, (layer, (dw, db))) in mlp.layers.iter().zip(tangents).enumerate() {
            let w = layer.weight.val();
            let b = layer.bias.as_ref().expect("bias").val();
            let [n, _] = h.dims();
            let out = w.dims()[1];
            let a = h.clone().matmul(w.clone()) + b.reshape([1, out]).expand([n, out]);
            let mut da =
                h.clone().matmul(dw.clone()) + db.clone().reshape([1, out]).expand([n, out]);
            if let Some(dh) = dh {
                da = da + dh.matmul(w);
            }
            if i == last {
                return da;
            }
            h = pofd_core::policy::mlp::fast_tanh(a);
            // d tanh(a) = (1 - tanh(a)^2) da
            dh = Some(h.clone().square().neg().add_scalar(1.0) * da);
        }
        unreachable!("an MLP has an output layer")
    }

    /// The Fisher-vector product at the old policy, plus damping: `(J^T M J + damping) v`
    /// averaged over the batch.
    fn burn_fisher_product(
        net: &ActorCritic,
        params: &PolicyParams,
        kind: ActionKind,
        obs: &Tensor<2>,
        old: &BurnFisher,
        damping: f64,
        v: &[f64],
    ) -> Vec<f64> {
        let device = obs.device();
        let tangents = tangents(params, v, old.plain.layers.len(), &device);
        let d_out = mlp_jvp(&old.plain, obs.clone().inner(), &tangents);
        let [n, k] = d_out.dims();
        let scale = 1.0 / n as f64;
        let u = match kind {
            ActionKind::Discrete { .. } => {
                let p = old.fisher.clone();
                let pd = (p.clone() * d_out.clone()).sum_dim(1).expand([n, k]);
                p * (d_out - pd)
            }
            ActionKind::Gaussian { .. } => d_out * old.fisher.clone().expand([n, k]),
        }
        .mul_scalar(scale);
        // J^T u: the gradient of sum(out * u) with u held fixed.
        let out = net.policy.forward(obs.clone());
        let u = Tensor::from_data(u.into_data(), &out.device());
        let mut fv = params.gradient(net, (out * u).sum());
        if let ActionKind::Gaussian { dim, .. } = kind {
            // The log-std block of the Fisher is 2 I (the mean over states of a constant).
            let start = fv.len() - dim;
            for i in 0..dim {
                fv[start + i] += 2.0 * v[start + i];
            }
        }
        for (f, x) in fv.iter_mut().zip(v) {
            *f += damping * x;
        }
        fv
    }

    #[test]
    fn conjugate_gradient_solves_a_known_spd_system() {
        // A = [[4, 1, 0], [1, 3, 1], [0, 1, 2]], x = [1, -2, 3]: b = A x = [2, -2, 4].
        let a = [[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]];
        let product = |v: &[f64]| -> Vec<f64> {
            a.iter()
                .map(|row| row.iter().zip(v).map(|(x, y)| x * y).sum())
                .collect()
        };
        let x = conjugate_gradient(product, &[2.0, -2.0, 4.0], 3);
        for (got, want) in x.iter().zip([1.0, -2.0, 3.0]) {
            assert!((got - want).abs() < 1e-10, "{x:?}");
        }
        // Fewer iterations than the dimension: not yet the answer.
        let partial = conjugate_gradient(product, &[2.0, -2.0, 4.0], 1);
        assert!((partial[0] - 1.0).abs() > 1e-3, "{partial:?}");
    }

    /// A batch of `n` random steps whose actions were sampled from the net.
    fn batch(net: &ActorCritic, kind: ActionKind, n: usize, device: &Device) -> Batch {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let obs: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let actions: Vec<f32> = match kind {
            ActionKind::Discrete { n: k } => {
                (0..n).map(|_| rng.random_range(0..k) as f32).collect()
            }
            ActionKind::Gaussian { dim, .. } => {
                (0..n * dim).map(|_| rng.random_range(-1.0..1.0)).collect()
            }
        };
        let mut b = Batch {
            obs_dim: 4,
            action_dim: kind.action_dim(),
            obs,
            actions,
            log_probs: vec![0.0; n],
            advantages: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
            returns: (0..n).map(|_| rng.random_range(0.0..2.0)).collect(),
            ..Batch::default()
        };
        // Behaviour log-probabilities of the net itself: the ratio starts at 1.
        let all: Vec<usize> = (0..n).collect();
        let mb = gather(&b, kind, &all, false, device);
        let out = net.policy.forward(mb.obs);
        let (lp, _) = log_prob_entropy(net, kind, out, mb.actions);
        b.log_probs = lp.into_data().iter::<f32>().collect();
        b
    }

    /// A policy small enough to check coordinate by coordinate, its log-std off the init's.
    fn small_policy() -> PolicyConfig {
        PolicyConfig {
            hidden: vec![8, 8],
            init_log_std: -0.5,
            ..PolicyConfig::default()
        }
    }

    #[test]
    fn the_fisher_product_is_burns_and_the_curvature_of_the_kl() {
        // KL(old || old + eps v) = eps^2 / 2 v^T F v + O(eps^3), for directions in every
        // parameter and in the first layer alone (whose effect passes through every tanh).
        let device = Device::flex().autodiff();
        for kind in kinds() {
            let config = small_policy();
            let net = ActorCritic::new(4, 0, kind, &config, &device);
            let params = PolicyParams::of(&net);
            // A trained-looking output layer (the init's gain 0.01 would hide the hidden
            // layers' part of the product).
            let mut theta = PolicyParams::values(&net);
            let out_layer = 2 * (net.policy.layers.len() - 1);
            let start: usize = params.shapes[..out_layer]
                .iter()
                .map(|s| s.iter().product::<usize>())
                .sum();
            let width: usize = params.shapes[out_layer].iter().product();
            theta[start..start + width]
                .iter_mut()
                .for_each(|w| *w *= 50.0);
            let net = params.with_values(net, &theta);
            let b = batch(&net, kind, 64, &device);
            let mb = gather(&b, kind, &(0..64).collect::<Vec<_>>(), false, &device);
            let old = OldPolicy::of(&net, &mb.obs);
            let burn_old = BurnFisher::of(&net, kind, &old);
            let agent = Agent::of(&net, kind);
            let one = Threads::default();
            let mut old_tape = OldTape::of(&agent, &b.obs, &one);
            let first_layer: usize = params.shapes[..2]
                .iter()
                .map(|s| s.iter().product::<usize>())
                .sum();
            let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
            for support in [params.len(), first_layer] {
                let v: Vec<f64> = (0..params.len())
                    .map(|i| {
                        if i < support {
                            rng.random_range(-1.0..1.0)
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let fv = old_tape.fisher_product(&agent, 0.0, &v, &one);
                // In shards over 2 and 3 threads (of 32 and 21-22 rows): the same product.
                for count in [2, 3] {
                    let threads = Threads::new(count).unwrap();
                    let sharded = OldTape::of(&agent, &b.obs, &threads)
                        .fisher_product(&agent, 0.0, &v, &threads);
                    let largest = fv.iter().fold(0f64, |m, x| m.max(x.abs()));
                    for (i, (a, e)) in sharded.iter().zip(&fv).enumerate() {
                        assert!(
                            (a - e).abs() <= 1e-5 * largest,
                            "{count} threads, [{i}]: {a} vs {e}"
                        );
                    }
                }
                // The hand-written product is burn's forward mode and autodiff's.
                let burns = burn_fisher_product(&net, &params, kind, &mb.obs, &burn_old, 0.1, &v);
                let largest = burns.iter().fold(0f64, |m, x| m.max(x.abs()));
                let damped = old_tape.fisher_product(&agent, 0.1, &v, &one);
                for (i, (a, e)) in damped.iter().zip(&burns).enumerate() {
                    assert!(
                        (a - e).abs() <= 1e-4 * largest,
                        "{kind:?}, [{i}]: {a} vs burn's {e}"
                    );
                }
                let vfv: f64 = v.iter().zip(&fv).map(|(a, b)| a * b).sum();
                let eps = 1e-2;
                let moved: Vec<f64> = theta.iter().zip(&v).map(|(t, d)| t + eps * d).collect();
                let moved = params.with_values(net.clone(), &moved);
                let kl = burn_mean_kl(&moved, kind, mb.obs.clone(), &old);
                let predicted = 0.5 * eps * eps * vfv;
                assert!(
                    (kl - predicted).abs() < 0.05 * predicted,
                    "{kind:?}, {support} of {} coordinates: KL {kl} vs 0.5 eps^2 v'Fv {predicted}",
                    params.len()
                );
            }
        }
    }

    /// The hand-written surrogate and its gradient (PPO's loss unclipped) are burn's autodiff
    /// of the same objective, with and without the entropy bonus and advantage
    /// normalisation, whole and in 3 shards; the line search's KL is burn's.
    #[test]
    fn the_surrogate_its_gradient_and_the_kl_are_burns() {
        let device = Device::flex().autodiff();
        for kind in kinds() {
            let config = small_policy();
            let behaviour = ActorCritic::new(4, 0, kind, &config, &device);
            let b = batch(&behaviour, kind, 64, &device);
            // Away from the behaviour policy, so that the ratios are not 1.
            let params = PolicyParams::of(&behaviour);
            let nudge = |scale: f64| {
                let theta: Vec<f64> = PolicyParams::values(&behaviour)
                    .iter()
                    .enumerate()
                    .map(|(i, t)| t + scale * ((i % 7) as f64 - 3.0))
                    .collect();
                params.with_values(behaviour.clone(), &theta)
            };
            let (net, other) = (nudge(0.03), nudge(-0.02));
            let (agent, candidate) = (Agent::of(&net, kind), Agent::of(&other, kind));
            let all: Vec<usize> = (0..b.len()).collect();
            for (lambda2, normalize) in [(0.0, false), (0.3, true)] {
                let mb = gather(&b, kind, &all, normalize, &device);
                let objective = burn_surrogate(&net, kind, &mb, lambda2);
                let expected = scalar(objective.clone());
                let expected_grad = params.gradient(&net, objective);
                let expected_kl =
                    burn_mean_kl(&other, kind, mb.obs.clone(), &OldPolicy::of(&net, &mb.obs));
                for count in [1, 3] {
                    let threads = Threads::new(count).unwrap();
                    let mut shards = Shards::new(&threads);
                    shards.gather(&b, &all, normalize);
                    let (value, _) = surrogate(&mut shards, &agent, lambda2, &threads, true);
                    let at = format!("{kind:?}, lambda2 {lambda2}, {count} shards");
                    assert!(
                        (value - expected).abs() < 1e-5 * expected.abs().max(1.0),
                        "{at}: {value} vs {expected}"
                    );
                    let grad = shards.summed_gradient();
                    let mut start = 0;
                    for shape in &params.shapes {
                        let n: usize = shape.iter().product();
                        let block = &expected_grad[start..start + n];
                        let scale = block.iter().fold(0f64, |m, g| m.max(g.abs()));
                        for (k, e) in block.iter().enumerate() {
                            let ours = -f64::from(grad[start + k]);
                            assert!(
                                (ours - e).abs() <= 1e-4 * scale + 1e-7,
                                "{at}, [{}]: {ours} vs burn's {e}",
                                start + k
                            );
                        }
                        start += n;
                    }
                    let old_tape = OldTape::of(&agent, &b.obs, &threads);
                    surrogate(&mut shards, &candidate, lambda2, &threads, false);
                    let kl = old_tape.mean_kl(&candidate, shards.outputs());
                    assert!(
                        kl > 1e-4 && (kl - expected_kl).abs() < 1e-4 * expected_kl,
                        "{at}: KL {kl} vs burn's {expected_kl}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_step_stays_inside_the_kl_bound_and_improves_the_surrogate() {
        let device = Device::flex().autodiff();
        for kind in kinds() {
            let net = ActorCritic::new(4, 0, kind, &PolicyConfig::default(), &device);
            let b = batch(&net, kind, 256, &device);

            let cfg = TrpoConfig::default();
            let all: Vec<usize> = (0..b.len()).collect();
            let objective = SharedSettings {
                lambda2: 0.0,
                normalize_advantages: true,
                max_grad_norm: 0.5,
            };
            let mb = gather(&b, kind, &all, objective.normalize_advantages, &device);
            let old = OldPolicy::of(&net, &mb.obs);
            let before = scalar(burn_surrogate(&net, kind, &mb, 0.0));
            let mut optim = Adam::default();
            let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
            let mut agent = Agent::of(&net, kind);
            let value_before = agent.layout.split(&agent.params).2.to_vec();
            let one = Threads::new(1).unwrap();
            let stats = update(&mut agent, &mut optim, &b, objective, &cfg, &mut rng, &one);
            let new = agent.to_net(&device);
            let kl = burn_mean_kl(&new, kind, mb.obs.clone(), &old);
            let after = scalar(burn_surrogate(&new, kind, &mb, 0.0));
            assert!(kl > 1e-4 && kl <= cfg.max_kl, "{kind:?}: KL {kl}");
            assert!((kl - stats.approx_kl).abs() < 1e-6, "{kind:?}");
            assert!(after > before, "{kind:?}: surrogate {before} -> {after}");
            assert_ne!(
                agent.layout.split(&agent.params).2,
                &value_before[..],
                "the critic is fitted"
            );
        }
    }

    #[test]
    fn bad_settings_are_named() {
        let bad = TrpoConfig {
            max_kl: 0.0,
            ..TrpoConfig::default()
        };
        assert!(bad.problem().unwrap().contains("trpo.max_kl"));
        let bad = TrpoConfig {
            backtrack: 1.0,
            ..TrpoConfig::default()
        };
        assert!(bad.problem().unwrap().contains("trpo.backtrack"));
        assert_eq!(TrpoConfig::default().problem(), None);
    }
}
