//! An MLP with a LayerNorm after every hidden layer's affine map (before its tanh), forward
//! and backward by hand over flat parameters: RLPD's critic (Ball et al. 2023, section 4.2:
//! LayerNorm bounds the critic's extrapolation to actions the data never showed). The same
//! GEMMs as [`super::dense`]; tests compare it with burn's autodiff.
//!
//! Parameters, flat: per layer the weight `[in, out]` row-major and the bias, then, on hidden
//! layers, the LayerNorm's gain and shift (`out` each).

use super::dense::{MlpShape, gemm, tanh_in_place};

/// LayerNorm's epsilon (flax's default, as RLPD's code runs it).
const EPSILON: f32 = 1e-6;

/// The layer sizes of a normed MLP, `[input, hidden..., output]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NormedMlpShape(pub MlpShape);

/// One forward pass's activations, kept for its backward pass.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NormedTape {
    rows: usize,
    /// `acts[0]` the input, `acts[l]` layer l's output (after tanh on hidden layers).
    acts: Vec<Vec<f32>>,
    /// Per hidden layer: the normalised pre-activations `(h - mean) / sd`, and `1 / sd` per row.
    normed: Vec<Vec<f32>>,
    inv_sd: Vec<Vec<f32>>,
}

impl NormedTape {
    /// The last forward pass's output, `[rows, output]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map_or(&[], Vec::as_slice)
    }
}

impl NormedMlpShape {
    pub fn new(input: usize, hidden: &[usize], output: usize) -> NormedMlpShape {
        NormedMlpShape(MlpShape::new(input, hidden, output))
    }

    fn n_layers(&self) -> usize {
        self.0.0.len() - 1
    }

    /// `(in, out, weight, bias, gain)` offsets of each layer; `gain` is `None` on the output
    /// layer (the shift follows the gain).
    fn layers(&self) -> Vec<(usize, usize, usize, usize, Option<usize>)> {
        let last = self.n_layers() - 1;
        let mut at = 0;
        self.0
            .0
            .windows(2)
            .enumerate()
            .map(|(l, w)| {
                let (i, o) = (w[0], w[1]);
                let layer = (i, o, at, at + i * o, (l < last).then_some(at + i * o + o));
                at += i * o + o + if l < last { 2 * o } else { 0 };
                layer
            })
            .collect()
    }

    pub fn param_count(&self) -> usize {
        let hidden: usize = self.0.0[1..self.0.0.len() - 1].iter().sum();
        self.0.param_count() + 2 * hidden
    }

    /// A plain MLP's parameters (same sizes) with unit gains and zero shifts inserted.
    pub fn from_plain(&self, plain: &[f32]) -> Vec<f32> {
        assert_eq!(
            plain.len(),
            self.0.param_count(),
            "a plain MLP of these sizes"
        );
        let mut out = Vec::with_capacity(self.param_count());
        let mut at = 0;
        for (i, o, _, _, gain) in self.layers() {
            out.extend_from_slice(&plain[at..at + i * o + o]);
            at += i * o + o;
            if gain.is_some() {
                out.extend(std::iter::repeat_n(1.0, o));
                out.extend(std::iter::repeat_n(0.0, o));
            }
        }
        out
    }

    pub fn forward(&self, params: &[f32], x: &[f32], rows: usize, tape: &mut NormedTape) {
        assert_eq!(
            params.len(),
            self.param_count(),
            "parameters of another shape"
        );
        assert_eq!(x.len(), rows * self.0.0[0], "inputs of another width");
        let n = self.n_layers();
        tape.rows = rows;
        tape.acts.resize_with(n + 1, Vec::new);
        tape.normed.resize_with(n - 1, Vec::new);
        tape.inv_sd.resize_with(n - 1, Vec::new);
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(x);
        for (l, (i, o, w, b, gain)) in self.layers().into_iter().enumerate() {
            let (done, rest) = tape.acts.split_at_mut(l + 1);
            let y = &mut rest[0];
            y.clear();
            for _ in 0..rows {
                y.extend_from_slice(&params[b..b + o]);
            }
            gemm((rows, i, o), &done[l], false, &params[w..], false, 1.0, y);
            let Some(g) = gain else { continue };
            let (gain, shift) = (&params[g..g + o], &params[g + o..g + 2 * o]);
            let (normed, inv_sd) = (&mut tape.normed[l], &mut tape.inv_sd[l]);
            normed.resize(rows * o, 0.0);
            inv_sd.clear();
            for (row, z_row) in y.chunks_exact_mut(o).zip(normed.chunks_exact_mut(o)) {
                let mean = lane_sum(row, row, |h, _| h) / o as f32;
                let var = lane_sum(row, row, |h, _| (h - mean) * (h - mean)) / o as f32;
                let inv = 1.0 / (var + EPSILON).sqrt();
                inv_sd.push(inv);
                for (((h, z), &g), &s) in row.iter_mut().zip(z_row).zip(gain).zip(shift) {
                    *z = (*h - mean) * inv;
                    *h = g * *z + s;
                }
            }
            tanh_in_place(y);
        }
    }

