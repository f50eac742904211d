//! DQfD (Hester et al. 2018) over flat parameters: a dueling Q-network (one MLP whose last
//! layer gives V and the advantages), double-DQN targets from a target network, and the
//! loss [`objective`] writes once:
//!
//! J(Q) = J_DQ + lambda_n J_n + lambda_e J_E + l2 |theta|^2, each transition's part weighted
//! by its importance weight, where J_DQ and J_n are Huber losses against the 1-step and
//! n-step double-DQN targets and J_E = max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E) is the
//! large-margin loss on the demonstration's transitions.

use burn::tensor::Device;
use pofd_core::policy::agent::argmax;
use pofd_core::policy::dense::{MlpShape, Tape};
use pofd_core::policy::mlp::Mlp;
use pofd_core::policy::{Acting, ActionKind, Agent};
use rand::Rng;

use super::config::DqfdConfig;
use super::replay::{Replay, Sample, Transitions};
use super::{Cadence, Method, OffPolicyStats, Parts, PartsMut};
use crate::Error;
use pofd_core::adam::Adam;
use pofd_core::adam::clip_global_norm;

/// The dueling head over an MLP's outputs `[V, A_1..A_n]`: Q_a = V + A_a - mean(A).
fn dueling(out: &[f32], n: usize, q: &mut Vec<f32>) {
    q.clear();
    for row in out.chunks_exact(n + 1) {
        let (v, a) = (row[0], &row[1..]);
        let mean = a.iter().sum::<f32>() / n as f32;
        q.extend(a.iter().map(|&x| v + x - mean));
    }
}

/// The gradient at the MLP's outputs from the gradient at the Q-values.
fn dueling_backward(dq: &[f32], n: usize, d_out: &mut Vec<f32>) {
    d_out.clear();
    for g in dq.chunks_exact(n) {
        let sum: f32 = g.iter().sum();
        d_out.push(sum);
        d_out.extend(g.iter().map(|&x| x - sum / n as f32));
    }
}

fn huber(x: f32) -> (f32, f32) {
    if x.abs() < 1.0 {
        (0.5 * x * x, x)
    } else {
        (x.abs() - 0.5, x.signum())
    }
}

/// The targets of one draw: y_1 = r + gamma (1 - terminal) Q'(s', argmax Q(s')) and the
/// n-step y_n the same way from s_{t+m} with gamma^m.
pub struct Targets {
    pub one: Vec<f32>,
    pub n: Vec<f32>,
}

/// What [`objective`] returns: the loss, its gradient at Q(s, .), the 1-step TD errors.
pub struct Objective {
    pub loss: f64,
    pub dq: Vec<f32>,
    pub td: Vec<f32>,
    pub n_td: Vec<f32>,
    pub margin: f64,
    pub q_taken: f64,
}

/// DQfD's objective on a draw, without its L2 term (added over the parameters by the
/// caller): the mean over the draw of importance weight x (Huber(y_1 - Q(s, a)) + lambda_n
/// Huber(y_n - Q(s, a)) + lambda_e [demo] J_E), with `q` = Q(s, .) `[B, n]`.
pub fn objective(
    q: &[f32],
    n: usize,
    sample: &Sample,
    targets: &Targets,
    config: &DqfdConfig,
) -> Objective {
    let b = sample.rows.len();
    let mut o = Objective {
        loss: 0.0,
        dq: vec![0.0; b * n],
        td: vec![0.0; b],
        n_td: vec![0.0; b],
        margin: 0.0,
        q_taken: 0.0,
    };
    let (lambda_n, lambda_e, margin) = (
        config.lambda_n as f32,
        config.lambda_e as f32,
        config.margin as f32,
    );
    for i in 0..b {
        let (row, g) = (&q[i * n..(i + 1) * n], &mut o.dq[i * n..(i + 1) * n]);
        let a = sample.transitions.actions[i] as usize;
        let w = sample.weights[i] / b as f32;
        let (l1, d1) = huber(row[a] - targets.one[i]);
        let (ln, dn) = huber(row[a] - targets.n[i]);
        o.td[i] = targets.one[i] - row[a];
        o.n_td[i] = targets.n[i] - row[a];
        o.q_taken += f64::from(row[a]);
        let mut loss = l1 + lambda_n * ln;
        g[a] += w * (d1 + lambda_n * dn);
        if sample.is_demo[i] && lambda_e > 0.0 {
            let shifted: Vec<f32> = (0..n)
                .map(|k| row[k] + if k == a { 0.0 } else { margin })
                .collect();
            let best = argmax(&shifted);
            let j_e = shifted[best] - row[a];
            o.margin += f64::from(j_e);
            loss += lambda_e * j_e;
            g[best] += w * lambda_e;
            g[a] -= w * lambda_e;
        }
        o.loss += f64::from(w * loss);
    }
    o.q_taken /= b as f64;
    o
}

