//! DDPGfD (Vecerik et al. 2017) over flat parameters: a deterministic actor pi(s) = tanh(MLP)
//! and a critic Q(s, a) (one, or TD3's twin pair as an option), each with a target network
//! updated softly, trained on the prioritised memory that holds the demonstration for good.
//! The two objectives are written once, in [`critic_objective`] and [`actor_objective`]:
//!
//! L(Q) = mean_i w_i [ (y_1 - Q(s, a))^2 + lambda_n (y_n - Q(s, a))^2 ] / 2 + l2 |theta_Q|^2,
//! L(pi) = -mean_i Q(s, pi(s)) + l2 |theta_pi|^2,
//!
//! with w_i the importance weights and y the 1-step and n-step targets from the target
//! actor and critic (the smaller of the twins'). Actions are in [-1, 1] inside the networks
//! (the env's bounds mapped linearly), as the tanh squash gives them.
//!
//! What differs from the paper: priorities are |y_1 - Q(s, a)| + epsilon (+ the
//! demonstration bonus), as DQfD's and Schaul et al.'s, without DDPGfD's extra
//! lambda_3 |grad_a Q|^2 term, which would cost a backward pass through the critic per draw.

use burn::tensor::Device;
use pofd_core::policy::dense::{MlpShape, Tape};
use pofd_core::policy::mlp::Mlp;
use pofd_core::policy::{Acting, ActionKind, Agent};
use rand::Rng;
use rand_distr::StandardNormal;

use super::config::DdpgfdConfig;
use super::replay::{Replay, Sample};
use super::{Cadence, Method, OffPolicyStats, Parts, PartsMut};
use crate::Error;
use pofd_core::adam::Adam;

/// The targets of a draw: y_1 = r + gamma (1 - terminal) Q'(s', pi'(s')) and y_n the same
/// from the state m steps on, discounted gamma^m.
#[derive(Clone)]
pub struct Targets {
    pub one: Vec<f32>,
    pub n: Vec<f32>,
}

/// What [`critic_objective`] returns: the loss (without L2), its gradient at Q(s, a), and
/// the TD errors y - Q.
pub struct CriticObjective {
    pub loss: f64,
    pub dq: Vec<f32>,
    pub td: Vec<f32>,
    pub n_td: Vec<f32>,
}

/// DDPGfD's critic loss on a draw, without its L2 term (added over the parameters by the
/// caller): mean_i w_i [(y_1 - q_i)^2 + lambda_n (y_n - q_i)^2] / 2, with `q` = Q(s, a).
/// With `lambda_n` 0 (SAC's 1-step loss) `targets.n` is not read and may be empty.
pub fn critic_objective(
    q: &[f32],
    weights: &[f32],
    targets: &Targets,
    lambda_n: f64,
) -> CriticObjective {
    let b = q.len();
    let lambda_n = lambda_n as f32;
    let mut o = CriticObjective {
        loss: 0.0,
        dq: vec![0.0; b],
        td: vec![0.0; b],
        n_td: vec![0.0; b],
    };
    for i in 0..b {
        let w = weights[i] / b as f32;
        let e1 = q[i] - targets.one[i];
        let en = if lambda_n > 0.0 {
            q[i] - targets.n[i]
        } else {
            0.0
        };
        o.td[i] = -e1;
        o.n_td[i] = -en;
        o.loss += f64::from(w * 0.5 * (e1 * e1 + lambda_n * en * en));
        o.dq[i] = w * (e1 + lambda_n * en);
    }
    o
}

/// DDPGfD's actor loss without its L2 term: -mean_i Q(s_i, pi(s_i)), and its gradient at
/// those Q-values.
pub fn actor_objective(q: &[f32]) -> (f64, Vec<f32>) {
    let b = q.len() as f32;
    let loss = -q.iter().map(|&x| f64::from(x)).sum::<f64>() / f64::from(b);
    (loss, vec![-1.0 / b; q.len()])
}

