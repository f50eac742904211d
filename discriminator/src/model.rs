//! D_w(s, a): an MLP (tanh, 2 x 100 by default) on concat(normalised obs, action) giving one
//! logit; discrete actions enter one-hot, continuous ones clipped to the action bounds.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::Error;
use pofd_core::policy::ActionKind;
use pofd_core::policy::mlp::{Mlp, fast_tanh};
use serde::{Deserialize, Serialize};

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

#[derive(Module, Debug)]
pub struct Discriminator {
    pub net: Mlp,
}

impl Discriminator {
    pub fn new(
        obs_dim: usize,
        kind: ActionKind,
        config: &DiscriminatorConfig,
        device: &Device,
    ) -> Discriminator {
        let mut sizes = vec![obs_dim + kind.out_dim()];
        sizes.extend(&config.hidden);
        sizes.push(1);
        Discriminator {
            net: Mlp::new(&sizes, 1.0, device),
        }
    }

    /// Logits `[B]` for inputs `[B, obs_dim + action width]`.
    pub fn logits(&self, input: Tensor<2>) -> Tensor<1> {
        let [b, _] = input.dims();
        self.net.forward(input).reshape([b])
    }

    /// Logits `[B]` and their gradients with respect to the inputs `[B, width]`, by the chain
    /// rule written out for the tanh MLP: burn has no double backward, and in this form the
    /// gradient is an ordinary expression that the optimiser can differentiate (for the
    /// gradient penalty).
    pub fn logits_and_input_gradients(&self, input: Tensor<2>) -> (Tensor<1>, Tensor<2>) {
        let [b, _] = input.dims();
        let layers = &self.net.layers;
        let last = layers.len() - 1;
        let mut hidden = Vec::with_capacity(last);
        let mut x = input;
        for layer in &layers[..last] {
            x = fast_tanh(layer.forward(x));
            hidden.push(x.clone());
        }
        let logits = layers[last].forward(x).reshape([b]);
        // d logit / d h_last = W_last^T for every row.
        let w_last = layers[last].weight.val().transpose(); // [1, H]
        let mut grad = w_last.repeat_dim(0, b); // [B, H]
        for (layer, h) in layers[..last].iter().zip(&hidden).rev() {
            let dz = grad * h.clone().square().neg().add_scalar(1.0);
            grad = dz.matmul(layer.weight.val().transpose());
        }
        (logits, grad)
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
                let mut one_hot = vec![0f32; k];
                one_hot[(actions[i] as usize).min(k - 1)] = 1.0;
                rows.extend(one_hot);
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

/// Uploads input rows to a device.
pub fn input_tensor(rows: Vec<f32>, width: usize, device: &Device) -> Tensor<2> {
    let n = rows.len() / width;
    Tensor::from_data(TensorData::new(rows, [n, width]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_gradients_match_finite_differences() {
        let device = Device::flex();
        device.seed(3);
        let kind = ActionKind::Gaussian {
            dim: 1,
            low: -1.0,
            high: 1.0,
        };
        let config = DiscriminatorConfig {
            hidden: vec![8, 8],
            ..DiscriminatorConfig::default()
        };
        let d = Discriminator::new(2, kind, &config, &device);
        let x = vec![0.3f32, -0.2, 0.5, -0.7, 0.1, 0.9];
        let (_, grad) = d.logits_and_input_gradients(input_tensor(x.clone(), 3, &device));
        let grad: Vec<f32> = grad.into_data().try_to_vec::<f32>().unwrap();
        let logit = |rows: Vec<f32>| -> Vec<f32> {
            d.logits(input_tensor(rows, 3, &device))
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let eps = 1e-2f32;
        for j in 0..x.len() {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[j] += eps;
            down[j] -= eps;
            let row = j / 3;
            let fd = (logit(up)[row] - logit(down)[row]) / (2.0 * eps);
            assert!(
                (fd - grad[j]).abs() < 2e-3 * fd.abs().max(1.0),
                "input {j}: analytic {} vs finite difference {fd}",
                grad[j]
            );
        }
    }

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