/// The Q-network, its target and Adam.
pub struct Dqfd {
    pub config: DqfdConfig,
    gamma: f64,
    actions: usize,
    hidden: Vec<usize>,
    /// `[obs, hidden..., 1 + actions]`.
    shape: MlpShape,
    pub online: Vec<f32>,
    pub target: Vec<f32>,
    pub adam: Adam,
    /// Gradient steps taken.
    pub updates: u64,
    tape: Tape,
    next_tape: Tape,
}

impl Dqfd {
    /// A fresh Q-network (orthogonal initialisation, as the policy's).
    pub fn new(
        obs_dim: usize,
        actions: usize,
        hidden: &[usize],
        gamma: f64,
        config: DqfdConfig,
        device: &Device,
    ) -> Dqfd {
        let shape = MlpShape::new(obs_dim, hidden, 1 + actions);
        let online = Mlp::new(&shape.0, 1.0, device).flat_params();
        Dqfd {
            config,
            gamma,
            actions,
            hidden: hidden.to_vec(),
            shape,
            target: online.clone(),
            online,
            adam: Adam::default(),
            updates: 0,
            tape: Tape::default(),
            next_tape: Tape::default(),
        }
    }

    pub fn param_count(&self) -> usize {
        self.shape.param_count()
    }

    /// Q-values `[rows, actions]` of `obs` under `params`.
    fn q_values(&self, params: &[f32], obs: &[f32], tape: &mut Tape, q: &mut Vec<f32>) {
        let rows = obs.len() / self.shape.0[0];
        self.shape.forward(params, obs, rows, tape);
        dueling(tape.output(), self.actions, q);
    }

    /// Double-DQN targets of a draw: the online network picks the next action, the target
    /// network values it.
    fn targets(&mut self, t: &Transitions) -> Targets {
        let b = t.len();
        let next: Vec<f32> = t.next_obs.iter().chain(&t.n_obs).copied().collect();
        let (mut online, mut target) = (Vec::new(), Vec::new());
        let mut tape = std::mem::take(&mut self.next_tape);
        self.q_values(&self.online, &next, &mut tape, &mut online);
        self.q_values(&self.target, &next, &mut tape, &mut target);
        self.next_tape = tape;
        let n = self.actions;
        let value = |row: usize| {
            let pick = argmax(&online[row * n..(row + 1) * n]);
            f64::from(target[row * n + pick])
        };
        let g = self.gamma;
        let one = (0..b)
            .map(|i| {
                let bootstrap = if t.terminal[i] { 0.0 } else { g * value(i) };
                (f64::from(t.rewards[i]) + bootstrap) as f32
            })
            .collect();
        let n_step = (0..b)
            .map(|i| {
                let bootstrap = if t.n_terminal[i] {
                    0.0
                } else {
                    g.powi(t.n_steps[i] as i32) * value(b + i)
                };
                (f64::from(t.n_returns[i]) + bootstrap) as f32
            })
            .collect();
        Targets { one, n: n_step }
    }

