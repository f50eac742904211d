//! The actor-critic: a policy network (logits, or Gaussian means with a learnable
//! state-independent log-std) and a separate value network, as Stable-Baselines3's
//! `MlpPolicy` builds them for PPO. [`ActorCritic`] is the burn module (initialisation,
//! autodiff); [`Agent`] the same parameters flat, for acting and PPO's hand-written steps.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::dense::{MlpShape, Tape};
use super::distribution::{sample_categorical, sample_gaussian, squashed_draw};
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

/// How the policy network's output becomes an action: the on-policy methods sample the
/// distribution it parameterises; the off-policy ones read it as action values and explore
/// around their greedy choice.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Acting {
    /// Sample the categorical / Gaussian distribution (deterministic: its mode).
    #[default]
    Sample,
    /// The outputs are Q-values: the greedy action, or with probability `epsilon` (when not
    /// deterministic) one drawn uniformly (DQN's epsilon-greedy exploration).
    Greedy { epsilon: f64 },
    /// The outputs are a deterministic policy's pre-squash action: `tanh` maps it into the
    /// bounds, and (when not deterministic) Gaussian noise of standard deviation `noise`
    /// times half the bounds' range is added before clipping (DDPG's exploration).
    Deterministic { noise: f64 },
    /// The outputs are a tanh-squashed Gaussian's means then raw log-stds (SAC's policy,
    /// `2 x dim` wide, no separate log-std): the action is the bounds' centre plus half the
    /// range times tanh(mean + std z) (deterministic: tanh(mean)).
    Squashed,
    /// Continuous actions drawn uniformly in the bounds whatever the network says
    /// (deterministic: the bounds' centre): how SAC and RLPD fill their memory before
    /// learning starts.
    Uniform,
}

/// DDPG's squashed action in the bounds: the centre plus half the range times `tanh(out)`.
pub fn squash(out: f32, low: f64, high: f64) -> f64 {
    let half = 0.5 * (high - low);
    low + half + half * f64::from(out).tanh()
}

/// Network shapes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// Hidden layer widths, shared by the policy and the value network.
    pub hidden: Vec<usize>,
    /// Initial log standard deviation of Gaussian policies.
    pub init_log_std: f64,
    /// Whether the value network also sees the sparse reward's own state (TYPE3: the units
    /// still to go to the next milestone), which the observation does not show. Only the
    /// critic: the policy, and so a served policy, acts on the observation alone. No effect
    /// under GAIL, whose reward does not read the sparse reward.
    pub critic_reward_state: bool,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            hidden: vec![64, 64],
            init_log_std: 0.0,
            critic_reward_state: false,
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
    /// A fresh network; the value network reads `reward_state_dim` entries past the
    /// observation.
    pub fn new(
        obs_dim: usize,
        reward_state_dim: usize,
        kind: ActionKind,
        config: &PolicyConfig,
        device: &Device,
    ) -> Self {
        let layout = Layout::new(kind, obs_dim, reward_state_dim, &config.hidden);
        let log_std = match kind {
            ActionKind::Gaussian { dim, .. } => Some(Param::from_data(
                TensorData::new(vec![config.init_log_std as f32; dim], [dim]),
                device,
            )),
            ActionKind::Discrete { .. } => None,
        };
        ActorCritic {
            // Small output gain: the initial policy is near-uniform / near-zero-mean.
            policy: Mlp::new(&layout.policy.0, 0.01, device),
            log_std,
            value: Mlp::new(&layout.value.0, 1.0, device),
        }
    }

    /// Policy outputs `[B, out]` for normalised observations `[B, obs]`, and values `[B]`
    /// for the critic's inputs `[B, obs + reward state]` (the observations themselves when
    /// the critic sees no reward state).
    pub fn forward(&self, obs: Tensor<2>, critic_obs: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let [b, _] = obs.dims();
        let out = self.policy.forward(obs);
        let value = self.value.forward(critic_obs).reshape([b]);
        (out, value)
    }
}

/// The critic's input rows: `obs` itself when it reads no reward state (`k` = 0), else each
/// observation row (`obs_dim` wide) then its row of the sparse reward's state (`k` wide),
/// built in `buf`.
pub fn critic_input<'a>(
    obs: &'a [f32],
    obs_dim: usize,
    states: &[f32],
    k: usize,
    buf: &'a mut Vec<f32>,
) -> &'a [f32] {
    if k == 0 {
        return obs;
    }
    buf.clear();
    for (row, state) in obs.chunks_exact(obs_dim).zip(states.chunks_exact(k)) {
        buf.extend_from_slice(row);
        buf.extend_from_slice(state);
    }
    buf
}

