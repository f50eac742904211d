//! Training D: binary cross-entropy on logits (policy pairs labelled 1, expert pairs 0, as in
//! the paper), Adam, `steps` updates per iteration on minibatches that mix both classes, with
//! an optional gradient penalty.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use pofd_core::Error;
use pofd_core::policy::ActionKind;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::model::{Discriminator, DiscriminatorConfig, input_rows, input_tensor};
use crate::shaping::{softplus, softplus_f64};

/// (obs, action) pairs of one class: normalised obs `N x obs_dim`, actions `N x action_dim`.
#[derive(Debug, Clone, Copy)]
pub struct Pairs<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
}

impl Pairs<'_> {
    pub fn len(&self, obs_dim: usize) -> usize {
        self.obs.len() / obs_dim
    }
}

/// What one iteration's discriminator update measured (a row of metrics.jsonl).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DiscriminatorStats {
    /// Mean binary cross-entropy over the steps (without the penalty).
    pub loss: f64,
    /// Mean gradient penalty term before its weight (0 when off).
    pub gradient_penalty: f64,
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

/// `count` pairs drawn with replacement: (obs, actions).
fn sample(
    p: Pairs,
    count: usize,
    obs_dim: usize,
    a: usize,
    rng: &mut impl Rng,
) -> (Vec<f32>, Vec<f32>) {
    let n = p.len(obs_dim);
    let (mut obs, mut actions) = (Vec::with_capacity(count * obs_dim), Vec::new());
    for _ in 0..count {
        let i = rng.random_range(0..n);
        obs.extend_from_slice(&p.obs[i * obs_dim..(i + 1) * obs_dim]);
        actions.extend_from_slice(&p.actions[i * a..(i + 1) * a]);
    }
    (obs, actions)
}

