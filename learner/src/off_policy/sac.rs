//! SAC (Haarnoja et al. 2018) and RLPD (Ball et al. 2023) over flat parameters: a
//! tanh-squashed Gaussian policy whose network outputs its means and log-stds, an ensemble
//! of critics Q_k(s, a) (two for SAC; with LayerNorm for RLPD), each with a softly updated
//! target, and the temperature alpha. The three objectives are written once, in
//! [`critic_objective`] (DDPGfD's, with its n-step weight 0), [`actor_objective`] and
//! [`temperature_objective`]:
//!
//! L(Q_k) = mean_i (y_i - Q_k(s, a))^2 / 2,
//!   y = r + gamma (1 - terminal) [min_{k in K} Q'_k(s', a') - alpha log pi(a' | s')],
//! L(pi) = mean_i [alpha log pi(a~ | s) - Q(s, a~)],   a~ = tanh(mu(s) + sigma(s) z),
//! L(alpha) = -alpha mean_i [log pi(a~ | s) + target entropy],
//!
//! with a' drawn from pi at s', K all the critics (SAC) or a random subset of them (RLPD),
//! and Q in the actor's loss the critics' minimum (SAC) or mean (RLPD). Actions are in
//! [-1, 1] inside the networks, the env's bounds mapped linearly.

use burn::tensor::Device;
use pofd_core::policy::dense::{MlpShape, Tape};
use pofd_core::policy::distribution::{SquashedDraw, squashed_draw};
use pofd_core::policy::mlp::Mlp;
use pofd_core::policy::normed::{NormedMlpShape, NormedTape};
use pofd_core::policy::{Acting, ActionKind, Agent};
use rand::Rng;
use rand::seq::index::sample as sample_indices;
use rand_distr::StandardNormal;

use super::config::SacSettings;
use super::ddpgfd::{Targets, critic_objective, join, normalise, soft_update};
use super::replay::{Replay, Sample};
use super::{Cadence, Method, OffPolicyStats, Parts, PartsMut};
use crate::Error;
use pofd_core::adam::Adam;

/// SAC's actor loss: mean_i [alpha log pi_i - q_i], and its gradients at each log pi_i and
/// each q_i (the same for every row).
pub fn actor_objective(log_probs: &[f32], q: &[f32], alpha: f32) -> (f64, f32, f32) {
    let b = log_probs.len() as f32;
    let loss = log_probs
        .iter()
        .zip(q)
        .map(|(&lp, &q)| f64::from(alpha * lp - q))
        .sum::<f64>()
        / f64::from(b);
    (loss, alpha / b, -1.0 / b)
}

/// The temperature's loss, -alpha mean_i [log pi_i + target], and its gradient with
/// respect to log alpha (the parameter stepped, so that alpha stays positive).
pub fn temperature_objective(log_probs: &[f32], alpha: f32, target: f64) -> (f64, f32) {
    let mean = log_probs.iter().map(|&x| f64::from(x)).sum::<f64>() / log_probs.len() as f64;
    let loss = -f64::from(alpha) * (mean + target);
    // Linear in alpha = e^(log alpha): the gradient in log alpha is the loss itself.
    (loss, loss as f32)
}

/// A critic network: a plain MLP (SAC's) or one with LayerNorm (RLPD's).
#[derive(Debug, Clone)]
enum CriticShape {
    Plain(MlpShape),
    Normed(NormedMlpShape),
}

/// A critic's forward pass, kept for its backward pass.
#[derive(Default)]
struct CriticTape {
    plain: Tape,
    normed: NormedTape,
}

