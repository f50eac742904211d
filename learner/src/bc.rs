//! Behavioural cloning: maximum likelihood of the demonstrated actions under the policy, an
//! optional first phase before any of the algorithms (a warm start from the demonstrations).

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::distribution::{categorical_log_prob_entropy, gaussian_log_prob_entropy};
use pofd_core::policy::{ActionKind, ActorCritic};
use rand::seq::SliceRandom;

use crate::config::BcConfig;

/// Mean negative log-likelihood of the demonstrated actions, first and last epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BcReport {
    pub epochs: usize,
    pub first_nll: f64,
    pub last_nll: f64,
}

/// Mean -log pi(a | s) of `actions` at normalised `obs` (rows `idx`), with its graph.
fn nll(
    net: &ActorCritic,
    kind: ActionKind,
    obs: &[f32],
    actions: &[f32],
    idx: &[usize],
    obs_dim: usize,
    device: &Device,
) -> Tensor<1> {
    let m = idx.len();
    let mut x = Vec::with_capacity(m * obs_dim);
    for &i in idx {
        x.extend_from_slice(&obs[i * obs_dim..(i + 1) * obs_dim]);
    }
    let out = net
        .policy
        .forward(Tensor::from_data(TensorData::new(x, [m, obs_dim]), device));
    let log_probs = match kind {
        ActionKind::Discrete { n } => {
            let mut one_hot = vec![0f32; m * n];
            for (row, &i) in idx.iter().enumerate() {
                one_hot[row * n + actions[i] as usize] = 1.0;
            }
            let one_hot = Tensor::from_data(TensorData::new(one_hot, [m, n]), device);
            categorical_log_prob_entropy(out, one_hot).0
        }
        ActionKind::Gaussian { dim, .. } => {
            let mut a = Vec::with_capacity(m * dim);
            for &i in idx {
                a.extend_from_slice(&actions[i * dim..(i + 1) * dim]);
            }
            let a = Tensor::from_data(TensorData::new(a, [m, dim]), device);
            let log_std = net.log_std.as_ref().expect("Gaussian policy").val();
            gaussian_log_prob_entropy(out, log_std, a).0
        }
    };
    log_probs.mean().neg()
}

/// `config.epochs` epochs of Adam on shuffled minibatches of the demonstration.
pub fn pretrain(
    mut net: ActorCritic,
    kind: ActionKind,
    obs: &[f32],
    actions: &[f32],
    config: &BcConfig,
    rng: &mut impl rand::Rng,
) -> (ActorCritic, BcReport) {
    let device = net.value.layers[0].weight.device();
    let obs_dim = net.policy.sizes()[0];
    let mut optimizer = AdamConfig::new().init();
    let mut order: Vec<usize> = (0..obs.len() / obs_dim).collect();
    let mut epoch_nll = Vec::with_capacity(config.epochs);
    for _ in 0..config.epochs {
        order.shuffle(rng);
        let (mut sum, mut batches) = (0.0, 0);
        for idx in order.chunks(config.minibatch) {
            let loss = nll(&net, kind, obs, actions, idx, obs_dim, &device);
            sum += f64::from(loss.clone().into_scalar::<f32>());
            batches += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optimizer.step(config.lr, net, grads);
        }
        epoch_nll.push(sum / f64::from(batches));
    }
    let report = BcReport {
        epochs: config.epochs,
        first_nll: epoch_nll.first().copied().unwrap_or(f64::NAN),
        last_nll: epoch_nll.last().copied().unwrap_or(f64::NAN),
    };
    (net, report)
}

#[cfg(test)]
mod tests {
    use pofd_core::policy::PolicyConfig;
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn cloning_makes_the_demonstrated_actions_likely() {
        let device = Device::flex().autodiff();
        device.seed(0);
        let kind = ActionKind::Discrete { n: 2 };
        let net = ActorCritic::new(1, 0, kind, &PolicyConfig::default(), &device);
        // Action 1 for positive observations, 0 for negative ones.
        let obs: Vec<f32> = (0..200).map(|i| (i as f32 - 99.5) / 50.0).collect();
        let actions: Vec<f32> = obs.iter().map(|&x| f32::from(u8::from(x > 0.0))).collect();
        let config = BcConfig {
            epochs: 30,
            minibatch: 32,
            lr: 3e-3,
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
        let (_, report) = pretrain(net, kind, &obs, &actions, &config, &mut rng);
        assert!(
            report.first_nll > 0.4 && report.first_nll < std::f64::consts::LN_2 + 0.05,
            "the first epoch starts near uniform: {report:?}"
        );
        assert!(report.last_nll < 0.2, "{report:?}");
    }
}