/// Adds the L2 penalty's gradient to `grads`; returns the penalty.
pub(super) fn add_l2(params: &[f32], grads: &mut [f32], l2: f64) -> f64 {
    let l2_f = l2 as f32;
    let mut sum = 0.0f64;
    for (g, &p) in grads.iter_mut().zip(params) {
        *g += 2.0 * l2_f * p;
        sum += f64::from(p * p);
    }
    l2 * sum
}

/// theta' <- tau theta + (1 - tau) theta'.
pub(super) fn soft_update(target: &mut [f32], online: &[f32], tau: f64) {
    let tau = tau as f32;
    for (t, &o) in target.iter_mut().zip(online) {
        *t += tau * (o - *t);
    }
}

/// Env actions in [low, high] into the networks' [-1, 1].
pub(crate) fn normalise(actions: &[f32], low: f64, high: f64, out: &mut Vec<f32>) {
    let half = 0.5 * (high - low);
    let centre = low + half;
    out.clear();
    out.extend(
        actions
            .iter()
            .map(|&a| ((f64::from(a) - centre) / half) as f32),
    );
}

/// Rows `[obs, action]`, the critic's input.
pub(crate) fn join(
    obs: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    out: &mut Vec<f32>,
) {
    out.clear();
    for (o, a) in obs.chunks_exact(obs_dim).zip(actions.chunks_exact(act_dim)) {
        out.extend_from_slice(o);
        out.extend_from_slice(a);
    }
}

/// Buffers reused across gradient steps, so that a warm step allocates little.
#[derive(Default)]
struct Scratch {
    tape: Tape,
    critic_tape: Tape,
    input: Vec<f32>,
    actions: Vec<f32>,
    d_out: Vec<f32>,
    below: Vec<f32>,
    d_input: Vec<f32>,
    grads: Vec<f32>,
    critic_grads: Vec<Vec<f32>>,
}

/// The actor, the critic(s), their targets and Adam states.
pub struct Ddpgfd {
    pub config: DdpgfdConfig,
    gamma: f64,
    obs_dim: usize,
    act_dim: usize,
    /// The env's action bounds.
    low: f64,
    high: f64,
    hidden: Vec<usize>,
    /// `[obs, hidden..., actions]`, tanh after the last layer.
    actor_shape: MlpShape,
    /// `[obs + actions, hidden..., 1]`.
    critic_shape: MlpShape,
    pub actor: Vec<f32>,
    pub actor_target: Vec<f32>,
    pub critics: Vec<Vec<f32>>,
    pub critic_targets: Vec<Vec<f32>>,
    pub actor_adam: Adam,
    pub critic_adams: Vec<Adam>,
    /// Gradient steps taken (critic steps; the actor steps every `policy_delay`).
    pub updates: u64,
    scratch: Scratch,
}

impl Ddpgfd {
    /// Fresh networks (orthogonal initialisation; the actor's last layer small, so that
    /// the first actions are near the bounds' centre). `action` is (dim, low, high).
    pub fn new(
        obs_dim: usize,
        (act_dim, low, high): (usize, f64, f64),
        hidden: &[usize],
        gamma: f64,
        config: DdpgfdConfig,
        device: &Device,
    ) -> Ddpgfd {
        let actor_shape = MlpShape::new(obs_dim, hidden, act_dim);
        let critic_shape = MlpShape::new(obs_dim + act_dim, hidden, 1);
        let actor = Mlp::new(&actor_shape.0, 0.01, device).flat_params();
        let critics: Vec<Vec<f32>> = (0..if config.twin { 2 } else { 1 })
            .map(|_| Mlp::new(&critic_shape.0, 1.0, device).flat_params())
            .collect();
        Ddpgfd {
            gamma,
            obs_dim,
            act_dim,
            low,
            high,
            hidden: hidden.to_vec(),
            actor_shape,
            critic_shape,
            actor_target: actor.clone(),
            actor,
            critic_targets: critics.clone(),
            critic_adams: critics.iter().map(|_| Adam::default()).collect(),
            critics,
            actor_adam: Adam::default(),
            updates: 0,
            scratch: Scratch::default(),
            config,
        }
    }

    /// Env actions into the networks' [-1, 1].
    fn normalise(&self, actions: &[f32], out: &mut Vec<f32>) {
        normalise(actions, self.low, self.high, out);
    }