impl CriticShape {
    /// Q of the rows `input = [obs, a]`.
    fn forward<'t>(&self, params: &[f32], input: &[f32], tape: &'t mut CriticTape) -> &'t [f32] {
        match self {
            CriticShape::Plain(s) => {
                s.forward(params, input, input.len() / s.0[0], &mut tape.plain);
                tape.plain.output()
            }
            CriticShape::Normed(s) => {
                s.forward(params, input, input.len() / s.0.0[0], &mut tape.normed);
                tape.normed.output()
            }
        }
    }

    fn backward(
        &self,
        params: &[f32],
        tape: &CriticTape,
        d_out: &mut Vec<f32>,
        grads: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        match self {
            CriticShape::Plain(s) => s.backward(params, &tape.plain, d_out, grads, scratch),
            CriticShape::Normed(s) => s.backward(params, &tape.normed, d_out, grads, scratch),
        }
    }

    fn input_gradient(
        &self,
        params: &[f32],
        tape: &CriticTape,
        d_out: &mut Vec<f32>,
        scratch: &mut Vec<f32>,
        d_input: &mut Vec<f32>,
    ) {
        match self {
            CriticShape::Plain(s) => s.input_gradient(params, &tape.plain, d_out, scratch, d_input),
            CriticShape::Normed(s) => {
                s.input_gradient(params, &tape.normed, d_out, scratch, d_input)
            }
        }
    }
}

/// The policy's draws for a batch of states: per entry the noise and the draw, per row
/// log pi, and the actions in [-1, 1].
#[derive(Default)]
struct Draws {
    z: Vec<f32>,
    entries: Vec<SquashedDraw>,
    log_probs: Vec<f32>,
    actions: Vec<f32>,
}

/// Buffers reused across gradient steps.
#[derive(Default)]
struct Scratch {
    actor_tape: Tape,
    critic_tapes: Vec<CriticTape>,
    draws: Draws,
    input: Vec<f32>,
    actions: Vec<f32>,
    d_out: Vec<f32>,
    below: Vec<f32>,
    d_input: Vec<f32>,
    d_actions: Vec<f32>,
    grads: Vec<f32>,
    q: Vec<Vec<f32>>,
}

/// The actor, the critics, their targets, the temperature and their Adam states.
pub struct Sac {
    pub settings: SacSettings,
    gamma: f64,
    obs_dim: usize,
    act_dim: usize,
    low: f64,
    high: f64,
    hidden: Vec<usize>,
    /// `[obs, hidden..., 2 x actions]`: the means, then the raw log-stds.
    actor_shape: MlpShape,
    critic_shape: CriticShape,
    pub actor: Vec<f32>,
    pub critics: Vec<Vec<f32>>,
    pub critic_targets: Vec<Vec<f32>>,
    /// log alpha, one entry (a vector so that it checkpoints as the networks do).
    pub log_temperature: Vec<f32>,
    pub actor_adam: Adam,
    pub critic_adams: Vec<Adam>,
    pub temperature_adam: Adam,
    /// Critic steps taken (the actor and alpha step every `policy_delay`).
    pub updates: u64,
    scratch: Scratch,
}

impl Sac {
    /// Fresh networks (orthogonal initialisation, the actor's last layer small; LayerNorm
    /// gains 1 and shifts 0). `action` is (dim, low, high).
    pub fn new(
        obs_dim: usize,
        (act_dim, low, high): (usize, f64, f64),
        hidden: &[usize],
        gamma: f64,
        settings: SacSettings,
        device: &Device,
    ) -> Sac {
        let actor_shape = MlpShape::new(obs_dim, hidden, 2 * act_dim);
        let plain = MlpShape::new(obs_dim + act_dim, hidden, 1);
        let critic_shape = match settings.layer_norm {
            true => CriticShape::Normed(NormedMlpShape(plain.clone())),
            false => CriticShape::Plain(plain.clone()),
        };
        let actor = Mlp::new(&actor_shape.0, 0.01, device).flat_params();
        let critics: Vec<Vec<f32>> = (0..settings.sac.critics)
            .map(|_| {
                let p = Mlp::new(&plain.0, 1.0, device).flat_params();
                match &critic_shape {
                    CriticShape::Normed(s) => s.from_plain(&p),
                    CriticShape::Plain(_) => p,
                }
            })
            .collect();
        Sac {
            gamma,
            obs_dim,
            act_dim,
            low,
            high,
            hidden: hidden.to_vec(),
            actor_shape,
            critic_shape,
            actor,
            critic_targets: critics.clone(),
            critic_adams: critics.iter().map(|_| Adam::default()).collect(),
            critics,
            log_temperature: vec![settings.sac.init_temperature.ln() as f32],
            actor_adam: Adam::default(),
            temperature_adam: Adam::default(),
            updates: 0,
            scratch: Scratch {
                critic_tapes: (0..settings.sac.critics)
                    .map(|_| CriticTape::default())
                    .collect(),
                ..Scratch::default()
            },
            settings,
        }
    }

