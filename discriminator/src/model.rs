//! D_w(s, a): an MLP (tanh, 2 x 100 by default) on concat(normalised obs, action) giving one
//! logit; discrete actions enter one-hot.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::ActionKind;
use pofd_core::policy::mlp::Mlp;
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
}

impl Default for DiscriminatorConfig {
    fn default() -> Self {
        DiscriminatorConfig {
            hidden: vec![100, 100],
            lr: 3e-4,
            steps: 1,
            minibatch: 256,
            expert_fraction: 0.5,
        }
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
}

/// Builds the network input rows: normalised obs then the action (one-hot if discrete).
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
            ActionKind::Gaussian { dim, .. } => {
                rows.extend_from_slice(&actions[i * dim..(i + 1) * dim])
            }
        }
    }
    (rows, width)
}

/// Uploads input rows to a device.
pub fn input_tensor(rows: Vec<f32>, width: usize, device: &Device) -> Tensor<2> {
    let n = rows.len() / width;
    Tensor::from_data(TensorData::new(rows, [n, width]), device)
}