    /// pi(s) in [-1, 1] by `params` into `out`, the actor's forward pass on `tape`.
    fn act(&self, params: &[f32], obs: &[f32], tape: &mut Tape, out: &mut Vec<f32>) {
        let rows = obs.len() / self.obs_dim;
        self.actor_shape.forward(params, obs, rows, tape);
        out.clear();
        out.extend(tape.output().iter().map(|&x| x.tanh()));
    }

    /// Q(s, a) of the rows `input = [obs, a]` by `params`.
    fn value(&self, params: &[f32], input: &[f32], tape: &mut Tape) {
        let rows = input.len() / (self.obs_dim + self.act_dim);
        self.critic_shape.forward(params, input, rows, tape);
    }

    /// The 1-step and n-step targets of a draw, from the target actor (with TD3's clipped
    /// noise when `target_noise` > 0) and the smallest of the target critics.
    fn targets(&mut self, sample: &Sample, rng: &mut impl Rng) -> Targets {
        let t = &sample.transitions;
        let b = t.len();
        let with_n = self.config.lambda_n > 0.0;
        let mut s = std::mem::take(&mut self.scratch);
        let mut next = t.next_obs.clone();
        if with_n {
            next.extend_from_slice(&t.n_obs);
        }
        self.act(&self.actor_target, &next, &mut s.tape, &mut s.actions);
        let (sigma, clip) = (
            self.config.target_noise as f32,
            self.config.target_noise_clip as f32,
        );
        if sigma > 0.0 {
            for a in &mut s.actions {
                let z: f32 = rng.sample(StandardNormal);
                *a = (*a + (sigma * z).clamp(-clip, clip)).clamp(-1.0, 1.0);
            }
        }
        join(&next, self.obs_dim, &s.actions, self.act_dim, &mut s.input);
        let mut value = vec![f32::INFINITY; next.len() / self.obs_dim];
        for critic in &self.critic_targets {
            self.value(critic, &s.input, &mut s.critic_tape);
            for (v, &q) in value.iter_mut().zip(s.critic_tape.output()) {
                *v = v.min(q);
            }
        }
        self.scratch = s;
        let g = self.gamma;
        let one = (0..b)
            .map(|i| {
                let bootstrap = if t.terminal[i] {
                    0.0
                } else {
                    g * f64::from(value[i])
                };
                (f64::from(t.rewards[i]) + bootstrap) as f32
            })
            .collect();
        let n = (0..b)
            .map(|i| {
                if !with_n {
                    return 0.0;
                }
                let bootstrap = if t.n_terminal[i] {
                    0.0
                } else {
                    g.powi(t.n_steps[i] as i32) * f64::from(value[b + i])
                };
                (f64::from(t.n_returns[i]) + bootstrap) as f32
            })
            .collect();
        Targets { one, n }
    }

    /// The critics' gradients on a draw (into `scratch.critic_grads`), each one's loss
    /// against the same targets. Returns the first critic's objective (its TD errors are the
    /// priorities) and the mean loss, L2 included.
    fn critic_gradients(&mut self, sample: &Sample, targets: &Targets) -> (CriticObjective, f64) {
        let t = &sample.transitions;
        let mut s = std::mem::take(&mut self.scratch);
        self.normalise(&t.actions, &mut s.actions);
        join(&t.obs, self.obs_dim, &s.actions, self.act_dim, &mut s.input);
        s.critic_grads.resize_with(self.critics.len(), Vec::new);
        let mut first = None;
        let mut loss = 0.0;
        for (critic, grads) in self.critics.iter().zip(&mut s.critic_grads) {
            self.value(critic, &s.input, &mut s.tape);
            let o = critic_objective(
                s.tape.output(),
                &sample.weights,
                targets,
                self.config.lambda_n,
            );
            s.d_out.clear();
            s.d_out.extend_from_slice(&o.dq);
            grads.clear();
            grads.resize(critic.len(), 0.0);
            self.critic_shape
                .backward(critic, &s.tape, &mut s.d_out, grads, &mut s.below);
            loss += o.loss + add_l2(critic, grads, self.config.l2);
            first.get_or_insert(o);
        }
        self.scratch = s;
        let k = self.critics.len() as f64;
        (first.expect("a critic"), loss / k)
    }