    pub fn temperature(&self) -> f32 {
        self.log_temperature[0].exp()
    }

    /// The target entropy, for the whole action.
    fn target_entropy(&self) -> f64 {
        self.settings.sac.target_entropy * self.act_dim as f64
    }

    /// pi's draws at `obs` (fresh noise), the actor's forward pass on `tape`.
    fn draw(&self, obs: &[f32], rng: &mut impl Rng, tape: &mut Tape, draws: &mut Draws) {
        let (rows, a) = (obs.len() / self.obs_dim, self.act_dim);
        self.actor_shape.forward(&self.actor, obs, rows, tape);
        let out = tape.output();
        draws.z.clear();
        draws.entries.clear();
        draws.log_probs.clear();
        draws.actions.clear();
        for row in out.chunks_exact(2 * a) {
            let (means, raw) = row.split_at(a);
            let mut log_prob = 0.0;
            for (&mean, &raw) in means.iter().zip(raw) {
                let z: f32 = rng.sample(StandardNormal);
                let d = squashed_draw(mean, raw, z);
                log_prob += d.log_prob;
                draws.z.push(z);
                draws.entries.push(d);
                draws.actions.push(d.action);
            }
            draws.log_probs.push(log_prob);
        }
    }

    /// y = r + gamma (1 - terminal) [min over a subset of the target critics of Q'(s', a')
    /// - alpha log pi(a' | s')], a' drawn from pi at s'.
    fn targets(&mut self, sample: &Sample, rng: &mut impl Rng) -> Targets {
        let t = &sample.transitions;
        let mut s = std::mem::take(&mut self.scratch);
        s.critic_tapes
            .resize_with(self.critics.len(), CriticTape::default);
        self.draw(&t.next_obs, rng, &mut s.actor_tape, &mut s.draws);
        join(
            &t.next_obs,
            self.obs_dim,
            &s.draws.actions,
            self.act_dim,
            &mut s.input,
        );
        let (e, m) = (self.critics.len(), self.settings.target_subset);
        let subset = sample_indices(rng, e, m).into_vec();
        let mut value = vec![f32::INFINITY; t.len()];
        for k in subset {
            let q = self.critic_shape.forward(
                &self.critic_targets[k],
                &s.input,
                &mut s.critic_tapes[0],
            );
            value.iter_mut().zip(q).for_each(|(v, &q)| *v = v.min(q));
        }
        let backup = if self.settings.sac.backup_entropy {
            self.temperature()
        } else {
            0.0
        };
        let g = self.gamma as f32;
        let one = (0..t.len())
            .map(|i| {
                let soft = value[i] - backup * s.draws.log_probs[i];
                t.rewards[i] + if t.terminal[i] { 0.0 } else { g * soft }
            })
            .collect();
        self.scratch = s;
        Targets { one, n: Vec::new() }
    }

