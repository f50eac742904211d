//! A tanh MLP with orthogonal initialisation (gain sqrt 2 on hidden layers, a chosen gain on
//! the output layer), as PPO implementations that work on MuJoCo initialise their networks.

use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

/// Beyond this x, tanh is exactly 1 in f32 (from about 9.01) and its derivative 0.
const TANH_SATURATION: f64 = 15.0;

/// tanh as `1 - 2 / (exp(2x) + 1)`: the same function, and several times faster than burn's
/// tanh op here (STACK.md: 24 us against 114 us on 64x64). The argument is capped where tanh
/// has saturated: for x > 44 exp(2x) overflows to inf, and the chain rule through the
/// division then multiplies 0 by inf, a NaN gradient that once wiped out a critic (GAIL on
/// MountainCar, seed 2, iteration 524) though every forward value was finite. Large negative
/// x only underflows exp to 0, which is harmless, and a one-sided cap costs half of a clamp
/// (measured: 64x64 forward + backward 44 us capped, 50 us clamped, 38 us bare).
pub fn fast_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let e = x
        .clamp_max(TANH_SATURATION)
        .mul_scalar(2.0)
        .exp()
        .add_scalar(1.0);
    e.recip().mul_scalar(-2.0).add_scalar(1.0)
}

impl Mlp {
    /// `sizes` = [input, hidden..., output].
    pub fn new(sizes: &[usize], output_gain: f64, device: &Device) -> Mlp {
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let gain = if i == last {
                    output_gain
                } else {
                    std::f64::consts::SQRT_2
                };
                let mut layer = LinearConfig::new(w[0], w[1])
                    .with_initializer(Initializer::Orthogonal { gain })
                    .init(device);
                layer.bias = Some(Param::from_data(
                    TensorData::new(vec![0f32; w[1]], [w[1]]),
                    device,
                ));
                layer
            })
            .collect();
        Mlp { layers }
    }

    /// Builds the MLP from given weights (`[in, out]` row-major) and biases.
    pub fn from_parts(parts: Vec<(Vec<f32>, Vec<f32>)>, sizes: &[usize], device: &Device) -> Mlp {
        let layers = parts
            .into_iter()
            .zip(sizes.windows(2))
            .map(|((w, b), s)| Linear {
                weight: Param::from_data(TensorData::new(w, [s[0], s[1]]), device),
                bias: Some(Param::from_data(TensorData::new(b, [s[1]]), device)),
            })
            .collect();
        Mlp { layers }
    }

    /// The MLP over flat parameters in [`Mlp::flat_params`]' order.
    pub fn from_flat(params: &[f32], sizes: &[usize], device: &Device) -> Mlp {
        let mut at = 0;
        let mut take = |n: usize| {
            at += n;
            params[at - n..at].to_vec()
        };
        let parts = sizes
            .windows(2)
            .map(|w| (take(w[0] * w[1]), take(w[1])))
            .collect();
        Mlp::from_parts(parts, sizes, device)
    }

    /// The parameters flat: per layer the weight `[in, out]` row-major, then the bias (the
    /// order of [`super::dense::MlpShape`]).
    pub fn flat_params(&self) -> Vec<f32> {
        let values = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().expect("f32 parameters");
        let mut params = Vec::new();
        for layer in &self.layers {
            params.extend(values(layer.weight.val()));
            let bias = layer.bias.as_ref().expect("a bias").val();
            params.extend(
                bias.into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 parameters"),
            );
        }
        params
    }

    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = fast_tanh(x);
            }
        }
        x
    }

    /// [input, hidden..., output]
    pub fn sizes(&self) -> Vec<usize> {
        let mut sizes = vec![self.layers[0].weight.dims()[0]];
        sizes.extend(self.layers.iter().map(|l| l.weight.dims()[1]));
        sizes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Backend;

    #[test]
    fn fast_tanh_is_tanh_with_a_finite_gradient_everywhere() {
        let xs = [
            -1e4f32, -100.0, -45.0, -9.0, -1.5, 0.0, 0.3, 2.0, 9.0, 45.0, 100.0, 1e4,
        ];
        for backend in [Backend::Flex, Backend::Ndarray] {
            let device = backend.autodiff_device();
            let x = Tensor::<1>::from_data(TensorData::new(xs.to_vec(), [xs.len()]), &device)
                .require_grad();
            let y = fast_tanh(x.clone());
            let grads = y.clone().sum().backward();
            let dy: Vec<f32> = x
                .grad(&grads)
                .unwrap()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            let y: Vec<f32> = y.into_data().try_to_vec::<f32>().unwrap();
            for ((x, y), dy) in xs.iter().zip(&y).zip(&dy) {
                let (t, dt) = (x.tanh(), 1.0 - x.tanh() * x.tanh());
                assert!((y - t).abs() < 1e-6, "{backend}: tanh({x}) = {y}, not {t}");
                assert!(
                    dy.is_finite() && (dy - dt).abs() < 1e-5,
                    "{backend}: tanh'({x}) = {dy}, not {dt}"
                );
            }
        }
    }
}