    /// The actor's gradient (into `scratch.grads`): -Q(s, pi(s)) differentiated through the
    /// first critic (whose parameters stay) and the tanh squash into the actor. Returns the
    /// actor's loss, L2 included.
    fn actor_gradient(&mut self, obs: &[f32]) -> f64 {
        let mut s = std::mem::take(&mut self.scratch);
        let rows = obs.len() / self.obs_dim;
        self.act(&self.actor, obs, &mut s.tape, &mut s.actions);
        join(obs, self.obs_dim, &s.actions, self.act_dim, &mut s.input);
        self.value(&self.critics[0], &s.input, &mut s.critic_tape);
        let (loss, dq) = actor_objective(s.critic_tape.output());
        s.d_out.clear();
        s.d_out.extend_from_slice(&dq);
        self.critic_shape.input_gradient(
            &self.critics[0],
            &s.critic_tape,
            &mut s.d_out,
            &mut s.below,
            &mut s.d_input,
        );
        // dL/d out = dL/da (1 - a^2), through the squash.
        let width = self.obs_dim + self.act_dim;
        s.d_out.clear();
        for i in 0..rows {
            let d_a = &s.d_input[i * width + self.obs_dim..(i + 1) * width];
            let a = &s.actions[i * self.act_dim..(i + 1) * self.act_dim];
            s.d_out
                .extend(d_a.iter().zip(a).map(|(&g, &a)| g * (1.0 - a * a)));
        }
        s.grads.clear();
        s.grads.resize(self.actor.len(), 0.0);
        self.actor_shape.backward(
            &self.actor,
            &s.tape,
            &mut s.d_out,
            &mut s.grads,
            &mut s.below,
        );
        let loss = loss + add_l2(&self.actor, &mut s.grads, self.config.l2);
        self.scratch = s;
        loss
    }

    fn diverged(&self, what: &str, loss: f64) -> Error {
        Error::Diverged(format!(
            "DDPGfD gradient step {}: {what} loss {loss}; the learner keeps the previous \
             weights (lower ddpgfd learning rates may help)",
            self.updates + 1
        ))
    }

    /// One gradient step on a draw of `replay`: the critics, then (every `policy_delay`
    /// steps) the actor and the soft target updates.
    pub fn train_step(
        &mut self,
        replay: &mut Replay,
        beta: f64,
        rng: &mut impl Rng,
    ) -> Result<OffPolicyStats, Error> {
        let sample = replay.sample(self.config.minibatch, beta, rng);
        let targets = self.targets(&sample, rng);
        let (o, loss) = self.critic_gradients(&sample, &targets);
        if !loss.is_finite() {
            return Err(self.diverged("critic", loss));
        }
        for ((critic, adam), grads) in self
            .critics
            .iter_mut()
            .zip(&mut self.critic_adams)
            .zip(&self.scratch.critic_grads)
        {
            adam.step(critic, grads, self.config.critic_lr);
        }
        let actor_turn = (self.updates + 1).is_multiple_of(self.config.policy_delay as u64);
        let mut actor_loss = 0.0;
        if actor_turn {
            actor_loss = self.actor_gradient(&sample.transitions.obs);
            if !actor_loss.is_finite() {
                return Err(self.diverged("actor", actor_loss));
            }
            self.actor_adam
                .step(&mut self.actor, &self.scratch.grads, self.config.actor_lr);
            let tau = self.config.tau;
            soft_update(&mut self.actor_target, &self.actor, tau);
            for (target, online) in self.critic_targets.iter_mut().zip(&self.critics) {
                soft_update(target, online, tau);
            }
        }
        replay.update_priorities(&sample.rows, &o.td);
        self.updates += 1;
        let b = sample.rows.len() as f64;
        let demos = sample.is_demo.iter().filter(|&&d| d).count();
        let mean_abs = |v: &[f32]| v.iter().map(|x| f64::from(x.abs())).sum::<f64>() / b;
        let q =
            o.td.iter()
                .zip(&targets.one)
                .map(|(td, y)| f64::from(y - td))
                .sum::<f64>()
                / b;
        Ok(OffPolicyStats {
            updates: 1,
            loss,
            td_error: mean_abs(&o.td),
            n_step_td_error: if self.config.lambda_n > 0.0 {
                mean_abs(&o.n_td)
            } else {
                0.0
            },
            q,
            // The mean over all steps: the actor's share of them is 1 / policy_delay.
            actor_loss: actor_loss * self.config.policy_delay as f64,
            demo_drawn: demos as f64 / b,
            beta,
            ..OffPolicyStats::default()
        })
    }

