//! Adam over a flat parameter vector, as burn's and PyTorch's Adam compute it (bias-corrected
//! moments, epsilon added to the corrected second moment's root), with its state as bytes
//! for checkpoints.

use crate::Error;
use crate::threads::Threads;

const MAGIC: &[u8; 8] = b"POFDADAM";
const FORMAT: u16 = 1;

#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    /// Steps taken.
    time: i32,
    moment_1: Vec<f32>,
    moment_2: Vec<f32>,
}

/// The constants of one Adam step, for parameters taken in parts ([`Adam::begin`]).
#[derive(Debug, Clone, Copy)]
pub struct AdamStep {
    beta_1: f32,
    beta_2: f32,
    step: f32,
    epsilon: f32,
}

impl AdamStep {
    /// The step on `params`, down `grads`, with their moments.
    pub fn apply(
        &self,
        params: &mut [f32],
        grads: &[f32],
        moment_1: &mut [f32],
        moment_2: &mut [f32],
    ) {
        let n = params.len();
        assert!(
            grads.len() == n && moment_1.len() == n && moment_2.len() == n,
            "a gradient and moments per parameter"
        );
        let (b1, b2, step, epsilon) = (self.beta_1, self.beta_2, self.step, self.epsilon);
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(moment_1).zip(moment_2) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step * *m / (v.sqrt() + epsilon);
        }
    }
}

/// The factor that brings a gradient of global L2 norm `norm` to at most `max_norm`.
fn clip_scale(norm: f64, max_norm: f64) -> f32 {
    match norm > max_norm {
        true => (max_norm / (norm + 1e-6)) as f32,
        false => 1.0,
    }
}

fn squared_norm(grads: &[f32]) -> f64 {
    grads.iter().map(|&g| f64::from(g) * f64::from(g)).sum()
}

/// The squared L2 norm of the sum of `shards` (summed in shard order, as the step sums
/// them), in four running sums: the same number on every thread that computes it.
fn summed_squared_norm(shards: &[&[f32]]) -> f64 {
    let summed = |i: usize| f64::from(shards.iter().fold(0f32, |g, shard| g + shard[i]));
    let len = shards[0].len();
    let mut lanes = [0f64; 4];
    for base in (0..len - len % 4).step_by(4) {
        for (lane, sum) in lanes.iter_mut().enumerate() {
            let g = summed(base + lane);
            *sum += g * g;
        }
    }
    for i in len - len % 4..len {
        let g = summed(i);
        lanes[0] += g * g;
    }
    lanes.iter().sum()
}

/// Scales `grads` so that their global L2 norm is at most `max_norm`; returns the norm
/// before scaling.
pub fn clip_global_norm(grads: &mut [f32], max_norm: f64) -> f64 {
    let norm = squared_norm(grads).sqrt();
    let scale = clip_scale(norm, max_norm);
    if scale != 1.0 {
        grads.iter_mut().for_each(|g| *g *= scale);
    }
    norm
}

impl Default for Adam {
    /// SB3 / PyTorch's defaults, with SB3's epsilon of 1e-5.
    fn default() -> Self {
        Adam {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-5,
            time: 0,
            moment_1: Vec::new(),
            moment_2: Vec::new(),
        }
    }
}