    /// Each critic's step towards the same targets (its target updated softly after it).
    /// Returns the first critic's TD errors' mean |.|, its mean Q, and the mean loss.
    pub(crate) fn critic_steps(
        &mut self,
        sample: &Sample,
        targets: &Targets,
    ) -> Result<(f64, f64, f64), Error> {
        let t = &sample.transitions;
        let mut s = std::mem::take(&mut self.scratch);
        normalise(&t.actions, self.low, self.high, &mut s.actions);
        join(&t.obs, self.obs_dim, &s.actions, self.act_dim, &mut s.input);
        let (mut loss, mut first) = (0.0, None);
        let lr = self.settings.sac.critic_lr;
        for k in 0..self.critics.len() {
            let q = self
                .critic_shape
                .forward(&self.critics[k], &s.input, &mut s.critic_tapes[0]);
            let o = critic_objective(q, &sample.weights, targets, 0.0);
            s.d_out.clear();
            s.d_out.extend_from_slice(&o.dq);
            s.grads.clear();
            s.grads.resize(self.critics[k].len(), 0.0);
            self.critic_shape.backward(
                &self.critics[k],
                &s.critic_tapes[0],
                &mut s.d_out,
                &mut s.grads,
                &mut s.below,
            );
            if !o.loss.is_finite() {
                self.scratch = s;
                return Err(self.diverged("critic", o.loss));
            }
            self.critic_adams[k].step(&mut self.critics[k], &s.grads, lr);
            soft_update(
                &mut self.critic_targets[k],
                &self.critics[k],
                self.settings.sac.tau,
            );
            loss += o.loss;
            first.get_or_insert(o);
        }
        self.scratch = s;
        let o = first.expect("a critic");
        let b = o.td.len() as f64;
        let td = o.td.iter().map(|x| f64::from(x.abs())).sum::<f64>() / b;
        let q =
            o.td.iter()
                .zip(&targets.one)
                .map(|(td, y)| f64::from(y - td))
                .sum::<f64>()
                / b;
        Ok((td, q, loss / self.critics.len() as f64))
    }

    /// The actor's gradient (into `scratch.grads`) by the reparameterisation a~ = tanh(mu +
    /// sigma z): through the critics' action input and through log pi itself. Returns the
    /// actor's loss; the draws' log pi stay in `scratch.draws`.
    fn actor_gradient(&mut self, obs: &[f32], rng: &mut impl Rng) -> f64 {
        let mut s = std::mem::take(&mut self.scratch);
        let (rows, a) = (obs.len() / self.obs_dim, self.act_dim);
        self.draw(obs, rng, &mut s.actor_tape, &mut s.draws);
        join(obs, self.obs_dim, &s.draws.actions, a, &mut s.input);
        let e = self.critics.len();
        s.q.resize_with(e, Vec::new);
        for k in 0..e {
            let q = self
                .critic_shape
                .forward(&self.critics[k], &s.input, &mut s.critic_tapes[k]);
            s.q[k].clear();
            s.q[k].extend_from_slice(q);
        }
        // The Q the actor maximises, per row, and which critics it reads.
        let mean_q = self.settings.actor_mean_q;
        let chosen: Vec<usize> = (0..rows)
            .map(|i| {
                (0..e)
                    .min_by(|&x, &y| s.q[x][i].total_cmp(&s.q[y][i]))
                    .expect("a critic")
            })
            .collect();
        let q: Vec<f32> = (0..rows)
            .map(|i| match mean_q {
                true => (0..e).map(|k| s.q[k][i]).sum::<f32>() / e as f32,
                false => s.q[chosen[i]][i],
            })
            .collect();
        let alpha = self.temperature();
        let (loss, d_log_prob, d_q) = actor_objective(&s.draws.log_probs, &q, alpha);
        // dL/da~ through the critics.
        s.d_actions.clear();
        s.d_actions.resize(rows * a, 0.0);
        let width = self.obs_dim + a;
        for k in 0..e {
            s.d_out.clear();
            s.d_out.extend((0..rows).map(|i| match mean_q {
                true => d_q / e as f32,
                false if chosen[i] == k => d_q,
                false => 0.0,
            }));
            self.critic_shape.input_gradient(
                &self.critics[k],
                &s.critic_tapes[k],
                &mut s.d_out,
                &mut s.below,
                &mut s.d_input,
            );
            for i in 0..rows {
                let d_a = &s.d_input[i * width + self.obs_dim..(i + 1) * width];
                s.d_actions[i * a..(i + 1) * a]
                    .iter_mut()
                    .zip(d_a)
                    .for_each(|(g, &d)| *g += d);
            }
        }
        // Into the actor's outputs: u = mean + std z, a~ = tanh u, and log pi's own terms
        // -log std - log(1 - a~^2 + 1e-6).
        s.d_out.clear();
        for i in 0..rows {
            let row = i * a..(i + 1) * a;
            let means = s.d_out.len();
            s.d_out.extend(row.clone().map(|j| {
                let d = s.draws.entries[j];
                let slope = 1.0 - d.action * d.action;
                let squash = 2.0 * d.action * slope / (slope + 1e-6);
                d_log_prob * squash + s.d_actions[j] * slope
            }));
            for (k, j) in row.enumerate() {
                let (d, d_u) = (s.draws.entries[j], s.d_out[means + k]);
                s.d_out
                    .push((-d_log_prob + d_u * d.std * s.draws.z[j]) * d.d_log_std);
            }
        }
        s.grads.clear();
        s.grads.resize(self.actor.len(), 0.0);
        self.actor_shape.backward(
            &self.actor,
            &s.actor_tape,
            &mut s.d_out,
            &mut s.grads,
            &mut s.below,
        );
        self.scratch = s;
        loss
    }