    /// The policy actors run: the actor as a Gaussian agent's policy MLP, acting
    /// deterministically (squashed) with `noise`; its log-std and value network are zero
    /// (nothing reads them off-policy).
    pub fn acting_agent(&self, noise: f64) -> Agent {
        let kind = ActionKind::Gaussian {
            dim: self.act_dim,
            low: self.low,
            high: self.high,
        };
        let hidden = &self.hidden;
        let mut params = self.actor.clone();
        params.extend(std::iter::repeat_n(0.0, self.act_dim));
        let value = MlpShape::new(self.obs_dim, hidden, 1).param_count();
        params.extend(std::iter::repeat_n(0.0, value));
        let mut agent = Agent::from_params(kind, self.obs_dim, 0, hidden, params);
        agent.acting = Acting::Deterministic { noise };
        agent
    }
}

impl Method for Ddpgfd {
    fn cadence(&self) -> Cadence {
        let c = &self.config;
        Cadence {
            minibatch: c.minibatch,
            learning_starts: c.learning_starts,
            updates_per_step: c.updates_per_step,
            pretrain_steps: c.pretrain_steps,
            lr: c.critic_lr,
        }
    }

    fn train_step(
        &mut self,
        replay: &mut Replay,
        beta: f64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<OffPolicyStats, Error> {
        Ddpgfd::train_step(self, replay, beta, rng)
    }

    fn exploration(&self, env_steps: u64, steps: u64) -> f64 {
        self.config.noise(env_steps, steps)
    }

    fn acting_agent(&self, noise: f64) -> Agent {
        Ddpgfd::acting_agent(self, noise)
    }

    fn parts(&self) -> Parts<'_> {
        Parts::with_critics(
            vec![&self.actor, &self.actor_target],
            (&self.critics, &self.critic_targets),
            vec![&self.actor_adam],
            &self.critic_adams,
            self.updates,
        )
    }