impl Adam {
    /// One step of `params` down `grads` at learning rate `lr`. The first step fixes the
    /// number of parameters.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f64) {
        assert_eq!(params.len(), grads.len(), "a gradient per parameter");
        let (step, moment_1, moment_2) = self.begin(params.len(), lr);
        step.apply(params, grads, moment_1, moment_2);
    }

    /// A step begun, to be taken in parts (a part of the parameters per thread): its
    /// constants, and the moments of every parameter, to be split as the parameters are.
    pub fn begin(&mut self, params: usize, lr: f64) -> (AdamStep, &mut [f32], &mut [f32]) {
        if self.time == 0 && self.moment_1.is_empty() {
            self.moment_1 = vec![0.0; params];
            self.moment_2 = vec![0.0; params];
        }
        assert_eq!(self.moment_1.len(), params, "Adam state of another network");
        self.time += 1;
        let (b1, b2) = (self.beta_1, self.beta_2);
        let correction_2 = (1.0 - b2.powi(self.time)).sqrt();
        let step = AdamStep {
            beta_1: b1,
            beta_2: b2,
            step: lr as f32 * correction_2 / (1.0 - b1.powi(self.time)),
            epsilon: self.epsilon * correction_2,
        };
        (step, &mut self.moment_1, &mut self.moment_2)
    }

    /// One step of `params` at `lr` down a minibatch's gradient computed in `shards` (parts
    /// over its rows, summed in shard order into `sum`), its global L2 norm clipped to
    /// `max_norm` when there is one; returns that norm before clipping. With several shards
    /// the parameters are split in as many parts, one a thread of `threads`: each part's
    /// gradient is its shards' parts summed, then clipped and stepped. One shard steps as
    /// [`clip_global_norm`] and [`Adam::step`] do.
    pub fn step_sharded(
        &mut self,
        threads: &Threads,
        params: &mut [f32],
        shards: &[&[f32]],
        sum: &mut Vec<f32>,
        lr: f64,
        max_norm: Option<f64>,
    ) -> Option<f64> {
        let len = params.len();
        assert!(
            shards.iter().all(|s| s.len() == len),
            "a gradient per parameter in every shard"
        );
        if let [only] = shards {
            let norm = max_norm.map(|_| squared_norm(only).sqrt());
            let scale = norm.zip(max_norm).map_or(1.0, |(n, m)| clip_scale(n, m));
            if scale == 1.0 {
                self.step(params, only, lr);
            } else {
                sum.clear();
                sum.extend(only.iter().map(|&g| g * scale));
                self.step(params, sum, lr);
            }
            return norm;
        }
        // One hand-off to the threads, not two: every part computes the whole gradient's
        // norm itself (it needs it before its step), and sums and steps its own parameters.
        let part = len.div_ceil(shards.len());
        sum.resize(len, 0.0);
        let (adam_step, moment_1, moment_2) = self.begin(len, lr);
        let mut parts: Vec<_> = params
            .chunks_mut(part)
            .zip(sum.chunks_mut(part))
            .zip(moment_1.chunks_mut(part).zip(moment_2.chunks_mut(part)))
            .map(|parts| (parts, 0.0))
            .collect();
        threads.each(&mut parts, |p, (((params, grads), (m1, m2)), norm)| {
            *norm = max_norm.map_or(0.0, |_| summed_squared_norm(shards).sqrt());
            let scale = max_norm.map_or(1.0, |m| clip_scale(*norm, m));
            let start = p * part;
            grads.copy_from_slice(&shards[0][start..start + grads.len()]);
            for shard in &shards[1..] {
                let shard = &shard[start..start + grads.len()];
                grads.iter_mut().zip(shard).for_each(|(g, &x)| *g += x);
            }
            if scale != 1.0 {
                grads.iter_mut().for_each(|g| *g *= scale);
            }
            adam_step.apply(params, grads, m1, m2);
        });
        max_norm.map(|_| parts[0].1)
    }

    /// Parameters the state is for (0 before the first step).
    pub fn len(&self) -> usize {
        self.moment_1.len()
    }

    pub fn is_empty(&self) -> bool {
        self.moment_1.is_empty()
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(26 + 8 * self.len());
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        b.extend_from_slice(&(self.time as u64).to_le_bytes());
        b.extend_from_slice(&(self.len() as u64).to_le_bytes());
        crate::le::put_f32s(&mut b, &self.moment_1);
        crate::le::put_f32s(&mut b, &self.moment_2);
        b
    }

    /// The state saved by [`Adam::to_bytes`], for a network of `params` parameters.
    pub fn from_bytes(bytes: &[u8], params: usize) -> Result<Adam, Error> {
        let bad = |what: String| Error::Optimizer(format!("Adam state: {what}"));
        if bytes.len() < 26 || &bytes[..8] != MAGIC {
            return Err(bad("not a pofd Adam state (bad magic)".into()));
        }
        let format = u16::from_le_bytes([bytes[8], bytes[9]]);
        if format != FORMAT {
            return Err(bad(format!("format {format}, this pofd reads {FORMAT}")));
        }
        let word = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
        let (time, n) = (word(10), word(18) as usize);
        if n != 0 && n != params {
            return Err(bad(format!(
                "it holds {n} parameters, the network has {params}"
            )));
        }
        if bytes.len() != 26 + 8 * n {
            return Err(bad(format!("{} bytes for {n} parameters", bytes.len())));
        }
        let floats = crate::le::f32s(&bytes[26..]);
        if floats.iter().any(|x| !x.is_finite()) || time > i32::MAX as u64 {
            return Err(bad("non-finite moment or implausible step count".into()));
        }
        let (moment_1, moment_2) = floats.split_at(n);
        Ok(Adam {
            time: time as i32,
            moment_1: moment_1.to_vec(),
            moment_2: moment_2.to_vec(),
            ..Adam::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Device, Tensor, TensorData};

    use super::*;

    #[derive(burn::module::Module, Debug)]
    struct Flat {
        w: Param<Tensor<1>>,
    }

    /// A gradient in 1, 2 and 3 shards over as many threads steps as the whole gradient,
    /// clipped or not, and reports the whole's norm.
    #[test]
    fn a_sharded_step_is_the_whole_gradients_step() {
        let len = 103;
        let grads: Vec<Vec<f32>> = (0..3)
            .map(|s| {
                (0..len)
                    .map(|i| ((i * 7 + s * 13) % 11) as f32 - 5.0)
                    .collect()
            })
            .collect();
        for max_norm in [None, Some(1e9), Some(0.5)] {
            for count in 1..=3 {
                let shards: Vec<&[f32]> = grads[..count].iter().map(|g| g.as_slice()).collect();
                let mut whole: Vec<f32> = (0..len)
                    .map(|i| shards.iter().map(|s| s[i]).sum())
                    .collect();
                let expected_norm = max_norm.map(|m| clip_global_norm(&mut whole, m));
                let start: Vec<f32> = (0..len).map(|i| i as f32 * 0.01).collect();
                let (mut ours, mut theirs) = (start.clone(), start.clone());
                let (mut adam, mut reference) = (Adam::default(), Adam::default());
                reference.step(&mut theirs, &whole, 0.1);
                let threads = Threads::new(count).unwrap();
                let norm =
                    adam.step_sharded(&threads, &mut ours, &shards, &mut Vec::new(), 0.1, max_norm);
                match (norm, expected_norm) {
                    (Some(a), Some(e)) => assert!((a - e).abs() < 1e-9 * e, "{count}: {a} vs {e}"),
                    (None, None) => {}
                    other => panic!("{count} shards, {max_norm:?}: norms {other:?}"),
                }
                for (a, e) in ours.iter().zip(&theirs) {
                    assert!(
                        (a - e).abs() < 1e-6,
                        "{count} shards, {max_norm:?}: {a} vs {e}"
                    );
                }
                assert_ne!(ours, start);
            }
        }
    }

    /// Three steps with changing gradients land where burn's Adam lands.
    #[test]
    fn steps_as_burns_adam_does_and_round_trips_through_bytes() {
        let device = Device::flex().autodiff();
        let start = vec![0.5f32, -1.0, 2.0, 0.0];
        let mut ours = start.clone();
        let mut adam = Adam::default();
        let mut burn_adam = AdamConfig::new().with_epsilon(1e-5).init();
        let mut module = Flat {
            w: Param::from_data(TensorData::new(start, [4]), &device),
        };
        for step in 0..3 {
            let target = Tensor::<1>::from_data(
                TensorData::new(vec![1.0f32, step as f32, -3.0, 0.25], [4]),
                &device,
            );
            let loss = (module.w.val() - target.clone()).square().sum();
            let grads = loss.backward();
            let g: Vec<f32> = module
                .w
                .grad(&grads)
                .unwrap()
                .into_data()
                .try_to_vec()
                .unwrap();
            let grads = GradientsParams::from_grads(grads, &module);
            module = burn_adam.step(0.1, module, grads);
            adam.step(&mut ours, &g, 0.1);
        }
        let theirs: Vec<f32> = module.w.val().into_data().try_to_vec().unwrap();
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() < 1e-6, "{ours:?} vs {theirs:?}");
        }
        let back = Adam::from_bytes(&adam.to_bytes(), 4).unwrap();
        assert_eq!(back, adam);
        let err = Adam::from_bytes(&adam.to_bytes(), 5)
            .unwrap_err()
            .to_string();
        assert!(err.contains("4 parameters, the network has 5"), "{err}");
        let err = Adam::from_bytes(b"garbage", 4).unwrap_err().to_string();
        assert!(err.contains("magic"), "{err}");
        let bytes = adam.to_bytes();
        let err = Adam::from_bytes(&bytes[..bytes.len() - 4], 4)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bytes for 4 parameters"), "{err}");
    }
}