/// What the policy chose for a batch of observations.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decision {
    /// The sampled actions as stored (unclipped; an index for discrete), `B x action_dim`.
    pub actions: Vec<f64>,
    /// The actions as the env gets them (Gaussian samples clipped to the bounds).
    pub env_actions: Vec<f64>,
    pub log_probs: Vec<f64>,
    /// Filled by [`Agent::value_into`], not by [`Agent::decide`].
    pub values: Vec<f64>,
    /// The forward passes' activations, kept so that acting allocates nothing once warm.
    tape: Tape,
}

/// Where each part of an [`Agent`]'s flat parameters is.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub policy: MlpShape,
    pub value: MlpShape,
    /// Entries of the log-std (0 for categorical policies).
    pub log_std: usize,
}

impl Layout {
    pub fn new(
        kind: ActionKind,
        obs_dim: usize,
        reward_state_dim: usize,
        hidden: &[usize],
    ) -> Layout {
        Layout::acting(kind, Acting::Sample, obs_dim, reward_state_dim, hidden)
    }

    /// The layout of a policy that acts by `acting`: a squashed Gaussian's network outputs
    /// its log-stds beside its means, so it has twice the outputs and no log-std vector.
    pub fn acting(
        kind: ActionKind,
        acting: Acting,
        obs_dim: usize,
        reward_state_dim: usize,
        hidden: &[usize],
    ) -> Layout {
        let (out, log_std) = match (kind, acting) {
            (ActionKind::Gaussian { dim, .. }, Acting::Squashed) => (2 * dim, 0),
            (ActionKind::Gaussian { dim, .. }, _) => (dim, dim),
            (ActionKind::Discrete { n }, _) => (n, 0),
        };
        Layout {
            policy: MlpShape::new(obs_dim, hidden, out),
            value: MlpShape::new(obs_dim + reward_state_dim, hidden, 1),
            log_std,
        }
    }

    pub fn param_count(&self) -> usize {
        self.policy.param_count() + self.log_std + self.value.param_count()
    }

    /// `params` (or gradients in the same layout) as (policy, log-std, value).
    pub fn split<'a>(&self, params: &'a [f32]) -> (&'a [f32], &'a [f32], &'a [f32]) {
        let (policy, rest) = params.split_at(self.policy.param_count());
        let (log_std, value) = rest.split_at(self.log_std);
        (policy, log_std, value)
    }

    pub fn split_mut<'a>(
        &self,
        params: &'a mut [f32],
    ) -> (&'a mut [f32], &'a mut [f32], &'a mut [f32]) {
        let (policy, rest) = params.split_at_mut(self.policy.param_count());
        let (log_std, value) = rest.split_at_mut(self.log_std);
        (policy, log_std, value)
    }
}

/// An actor-critic's parameters, flat, with its action space: what acts in rollouts and
/// what PPO updates.
#[derive(Debug, Clone, PartialEq)]
pub struct Agent {
    pub kind: ActionKind,
    pub obs_dim: usize,
    /// Where each part of `params` is (kept, not rebuilt for every action).
    pub layout: Layout,
    pub acting: Acting,
    /// Policy layers (weight `[in, out]` row-major, then bias), the log-std (Gaussian), then
    /// the value layers.
    pub params: Vec<f32>,
}

fn tensor_values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("parameters are f32")
}

impl Agent {
    /// A freshly initialised agent (burn's orthogonal initialisation) whose critic reads
    /// `reward_state_dim` entries of the sparse reward's state past the observation.
    pub fn new(
        spec: &EnvSpec,
        reward_state_dim: usize,
        config: &PolicyConfig,
        device: &Device,
    ) -> Agent {
        let kind = ActionKind::of(spec);
        let net = ActorCritic::new(spec.obs_dim, reward_state_dim, kind, config, device);
        Agent::of(&net, kind)
    }

    /// The parameters of a burn actor-critic.
    pub fn of(net: &ActorCritic, kind: ActionKind) -> Agent {
        let mut params = net.policy.flat_params();
        if let Some(ls) = &net.log_std {
            params.extend(tensor_values(ls.val()));
        }
        params.extend(net.value.flat_params());
        let sizes = net.policy.sizes();
        let reward_state_dim = net.value.sizes()[0] - sizes[0];
        let hidden = &sizes[1..sizes.len() - 1];
        Agent::from_params(kind, sizes[0], reward_state_dim, hidden, params)
    }