fn adam() -> ModuleOptimizer {
    AdamConfig::new().init()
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
            optimizer: adam(),
            device,
        }
    }

    /// The network and the optimizer state as two byte buffers (for checkpoints).
    pub fn to_bytes(&self) -> Result<(Vec<u8>, Vec<u8>), Error> {
        let state = |e: burn::store::RecordError| Error::Weights(format!("discriminator: {e}"));
        let model = self
            .model
            .clone()
            .into_record()
            .into_bytes()
            .map_err(state)?;
        let optimizer = self.optimizer.into_bytes().map_err(state)?;
        Ok((model.to_vec(), optimizer.to_vec()))
    }

    /// Restores what [`DiscriminatorTrainer::to_bytes`] wrote; fails if it does not fit.
    pub fn restore(&mut self, model: &[u8], optimizer: &[u8]) -> Result<(), Error> {
        let state = |e: burn::store::RecordError| Error::Weights(format!("discriminator: {e}"));
        let record =
            ModuleRecord::from_bytes(Bytes::from_bytes_vec(model.to_vec())).map_err(state)?;
        self.model = self.model.clone().try_load_record(record).map_err(state)?;
        self.optimizer = adam()
            .from_bytes(Bytes::from_bytes_vec(optimizer.to_vec()))
            .map_err(state)?;
        Ok(())
    }

    /// The observation width D reads (with the absorbing column when it judges that state).
    pub(crate) fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub(crate) fn action_dim(&self) -> usize {
        self.kind.action_dim()
    }

    /// Logits of pairs under the current D (no gradient).
    pub fn logits(&self, pairs: Pairs) -> Vec<f64> {
        if pairs.obs.is_empty() {
            return Vec::new();
        }
        let (rows, width) = input_rows(pairs.obs, pairs.actions, self.obs_dim, self.kind);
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
        policy: Pairs,
        expert: Pairs,
        rng: &mut impl Rng,
    ) -> DiscriminatorStats {
        let a = self.kind.action_dim();
        let n_expert = ((self.config.minibatch as f64 * self.config.expert_fraction).round()
            as usize)
            .clamp(1, self.config.minibatch - 1);
        let n_policy = self.config.minibatch - n_expert;
        let (mut loss_sum, mut penalty_sum) = (0.0, 0.0);
        let penalty_weight = self.config.gradient_penalty;
        for _ in 0..self.config.steps {
            let (p_obs, p_act) = sample(policy, n_policy, self.obs_dim, a, rng);
            let (e_obs, e_act) = sample(expert, n_expert, self.obs_dim, a, rng);
            let (mut rows, width) = input_rows(&p_obs, &p_act, self.obs_dim, self.kind);
            rows.extend(input_rows(&e_obs, &e_act, self.obs_dim, self.kind).0);
            let mut labels = vec![1f32; n_policy];
            labels.extend(vec![0f32; n_expert]);
            let input = input_tensor(rows, width, &self.device);
            let (logits, penalty) = if penalty_weight > 0.0 {
                let (logits, grad) = self.model.logits_and_input_gradients(input);
                (logits, Some(grad.square().sum_dim(1).mean()))
            } else {
                (self.model.logits(input), None)
            };
            let y = Tensor::<1>::from_data(
                TensorData::new(labels, [n_policy + n_expert]),
                &self.device,
            );
            // BCE with logits: y * softplus(-z) + (1 - y) * softplus(z).
            let bce = (y.clone() * softplus(logits.clone().neg())
                + y.neg().add_scalar(1.0) * softplus(logits))
            .mean();
            loss_sum += f64::from(bce.clone().into_scalar::<f32>());
            let loss = match penalty {
                Some(p) => {
                    let p = p.reshape([1]);
                    penalty_sum += f64::from(p.clone().into_scalar::<f32>());
                    bce + p.mul_scalar(penalty_weight)
                }
                None => bce,
            };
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
        let steps = self.config.steps as f64;
        DiscriminatorStats {
            loss: loss_sum / steps,
            gradient_penalty: penalty_sum / steps,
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
    use crate::shaping::minus_log_d;

    const KIND: ActionKind = ActionKind::Gaussian {
        dim: 1,
        low: -1.0,
        high: 1.0,
    };

    /// Policy pairs around obs +1, expert pairs around obs -1 (2-d obs, 1-d action).
    fn separable() -> [(Vec<f32>, Vec<f32>); 2] {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
        let mut make = |centre: f32| {
            (
                (0..400)
                    .map(|_| centre + rng.random_range(-0.3..0.3))
                    .collect(),
                (0..200).map(|_| rng.random_range(-0.1..0.1)).collect(),
            )
        };
        [make(1.0), make(-1.0)]
    }

    fn trained(gradient_penalty: f64) -> (DiscriminatorTrainer, DiscriminatorStats) {
        let [p, e] = separable();
        let device = Device::flex().autodiff();
        device.seed(0);
        let config = DiscriminatorConfig {
            steps: 200,
            minibatch: 64,
            lr: 1e-3,
            gradient_penalty,
            ..DiscriminatorConfig::default()
        };
        let mut trainer = DiscriminatorTrainer::new(2, KIND, config, device);
        let stats = trainer.update(
            Pairs {
                obs: &p.0,
                actions: &p.1,
            },
            Pairs {
                obs: &e.0,
                actions: &e.1,
            },
            &mut rand_pcg::Pcg64::seed_from_u64(1),
        );
        (trainer, stats)
    }

    #[test]
    fn after_training_on_separable_data_expert_pairs_earn_more() {
        let [p, e] = separable();
        let (policy, expert) = (
            Pairs {
                obs: &p.0,
                actions: &p.1,
            },
            Pairs {
                obs: &e.0,
                actions: &e.1,
            },
        );
        let (trainer, stats) = trained(0.0);
        assert!(
            stats.policy_accuracy > 0.95 && stats.expert_accuracy > 0.95,
            "{stats:?}"
        );
        assert!(
            stats.mean_d_policy > 0.5 && stats.mean_d_expert < 0.5,
            "D is P(policy): {stats:?}"
        );
        let shaped = |p: Pairs| {
            let l = trainer.logits(p);
            l.iter().map(|&z| 0.1 * minus_log_d(z)).sum::<f64>() / l.len() as f64
        };
        assert!(
            shaped(expert) > shaped(policy),
            "expert pairs must earn the larger bonus"
        );
    }

    #[test]
    fn the_gradient_penalty_keeps_d_smoother() {
        let [p, _] = separable();
        let slope = |t: &DiscriminatorTrainer| {
            let (rows, width) = input_rows(&p.0, &p.1, 2, KIND);
            let model = t.model.valid();
            let device = model.net.layers[0].weight.device();
            let (_, g) = model.logits_and_input_gradients(input_tensor(rows, width, &device));
            f64::from(g.square().sum_dim(1).mean().into_scalar::<f32>())
        };
        let (free, free_stats) = trained(0.0);
        let (smooth, smooth_stats) = trained(1.0);
        assert_eq!(free_stats.gradient_penalty, 0.0);
        assert!(smooth_stats.gradient_penalty > 0.0);
        assert!(
            slope(&smooth) < 0.5 * slope(&free),
            "penalised {} vs free {}",
            slope(&smooth),
            slope(&free)
        );
        // Still the right way round.
        assert!(smooth_stats.mean_d_policy > smooth_stats.mean_d_expert);
    }

    #[test]
    fn state_round_trips_through_bytes_and_bad_bytes_are_refused() {
        let (trainer, _) = trained(0.0);
        let [p, _] = separable();
        let pairs = Pairs {
            obs: &p.0,
            actions: &p.1,
        };
        let (model, optimizer) = trainer.to_bytes().unwrap();
        let device = Device::flex().autodiff();
        let mut fresh = DiscriminatorTrainer::new(2, KIND, trainer.config.clone(), device.clone());
        assert_ne!(fresh.logits(pairs), trainer.logits(pairs));
        fresh.restore(&model, &optimizer).unwrap();
        assert_eq!(fresh.logits(pairs), trainer.logits(pairs));
        let mut other = DiscriminatorTrainer::new(3, KIND, trainer.config.clone(), device);
        assert!(other.restore(&model, &optimizer).is_err(), "wrong shapes");
        assert!(fresh.restore(b"junk", &optimizer).is_err());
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