    /// Adds the loss's gradient (given `d_out` at the output of the pass on `tape`) to
    /// `grads`; `d_out` is used as scratch.
    pub fn backward(
        &self,
        params: &[f32],
        tape: &NormedTape,
        d_out: &mut Vec<f32>,
        grads: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        assert_eq!(
            grads.len(),
            self.param_count(),
            "gradients of another shape"
        );
        self.backpropagate(params, tape, d_out, Some(grads), scratch, None);
    }

    /// The loss's gradient at the pass's input, `[rows, input]` (SAC's actor step
    /// differentiates the critic by its action input).
    pub fn input_gradient(
        &self,
        params: &[f32],
        tape: &NormedTape,
        d_out: &mut Vec<f32>,
        scratch: &mut Vec<f32>,
        d_input: &mut Vec<f32>,
    ) {
        self.backpropagate(params, tape, d_out, None, scratch, Some(d_input));
    }

    fn backpropagate(
        &self,
        params: &[f32],
        tape: &NormedTape,
        d_out: &mut Vec<f32>,
        mut grads: Option<&mut [f32]>,
        scratch: &mut Vec<f32>,
        d_input: Option<&mut Vec<f32>>,
    ) {
        let rows = tape.rows;
        assert_eq!(
            d_out.len(),
            rows * self.0.output(),
            "output gradient of another width"
        );
        let layers = self.layers();
        // `delta`: the gradient at layer l's affine output.
        let (mut delta, mut below) = (d_out, scratch);
        for (l, &(i, o, w, b, _)) in layers.iter().enumerate().rev() {
            let input = &tape.acts[l];
            if let Some(grads) = grads.as_deref_mut() {
                gemm(
                    (i, rows, o),
                    input,
                    true,
                    delta,
                    false,
                    1.0,
                    &mut grads[w..b],
                );
                for row in delta.chunks_exact(o) {
                    grads[b..b + o]
                        .iter_mut()
                        .zip(row)
                        .for_each(|(g, d)| *g += d);
                }
            }
            if l == 0 {
                break;
            }
            below.resize(rows * i, 0.0);
            gemm((rows, o, i), delta, false, &params[w..b], true, 0.0, below);
            // Through the tanh, then the LayerNorm of layer l - 1 (width i).
            let g = layers[l - 1].4.expect("a hidden layer has a gain");
            let gain = &params[g..g + i];
            let (normed, inv_sd) = (&tape.normed[l - 1], &tape.inv_sd[l - 1]);
            for (r, (d_row, a_row)) in below
                .chunks_exact_mut(i)
                .zip(input.chunks_exact(i))
                .enumerate()
            {
                let z_row = &normed[r * i..(r + 1) * i];
                for (d, a) in d_row.iter_mut().zip(a_row) {
                    *d *= 1.0 - a * a;
                }
                if let Some(grads) = grads.as_deref_mut() {
                    let (d_gain, d_shift) = grads[g..g + 2 * i].split_at_mut(i);
                    for (((dg, ds), &d), &z) in
                        d_gain.iter_mut().zip(d_shift).zip(&*d_row).zip(z_row)
                    {
                        *dg += d * z;
                        *ds += d;
                    }
                }
                // d z = gain * d out; d h = (d z - mean(d z) - z mean(d z z)) / sd.
                d_row.iter_mut().zip(gain).for_each(|(d, &g)| *d *= g);
                let mean_d = lane_sum(d_row, d_row, |d, _| d) / i as f32;
                let mean_dz = lane_sum(d_row, z_row, |d, z| d * z) / i as f32;
                let inv = inv_sd[r];
                for (d, &z) in d_row.iter_mut().zip(z_row) {
                    *d = inv * (*d - mean_d - z * mean_dz);
                }
            }
            std::mem::swap(&mut delta, &mut below);
        }
        if let Some(d_input) = d_input {
            let (i, o, w, b, _) = layers[0];
            d_input.resize(rows * i, 0.0);
            gemm(
                (rows, o, i),
                delta,
                false,
                &params[w..b],
                true,
                0.0,
                d_input,
            );
        }
    }
}