    fn diverged(&self, what: &str, loss: f64) -> Error {
        Error::Diverged(format!(
            "SAC gradient step {}: {what} loss {loss}; the learner keeps the previous weights \
             (lower sac learning rates may help)",
            self.updates + 1
        ))
    }

    /// One critic step on a draw of `replay`, and every `policy_delay` steps one actor and
    /// one temperature step.
    pub fn train_step(
        &mut self,
        replay: &mut Replay,
        rng: &mut impl Rng,
    ) -> Result<OffPolicyStats, Error> {
        let sample =
            replay.sample_uniform(self.settings.sac.minibatch, self.settings.demo_share, rng);
        let targets = self.targets(&sample, rng);
        let (td_error, q, loss) = self.critic_steps(&sample, &targets)?;
        let delay = self.settings.policy_delay;
        let (mut actor_loss, mut entropy) = (0.0, 0.0);
        if (self.updates + 1).is_multiple_of(delay as u64) {
            let l = self.actor_gradient(&sample.transitions.obs, rng);
            if !l.is_finite() {
                return Err(self.diverged("actor", l));
            }
            self.actor_adam.step(
                &mut self.actor,
                &self.scratch.grads,
                self.settings.sac.actor_lr,
            );
            let log_probs = &self.scratch.draws.log_probs;
            let (_, d_log_alpha) =
                temperature_objective(log_probs, self.temperature(), self.target_entropy());
            self.temperature_adam.step(
                &mut self.log_temperature,
                &[d_log_alpha],
                self.settings.sac.temperature_lr,
            );
            // Means over all steps: the actor's share of them is 1 / delay.
            actor_loss = l * delay as f64;
            entropy = -log_probs.iter().map(|&x| f64::from(x)).sum::<f64>()
                / log_probs.len() as f64
                * delay as f64;
        }
        self.updates += 1;
        let b = sample.rows.len() as f64;
        Ok(OffPolicyStats {
            updates: 1,
            loss,
            td_error,
            q,
            actor_loss,
            entropy,
            demo_drawn: sample.is_demo.iter().filter(|&&d| d).count() as f64 / b,
            ..OffPolicyStats::default()
        })
    }

    /// The policy actors run: the squashed Gaussian actor (its value network zero, unread
    /// off-policy).
    pub fn acting_agent(&self) -> Agent {
        let kind = ActionKind::Gaussian {
            dim: self.act_dim,
            low: self.low,
            high: self.high,
        };
        let mut params = self.actor.clone();
        let value = MlpShape::new(self.obs_dim, &self.hidden, 1).param_count();
        params.extend(std::iter::repeat_n(0.0, value));
        Agent::squashed(kind, self.obs_dim, &self.hidden, params)
    }

    /// Uniformly random actions: what fills the memory before learning starts.
    fn uniform_agent(&self) -> Agent {
        let kind = ActionKind::Gaussian {
            dim: self.act_dim,
            low: self.low,
            high: self.high,
        };
        let layout = pofd_core::policy::Layout::new(kind, self.obs_dim, 0, &self.hidden);
        let params = vec![0.0; layout.param_count()];
        let mut agent = Agent::from_params(kind, self.obs_dim, 0, &self.hidden, params);
        agent.acting = Acting::Uniform;
        agent
    }
}