    /// An agent of these spaces and hidden widths over `params` (in [`Layout`]'s order).
    pub fn from_params(
        kind: ActionKind,
        obs_dim: usize,
        reward_state_dim: usize,
        hidden: &[usize],
        params: Vec<f32>,
    ) -> Agent {
        Agent {
            kind,
            obs_dim,
            layout: Layout::new(kind, obs_dim, reward_state_dim, hidden),
            acting: Acting::Sample,
            params,
        }
    }

    /// A squashed-Gaussian agent (SAC's) over `params` in [`Layout::acting`]'s order.
    pub fn squashed(kind: ActionKind, obs_dim: usize, hidden: &[usize], params: Vec<f32>) -> Agent {
        Agent {
            kind,
            obs_dim,
            layout: Layout::acting(kind, Acting::Squashed, obs_dim, 0, hidden),
            acting: Acting::Squashed,
            params,
        }
    }

    /// Entries of the sparse reward's state the critic reads past the observation.
    pub fn reward_state_dim(&self) -> usize {
        self.layout.value.0[0] - self.obs_dim
    }

    /// Width of the critic's input rows: the observation, then the reward state.
    pub fn critic_dim(&self) -> usize {
        self.layout.value.0[0]
    }

    /// The hidden layer widths.
    pub fn hidden(&self) -> &[usize] {
        let sizes = &self.layout.policy.0;
        &sizes[1..sizes.len() - 1]
    }

    /// The same parameters as a burn actor-critic on `device`.
    pub fn to_net(&self, device: &Device) -> ActorCritic {
        let layout = &self.layout;
        let (policy, log_std, value) = layout.split(&self.params);
        let mlp = |shape: &MlpShape, params: &[f32]| Mlp::from_flat(params, &shape.0, device);
        ActorCritic {
            policy: mlp(&layout.policy, policy),
            log_std: (!log_std.is_empty()).then(|| {
                Param::from_data(TensorData::new(log_std.to_vec(), [log_std.len()]), device)
            }),
            value: mlp(&layout.value, value),
        }
    }

    /// Values of the critic's input rows (`B x critic_dim`: the normalised observation,
    /// then the reward state).
    pub fn values(&self, critic_obs: &[f32]) -> Vec<f64> {
        let mut out = Decision::default();
        self.value_into(critic_obs, &mut out);
        out.values
    }

    /// [`Agent::values`] into `out.values`, reusing its buffers.
    pub fn value_into(&self, critic_obs: &[f32], out: &mut Decision) {
        out.values.clear();
        if critic_obs.is_empty() {
            return;
        }
        let layout = &self.layout;
        let rows = critic_obs.len() / self.critic_dim();
        let params = layout.split(&self.params).2;
        layout
            .value
            .forward(params, critic_obs, rows, &mut out.tape);
        out.values
            .extend(out.tape.output().iter().map(|&v| f64::from(v)));
    }