    fn parts_mut(&mut self) -> PartsMut<'_> {
        let actor_len = self.actor.len();
        PartsMut::with_critics(
            vec![&mut self.actor, &mut self.actor_target],
            (&mut self.critics, &mut self.critic_targets),
            vec![(&mut self.actor_adam, actor_len)],
            &mut self.critic_adams,
            &mut self.updates,
        )
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Tensor, TensorData};
    use rand::SeedableRng;

    use super::super::replay::{TransitionRef, Transitions};
    use super::*;

    /// A draw of `b` random Hopper-shaped transitions.
    fn sample(b: usize, obs_dim: usize, act_dim: usize, rng: &mut impl Rng) -> Sample {
        let mut t = Transitions::new(obs_dim, act_dim);
        for _ in 0..b {
            let o: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let a: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            t.push(TransitionRef {
                obs: &o,
                action: &a,
                reward: 1.0,
                next_obs: &o,
                terminal: false,
                n_return: 2.0,
                n_obs: &o,
                n_steps: 2,
                n_terminal: false,
            });
        }
        Sample {
            rows: (0..b).collect(),
            transitions: t,
            weights: (0..b).map(|_| rng.random_range(0.2..1.0)).collect(),
            is_demo: vec![false; b],
        }
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn grads_of(mlp: &Mlp, grads: &burn::tensor::Gradients) -> Vec<f32> {
        let mut out = Vec::new();
        for layer in &mlp.layers {
            out.extend(values(layer.weight.grad(grads).unwrap()));
            out.extend(values(layer.bias.as_ref().unwrap().grad(grads).unwrap()));
        }
        out
    }

    fn close(ours: &[f32], burn: &[f32], what: &str) {
        assert_eq!(ours.len(), burn.len(), "{what}");
        for (k, (x, y)) in ours.iter().zip(burn).enumerate() {
            assert!(
                (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                "{what} {k}: {x} vs {y}"
            );
        }
    }

    /// The critic's and the actor's hand-written gradients (objectives, L2, the critic's
    /// input gradient and the tanh squash) give burn's autodiff of the same losses.
    #[test]
    fn the_gradients_are_burn_s_autodiff_of_the_same_losses() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let device = Device::flex().autodiff();
        let (b, obs_dim, act_dim) = (12, 5, 3);
        let config = DdpgfdConfig {
            l2: 1e-2,
            lambda_n: 0.7,
            ..DdpgfdConfig::default()
        };
        let mut d = Ddpgfd::new(
            obs_dim,
            (act_dim, -0.4, 0.4),
            &[8, 6],
            0.99,
            config.clone(),
            &device,
        );
        // Away from the small initial actor, so that the squash matters.
        d.actor
            .iter_mut()
            .for_each(|p| *p += rng.random_range(-0.5..0.5));
        d.actor_target = d.actor.clone();
        let s = sample(b, obs_dim, act_dim, &mut rng);
        let targets = Targets {
            one: (0..b).map(|i| i as f32 * 0.3 - 1.0).collect(),
            n: (0..b).map(|i| 2.0 - i as f32 * 0.2).collect(),
        };
        let tensor = |v: Vec<f32>, shape: [usize; 2]| {
            Tensor::<2>::from_data(TensorData::new(v, shape), &device)
        };
        let l2_of = |mlp: &Mlp| {
            let mut sum = tensor(vec![0.0], [1, 1]).sum();
            for layer in &mlp.layers {
                sum = sum
                    + layer.weight.val().powf_scalar(2.0).sum()
                    + layer.bias.as_ref().unwrap().val().powf_scalar(2.0).sum();
            }
            sum.mul_scalar(config.l2)
        };

        // The critic.
        let critic = d.critics[0].clone();
        let (critic_before, actor_before) = (critic.clone(), d.actor.clone());
        let mut actions = Vec::new();
        d.normalise(&s.transitions.actions, &mut actions);
        let mut input = Vec::new();
        join(&s.transitions.obs, obs_dim, &actions, act_dim, &mut input);
        let mut tape = Tape::default();
        d.value(&critic, &input, &mut tape);
        let o = critic_objective(tape.output(), &s.weights, &targets, config.lambda_n);
        let mut ours = vec![0f32; critic.len()];
        let mut d_out = o.dq.clone();
        d.critic_shape
            .backward(&critic, &tape, &mut d_out, &mut ours, &mut Vec::new());
        let ours_loss = o.loss + add_l2(&critic, &mut ours, config.l2);

        let mlp = Mlp::from_flat(&critic, &d.critic_shape.0, &device);
        let q = mlp.forward(tensor(input.clone(), [b, obs_dim + act_dim]));
        let e1 = q.clone() - tensor(targets.one.clone(), [b, 1]);
        let en = q - tensor(targets.n.clone(), [b, 1]);
        let per_row =
            (e1.powf_scalar(2.0) + en.powf_scalar(2.0).mul_scalar(config.lambda_n)).mul_scalar(0.5);
        let loss = (per_row * tensor(s.weights.clone(), [b, 1]))
            .sum()
            .div_scalar(b as f64)
            + l2_of(&mlp);
        let burn_loss = f64::from(values(loss.clone().reshape([1, 1]))[0]);
        assert!((burn_loss - ours_loss).abs() < 1e-4 * (1.0 + ours_loss.abs()));
        close(&ours, &grads_of(&mlp, &loss.backward()), "critic gradient");

        // The actor through the critic: the step ours takes is Adam's of our gradient;
        // compare the gradient itself by recomputing it the same way actor_step does.
        let obs = s.transitions.obs.clone();
        let mut acts = Vec::new();
        d.act(&d.actor.clone(), &obs, &mut tape, &mut acts);
        join(&obs, obs_dim, &acts, act_dim, &mut input);
        let mut critic_tape = Tape::default();
        d.value(&critic, &input, &mut critic_tape);
        let (actor_loss, dq) = actor_objective(critic_tape.output());
        let (mut d_out, mut d_input) = (dq, Vec::new());
        d.critic_shape.input_gradient(
            &critic,
            &critic_tape,
            &mut d_out,
            &mut Vec::new(),
            &mut d_input,
        );
        let w = obs_dim + act_dim;
        let mut d_mu: Vec<f32> = (0..b)
            .flat_map(|i| {
                let (d_input, acts) = (&d_input, &acts);
                (0..act_dim).map(move |j| {
                    let a = acts[i * act_dim + j];
                    d_input[i * w + obs_dim + j] * (1.0 - a * a)
                })
            })
            .collect();
        let mut ours = vec![0f32; d.actor.len()];
        let actor = d.actor.clone();
        d.actor_shape
            .backward(&actor, &tape, &mut d_mu, &mut ours, &mut Vec::new());
        let ours_loss = actor_loss + add_l2(&actor, &mut ours, config.l2);

        let actor_mlp = Mlp::from_flat(&actor, &d.actor_shape.0, &device);
        let critic_mlp = Mlp::from_flat(&critic, &d.critic_shape.0, &device);
        let obs_t = tensor(obs.clone(), [b, obs_dim]);
        let a = actor_mlp.forward(obs_t.clone()).tanh();
        let q = critic_mlp.forward(Tensor::cat(vec![obs_t, a], 1));
        let loss = q.mean().neg() + l2_of(&actor_mlp);
        let burn_loss = f64::from(values(loss.clone().reshape([1, 1]))[0]);
        assert!((burn_loss - ours_loss).abs() < 1e-4 * (1.0 + ours_loss.abs()));
        close(
            &ours,
            &grads_of(&actor_mlp, &loss.backward()),
            "actor gradient",
        );

        // A step moves the actor and the critic, and the targets softly behind them.
        let mut replay = Replay::new(s.transitions.clone(), 64, 0.4, 1e-3, 1.0).unwrap();
        let stats = d.train_step(&mut replay, 0.6, &mut rng).unwrap();
        assert!(stats.loss.is_finite() && stats.actor_loss.is_finite());
        assert_ne!(d.critics[0], critic_before);
        assert_ne!(d.actor, actor_before);
        let moved = |t: &[f32], o: &[f32], before: &[f32]| {
            t.iter()
                .zip(o)
                .zip(before)
                .all(|((t, o), b)| (t - (b + config.tau as f32 * (o - b))).abs() < 1e-6)
        };
        assert!(moved(&d.critic_targets[0], &d.critics[0], &critic_before));
        assert!(moved(&d.actor_target, &d.actor, &actor_before));
    }

    /// The acting agent's deterministic action is the actor's, mapped into the bounds.
    #[test]
    fn the_acting_agent_acts_as_the_actor() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let device = Device::flex();
        let mut d = Ddpgfd::new(
            4,
            (2, -2.0, 3.0),
            &[64, 64],
            0.99,
            DdpgfdConfig::default(),
            &device,
        );
        d.actor
            .iter_mut()
            .for_each(|p| *p += rng.random_range(-0.3..0.3));
        let obs: Vec<f32> = (0..20).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut acts = Vec::new();
        d.act(&d.actor.clone(), &obs, &mut Tape::default(), &mut acts);
        let agent = d.acting_agent(0.1);
        assert_eq!(agent.params.len(), agent.layout.param_count());
        let mut decision = pofd_core::policy::agent::Decision::default();
        agent.decide(&obs, true, &mut rng, &mut decision);
        for (env, a) in decision.env_actions.iter().zip(&acts) {
            let want = -2.0 + 2.5 * (f64::from(*a) + 1.0);
            assert!((env - want).abs() < 1e-5, "{env} vs {want}");
        }
        let mut back = Vec::new();
        let env: Vec<f32> = decision.env_actions.iter().map(|&x| x as f32).collect();
        d.normalise(&env, &mut back);
        close(&back, &acts, "normalised actions");
    }
}
