//! Training D: binary cross-entropy on logits (policy pairs labelled 1, expert pairs 0, as in
//! the paper), Adam, `steps` updates per iteration on minibatches that mix both classes, with
//! an optional gradient penalty.
//!
//! Forward, backward (the penalty's double backward included) and Adam run over flat
//! parameters, by hand, as the policy's PPO step does: at D's sizes burn spent most of an
//! update in per-op overhead. The tests hold the hand-written step to burn's autodiff of the
//! same loss. Like the policy's, a minibatch's gradient (and the judging of a rollout) is
//! computed in shards of its rows over the learner's threads and summed in shard order.

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use pofd_core::Error;
use pofd_core::adam::Adam;
use pofd_core::le::{f32s, put_f32s};
use pofd_core::policy::ActionKind;
use pofd_core::policy::dense::{MlpShape, PenaltyScratch, Tape};
use pofd_core::threads::Threads;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::model::{Discriminator, DiscriminatorConfig, input_rows, shape};
use crate::shaping::softplus_f64;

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
    /// Share of policy pairs with D > 0.5, and of expert pairs with D < 0.5, after the
    /// update (the expert's of the last step's minibatch: a sample of the demonstrations).
    pub policy_accuracy: f64,
    pub expert_accuracy: f64,
    pub mean_d_policy: f64,
    pub mean_d_expert: f64,
    /// Mean of -log D over the policy pairs: the shaping reward before lambda1.
    pub mean_shaping: f64,
}

/// The network's bytes in a checkpoint: magic, format, the layer sizes, the parameters.
const MAGIC: &[u8; 8] = b"POFDDISC";
const FORMAT: u16 = 1;

pub struct DiscriminatorTrainer {
    pub config: DiscriminatorConfig,
    shape: MlpShape,
    /// D's parameters, flat in [`MlpShape`]'s order.
    params: Vec<f32>,
    adam: Adam,
    obs_dim: usize,
    kind: ActionKind,
    /// Where a minibatch's shards are computed, a workspace each.
    threads: Threads,
    shards: Vec<Workspace>,
    /// The shards' gradients summed.
    sum: Vec<f32>,
}

/// Buffers of one shard of an Adam step, kept so that a warm step allocates nothing.
#[derive(Default)]
struct Workspace {
    tape: Tape,
    d_logits: Vec<f32>,
    grads: Vec<f32>,
    below: Vec<f32>,
    penalty: PenaltyScratch,
    /// The shard's part of (cross-entropy, penalty).
    losses: (f64, f64),
    /// The shard's logits when judging.
    logits: Vec<f64>,
}

