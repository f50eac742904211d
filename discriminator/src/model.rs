//! D_w(s, a): an MLP (tanh, 2 x 100 by default) on concat(normalised obs, action) giving one
//! logit; discrete actions enter one-hot, continuous ones clipped to the action bounds. Its
//! parameters are flat, in [`MlpShape`]'s order, like the policy's.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::Error;
use pofd_core::policy::ActionKind;
use pofd_core::policy::dense::MlpShape;
use pofd_core::policy::mlp::{Mlp, fast_tanh};
use serde::{Deserialize, Serialize};

use crate::shaping::softplus;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiscriminatorConfig {
    pub hidden: Vec<usize>,
    pub lr: f64,
    /// Adam steps per iteration (the paper's discriminator steps).
    pub steps: usize,
    pub minibatch: usize,
    /// Share of expert pairs in a minibatch.
    pub expert_fraction: f64,
    /// Weight of the gradient penalty `E ||d logit / d input||^2` on each minibatch (0: off).
    /// It keeps D smooth, so it cannot become so sure that the shaping reward saturates.
    pub gradient_penalty: f64,
    /// D also judges the absorbing state an episode enters when it terminates (not when it
    /// is cut off), and the shaping term is `log((1 - D) / D) = -logit` instead of `-log D`,
    /// as Kostrikov et al. (2019) correct GAIL: `-log D` is positive on every step, so on an
    /// env that ends when the agent fails it pays for staying alive whatever the
    /// demonstration did, and with the absorbing state alone it pays as much for ending.
    /// The learner adds the column that marks the state; the policy earns the state's
    /// discounted reward at termination.
    pub absorbing: bool,
}

impl Default for DiscriminatorConfig {
    fn default() -> Self {
        DiscriminatorConfig {
            hidden: vec![100, 100],
            lr: 3e-4,
            steps: 1,
            minibatch: 256,
            expert_fraction: 0.5,
            gradient_penalty: 0.0,
            absorbing: false,
        }
    }
}

impl DiscriminatorConfig {
    /// Validates once; the error names the key.
    pub fn check(&self) -> Result<(), Error> {
        let bad = |msg: String| Err(Error::Config(format!("discriminator.{msg}")));
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return bad(format!(
                "hidden must list 1 or more layer widths in 1..=4096, got {:?}",
                self.hidden
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be a positive number, got {}", self.lr));
        }
        if self.steps == 0 || self.steps > 10_000 {
            return bad(format!("steps must be in 1..=10000, got {}", self.steps));
        }
        if self.minibatch < 2 {
            return bad(format!(
                "minibatch must be at least 2 (one pair of each class), got {}",
                self.minibatch
            ));
        }
        if !(self.expert_fraction > 0.0 && self.expert_fraction < 1.0) {
            return bad(format!(
                "expert_fraction must be in (0, 1), got {}",
                self.expert_fraction
            ));
        }
        if !(self.gradient_penalty.is_finite() && self.gradient_penalty >= 0.0) {
            return bad(format!(
                "gradient_penalty must be a non-negative number, got {}",
                self.gradient_penalty
            ));
        }
        Ok(())
    }
}

/// D's layer sizes: the input row (observation, action) to one logit.
pub fn shape(obs_dim: usize, kind: ActionKind, config: &DiscriminatorConfig) -> MlpShape {
    MlpShape::new(obs_dim + kind.out_dim(), &config.hidden, 1)
}

/// D as a burn module: its initialisation (orthogonal, gain 1 on the logit), the record that
/// checkpoints before format 6 hold, and, in the tests, the autodiff reference of the
/// hand-written update. Training runs over flat parameters ([`crate::train`]).
#[derive(Module, Debug)]
pub struct Discriminator {
    pub net: Mlp,
}

impl Discriminator {
    pub fn new(shape: &MlpShape, device: &Device) -> Discriminator {
        Discriminator {
            net: Mlp::new(&shape.0, 1.0, device),
        }
    }