    /// Chooses actions for `obs` (normalised, `B x obs_dim`), sampled or deterministic.
    pub fn decide(&self, obs: &[f32], deterministic: bool, rng: &mut impl Rng, out: &mut Decision) {
        let b = obs.len() / self.obs_dim;
        let layout = &self.layout;
        let (policy, log_std, _) = layout.split(&self.params);
        layout.policy.forward(policy, obs, b, &mut out.tape);
        let policy_out = out.tape.output();
        let k = self.kind.out_dim();
        let a = self.kind.action_dim();
        out.actions.resize(b * a, 0.0);
        out.env_actions.resize(b * a, 0.0);
        out.log_probs.resize(b, 0.0);
        match (self.kind, self.acting) {
            (ActionKind::Discrete { n }, Acting::Greedy { epsilon }) => {
                let epsilon = if deterministic { 0.0 } else { epsilon };
                for i in 0..b {
                    let q = &policy_out[i * k..(i + 1) * k];
                    let greedy = argmax(q);
                    let index = if epsilon > 0.0 && rng.random::<f64>() < epsilon {
                        rng.random_range(0..n)
                    } else {
                        greedy
                    };
                    // The behaviour policy's probability of what it did.
                    let p = epsilon / n as f64 + if index == greedy { 1.0 - epsilon } else { 0.0 };
                    out.actions[i] = index as f64;
                    out.env_actions[i] = index as f64;
                    out.log_probs[i] = p.ln();
                }
            }
            (ActionKind::Discrete { .. }, _) => {
                for i in 0..b {
                    let (index, lp) =
                        sample_categorical(&policy_out[i * k..(i + 1) * k], deterministic, rng);
                    out.actions[i] = index as f64;
                    out.env_actions[i] = index as f64;
                    out.log_probs[i] = lp;
                }
            }
            (ActionKind::Gaussian { low, high, .. }, Acting::Deterministic { noise }) => {
                let scale = if deterministic {
                    0.0
                } else {
                    noise * 0.5 * (high - low)
                };
                for (i, &out_i) in policy_out.iter().enumerate().take(b * a) {
                    let z: f64 = if scale > 0.0 {
                        rng.sample(StandardNormal)
                    } else {
                        0.0
                    };
                    let x = (squash(out_i, low, high) + scale * z).clamp(low, high);
                    out.actions[i] = x;
                    out.env_actions[i] = x;
                }
                // A density nothing reads off-policy.
                out.log_probs.fill(0.0);
            }
            (ActionKind::Gaussian { low, high, dim }, Acting::Uniform) => {
                for i in 0..b * a {
                    let x = if deterministic {
                        0.5 * (low + high)
                    } else {
                        rng.random_range(low..=high)
                    };
                    out.actions[i] = x;
                    out.env_actions[i] = x;
                }
                out.log_probs.fill(-(dim as f64) * (high - low).ln());
            }
            (ActionKind::Gaussian { low, high, .. }, Acting::Squashed) => {
                let half = 0.5 * (high - low);
                for i in 0..b {
                    let row = &policy_out[i * 2 * a..(i + 1) * 2 * a];
                    let (means, raw_log_stds) = row.split_at(a);
                    out.log_probs[i] = 0.0;
                    for j in 0..a {
                        let z: f32 = if deterministic {
                            0.0
                        } else {
                            rng.sample(StandardNormal)
                        };
                        let draw = squashed_draw(means[j], raw_log_stds[j], z);
                        let x = (low + half + half * f64::from(draw.action)).clamp(low, high);
                        out.actions[i * a + j] = x;
                        out.env_actions[i * a + j] = x;
                        out.log_probs[i] += f64::from(draw.log_prob);
                    }
                }
            }
            (ActionKind::Gaussian { low, high, .. }, _) => {
                for i in 0..b {
                    let row = i * a..(i + 1) * a;
                    out.log_probs[i] = sample_gaussian(
                        &policy_out[row.clone()],
                        log_std,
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

/// The index of the largest entry (the first of equals).
pub fn argmax(xs: &[f32]) -> usize {
    xs.iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &x)| {
            if x > best.1 { (i, x) } else { best }
        })
        .0
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;
    use crate::policy::distribution::{categorical_log_prob_entropy, gaussian_log_prob_entropy};

    /// Acting by the flat parameters gives what burn's forward pass of the same network
    /// gives, and the parameters round-trip through the burn module exactly; also for a
    /// critic that reads the reward state past the observation.
    #[test]
    fn the_flat_agent_acts_as_the_burn_network_does() {
        let device = Device::flex();
        for (id, k) in [("Hopper-v4", 0), ("CartPole-v1", 0), ("Hopper-v4", 1)] {
            let spec = crate::env::spec(id).unwrap();
            let kind = ActionKind::of(spec);
            let agent = Agent::new(spec, k, &PolicyConfig::default(), &device);
            assert_eq!(
                (agent.reward_state_dim(), agent.critic_dim()),
                (k, spec.obs_dim + k)
            );
            let net = agent.to_net(&device);
            assert_eq!(Agent::of(&net, kind), agent, "{id}: round trip");
            let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
            let b = 6;
            let obs: Vec<f32> = (0..b * spec.obs_dim)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect();
            let critic_obs: Vec<f32> = obs
                .chunks_exact(spec.obs_dim)
                .flat_map(|row| row.iter().copied().chain((0..k).map(|_| 0.7)))
                .collect();
            let mut decision = Decision::default();
            agent.decide(&obs, false, &mut rng, &mut decision);
            agent.value_into(&critic_obs, &mut decision);
            let (out, values) = net.forward(
                Tensor::from_data(TensorData::new(obs.clone(), [b, spec.obs_dim]), &device),
                Tensor::from_data(
                    TensorData::new(critic_obs.clone(), [b, spec.obs_dim + k]),
                    &device,
                ),
            );
            let values: Vec<f32> = values.into_data().try_to_vec().unwrap();
            for (v, w) in decision.values.iter().zip(&values) {
                assert!((v - f64::from(*w)).abs() < 1e-5, "{id}: value {v} vs {w}");
            }
            assert_eq!(agent.values(&critic_obs), decision.values);
            if k > 0 {
                // The critic reads the reward state: another one gives other values.
                let other: Vec<f32> = critic_obs
                    .chunks_exact(spec.obs_dim + k)
                    .flat_map(|row| row[..spec.obs_dim].iter().copied().chain([-0.7]))
                    .collect();
                assert_ne!(
                    agent.values(&other),
                    decision.values,
                    "{id}: reward state unread"
                );
            }
            let k = kind.out_dim();
            let actions = match kind {
                ActionKind::Discrete { n } => {
                    let mut one_hot = vec![0f32; b * n];
                    for (i, a) in decision.actions.iter().enumerate() {
                        one_hot[i * n + *a as usize] = 1.0;
                    }
                    one_hot
                }
                ActionKind::Gaussian { .. } => decision.actions.iter().map(|&a| a as f32).collect(),
            };
            let actions = Tensor::from_data(TensorData::new(actions, [b, k]), &device);
            let log_probs = match kind {
                ActionKind::Discrete { .. } => categorical_log_prob_entropy(out, actions).0,
                ActionKind::Gaussian { .. } => {
                    gaussian_log_prob_entropy(out, net.log_std.unwrap().val(), actions).0
                }
            };
            let log_probs: Vec<f32> = log_probs.into_data().try_to_vec().unwrap();
            for (a, b) in decision.log_probs.iter().zip(&log_probs) {
                assert!(
                    (a - f64::from(*b)).abs() < 1e-4,
                    "{id}: log-prob {a} vs {b}"
                );
            }
        }
    }

    /// Deterministic acting squashes the output into the bounds, and explores around that
    /// action with noise of the stated scale, clipped to the bounds.
    #[test]
    fn deterministic_acting_squashes_and_adds_scaled_noise() {
        let spec = crate::env::spec("Hopper-v4").unwrap();
        let ActionKind::Gaussian { low, high, .. } = ActionKind::of(spec) else {
            unreachable!()
        };
        let mut agent = Agent::new(spec, 0, &PolicyConfig::default(), &Device::flex());
        let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
        let obs: Vec<f32> = (0..2000 * spec.obs_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut d = Decision::default();
        agent.acting = Acting::Deterministic { noise: 0.2 };
        agent.decide(&obs, true, &mut rng, &mut d);
        let (policy, _, _) = agent.layout.split(&agent.params);
        let mut tape = Tape::default();
        agent.layout.policy.forward(policy, &obs, 2000, &mut tape);
        for (a, &out) in d.actions.iter().zip(tape.output()) {
            assert!((a - squash(out, low, high)).abs() < 1e-12);
        }
        let mean = d.actions.clone();
        agent.decide(&obs, false, &mut rng, &mut d);
        assert_eq!(d.actions, d.env_actions);
        assert!(d.actions.iter().all(|a| (low..=high).contains(a)));
        // Noise of 0.2 x half the range, where the clip does not bite.
        let inside: Vec<f64> = d
            .actions
            .iter()
            .zip(&mean)
            .filter(|&(_, m)| m.abs() < 0.3 * high)
            .map(|(a, m)| a - m)
            .collect();
        let sd = (inside.iter().map(|x| x * x).sum::<f64>() / inside.len() as f64).sqrt();
        let want = 0.2 * 0.5 * (high - low);
        assert!((sd - want).abs() < 0.1 * want, "noise sd {sd}, want {want}");
    }

    /// Greedy acting takes the largest output, or with probability epsilon a uniform action,
    /// and reports the behaviour policy's log-probability of what it took.
    #[test]
    fn greedy_acting_explores_with_probability_epsilon() {
        let spec = crate::env::spec("CartPole-v1").unwrap();
        let mut agent = Agent::new(spec, 0, &PolicyConfig::default(), &Device::flex());
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let obs: Vec<f32> = (0..4000 * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut d = Decision::default();
        agent.acting = Acting::Greedy { epsilon: 0.0 };
        agent.decide(&obs, false, &mut rng, &mut d);
        let greedy = d.actions.clone();
        assert!(d.log_probs.iter().all(|&lp| lp == 0.0));
        agent.acting = Acting::Greedy { epsilon: 0.5 };
        agent.decide(&obs, true, &mut rng, &mut d);
        assert_eq!(d.actions, greedy, "deterministic is greedy");
        agent.decide(&obs, false, &mut rng, &mut d);
        let other = d
            .actions
            .iter()
            .zip(&greedy)
            .filter(|(a, g)| a != g)
            .count();
        // Half explore, and half of those pick the other of CartPole's two actions.
        assert!((800..1200).contains(&other), "{other} of 4000 differ");
        for (a, (g, lp)) in d.actions.iter().zip(greedy.iter().zip(&d.log_probs)) {
            let p = if a == g { 0.75 } else { 0.25 };
            assert!((lp - f64::ln(p)).abs() < 1e-12);
        }
    }
}