    /// One gradient step on a draw of `replay`.
    pub fn train_step(
        &mut self,
        replay: &mut Replay,
        beta: f64,
        rng: &mut impl Rng,
    ) -> Result<OffPolicyStats, Error> {
        let sample = replay.sample(self.config.minibatch, beta, rng);
        let targets = self.targets(&sample.transitions);
        let mut q = Vec::new();
        let mut tape = std::mem::take(&mut self.tape);
        self.q_values(&self.online, &sample.transitions.obs, &mut tape, &mut q);
        let o = objective(&q, self.actions, &sample, &targets, &self.config);
        let mut d_out = Vec::new();
        dueling_backward(&o.dq, self.actions, &mut d_out);
        let mut grads = vec![0f32; self.online.len()];
        self.shape
            .backward(&self.online, &tape, &mut d_out, &mut grads, &mut Vec::new());
        self.tape = tape;
        let l2 = self.config.l2 as f32;
        let mut penalty = 0.0f64;
        for (g, &p) in grads.iter_mut().zip(&self.online) {
            *g += 2.0 * l2 * p;
            penalty += f64::from(p * p);
        }
        let loss = o.loss + self.config.l2 * penalty;
        if !loss.is_finite() {
            return Err(Error::Diverged(format!(
                "DQfD gradient step {}: loss {loss}; the learner keeps the previous weights \
                 (a lower dqfd.lr may help)",
                self.updates + 1
            )));
        }
        clip_global_norm(&mut grads, self.config.max_grad_norm);
        self.adam.step(&mut self.online, &grads, self.config.lr);
        replay.update_priorities(&sample.rows, &o.td);
        self.updates += 1;
        if self.updates.is_multiple_of(self.config.target_every as u64) {
            self.target.copy_from_slice(&self.online);
        }
        let b = sample.rows.len() as f64;
        let demos = sample.is_demo.iter().filter(|&&d| d).count();
        let mean_abs = |v: &[f32]| v.iter().map(|x| f64::from(x.abs())).sum::<f64>() / b;
        Ok(OffPolicyStats {
            updates: 1,
            loss,
            td_error: mean_abs(&o.td),
            n_step_td_error: mean_abs(&o.n_td),
            q: o.q_taken,
            margin_loss: if demos > 0 {
                o.margin / demos as f64
            } else {
                0.0
            },
            demo_drawn: demos as f64 / b,
            beta,
            ..OffPolicyStats::default()
        })
    }

    /// The greedy policy actors run: the dueling head folded into the last layer (Q is
    /// linear in the last hidden layer), so that the agent's plain MLP outputs Q-values; its
    /// value network is zero (nothing reads it off-policy).
    pub fn acting_agent(&self, epsilon: f64) -> Agent {
        let n = self.actions;
        let layers: Vec<(usize, usize)> = self.shape.0.windows(2).map(|w| (w[0], w[1])).collect();
        let (inputs, _) = *layers.last().expect("an MLP has layers");
        let last_at = self.param_count() - (inputs * (n + 1) + n + 1);
        let mut params = self.online[..last_at].to_vec();
        let (w, bias) = self.online[last_at..].split_at(inputs * (n + 1));
        let fold = |row: &[f32], out: &mut Vec<f32>| {
            let mean = row[1..].iter().sum::<f32>() / n as f32;
            out.extend(row[1..].iter().map(|&a| row[0] + a - mean));
        };
        for row in w.chunks_exact(n + 1) {
            fold(row, &mut params);
        }
        fold(bias, &mut params);
        let obs_dim = self.shape.0[0];
        let kind = ActionKind::Discrete { n };
        let value = MlpShape::new(obs_dim, &self.hidden, 1).param_count();
        params.extend(std::iter::repeat_n(0.0, value));
        let mut agent = Agent::from_params(kind, obs_dim, 0, &self.hidden, params);
        agent.acting = Acting::Greedy { epsilon };
        agent
    }
}