    /// D's loss on input rows `[B, width]` against labels (1: policy), in burn: binary
    /// cross-entropy on the logits plus `penalty_weight` times the mean squared input
    /// gradient, written out by the chain rule (burn has no double backward; in this form
    /// the gradient is an expression autodiff can differentiate). The reference the
    /// hand-written step is tested and timed against.
    pub fn reference_loss(&self, rows: &[f32], labels: &[f32], penalty_weight: f64) -> Tensor<1> {
        let device = self.net.layers[0].weight.device();
        let b = labels.len();
        let input =
            Tensor::<2>::from_data(TensorData::new(rows.to_vec(), [b, rows.len() / b]), &device);
        let layers = &self.net.layers;
        let last = layers.len() - 1;
        let (mut x, mut hidden) = (input, Vec::new());
        for layer in &layers[..last] {
            x = fast_tanh(layer.forward(x));
            hidden.push(x.clone());
        }
        let logits = layers[last].forward(x).reshape([b]);
        // d logit / d h_last = W_last^T on every row, then back through each tanh layer.
        let mut grad = layers[last].weight.val().transpose().repeat_dim(0, b);
        for (layer, h) in layers[..last].iter().zip(&hidden).rev() {
            let dz = grad * h.clone().square().neg().add_scalar(1.0);
            grad = dz.matmul(layer.weight.val().transpose());
        }
        let y = Tensor::<1>::from_data(TensorData::new(labels.to_vec(), [b]), &device);
        let bce = (y.clone() * softplus(logits.clone().neg())
            + y.neg().add_scalar(1.0) * softplus(logits))
        .mean();
        bce + grad
            .square()
            .sum_dim(1)
            .mean()
            .reshape([1])
            .mul_scalar(penalty_weight)
    }
}

/// Builds the network input rows: normalised obs then the action (one-hot if discrete,
/// clipped to the bounds if continuous: the env only ever sees clipped actions, and expert
/// actions are recorded as the env saw them, so unclipped policy samples would give D a
/// feature that has nothing to do with behaviour).
pub fn input_rows(
    obs: &[f32],
    actions: &[f32],
    obs_dim: usize,
    kind: ActionKind,
) -> (Vec<f32>, usize) {
    let n = obs.len() / obs_dim;
    let width = obs_dim + kind.out_dim();
    let mut rows = Vec::with_capacity(n * width);
    for i in 0..n {
        rows.extend_from_slice(&obs[i * obs_dim..(i + 1) * obs_dim]);
        match kind {
            ActionKind::Discrete { n: k } => {
                let at = rows.len();
                rows.resize(at + k, 0.0);
                rows[at + (actions[i] as usize).min(k - 1)] = 1.0;
            }
            ActionKind::Gaussian { dim, low, high } => rows.extend(
                actions[i * dim..(i + 1) * dim]
                    .iter()
                    .map(|&a| a.clamp(low as f32, high as f32)),
            ),
        }
    }
    (rows, width)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn continuous_actions_are_clipped_and_bad_config_is_named() {
        let kind = ActionKind::Gaussian {
            dim: 1,
            low: -0.4,
            high: 0.4,
        };
        let (rows, width) = input_rows(&[1.0, 2.0], &[3.0, -3.0], 1, kind);
        assert_eq!(width, 2);
        assert_eq!(rows, [1.0, 0.4, 2.0, -0.4]);
        type Mutation = fn(&mut DiscriminatorConfig);
        let cases: [(Mutation, &str); 5] = [
            (|c| c.lr = -1.0, "discriminator.lr"),
            (|c| c.minibatch = 1, "discriminator.minibatch"),
            (|c| c.expert_fraction = 1.0, "discriminator.expert_fraction"),
            (
                |c| c.gradient_penalty = f64::NAN,
                "discriminator.gradient_penalty",
            ),
            (|c| c.hidden = vec![], "discriminator.hidden"),
        ];
        for (mutate, key) in cases {
            let mut c = DiscriminatorConfig::default();
            mutate(&mut c);
            let err = c.check().unwrap_err().to_string();
            assert!(err.contains(key), "{key}: {err}");
        }
    }
}