impl Method for Sac {
    fn cadence(&self) -> Cadence {
        let c = &self.settings.sac;
        Cadence {
            minibatch: c.minibatch,
            learning_starts: c.learning_starts,
            updates_per_step: c.updates_per_step,
            pretrain_steps: 0,
            lr: c.critic_lr,
        }
    }

    fn train_step(
        &mut self,
        replay: &mut Replay,
        _beta: f64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<OffPolicyStats, Error> {
        Sac::train_step(self, replay, rng)
    }

    /// The temperature alpha (no schedule: it is learnt).
    fn exploration(&self, _env_steps: u64, _steps: u64) -> f64 {
        f64::from(self.temperature())
    }

    fn acting_agent(&self, _alpha: f64) -> Agent {
        Sac::acting_agent(self)
    }

    fn warmup_agent(&self) -> Option<Agent> {
        Some(self.uniform_agent())
    }

    fn parts(&self) -> Parts<'_> {
        Parts::with_critics(
            vec![&self.actor, &self.log_temperature],
            (&self.critics, &self.critic_targets),
            vec![&self.actor_adam, &self.temperature_adam],
            &self.critic_adams,
            self.updates,
        )
    }

    fn parts_mut(&mut self) -> PartsMut<'_> {
        let actor_len = self.actor.len();
        PartsMut::with_critics(
            vec![&mut self.actor, &mut self.log_temperature],
            (&mut self.critics, &mut self.critic_targets),
            vec![
                (&mut self.actor_adam, actor_len),
                (&mut self.temperature_adam, 1),
            ],
            &mut self.critic_adams,
            &mut self.updates,
        )
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Tensor, TensorData};
    use rand::SeedableRng;

    use super::super::config::{RlpdConfig, SacConfig};
    use super::super::replay::{TransitionRef, Transitions};
    use super::*;

    fn settings(rlpd: Option<RlpdConfig>) -> SacSettings {
        let replay = super::super::config::ReplayConfig::default();
        let sac = SacConfig {
            minibatch: 16,
            ..SacConfig::default()
        };
        sac.check(rlpd.as_ref(), &replay).unwrap()
    }

    fn transitions(n: usize, obs_dim: usize, act_dim: usize, rng: &mut impl Rng) -> Transitions {
        let mut t = Transitions::new(obs_dim, act_dim);
        for i in 0..n {
            let o: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let p: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let a: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-0.4..0.4)).collect();
            t.push(TransitionRef {
                obs: &o,
                action: &a,
                reward: i as f32 * 0.1,
                next_obs: &p,
                terminal: i % 3 == 0,
                n_return: 0.0,
                n_obs: &p,
                n_steps: 1,
                n_terminal: false,
            });
        }
        t
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// The actor's hand-written gradient (the reparameterised draw, log pi's own terms, the
    /// smooth log-std bound, the critics' action input, the minimum or the mean over them)
    /// gives burn's autodiff of the same loss, with the same noise.
    #[test]
    fn the_actor_gradient_is_burn_s_autodiff_of_the_same_loss() {
        for mean_q in [false, true] {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
            let device = Device::flex().autodiff();
            let (b, obs_dim, act_dim) = (10, 5, 3);
            let rlpd = mean_q.then(|| RlpdConfig {
                critics: 3,
                layer_norm: false,
                ..RlpdConfig::default()
            });
            let mut d = Sac::new(
                obs_dim,
                (act_dim, -0.4, 0.4),
                &[8, 6],
                0.99,
                settings(rlpd),
                &device,
            );
            // Away from the small initial actor, so that the squash and the bound matter,
            // but short of saturation (where 1 - a^2 is a few ulps, in ours as in burn's).
            let last = d.actor.len()
                - d.actor_shape.0[d.actor_shape.0.len() - 2] * 2 * act_dim
                - 2 * act_dim;
            for (k, p) in d.actor.iter_mut().enumerate() {
                *p += rng.random_range(-0.3..0.3) * if k < last { 1.0 } else { 0.3 };
            }
            d.log_temperature[0] = 0.3f32.ln();
            let obs: Vec<f32> = (0..b * obs_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let ours_loss = d.actor_gradient(&obs, &mut rng);
            let ours = d.scratch.grads.clone();
            let z = d.scratch.draws.z.clone();

            let t2 = |v: Vec<f32>, shape: [usize; 2]| {
                Tensor::<2>::from_data(TensorData::new(v, shape), &device)
            };
            let actor = Mlp::from_flat(&d.actor, &d.actor_shape.0, &device);
            let obs_t = t2(obs.clone(), [b, obs_dim]);
            let out = actor.forward(obs_t.clone());
            let mean = out.clone().slice([0..b, 0..act_dim]);
            let raw = out.slice([0..b, act_dim..2 * act_dim]);
            let (lo, hi) = pofd_core::policy::distribution::SQUASHED_LOG_STD;
            let log_std = raw
                .tanh()
                .add_scalar(1.0)
                .mul_scalar(0.5 * f64::from(hi - lo))
                .add_scalar(f64::from(lo));
            let z = t2(z, [b, act_dim]);
            let a = (mean + log_std.clone().exp() * z.clone()).tanh();
            let log_prob = (z.powf_scalar(2.0).mul_scalar(-0.5)
                - log_std
                - (a.clone().powf_scalar(2.0).neg().add_scalar(1.0 + 1e-6)).log())
            .sum_dim(1)
            .sub_scalar(0.5 * act_dim as f64 * 1.837_877_066_409_345_3);
            let input = Tensor::cat(vec![obs_t, a], 1);
            let qs: Vec<Tensor<2>> = d
                .critics
                .iter()
                .map(|c| {
                    let CriticShape::Plain(shape) = &d.critic_shape else {
                        unreachable!()
                    };
                    Mlp::from_flat(c, &shape.0, &device).forward(input.clone())
                })
                .collect();
            let q = Tensor::cat(qs, 1);
            let q = if mean_q { q.mean_dim(1) } else { q.min_dim(1) };
            let loss = (log_prob.mul_scalar(0.3) - q).mean();
            let burn_loss = f64::from(values(loss.clone().reshape([1, 1]))[0]);
            assert!(
                (burn_loss - ours_loss).abs() < 1e-4 * (1.0 + ours_loss.abs()),
                "{burn_loss} vs {ours_loss}"
            );
            let grads = loss.backward();
            let mut expected = Vec::new();
            for layer in &actor.layers {
                expected.extend(values(layer.weight.grad(&grads).unwrap()));
                expected.extend(values(layer.bias.as_ref().unwrap().grad(&grads).unwrap()));
            }
            assert_eq!(ours.len(), expected.len());
            for (k, (x, y)) in ours.iter().zip(&expected).enumerate() {
                assert!(
                    (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                    "mean_q {mean_q}, gradient {k}: {x} vs {y}"
                );
            }
        }
    }

    /// The critics' targets: reward, plus (unless terminal) the discounted minimum of the
    /// target critics at a drawn next action, less alpha log pi of it.
    #[test]
    fn the_target_bootstraps_the_soft_value_unless_terminal() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let device = Device::flex();
        let mut d = Sac::new(3, (2, -1.0, 1.0), &[8], 0.9, settings(None), &device);
        let t = transitions(6, 3, 2, &mut rng);
        let mut replay = Replay::new(Transitions::new(3, 2), 64, 0.0, 1e-3, 0.0).unwrap();
        replay.extend(&t);
        let sample = replay.sample_uniform(6, 0.0, &mut rng);
        let mut check = rng.clone();
        let y = d.targets(&sample, &mut rng).one;
        // The same draws again, by hand.
        let mut draws = Draws::default();
        d.draw(
            &sample.transitions.next_obs,
            &mut check,
            &mut Tape::default(),
            &mut draws,
        );
        let _ = sample_indices(&mut check, 2, 2);
        let mut input = Vec::new();
        join(
            &sample.transitions.next_obs,
            3,
            &draws.actions,
            2,
            &mut input,
        );
        let q: Vec<Vec<f32>> = d
            .critic_targets
            .iter()
            .map(|c| {
                let mut tape = CriticTape::default();
                d.critic_shape.forward(c, &input, &mut tape).to_vec()
            })
            .collect();
        let alpha = d.temperature();
        for i in 0..6 {
            let tr = &sample.transitions;
            let soft = q[0][i].min(q[1][i]) - alpha * draws.log_probs[i];
            let want = tr.rewards[i] + if tr.terminal[i] { 0.0 } else { 0.9 * soft };
            assert!((y[i] - want).abs() < 1e-5, "{i}: {} vs {want}", y[i]);
        }
    }

    /// A step moves the critics and their targets softly behind them; the actor and alpha
    /// step every `policy_delay` critic steps (RLPD: G), alpha up while the policy's
    /// entropy is below its target.
    #[test]
    fn steps_move_the_critics_every_time_and_the_actor_once_per_env_step() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let device = Device::flex();
        let rlpd = RlpdConfig {
            critics: 3,
            updates_per_step: 2.0,
            // An entropy no policy reaches: alpha must rise.
            target_entropy: 50.0,
            ..RlpdConfig::default()
        };
        let mut d = Sac::new(
            4,
            (2, -1.0, 1.0),
            &[8, 8],
            0.99,
            settings(Some(rlpd)),
            &device,
        );
        assert_eq!((d.settings.policy_delay, d.settings.target_subset), (2, 2));
        let demo = transitions(20, 4, 2, &mut rng);
        let mut replay = Replay::new(demo, 200, 0.0, 1e-3, 0.0).unwrap();
        replay.extend(&transitions(40, 4, 2, &mut rng));
        let (critics, actor, alpha) = (d.critics.clone(), d.actor.clone(), d.temperature());
        let first = d.train_step(&mut replay, &mut rng).unwrap();
        assert_eq!(
            (first.actor_loss, d.actor == actor),
            (0.0, true),
            "no actor step yet"
        );
        assert_eq!(first.demo_drawn, 0.5, "symmetric sampling");
        for ((c, t), before) in d.critics.iter().zip(&d.critic_targets).zip(&critics) {
            assert_ne!(c, before);
            for ((c, t), b) in c.iter().zip(t).zip(before) {
                assert!((t - (b + 0.005 * (c - b))).abs() < 1e-6);
            }
        }
        let second = d.train_step(&mut replay, &mut rng).unwrap();
        assert!(second.actor_loss.is_finite() && second.actor_loss != 0.0 && second.entropy != 0.0);
        assert_ne!(d.actor, actor);
        assert!(d.temperature() > alpha, "{} vs {alpha}", d.temperature());
    }

    /// Actors act as the actor: deterministically tanh of its means, in the bounds; and
    /// uniformly before learning starts.
    #[test]
    fn the_acting_agent_acts_as_the_actor() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let device = Device::flex();
        let mut d = Sac::new(4, (2, -2.0, 3.0), &[16], 0.99, settings(None), &device);
        d.actor
            .iter_mut()
            .for_each(|p| *p += rng.random_range(-0.3..0.3));
        let obs: Vec<f32> = (0..20).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = Tape::default();
        d.actor_shape.forward(&d.actor, &obs, 5, &mut tape);
        let agent = d.acting_agent();
        assert_eq!(agent.params.len(), agent.layout.param_count());
        let mut decision = pofd_core::policy::agent::Decision::default();
        agent.decide(&obs, true, &mut rng, &mut decision);
        for (i, env) in decision.env_actions.iter().enumerate() {
            let mean = tape.output()[(i / 2) * 4 + i % 2];
            let want = -2.0 + 2.5 * (f64::from(mean.tanh()) + 1.0);
            assert!((env - want).abs() < 1e-5, "{env} vs {want}");
        }
        agent.decide(&obs, false, &mut rng, &mut decision);
        assert!(
            decision
                .env_actions
                .iter()
                .all(|a| (-2.0..=3.0).contains(a))
        );
        let uniform = d.uniform_agent();
        let mut seen = Vec::new();
        for _ in 0..200 {
            uniform.decide(&obs[..4], false, &mut rng, &mut decision);
            seen.extend_from_slice(&decision.env_actions);
        }
        let (lo, hi) = seen
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        assert!(
            lo < -1.9 && hi > 2.9 && lo >= -2.0 && hi <= 3.0,
            "{lo}..{hi}"
        );
    }
}