/// The rows of shard `s` of `count` over `rows` rows.
fn shard_span(s: usize, count: usize, rows: usize) -> std::ops::Range<usize> {
    s * rows / count..(s + 1) * rows / count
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

/// D's objective on one minibatch, before the penalty: the binary cross-entropy of logits
/// `z` against labels `y` (1: policy), `y softplus(-z) + (1 - y) softplus(z)`, averaged over
/// the minibatch's `rows` (of which these may be a shard); its gradient by the logits,
/// `(sigmoid(z) - y) / rows`, goes to `d_logits`.
fn cross_entropy(logits: &[f32], labels: &[f32], rows: usize, d_logits: &mut Vec<f32>) -> f64 {
    let rows = rows as f64;
    d_logits.clear();
    let mut sum = 0.0;
    for (&z, &y) in logits.iter().zip(labels) {
        let (z64, y64) = (f64::from(z), f64::from(y));
        sum += y64 * softplus_f64(-z64) + (1.0 - y64) * softplus_f64(z64);
        let d = 1.0 / (1.0 + (-z64).exp());
        d_logits.push(((d - y64) / rows) as f32);
    }
    sum / rows
}

impl DiscriminatorTrainer {
    /// A fresh D, initialised by burn on `device` (whose seed decides the weights).
    pub fn new(
        obs_dim: usize,
        kind: ActionKind,
        config: DiscriminatorConfig,
        device: &Device,
    ) -> Self {
        let shape = shape(obs_dim, kind, &config);
        let params = Discriminator::new(&shape, device).net.flat_params();
        DiscriminatorTrainer {
            config,
            shape,
            params,
            adam: Adam::default(),
            obs_dim,
            kind,
            threads: Threads::default(),
            shards: vec![Workspace::default()],
            sum: Vec::new(),
        }
    }

    /// This D with its minibatch gradients and its judging sharded over `threads`.
    pub fn with_threads(mut self, threads: Threads) -> Self {
        self.shards = (0..threads.count()).map(|_| Workspace::default()).collect();
        self.threads = threads;
        self
    }

    /// The network and the optimizer state as two byte buffers (for checkpoints).
    pub fn to_bytes(&self) -> (Vec<u8>, Vec<u8>) {
        let mut model = Vec::with_capacity(12 + 4 * (self.shape.0.len() + self.params.len()));
        model.extend_from_slice(MAGIC);
        model.extend_from_slice(&FORMAT.to_le_bytes());
        model.extend_from_slice(&(self.shape.0.len() as u16).to_le_bytes());
        for &size in &self.shape.0 {
            model.extend_from_slice(&(size as u32).to_le_bytes());
        }
        put_f32s(&mut model, &self.params);
        (model, self.adam.to_bytes())
    }

    /// Restores what [`DiscriminatorTrainer::to_bytes`] wrote; fails, naming what differs,
    /// if it does not fit. A burn record (checkpoints before format 6) loads its network, and
    /// Adam starts with fresh moments: burn's state is keyed by ids of burn's parameters.
    pub fn restore(&mut self, model: &[u8], optimizer: &[u8]) -> Result<(), Error> {
        let bad = |what: String| Error::Weights(format!("discriminator: {what}"));
        if !model.starts_with(MAGIC) {
            let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(model.to_vec()))
                .map_err(|e| bad(e.to_string()))?;
            let net = Discriminator::new(&self.shape, &Device::flex())
                .try_load_record(record)
                .map_err(|e| bad(e.to_string()))?;
            self.params = net.net.flat_params();
            self.adam = Adam::default();
            return Ok(());
        }
        let word = |at: usize, n: usize| {
            model
                .get(at..at + n)
                .ok_or_else(|| bad(format!("truncated at byte {at}")))
        };
        let format = u16::from_le_bytes(word(8, 2)?.try_into().expect("2 bytes"));
        if format != FORMAT {
            return Err(bad(format!("format {format}, this pofd reads {FORMAT}")));
        }
        let layers = u16::from_le_bytes(word(10, 2)?.try_into().expect("2 bytes")) as usize;
        let sizes = (0..layers)
            .map(|k| {
                Ok(u32::from_le_bytes(
                    word(12 + 4 * k, 4)?.try_into().expect("4 bytes"),
                ))
            })
            .collect::<Result<Vec<u32>, Error>>()?;
        if sizes
            .iter()
            .map(|&s| s as usize)
            .ne(self.shape.0.iter().copied())
        {
            return Err(bad(format!(
                "the stored network has layer sizes {sizes:?}, this run's {:?}",
                self.shape.0
            )));
        }
        let floats = &model[12 + 4 * layers..];
        if floats.len() != 4 * self.shape.param_count() {
            return Err(bad(format!(
                "{} bytes of parameters, layers {sizes:?} need {}",
                floats.len(),
                4 * self.shape.param_count()
            )));
        }
        let params = f32s(floats);
        if params.iter().any(|p| !p.is_finite()) {
            return Err(bad("a parameter is not a finite number".into()));
        }
        self.adam = Adam::from_bytes(optimizer, params.len())?;
        self.params = params;
        Ok(())
    }

    /// The observation width D reads (with the absorbing column when it judges that state).
    pub(crate) fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub(crate) fn action_dim(&self) -> usize {
        self.kind.action_dim()
    }

    /// Logits of pairs under the current D.
    pub fn logits(&self, pairs: Pairs) -> Vec<f64> {
        let mut shards: Vec<Workspace> = (0..self.threads.count())
            .map(|_| Workspace::default())
            .collect();
        self.logits_in(pairs, &mut shards)
    }

    /// [`DiscriminatorTrainer::logits`] in the step's workspaces, whose buffers are warm: a
    /// rollout's judging allocates nothing but its result.
    fn judged(&mut self, pairs: Pairs) -> Vec<f64> {
        let mut shards = std::mem::take(&mut self.shards);
        let logits = self.logits_in(pairs, &mut shards);
        self.shards = shards;
        logits
    }

    fn logits_in(&self, pairs: Pairs, shards: &mut [Workspace]) -> Vec<f64> {
        if pairs.obs.is_empty() {
            return Vec::new();
        }
        let (rows, width) = input_rows(pairs.obs, pairs.actions, self.obs_dim, self.kind);
        let (n, count) = (rows.len() / width, shards.len());
        self.threads.each(shards, |s, ws| {
            let span = shard_span(s, count, n);
            ws.logits.clear();
            if !span.is_empty() {
                let shard = &rows[span.start * width..span.end * width];
                self.shape
                    .forward(&self.params, shard, span.len(), &mut ws.tape);
                ws.logits
                    .extend(ws.tape.output().iter().map(|&z| f64::from(z)));
            }
        });
        shards.iter().flat_map(|ws| &ws.logits).copied().collect()
    }

    /// The loss of input rows `rows` against `labels`, its gradient left in the shards'
    /// workspaces: (binary cross-entropy, gradient penalty before its weight; 0 when off).
    fn loss_and_gradient(&mut self, rows: &[f32], labels: &[f32]) -> (f64, f64) {
        let (m, count) = (labels.len(), self.shards.len());
        let width = rows.len() / m;
        let (shape, params) = (&self.shape, &self.params);
        let weight = self.config.gradient_penalty;
        self.threads.each(&mut self.shards, |s, ws| {
            let span = shard_span(s, count, m);
            ws.grads.clear();
            ws.grads.resize(params.len(), 0.0);
            ws.losses = (0.0, 0.0);
            if span.is_empty() {
                return;
            }
            let shard = &rows[span.start * width..span.end * width];
            shape.forward(params, shard, span.len(), &mut ws.tape);
            let bce = cross_entropy(ws.tape.output(), &labels[span], m, &mut ws.d_logits);
            let penalty = if weight > 0.0 {
                shape.backward_with_input_gradient_penalty(
                    params,
                    &ws.tape,
                    &mut ws.d_logits,
                    weight as f32,
                    m,
                    &mut ws.grads,
                    &mut ws.penalty,
                )
            } else {
                shape.backward(
                    params,
                    &ws.tape,
                    &mut ws.d_logits,
                    &mut ws.grads,
                    &mut ws.below,
                );
                0.0
            };
            ws.losses = (bce, f64::from(penalty));
        });
        self.shards
            .iter()
            .fold((0.0, 0.0), |(b, p), ws| (b + ws.losses.0, p + ws.losses.1))
    }

    /// One Adam step on input rows ([`input_rows`]) against their labels (1: policy):
    /// (binary cross-entropy, gradient penalty before its weight) before the step.
    pub fn step(&mut self, rows: &[f32], labels: &[f32]) -> (f64, f64) {
        let losses = self.loss_and_gradient(rows, labels);
        let shards: Vec<&[f32]> = self.shards.iter().map(|ws| ws.grads.as_slice()).collect();
        let lr = self.config.lr;
        self.adam.step_sharded(
            &self.threads,
            &mut self.params,
            &shards,
            &mut self.sum,
            lr,
            None,
        );
        losses
    }

    /// The last step's gradient, its shards' parts summed in shard order.
    #[cfg(test)]
    fn gradient(&self) -> Vec<f32> {
        let mut sum = self.shards[0].grads.clone();
        for ws in &self.shards[1..] {
            sum.iter_mut().zip(&ws.grads).for_each(|(g, &x)| *g += x);
        }
        sum
    }

    /// `config.steps` Adam steps on minibatches of policy and expert pairs.
    pub fn update(
        &mut self,
        policy: Pairs,
        expert: Pairs,
        rng: &mut impl Rng,
    ) -> DiscriminatorStats {
        self.update_and_judge(policy, expert, rng).0
    }

    /// [`DiscriminatorTrainer::update`], and the updated D's logits on `policy`, which its
    /// statistics read anyway.
    pub(crate) fn update_and_judge(
        &mut self,
        policy: Pairs,
        expert: Pairs,
        rng: &mut impl Rng,
    ) -> (DiscriminatorStats, Vec<f64>) {
        let a = self.kind.action_dim();
        let n_expert = ((self.config.minibatch as f64 * self.config.expert_fraction).round()
            as usize)
            .clamp(1, self.config.minibatch - 1);
        let n_policy = self.config.minibatch - n_expert;
        let mut labels = vec![1f32; n_policy];
        labels.extend(vec![0f32; n_expert]);
        let (mut loss_sum, mut penalty_sum) = (0.0, 0.0);
        let mut last_expert = (Vec::new(), Vec::new());
        for _ in 0..self.config.steps {
            let (p_obs, p_act) = sample(policy, n_policy, self.obs_dim, a, rng);
            let (e_obs, e_act) = sample(expert, n_expert, self.obs_dim, a, rng);
            let (mut rows, _) = input_rows(&p_obs, &p_act, self.obs_dim, self.kind);
            rows.extend(input_rows(&e_obs, &e_act, self.obs_dim, self.kind).0);
            let (bce, penalty) = self.step(&rows, &labels);
            loss_sum += bce;
            penalty_sum += penalty;
            last_expert = (e_obs, e_act);
        }
        let d = |z: f64| 1.0 / (1.0 + (-z).exp());
        // The policy's pairs are judged anyway; the expert's statistics are read on the last
        // step's expert minibatch, not on every demonstrated pair (15,000 with 15
        // demonstrations) each iteration.
        let lp = self.judged(policy);
        let le = self.judged(Pairs {
            obs: &last_expert.0,
            actions: &last_expert.1,
        });
        let mean = |v: &[f64], f: &dyn Fn(f64) -> f64| {
            v.iter().map(|&x| f(x)).sum::<f64>() / v.len().max(1) as f64
        };
        let steps = self.config.steps as f64;
        let stats = DiscriminatorStats {
            loss: loss_sum / steps,
            gradient_penalty: penalty_sum / steps,
            policy_accuracy: mean(&lp, &|z| f64::from(u8::from(z > 0.0))),
            expert_accuracy: mean(&le, &|z| f64::from(u8::from(z < 0.0))),
            mean_d_policy: mean(&lp, &d),
            mean_d_expert: mean(&le, &d),
            mean_shaping: mean(&lp, &|z| softplus_f64(-z)),
        };
        (stats, lp)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use burn::tensor::Tensor;
    use pofd_core::policy::mlp::Mlp;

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
        let mut trainer = DiscriminatorTrainer::new(2, KIND, config, &device);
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

    /// The mean squared input gradient of D's logit over the rows of `p`.
    fn slope(t: &DiscriminatorTrainer, p: &(Vec<f32>, Vec<f32>)) -> f64 {
        let (rows, width) = input_rows(&p.0, &p.1, 2, KIND);
        let mut tape = Tape::default();
        t.shape
            .forward(&t.params, &rows, rows.len() / width, &mut tape);
        let mut d_logits = vec![0.0; rows.len() / width];
        let mut grads = vec![0.0; t.params.len()];
        let penalty = t.shape.backward_with_input_gradient_penalty(
            &t.params,
            &tape,
            &mut d_logits,
            1.0,
            rows.len() / width,
            &mut grads,
            &mut PenaltyScratch::default(),
        );
        f64::from(penalty)
    }

    #[test]
    fn the_gradient_penalty_keeps_d_smoother() {
        let [p, _] = separable();
        let (free, free_stats) = trained(0.0);
        let (smooth, smooth_stats) = trained(1.0);
        assert_eq!(free_stats.gradient_penalty, 0.0);
        assert!(smooth_stats.gradient_penalty > 0.0);
        assert!(
            slope(&smooth, &p) < 0.5 * slope(&free, &p),
            "penalised {} vs free {}",
            slope(&smooth, &p),
            slope(&free, &p)
        );
        // Still the right way round.
        assert!(smooth_stats.mean_d_policy > smooth_stats.mean_d_expert);
    }

    /// The hand-written loss and gradient against burn's autodiff of the same loss: with and
    /// without the penalty, continuous and one-hot inputs, 2 and 3 hidden layers.
    #[test]
    fn the_hand_written_gradient_is_burns_autodiff_of_the_same_loss() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let kinds = [
            (KIND, vec![9, 7]),
            (ActionKind::Discrete { n: 3 }, vec![6, 8, 5]),
        ];
        for (kind, hidden) in kinds {
            for weight in [0.0, 0.7] {
                let config = DiscriminatorConfig {
                    hidden: hidden.clone(),
                    gradient_penalty: weight,
                    ..DiscriminatorConfig::default()
                };
                let device = Device::flex().autodiff();
                let mut ours = DiscriminatorTrainer::new(4, kind, config.clone(), &device);
                // Weights away from the initialisation, so that no layer is near-linear.
                ours.params
                    .iter_mut()
                    .for_each(|p| *p += rng.random_range(-0.5..0.5));
                let b = 11;
                let obs: Vec<f32> = (0..b * 4).map(|_| rng.random_range(-2.0..2.0)).collect();
                let actions: Vec<f32> = match kind {
                    ActionKind::Discrete { n } => (0..b).map(|i| (i % n) as f32).collect(),
                    _ => (0..b).map(|_| rng.random_range(-1.5..1.5)).collect(),
                };
                let (rows, _) = input_rows(&obs, &actions, 4, kind);
                let labels: Vec<f32> = (0..b).map(|i| (i % 2) as f32).collect();
                let (bce, penalty) = ours.loss_and_gradient(&rows, &labels);

                let burn_d = Discriminator {
                    net: Mlp::from_flat(&ours.params, &ours.shape.0, &device),
                };
                let loss = burn_d.reference_loss(&rows, &labels, weight);
                let total = f64::from(loss.clone().into_scalar::<f32>());
                assert!(
                    (bce + weight * penalty - total).abs() < 1e-5 * total.abs().max(1.0),
                    "loss {bce} + {weight} x {penalty} vs burn's {total}"
                );
                let grads = loss.backward();
                let mut expected = Vec::new();
                for layer in &burn_d.net.layers {
                    let g = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
                    expected.extend(g(layer.weight.grad(&grads).unwrap()));
                    let bias = layer.bias.as_ref().unwrap().grad(&grads).unwrap();
                    expected.extend(bias.into_data().try_to_vec::<f32>().unwrap());
                }
                // Each entry to 1e-4 of the largest gradient of its own layer, so that an
                // error in a hidden layer cannot hide behind a large output gradient.
                let mut at = 0;
                for w in ours.shape.0.windows(2) {
                    let n = w[0] * w[1] + w[1];
                    let (mine, theirs) = (&ours.gradient()[at..at + n], &expected[at..at + n]);
                    let scale = theirs.iter().fold(0f32, |m, g| m.max(g.abs()));
                    for (k, (a, e)) in mine.iter().zip(theirs).enumerate() {
                        assert!(
                            (a - e).abs() <= 1e-4 * scale.max(1e-6) + 1e-7,
                            "{kind:?}, penalty {weight}, parameter {}: {a} vs burn's {e}",
                            at + k
                        );
                    }
                    at += n;
                }
            }
        }
    }

    /// A minibatch in 2 and 3 shards (of 5-6 and 3-4 rows; the penalty on) has the whole's
    /// losses and gradient to rounding, and steps the same way twice for a thread count.
    #[test]
    fn sharded_over_threads_the_step_is_the_whole_minibatchs() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(6);
        let config = DiscriminatorConfig {
            hidden: vec![9, 7],
            gradient_penalty: 0.7,
            ..DiscriminatorConfig::default()
        };
        let b = 11;
        let obs: Vec<f32> = (0..b * 4).map(|_| rng.random_range(-2.0..2.0)).collect();
        let actions: Vec<f32> = (0..b).map(|_| rng.random_range(-1.5..1.5)).collect();
        let (rows, _) = input_rows(&obs, &actions, 4, KIND);
        let labels: Vec<f32> = (0..b).map(|i| (i % 2) as f32).collect();
        let trainer = |count: usize| {
            let device = Device::flex().autodiff();
            device.seed(3);
            DiscriminatorTrainer::new(4, KIND, config.clone(), &device)
                .with_threads(Threads::new(count).unwrap())
        };
        let mut whole = trainer(1);
        let (bce, penalty) = whole.loss_and_gradient(&rows, &labels);
        let expected = whole.gradient();
        let scale = expected.iter().fold(0f32, |m, g| m.max(g.abs()));
        let logits = whole.logits(Pairs {
            obs: &obs,
            actions: &actions,
        });
        for count in [2, 3] {
            let mut sharded = trainer(count);
            let (b2, p2) = sharded.loss_and_gradient(&rows, &labels);
            assert!((b2 - bce).abs() < 1e-6 && (p2 - penalty).abs() < 1e-6);
            for (k, (a, e)) in sharded.gradient().iter().zip(&expected).enumerate() {
                assert!(
                    (a - e).abs() <= 1e-5 * scale,
                    "{count} threads, {k}: {a} vs {e}"
                );
            }
            let l2 = sharded.logits(Pairs {
                obs: &obs,
                actions: &actions,
            });
            assert_eq!(l2.len(), logits.len());
            for (a, e) in l2.iter().zip(&logits) {
                assert!((a - e).abs() < 1e-5, "{count} threads: logit {a} vs {e}");
            }
            let mut again = trainer(count);
            for _ in 0..5 {
                sharded.step(&rows, &labels);
                again.step(&rows, &labels);
            }
            assert_eq!(sharded.params, again.params, "{count} threads, twice");
            assert_ne!(sharded.params, trainer(count).params, "the steps moved D");
        }
    }

    /// The whole step, Adam included, over many steps: the hand-written D lands where burn's
    /// module with burn's Adam lands on the same minibatches.
    #[test]
    fn two_hundred_steps_land_where_burns_adam_lands() {
        use burn::optim::{AdamConfig, GradientsParams};

        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let kind = ActionKind::Discrete { n: 2 };
        let config = DiscriminatorConfig {
            gradient_penalty: 0.3,
            minibatch: 64,
            ..DiscriminatorConfig::default()
        };
        let device = Device::flex().autodiff();
        let mut ours = DiscriminatorTrainer::new(4, kind, config.clone(), &device);
        let mut theirs = Some(Discriminator {
            net: Mlp::from_flat(&ours.params, &ours.shape.0, &device),
        });
        let mut adam = AdamConfig::new().init();
        let start = ours.params.clone();
        let labels: Vec<f32> = (0..64).map(|i| f32::from(u8::from(i < 32))).collect();
        for _ in 0..200 {
            let obs: Vec<f32> = (0..64 * 4)
                .map(|i| rng.random_range(-1.0..1.0) + if i < 128 { 0.3 } else { -0.3 })
                .collect();
            let actions: Vec<f32> = (0..64).map(|i| (i % 2) as f32).collect();
            let (rows, _) = input_rows(&obs, &actions, 4, kind);
            ours.step(&rows, &labels);
            let d = theirs.take().unwrap();
            let loss = d.reference_loss(&rows, &labels, config.gradient_penalty);
            let grads = GradientsParams::from_grads(loss.backward(), &d);
            theirs = Some(adam.step(config.lr, d, grads));
        }
        let expected = theirs.unwrap().net.flat_params();
        let moved = expected
            .iter()
            .zip(&start)
            .any(|(a, b)| (a - b).abs() > 1e-2);
        assert!(moved, "200 steps must move D");
        for (k, (a, e)) in ours.params.iter().zip(&expected).enumerate() {
            assert!((a - e).abs() < 1e-5, "parameter {k}: {a} vs burn's {e}");
        }
    }

    #[test]
    fn state_round_trips_through_bytes_and_bad_bytes_are_refused() {
        let (trainer, _) = trained(0.0);
        let [p, _] = separable();
        let pairs = Pairs {
            obs: &p.0,
            actions: &p.1,
        };
        let (model, optimizer) = trainer.to_bytes();
        let device = Device::flex();
        let mut fresh = DiscriminatorTrainer::new(2, KIND, trainer.config.clone(), &device);
        assert_ne!(fresh.logits(pairs), trainer.logits(pairs));
        fresh.restore(&model, &optimizer).unwrap();
        assert_eq!(fresh.logits(pairs), trainer.logits(pairs));
        assert_eq!(fresh.adam, trainer.adam, "the moments come back too");
        let mut other = DiscriminatorTrainer::new(3, KIND, trainer.config.clone(), &device);
        let err = other.restore(&model, &optimizer).unwrap_err().to_string();
        assert!(
            err.contains("layer sizes [3, 100, 100, 1], this run's [4, 100, 100, 1]"),
            "{err}"
        );
        assert!(fresh.restore(b"junk", &optimizer).is_err());
        let err = fresh
            .restore(&model[..model.len() - 4], &optimizer)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bytes of parameters"), "{err}");
        let mut nan = model.clone();
        let at = nan.len() - 4;
        nan[at..].copy_from_slice(&f32::NAN.to_le_bytes());
        let err = fresh.restore(&nan, &optimizer).unwrap_err().to_string();
        assert!(err.contains("not a finite number"), "{err}");
        assert!(
            fresh.restore(&model, b"junk").is_err(),
            "a damaged Adam state"
        );
        // What checkpoints before format 6 hold: burn's record of the network.
        let legacy = Discriminator {
            net: Mlp::from_flat(&trainer.params, &trainer.shape.0, &device),
        };
        let record = legacy.into_record().into_bytes().unwrap().to_vec();
        let mut old = DiscriminatorTrainer::new(2, KIND, trainer.config.clone(), &device);
        old.restore(&record, b"burn's optimizer record").unwrap();
        assert_eq!(old.logits(pairs), trainer.logits(pairs));
        assert!(old.adam.is_empty(), "Adam starts afresh");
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