/// The sum of `f(a[k], b[k])` over k in eight interleaved partial sums, added pairwise at
/// the end: the compiler keeps the partial sums in vector registers, where one running f32
/// sum is a chain of dependent adds (a LayerNorm row's mean and variance were most of RLPD's
/// critic step). The order is fixed, so every CPU gets the same bits.
fn lane_sum(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let (a_rest, b_rest) = (a8.remainder(), b8.remainder());
    for (x, y) in a8.zip(b8) {
        for k in 0..8 {
            lanes[k] += f(x[k], y[k]);
        }
    }
    for (lane, (&x, &y)) in lanes.iter_mut().zip(a_rest.iter().zip(b_rest)) {
        *lane += f(x, y);
    }
    let [a, b, c, d, e, f, g, h] = lanes;
    ((a + e) + (c + g)) + ((b + f) + (d + h))
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::{Rng, SeedableRng};

    use super::*;

    /// The normed MLP in burn's tensor ops, for autodiff: `params` as the flat layout.
    fn burn_forward(shape: &NormedMlpShape, params: &Tensor<1>, x: Tensor<2>) -> Tensor<2> {
        let mut x = x;
        let [rows, _] = x.dims();
        for (i, o, w, b, gain) in shape.layers() {
            let weight = params.clone().slice(w..w + i * o).reshape([i, o]);
            let bias = params.clone().slice(b..b + o).reshape([1, o]);
            let h = x.matmul(weight) + bias;
            x = match gain {
                None => h,
                Some(g) => {
                    let mean = h.clone().mean_dim(1);
                    let centred = h - mean;
                    let var = centred.clone().powf_scalar(2.0).mean_dim(1);
                    let z = centred / var.add_scalar(f64::from(EPSILON)).sqrt();
                    let gain = params.clone().slice(g..g + o).reshape([1, o]);
                    let shift = params.clone().slice(g + o..g + 2 * o).reshape([1, o]);
                    (z * gain.expand([rows, o]) + shift).tanh()
                }
            };
        }
        x
    }

    #[test]
    fn forward_backward_and_input_gradient_agree_with_burn() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        let shape = NormedMlpShape::new(5, &[7, 6], 2);
        let params: Vec<f32> = (0..shape.param_count())
            .map(|_| rng.random_range(-0.8..0.8))
            .collect();
        let rows = 9;
        let x: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let weights: Vec<f32> = (0..rows * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = NormedTape::default();
        shape.forward(&params, &x, rows, &mut tape);

        let device = Device::flex().autodiff();
        let p = Tensor::<1>::from_data(TensorData::new(params.clone(), [params.len()]), &device)
            .require_grad();
        let input =
            Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, 5]), &device).require_grad();
        let out = burn_forward(&shape, &p, input.clone());
        let loss = (out.clone()
            * Tensor::from_data(TensorData::new(weights.clone(), [rows, 2]), &device))
        .sum();
        let burn_out: Vec<f32> = out.into_data().try_to_vec().unwrap();
        for (a, b) in tape.output().iter().zip(&burn_out) {
            assert!((a - b).abs() < 1e-5, "forward {a} vs {b}");
        }
        let grads = loss.backward();
        let expected: Vec<f32> = p.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
        let mut ours = vec![0f32; shape.param_count()];
        let mut d_out = weights.clone();
        shape.backward(&params, &tape, &mut d_out, &mut ours, &mut Vec::new());
        for (k, (a, b)) in ours.iter().zip(&expected).enumerate() {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                "gradient {k}: {a} vs {b}"
            );
        }
        let expected: Vec<f32> = input
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec()
            .unwrap();
        let (mut d_out, mut d_input) = (weights, Vec::new());
        shape.input_gradient(&params, &tape, &mut d_out, &mut Vec::new(), &mut d_input);
        for (a, b) in d_input.iter().zip(&expected) {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                "input gradient {a} vs {b}"
            );
        }
    }

    #[test]
    fn from_plain_inserts_unit_gains_and_zero_shifts() {
        let shape = NormedMlpShape::new(3, &[4], 1);
        let plain: Vec<f32> = (0..shape.0.param_count()).map(|i| i as f32).collect();
        let normed = shape.from_plain(&plain);
        assert_eq!(normed.len(), shape.param_count());
        // Layer 0: 12 weights, 4 biases, then 4 gains and 4 shifts; then layer 1's 5.
        assert_eq!(&normed[..16], &plain[..16]);
        assert_eq!(&normed[16..24], &[1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(&normed[24..], &plain[16..]);
    }
}
