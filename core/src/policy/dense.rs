//! The policy and value MLPs in plain Rust over flat parameters, forward and backward by
//! hand: the two hot paths, acting (one forward pass per rollout step) and PPO's minibatch
//! steps. At SB3's sizes (64x64, minibatches of 64) burn spends most of a step in per-op
//! overhead (0.8 ms per minibatch step), while the arithmetic is three small GEMMs per layer
//! of a few microseconds each. burn's modules ([`super::mlp::Mlp`]) hold the same parameters
//! where autodiff is worth its cost (TRPO's natural gradient, behaviour cloning); tests keep
//! the two equal.
//!
//! Parameters of one MLP, flat: per layer the weight `[in, out]` row-major, then the bias,
//! the order of [`super::weights::PolicyWeights`].

use matrixmultiply::sgemm;

/// Up to this many rows, [`gemm`] sums rows itself (measured in `pofd bench backends`).
const SMALL_M: usize = 4;

/// `c = beta * c + a * b` for row-major `c [m, n]`; `a` is `[m, k]` (or, transposed, stored
/// as `[k, m]`), `b` is `[k, n]` (or stored as `[n, k]`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    a_transposed: bool,
    b: &[f32],
    b_transposed: bool,
    beta: f32,
    c: &mut [f32],
) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    if m <= SMALL_M && !a_transposed && !b_transposed {
        // A few rows (acting in a handful of envs): row-by-row sums of b's rows, which the
        // compiler vectorises, beat the packing a blocked GEMM does first.
        for (a_row, c_row) in a.chunks_exact(k).zip(c.chunks_exact_mut(n)).take(m) {
            if beta == 0.0 {
                c_row.fill(0.0); // as in BLAS: c is not read
            } else {
                c_row.iter_mut().for_each(|c| *c *= beta);
            }
            for (&x, b_row) in a_row.iter().zip(b.chunks_exact(n)) {
                c_row.iter_mut().zip(b_row).for_each(|(c, &w)| *c += x * w);
            }
        }
        return;
    }
    let (rsa, csa) = if a_transposed { (1, m) } else { (k, 1) };
    let (rsb, csb) = if b_transposed { (1, k) } else { (n, 1) };
    // SAFETY: the assert above keeps every index the strides reach inside the slices, and
    // `c` is borrowed mutably apart from `a` and `b`.
    unsafe {
        sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// tanh by the rational approximation Eigen uses for f32 (a degree 13/6 minimax fit on
/// [-7.9, 7.9], where f32 tanh reaches 1 - 3e-7): within 3.6e-7 (3 ulps at 1) of `f32::tanh`,
/// branch-free so the compiler vectorises it, and several times faster than libm's tanh.
#[inline(always)]
fn tanh(x: f32) -> f32 {
    let x = x.clamp(-7.905_311, 7.905_311);
    let x2 = x * x;
    let mut p = x2 * -2.760_768_5e-16 + 2.000_188e-13;
    p = p * x2 + -8.604_672e-11;
    p = p * x2 + 5.122_297e-8;
    p = p * x2 + 1.485_722_4e-5;
    p = p * x2 + 6.372_619_3e-4;
    p = p * x2 + 4.893_524_6e-3;
    let mut q = x2 * 1.198_258_4e-6 + 1.185_347_1e-4;
    q = q * x2 + 2.268_434_7e-3;
    q = q * x2 + 4.893_525e-3;
    x * p / q
}

/// tanh of every entry: 8 lanes at a time where the CPU has AVX2 (detected at run time; the
/// same IEEE operations, so the same bits as the portable loop).
pub(crate) fn tanh_in_place(xs: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is present on this CPU, checked just above.
        unsafe { tanh_avx2(xs) };
        return;
    }
    xs.iter_mut().for_each(|x| *x = tanh(*x));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_avx2(xs: &mut [f32]) {
    xs.iter_mut().for_each(|x| *x = tanh(*x));
}

/// The layer sizes of one MLP, `[input, hidden..., output]`, tanh between layers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpShape(pub Vec<usize>);

impl MlpShape {
    pub fn new(input: usize, hidden: &[usize], output: usize) -> MlpShape {
        let mut sizes = vec![input];
        sizes.extend(hidden);
        sizes.push(output);
        MlpShape(sizes)
    }

    pub fn param_count(&self) -> usize {
        self.0.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    pub fn output(&self) -> usize {
        *self.0.last().expect("an MLP has layers")
    }

    /// `(in, out, offset of the weight, offset of the bias)` of each layer.
    fn layers(&self) -> impl Iterator<Item = (usize, usize, usize, usize)> + '_ {
        self.0.windows(2).scan(0, |at, w| {
            let (i, o) = (w[0], w[1]);
            let layer = (i, o, *at, *at + i * o);
            *at += i * o + o;
            Some(layer)
        })
    }

    /// Runs `rows` inputs `x [rows, in]` through the MLP; the output is `tape.output()`.
    pub fn forward(&self, params: &[f32], x: &[f32], rows: usize, tape: &mut Tape) {
        assert_eq!(
            params.len(),
            self.param_count(),
            "parameters of another shape"
        );
        assert_eq!(x.len(), rows * self.0[0], "inputs of another width");
        let n_layers = self.0.len() - 1;
        tape.rows = rows;
        tape.acts.resize_with(n_layers + 1, Vec::new);
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(x);
        for (l, (i, o, w, b)) in self.layers().enumerate() {
            let (done, rest) = tape.acts.split_at_mut(l + 1);
            let y = &mut rest[0];
            y.clear();
            for _ in 0..rows {
                y.extend_from_slice(&params[b..b + o]);
            }
            gemm((rows, i, o), &done[l], false, &params[w..], false, 1.0, y);
            if l + 1 < n_layers {
                tanh_in_place(y);
            }
        }
    }

    /// Adds the gradient of a loss to `grads` (same layout as the parameters), given the
    /// loss's gradient `d_out [rows, output]` with respect to the output of the forward pass
    /// recorded on `tape`. `d_out` is used as scratch.
    pub fn backward(
        &self,
        params: &[f32],
        tape: &Tape,
        d_out: &mut Vec<f32>,
        grads: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        assert_eq!(
            grads.len(),
            self.param_count(),
            "gradients of another shape"
        );
        self.backpropagate(params, tape, d_out, Some(grads), scratch, None, &[]);
    }

    /// The gradient of a loss with respect to the forward pass's input, `d_input [rows,
    /// input]`, given its gradient `d_out` at the output (DDPG's actor step differentiates
    /// the critic by its action input; the critic's own parameters do not move). `d_out` is
    /// used as scratch.
    pub fn input_gradient(
        &self,
        params: &[f32],
        tape: &Tape,
        d_out: &mut Vec<f32>,
        scratch: &mut Vec<f32>,
        d_input: &mut Vec<f32>,
    ) {
        self.backpropagate(params, tape, d_out, None, scratch, Some(d_input), &[]);
    }

    /// The change of the forward pass's output on `tape` along the parameter direction `dir`
    /// (the parameters' layout), `J dir [rows, output]`, into `d_out`: forward-mode
    /// differentiation (`dz_l = dh_{l-1} W_l + h_{l-1} dW_l + db_l`, `dh_l = (1 - h_l^2)
    /// dz_l`). TRPO's Fisher product is `J^T M J v`: this, then [`MlpShape::backward`].
    pub fn jvp(
        &self,
        params: &[f32],
        dir: &[f32],
        tape: &Tape,
        d_out: &mut Vec<f32>,
        scratch: &mut Vec<f32>,
    ) {
        assert_eq!(
            dir.len(),
            self.param_count(),
            "a direction of another shape"
        );
        let rows = tape.rows;
        let n_layers = self.0.len() - 1;
        // `below` is the input's change (none at the first layer), `dz` this layer's.
        let (mut below, mut dz) = (scratch, d_out);
        for (l, (i, o, w, b)) in self.layers().enumerate() {
            dz.clear();
            for _ in 0..rows {
                dz.extend_from_slice(&dir[b..b + o]);
            }
            gemm(
                (rows, i, o),
                &tape.acts[l],
                false,
                &dir[w..],
                false,
                1.0,
                dz,
            );
            if l > 0 {
                gemm((rows, i, o), below, false, &params[w..], false, 1.0, dz);
            }
            if l + 1 < n_layers {
                for (d, y) in dz.iter_mut().zip(&tape.acts[l + 1]) {
                    *d *= 1.0 - y * y;
                }
            }
            std::mem::swap(&mut below, &mut dz);
        }
        // The last layer's change is in `below`, which is `scratch` after an even number of
        // layers: move it into `d_out`.
        if n_layers.is_multiple_of(2) {
            std::mem::swap(below, dz);
        }
    }

    /// For an MLP with one output (a logit): the input-gradient penalty of the last forward
    /// pass, `P = mean over rows of ||d out / d input||^2`, returned, with the gradient of
    /// `weight * P + L` added to `grads`, where `d_out` is the gradient of the loss `L` at the
    /// output (as for [`MlpShape::backward`]). This is the double backward the gradient penalty
    /// needs, written out: the input gradient is a second pass down the network
    /// (`u_{l-1} = (u_l * (1 - h_l^2)) W_l^T`, from `u = w_out`), and its own backward pass
    /// reaches the parameters twice, through the weights it multiplies by and through the
    /// hidden activations `h_l`, which it hands to the ordinary backward pass at each layer.
    /// When the pass is a shard of a minibatch of `mean_over` rows (`tape.rows` for a whole
    /// one), the mean is over those: the shards' penalties and gradients sum to the whole's.
    #[allow(clippy::too_many_arguments)]
    pub fn backward_with_input_gradient_penalty(
        &self,
        params: &[f32],
        tape: &Tape,
        d_out: &mut Vec<f32>,
        weight: f32,
        mean_over: usize,
        grads: &mut [f32],
        scratch: &mut PenaltyScratch,
    ) -> f32 {
        assert_eq!(self.output(), 1, "the penalty is of a one-output MLP");
        assert_eq!(
            grads.len(),
            self.param_count(),
            "gradients of another shape"
        );
        let rows = tape.rows;
        let layers: Vec<_> = self.layers().collect();
        let n = layers.len();
        let PenaltyScratch {
            u,
            d,
            u_bar,
            d_bar,
            hidden,
            below,
        } = scratch;
        // u[l]: d out / d acts[l], for l = n-1 (the output layer's input) down to 0.
        u.resize_with(n, Vec::new);
        d.resize_with(n, Vec::new);
        let (_, _, w_out, b_out) = layers[n - 1];
        u[n - 1].clear();
        for _ in 0..rows {
            u[n - 1].extend_from_slice(&params[w_out..b_out]);
        }
        for l in (0..n - 1).rev() {
            let (i, o, w, b) = layers[l];
            // d[l]: d out / d (layer l's pre-activation), through its tanh.
            let (below_l, above) = u.split_at_mut(l + 1);
            d[l].clear();
            d[l].extend(
                above[0]
                    .iter()
                    .zip(&tape.acts[l + 1])
                    .map(|(g, h)| g * (1.0 - h * h)),
            );
            below_l[l].resize(rows * i, 0.0);
            gemm(
                (rows, o, i),
                &d[l],
                false,
                &params[w..b],
                true,
                0.0,
                &mut below_l[l],
            );
        }
        let penalty = u[0].iter().map(|g| g * g).sum::<f32>() / mean_over as f32;

        // Backward through the input gradient, from d P / d u[0] = 2 u[0] / mean_over.
        u_bar.clear();
        u_bar.extend(u[0].iter().map(|g| 2.0 * weight * g / mean_over as f32));
        hidden.resize_with(n, Vec::new);
        hidden[0].clear();
        for l in 0..n - 1 {
            let (i, o, w, b) = layers[l];
            // u[l] = d[l] W_l^T: to W_l, and to d[l].
            gemm(
                (i, rows, o),
                u_bar,
                true,
                &d[l],
                false,
                1.0,
                &mut grads[w..b],
            );
            d_bar.resize(rows * o, 0.0);
            gemm((rows, i, o), u_bar, false, &params[w..b], false, 0.0, d_bar);
            // d[l] = u[l+1] * (1 - h^2): to u[l+1], and to the activation h = acts[l+1].
            let h = &tape.acts[l + 1];
            hidden[l + 1].clear();
            hidden[l + 1].extend(
                d_bar
                    .iter()
                    .zip(&u[l + 1])
                    .zip(h)
                    .map(|((db, g), h)| -2.0 * h * db * g),
            );
            u_bar.clear();
            u_bar.extend(d_bar.iter().zip(h).map(|(db, h)| db * (1.0 - h * h)));
        }
        // u[n-1] is the output layer's weight column on every row.
        for row in u_bar.chunks_exact(layers[n - 1].0) {
            grads[w_out..b_out]
                .iter_mut()
                .zip(row)
                .for_each(|(g, x)| *g += x);
        }
        self.backpropagate(params, tape, d_out, Some(grads), below, None, hidden);
        penalty
    }

    #[allow(clippy::too_many_arguments)]
    fn backpropagate(
        &self,
        params: &[f32],
        tape: &Tape,
        d_out: &mut Vec<f32>,
        mut grads: Option<&mut [f32]>,
        scratch: &mut Vec<f32>,
        d_input: Option<&mut Vec<f32>>,
        hidden: &[Vec<f32>],
    ) {
        let rows = tape.rows;
        assert_eq!(
            d_out.len(),
            rows * self.output(),
            "output gradient of another width"
        );
        let layers: Vec<_> = self.layers().collect();
        // `delta` is the gradient at layer l's pre-activation.
        let (mut delta, mut below) = (d_out, scratch);
        for (l, &(i, o, w, b)) in layers.iter().enumerate().rev() {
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
                    for (g, d) in grads[b..b + o].iter_mut().zip(row) {
                        *g += d;
                    }
                }
            }
            if l > 0 {
                below.resize(rows * i, 0.0);
                gemm((rows, o, i), delta, false, &params[w..b], true, 0.0, below);
                // What reaches this layer's input by another path (the gradient penalty's).
                if let Some(extra) = hidden.get(l).filter(|e| !e.is_empty()) {
                    below.iter_mut().zip(extra).for_each(|(d, e)| *d += e);
                }
                // Through the tanh that made this layer's input: d tanh = 1 - tanh^2.
                for (d, y) in below.iter_mut().zip(input) {
                    *d *= 1.0 - y * y;
                }
                std::mem::swap(&mut delta, &mut below);
            }
        }
        if let Some(d_input) = d_input {
            let (i, o, w, b) = layers[0];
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

/// Buffers of [`MlpShape::backward_with_input_gradient_penalty`], reused across calls.
#[derive(Debug, Clone, Default)]
pub struct PenaltyScratch {
    u: Vec<Vec<f32>>,
    d: Vec<Vec<f32>>,
    u_bar: Vec<f32>,
    d_bar: Vec<f32>,
    hidden: Vec<Vec<f32>>,
    below: Vec<f32>,
}

/// The activations of one forward pass, kept for its backward pass; reused across calls so
/// that a forward pass allocates nothing once warm.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tape {
    rows: usize,
    /// `acts[0]` the input, `acts[l]` layer l's output (after tanh on hidden layers).
    acts: Vec<Vec<f32>>,
}

impl Tape {
    /// The last forward pass's output, `[rows, output]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map_or(&[], Vec::as_slice)
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::policy::mlp::Mlp;

    #[test]
    fn tanh_is_within_three_ulps_of_libm() {
        let mut worst = 0f32;
        for i in -200_000..=200_000 {
            let x = i as f32 * 1e-4;
            worst = worst.max((tanh(x) - x.tanh()).abs());
        }
        for x in [-1e30f32, -50.0, 50.0, 1e30] {
            worst = worst.max((tanh(x) - x.tanh()).abs());
        }
        // The vectorised loop gives the portable one's bits.
        let xs: Vec<f32> = (-3000..3000).map(|i| i as f32 * 3.3e-3).collect();
        let mut fast = xs.clone();
        tanh_in_place(&mut fast);
        let portable: Vec<f32> = xs.iter().map(|&x| tanh(x)).collect();
        assert_eq!(fast, portable);
        assert!(worst <= 3.6e-7, "max error {worst}");
        assert!(tanh(f32::NAN).is_nan());
    }

    fn random_mlp(shape: &MlpShape, rng: &mut impl Rng) -> (Vec<f32>, Mlp) {
        let params: Vec<f32> = (0..shape.param_count())
            .map(|_| rng.random_range(-0.6..0.6))
            .collect();
        let parts = shape
            .layers()
            .map(|(_, o, w, b)| (params[w..b].to_vec(), params[b..b + o].to_vec()))
            .collect();
        let mlp = Mlp::from_parts(parts, &shape.0, &Device::flex().autodiff());
        (params, mlp)
    }

    #[test]
    fn forward_and_backward_agree_with_burn() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let shape = MlpShape::new(5, &[7, 6], 3);
        let (params, mlp) = random_mlp(&shape, &mut rng);
        let rows = 9;
        let x: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let weights: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = Tape::default();
        shape.forward(&params, &x, rows, &mut tape);

        // burn: the same loss, sum(out * weights), differentiated by autodiff.
        let device = Device::flex().autodiff();
        let out = mlp.forward(Tensor::from_data(TensorData::new(x, [rows, 5]), &device));
        let loss = (out.clone()
            * Tensor::from_data(TensorData::new(weights.clone(), [rows, 3]), &device))
        .sum();
        let burn_out: Vec<f32> = out.into_data().try_to_vec().unwrap();
        for (a, b) in tape.output().iter().zip(&burn_out) {
            assert!((a - b).abs() < 1e-5, "forward {a} vs {b}");
        }
        let grads = loss.backward();
        let mut expected = Vec::new();
        let values = |p: &Param<Tensor<2>>| -> Vec<f32> {
            p.grad(&grads).unwrap().into_data().try_to_vec().unwrap()
        };
        for layer in &mlp.layers {
            expected.extend(values(&layer.weight));
            let b = layer.bias.as_ref().unwrap();
            expected.extend(
                b.grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap(),
            );
        }
        let mut ours = vec![0f32; shape.param_count()];
        let mut d_out = weights;
        shape.backward(&params, &tape, &mut d_out, &mut ours, &mut Vec::new());
        for (k, (a, b)) in ours.iter().zip(&expected).enumerate() {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                "gradient {k}: {a} vs {b}"
            );
        }
        // The backward pass adds to what is there.
        let mut twice = ours.clone();
        let mut d_out: Vec<f32> = (0..rows * 3).map(|_| 0.0).collect();
        shape.backward(&params, &tape, &mut d_out, &mut twice, &mut Vec::new());
        assert_eq!(twice, ours, "a zero output gradient adds nothing");
    }

    #[test]
    fn the_input_gradient_agrees_with_burn() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(6);
        let shape = MlpShape::new(5, &[7, 6], 2);
        let (params, mlp) = random_mlp(&shape, &mut rng);
        let rows = 4;
        let x: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let weights: Vec<f32> = (0..rows * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
        let device = Device::flex().autodiff();
        let input =
            Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, 5]), &device).require_grad();
        let out = mlp.forward(input.clone());
        let loss =
            (out * Tensor::from_data(TensorData::new(weights.clone(), [rows, 2]), &device)).sum();
        let grads = loss.backward();
        let expected: Vec<f32> = input
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec()
            .unwrap();
        let mut tape = Tape::default();
        shape.forward(&params, &x, rows, &mut tape);
        let (mut d_out, mut ours) = (weights, Vec::new());
        shape.input_gradient(&params, &tape, &mut d_out, &mut Vec::new(), &mut ours);
        assert_eq!(ours.len(), expected.len());
        for (a, b) in ours.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    /// `J v` by forward mode is the adjoint of the backward pass (held to burn above):
    /// `u . (J v) = (J^T u) . v` for any u, v; and it is the output's central difference along
    /// v. Odd and even layer counts (the result's buffer swaps with the scratch's).
    #[test]
    fn the_forward_mode_product_is_the_backward_passs_adjoint_and_the_outputs_change() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        for hidden in [&[6][..], &[7, 6], &[5, 6, 4]] {
            let shape = MlpShape::new(5, hidden, 3);
            let (params, _) = random_mlp(&shape, &mut rng);
            let rows = 8;
            let x: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
            let n = shape.param_count();
            let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut tape = Tape::default();
            shape.forward(&params, &x, rows, &mut tape);
            let (mut jv, mut scratch) = (Vec::new(), Vec::new());
            shape.jvp(&params, &v, &tape, &mut jv, &mut scratch);
            assert_eq!(jv.len(), rows * 3, "{hidden:?}");
            let mut jtu = vec![0f32; n];
            shape.backward(&params, &tape, &mut u.clone(), &mut jtu, &mut scratch);
            let dot = |a: &[f32], b: &[f32]| -> f64 {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| f64::from(*x) * f64::from(*y))
                    .sum()
            };
            let (left, right) = (dot(&u, &jv), dot(&jtu, &v));
            assert!(
                (left - right).abs() < 1e-4 * left.abs().max(1.0),
                "{hidden:?}: u.Jv {left} vs J^T u.v {right}"
            );
            let eps = 1e-3f32;
            let moved = |sign: f32| {
                let p: Vec<f32> = params
                    .iter()
                    .zip(&v)
                    .map(|(p, d)| p + sign * eps * d)
                    .collect();
                let mut t = Tape::default();
                shape.forward(&p, &x, rows, &mut t);
                t.output().to_vec()
            };
            let (up, down) = (moved(1.0), moved(-1.0));
            for (k, a) in jv.iter().enumerate() {
                let fd = (up[k] - down[k]) / (2.0 * eps);
                assert!(
                    (a - fd).abs() < 2e-2 * (1.0 + fd.abs()),
                    "{hidden:?}[{k}]: {a} vs {fd}"
                );
            }
        }
    }

    /// The penalty is the mean squared input gradient, and its parameter gradient matches
    /// central differences of the penalty (the discriminator's tests hold the whole loss to
    /// burn's autodiff).
    #[test]
    fn the_input_gradient_penalty_and_its_gradient_agree_with_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        let shape = MlpShape::new(3, &[5, 4], 1);
        let (params, _) = random_mlp(&shape, &mut rng);
        let rows = 6;
        let x: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.5..1.5)).collect();
        let penalty = |params: &[f32], grads: &mut [f32]| {
            let mut tape = Tape::default();
            shape.forward(params, &x, rows, &mut tape);
            let mut zero = vec![0.0; rows];
            let mut scratch = PenaltyScratch::default();
            shape.backward_with_input_gradient_penalty(
                params,
                &tape,
                &mut zero,
                1.0,
                rows,
                grads,
                &mut scratch,
            )
        };
        let mut grads = vec![0.0; shape.param_count()];
        let p = penalty(&params, &mut grads);
        let mut tape = Tape::default();
        shape.forward(&params, &x, rows, &mut tape);
        let (mut ones, mut d_input) = (vec![1.0; rows], Vec::new());
        shape.input_gradient(&params, &tape, &mut ones, &mut Vec::new(), &mut d_input);
        let expected = d_input.iter().map(|g| g * g).sum::<f32>() / rows as f32;
        assert!((p - expected).abs() < 1e-5 * expected, "{p} vs {expected}");
        let eps = 1e-2f32;
        for k in 0..params.len() {
            let (mut up, mut down) = (params.clone(), params.clone());
            up[k] += eps;
            down[k] -= eps;
            let mut unused = vec![0.0; params.len()];
            let fd = (penalty(&up, &mut unused) - penalty(&down, &mut unused)) / (2.0 * eps);
            assert!(
                (fd - grads[k]).abs() < 3e-3 * (1.0 + fd.abs()),
                "parameter {k}: {} vs finite difference {fd}",
                grads[k]
            );
        }
    }
}