impl Method for Dqfd {
    fn cadence(&self) -> Cadence {
        let c = &self.config;
        Cadence {
            minibatch: c.minibatch,
            learning_starts: c.learning_starts,
            updates_per_step: c.updates_per_step,
            pretrain_steps: c.pretrain_steps,
            lr: c.lr,
        }
    }

    fn train_step(
        &mut self,
        replay: &mut Replay,
        beta: f64,
        rng: &mut rand_pcg::Pcg64,
    ) -> Result<OffPolicyStats, Error> {
        Dqfd::train_step(self, replay, beta, rng)
    }

    fn exploration(&self, env_steps: u64, steps: u64) -> f64 {
        self.config.epsilon(env_steps, steps)
    }

    fn acting_agent(&self, epsilon: f64) -> Agent {
        Dqfd::acting_agent(self, epsilon)
    }

    fn parts(&self) -> Parts<'_> {
        Parts {
            networks: vec![&self.online, &self.target],
            optimizers: vec![&self.adam],
            updates: self.updates,
        }
    }

    fn parts_mut(&mut self) -> PartsMut<'_> {
        let n = self.online.len();
        PartsMut {
            networks: vec![&mut self.online, &mut self.target],
            optimizers: vec![(&mut self.adam, n)],
            updates: &mut self.updates,
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Tensor, TensorData};
    use rand::SeedableRng;

    use super::*;

    /// A draw of `b` random CartPole-shaped transitions, every other one the demonstration's.
    fn sample(b: usize, rng: &mut impl Rng) -> Sample {
        let mut t = Transitions::new(4, 1);
        for _ in 0..b {
            let o: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
            t.push(super::super::replay::TransitionRef {
                obs: &o,
                action: &[f32::from(rng.random_range(0u8..3))],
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
            is_demo: (0..b).map(|i| i % 2 == 0).collect(),
        }
    }

    /// The hand-written objective, dueling head and backward pass give burn's autodiff of
    /// the same loss (Huber TD terms, large margin, L2) on the same network.
    #[test]
    fn the_gradient_is_burn_s_autodiff_of_the_same_loss() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let device = Device::flex().autodiff();
        let (b, n) = (10, 3);
        let config = DqfdConfig {
            l2: 1e-2,
            ..DqfdConfig::default()
        };
        let dqfd = Dqfd::new(4, n, &[8, 6], 0.99, config.clone(), &device);
        let s = sample(b, &mut rng);
        // Targets far and near, so both sides of the Huber loss are in the draw.
        let targets = Targets {
            one: (0..b).map(|i| if i % 3 == 0 { 5.0 } else { 0.1 }).collect(),
            n: (0..b)
                .map(|i| if i % 4 == 0 { -4.0 } else { 0.2 })
                .collect(),
        };
        let mut q = Vec::new();
        let mut tape = Tape::default();
        let params = dqfd.online.clone();
        dqfd.q_values(&params, &s.transitions.obs, &mut tape, &mut q);
        let o = objective(&q, n, &s, &targets, &config);
        let mut d_out = Vec::new();
        dueling_backward(&o.dq, n, &mut d_out);
        let mut ours = vec![0f32; params.len()];
        dqfd.shape
            .backward(&params, &tape, &mut d_out, &mut ours, &mut Vec::new());
        let penalty: f32 = params.iter().map(|p| p * p).sum();
        ours.iter_mut()
            .zip(&params)
            .for_each(|(g, p)| *g += 2.0 * config.l2 as f32 * p);

        // burn: the same loss by tensors.
        let mlp = Mlp::from_flat(&params, &dqfd.shape.0, &device);
        let tensor = |v: Vec<f32>, shape: [usize; 2]| {
            Tensor::<2>::from_data(TensorData::new(v, shape), &device)
        };
        let out = mlp.forward(tensor(s.transitions.obs.clone(), [b, 4]));
        let v = out.clone().slice([0..b, 0..1]);
        let a = out.slice([0..b, 1..n + 1]);
        let q_t = v + a.clone() - a.mean_dim(1);
        let taken: Vec<usize> = s.transitions.actions.iter().map(|&x| x as usize).collect();
        let one_hot: Vec<f32> = (0..b * n)
            .map(|k| f32::from(u8::from(taken[k / n] == k % n)))
            .collect();
        let one_hot = tensor(one_hot, [b, n]);
        let q_a = (q_t.clone() * one_hot.clone()).sum_dim(1);
        let huber_t = |x: Tensor<2>| {
            let c = x.clone().clamp(-1.0, 1.0);
            c.clone().powf_scalar(2.0).mul_scalar(0.5) + x.abs() - c.abs()
        };
        let y1 = tensor(targets.one.clone(), [b, 1]);
        let yn = tensor(targets.n.clone(), [b, 1]);
        let demo: Vec<f32> = s.is_demo.iter().map(|&d| f32::from(u8::from(d))).collect();
        let margins = (one_hot.neg().add_scalar(1.0)).mul_scalar(config.margin);
        let j_e = (q_t + margins).max_dim(1) - q_a.clone();
        let per_row = huber_t(q_a.clone() - y1)
            + huber_t(q_a - yn).mul_scalar(config.lambda_n)
            + (j_e * tensor(demo, [b, 1])).mul_scalar(config.lambda_e);
        let weights = tensor(s.weights.clone(), [b, 1]);
        let mut loss = (per_row * weights).sum().div_scalar(b as f64);
        for layer in &mlp.layers {
            let w = layer.weight.val();
            let bias = layer.bias.as_ref().unwrap().val();
            loss = loss
                + (w.powf_scalar(2.0).sum() + bias.powf_scalar(2.0).sum()).mul_scalar(config.l2);
        }
        let burn_loss: f32 = loss.clone().into_data().try_to_vec::<f32>().unwrap()[0];
        let ours_loss = o.loss + config.l2 * f64::from(penalty);
        assert!(
            (f64::from(burn_loss) - ours_loss).abs() < 1e-4 * (1.0 + ours_loss.abs()),
            "{burn_loss} vs {ours_loss}"
        );
        let grads = loss.backward();
        let mut expected = Vec::new();
        for layer in &mlp.layers {
            expected.extend(
                layer
                    .weight
                    .grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap(),
            );
            let bias = layer.bias.as_ref().unwrap();
            expected.extend(
                bias.grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap(),
            );
        }
        for (k, (x, y)) in ours.iter().zip(&expected).enumerate() {
            assert!(
                (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                "gradient {k}: {x} vs {y}"
            );
        }
    }

    /// The folded policy actors get outputs the dueling Q-values themselves.
    #[test]
    fn the_acting_agent_outputs_the_q_values() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        let device = Device::flex();
        let mut dqfd = Dqfd::new(4, 3, &[8], 0.99, DqfdConfig::default(), &device);
        // Make the advantages' mean matter.
        dqfd.online
            .iter_mut()
            .for_each(|p| *p += rng.random_range(-0.5..0.5));
        let obs: Vec<f32> = (0..20).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut q = Vec::new();
        let params = dqfd.online.clone();
        dqfd.q_values(&params, &obs, &mut Tape::default(), &mut q);
        let agent = dqfd.acting_agent(0.1);
        let mut tape = Tape::default();
        let (policy, _, _) = agent.layout.split(&agent.params);
        agent.layout.policy.forward(policy, &obs, 5, &mut tape);
        for (a, b) in tape.output().iter().zip(&q) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert_eq!(agent.acting, Acting::Greedy { epsilon: 0.1 });
        assert_eq!(agent.params.len(), agent.layout.param_count());
    }
}
