//! Training D: binary cross-entropy on logits (policy pairs labelled 1, expert pairs 0, as in
//! the paper), Adam, `steps` updates per iteration on minibatches that mix both classes.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use pofd_core::policy::ActionKind;
use rand::Rng;

use crate::model::{Discriminator, DiscriminatorConfig, input_rows, input_tensor};
use crate::shaping::{softplus, softplus_f64};

/// (obs, action) pairs of one class: normalised obs `N x obs_dim`, actions `N x action_dim`.
#[derive(Debug, Clone, Default)]
pub struct Pairs {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
}

impl Pairs {
    pub fn len(&self, obs_dim: usize) -> usize {
        self.obs.len() / obs_dim
    }
}

/// What one iteration's discriminator update measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DiscriminatorStats {
    pub loss: f64,
    /// Share of policy pairs with D > 0.5, and of expert pairs with D < 0.5.
    pub policy_accuracy: f64,
    pub expert_accuracy: f64,
    pub mean_d_policy: f64,
    pub mean_d_expert: f64,
    /// Mean of -log D over the policy pairs: the shaping reward before lambda1.
    pub mean_shaping: f64,
}

pub struct DiscriminatorTrainer {
    pub config: DiscriminatorConfig,
    pub model: Discriminator,
    obs_dim: usize,
    kind: ActionKind,
    optimizer: ModuleOptimizer,
    device: Device,
}

fn sample(p: &Pairs, count: usize, obs_dim: usize, a: usize, rng: &mut impl Rng) -> Pairs {
    let n = p.len(obs_dim);
    let mut out = Pairs::default();
    for _ in 0..count {
        let i = rng.random_range(0..n);
        out.obs
            .extend_from_slice(&p.obs[i * obs_dim..(i + 1) * obs_dim]);
        out.actions
            .extend_from_slice(&p.actions[i * a..(i + 1) * a]);
    }
    out
}

impl DiscriminatorTrainer {
    /// `device` must be an autodiff device.
    pub fn new(
        obs_dim: usize,
        kind: ActionKind,
        config: DiscriminatorConfig,
        device: Device,
    ) -> Self {
        let model = Discriminator::new(obs_dim, kind, &config, &device);
        DiscriminatorTrainer {
            config,
            model,
            obs_dim,
            kind,
            optimizer: AdamConfig::new().init(),
            device,
        }
    }

    /// Logits of pairs under the current D (no gradient).
    pub fn logits(&self, pairs: &Pairs) -> Vec<f64> {
        if pairs.obs.is_empty() {
            return Vec::new();
        }
        let (rows, width) = input_rows(&pairs.obs, &pairs.actions, self.obs_dim, self.kind);
        let model = self.model.valid();
        let device = model.net.layers[0].weight.device();
        let l: Vec<f32> = model
            .logits(input_tensor(rows, width, &device))
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        l.into_iter().map(f64::from).collect()
    }

    /// `config.steps` Adam steps on minibatches of policy and expert pairs.
    pub fn update(
        &mut self,
        policy: &Pairs,
        expert: &Pairs,
        rng: &mut impl Rng,
    ) -> DiscriminatorStats {
        let a = self.kind.action_dim();
        let n_expert = ((self.config.minibatch as f64 * self.config.expert_fraction).round()
            as usize)
            .clamp(1, self.config.minibatch - 1);
        let n_policy = self.config.minibatch - n_expert;
        let mut loss_sum = 0.0;
        for _ in 0..self.config.steps.max(1) {
            let p = sample(policy, n_policy, self.obs_dim, a, rng);
            let e = sample(expert, n_expert, self.obs_dim, a, rng);
            let (mut rows, width) = input_rows(&p.obs, &p.actions, self.obs_dim, self.kind);
            rows.extend(input_rows(&e.obs, &e.actions, self.obs_dim, self.kind).0);
            let mut labels = vec![1f32; n_policy];
            labels.extend(vec![0f32; n_expert]);
            let logits = self.model.logits(input_tensor(rows, width, &self.device));
            let y = Tensor::<1>::from_data(
                TensorData::new(labels, [n_policy + n_expert]),
                &self.device,
            );
            // BCE with logits: y * softplus(-z) + (1 - y) * softplus(z).
            let loss = (y.clone() * softplus(logits.clone().neg())
                + y.neg().add_scalar(1.0) * softplus(logits))
            .mean();
            loss_sum += f64::from(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &self.model);
            self.model = self
                .optimizer
                .step(self.config.lr, self.model.clone(), grads);
        }
        let d = |z: f64| 1.0 / (1.0 + (-z).exp());
        let (lp, le) = (self.logits(policy), self.logits(expert));
        let mean = |v: &[f64], f: &dyn Fn(f64) -> f64| {
            v.iter().map(|&x| f(x)).sum::<f64>() / v.len().max(1) as f64
        };
        DiscriminatorStats {
            loss: loss_sum / self.config.steps.max(1) as f64,
            policy_accuracy: mean(&lp, &|z| f64::from(u8::from(z > 0.0))),
            expert_accuracy: mean(&le, &|z| f64::from(u8::from(z < 0.0))),
            mean_d_policy: mean(&lp, &d),
            mean_d_expert: mean(&le, &d),
            mean_shaping: mean(&lp, &|z| softplus_f64(-z)),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;
    use crate::shaping::shaped_reward;

    #[test]
    fn after_training_on_separable_data_expert_pairs_earn_more() {
        // Policy pairs around obs +1, expert pairs around obs -1 (2-d obs, 1-d action).
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
        let mut make = |centre: f32| Pairs {
            obs: (0..400)
                .map(|_| centre + rng.random_range(-0.3..0.3))
                .collect(),
            actions: (0..200).map(|_| rng.random_range(-0.1..0.1)).collect(),
        };
        let (policy, expert) = (make(1.0), make(-1.0));
        let device = Device::flex().autodiff();
        device.seed(0);
        let config = DiscriminatorConfig {
            steps: 200,
            minibatch: 64,
            lr: 1e-3,
            ..DiscriminatorConfig::default()
        };
        let kind = ActionKind::Gaussian {
            dim: 1,
            low: -1.0,
            high: 1.0,
        };
        let mut trainer = DiscriminatorTrainer::new(2, kind, config, device);
        let stats = trainer.update(&policy, &expert, &mut rand_pcg::Pcg64::seed_from_u64(1));
        assert!(
            stats.policy_accuracy > 0.95 && stats.expert_accuracy > 0.95,
            "{stats:?}"
        );
        assert!(
            stats.mean_d_policy > 0.5 && stats.mean_d_expert < 0.5,
            "D is P(policy): {stats:?}"
        );
        let shaped = |p: &Pairs| {
            let l = trainer.logits(p);
            l.iter().map(|&z| shaped_reward(0.0, z, 0.1)).sum::<f64>() / l.len() as f64
        };
        assert!(
            shaped(&expert) > shaped(&policy),
            "expert pairs must earn the larger bonus"
        );
    }

    #[test]
    fn discrete_actions_enter_one_hot() {
        let (rows, width) = input_rows(
            &[0.5, -0.5, 1.0, 2.0],
            &[1.0, 0.0],
            2,
            ActionKind::Discrete { n: 3 },
        );
        assert_eq!(width, 5);
        assert_eq!(rows, [0.5, -0.5, 0.0, 1.0, 0.0, 1.0, 2.0, 1.0, 0.0, 0.0]);
    }
}
