//! Adam over a flat parameter vector, as burn's and PyTorch's Adam compute it (bias-corrected
//! moments, epsilon added to the corrected second moment's root), with its state as bytes
//! for checkpoints.

use crate::Error;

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
