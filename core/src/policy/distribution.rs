//! Action distributions: categorical over logits, diagonal Gaussian with a
//! state-independent log-std, and SAC's tanh-squashed Gaussian whose log-std the network
//! outputs. The burn versions feed the PPO loss; the plain-Rust versions sample during
//! rollouts. Both compute the same log-probabilities (tested).

use burn::tensor::Tensor;
use burn::tensor::activation::log_softmax;
use rand::Rng;
use rand_distr::StandardNormal;

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// Log-probability and entropy per row, in burn.
/// Gaussian: `out` holds the means `[B, A]`, `actions` `[B, A]`, `log_std` `[A]`.
pub fn gaussian_log_prob_entropy(
    mean: Tensor<2>,
    log_std: Tensor<1>,
    actions: Tensor<2>,
) -> (Tensor<1>, Tensor<1>) {
    let [b, a] = mean.dims();
    let log_std_row: Tensor<2> = log_std.clone().reshape([1, a]);
    let z = (actions - mean) * log_std_row.clone().neg().exp();
    let sum_log_std = log_std.sum();
    let log_prob = z
        .square()
        .sum_dim(1)
        .reshape([b])
        .mul_scalar(-0.5)
        .sub(sum_log_std.clone().expand([b]))
        .sub_scalar(0.5 * a as f64 * LN_2PI);
    let entropy = sum_log_std
        .add_scalar(0.5 * a as f64 * (1.0 + LN_2PI))
        .expand([b]);
    (log_prob, entropy)
}

/// Categorical: `logits` `[B, N]`, `one_hot` actions `[B, N]`.
pub fn categorical_log_prob_entropy(
    logits: Tensor<2>,
    one_hot: Tensor<2>,
) -> (Tensor<1>, Tensor<1>) {
    let [b, _] = logits.dims();
    let log_p = log_softmax(logits, 1);
    let log_prob = (log_p.clone() * one_hot).sum_dim(1).reshape([b]);
    let entropy = (log_p.clone().exp() * log_p).sum_dim(1).reshape([b]).neg();
    (log_prob, entropy)
}

/// Samples (or takes the mode of) a Gaussian row; returns the log-probability of the
/// (unclipped) action.
pub fn sample_gaussian(
    mean: &[f32],
    log_std: &[f32],
    deterministic: bool,
    rng: &mut impl Rng,
    action: &mut [f64],
) -> f64 {
    let mut log_prob = -0.5 * mean.len() as f64 * LN_2PI;
    for ((a, &m), &ls) in action.iter_mut().zip(mean).zip(log_std) {
        let z: f64 = if deterministic {
            0.0
        } else {
            rng.sample(StandardNormal)
        };
        let ls = ls as f64;
        *a = m as f64 + ls.exp() * z;
        log_prob -= 0.5 * z * z + ls;
    }
    log_prob
}

/// The log-std range of a squashed Gaussian: the network's raw output r becomes
/// `min + (max - min) (tanh r + 1) / 2`, a smooth bound (CleanRL's) whose gradient never
/// stops, where a clamp's would.
pub const SQUASHED_LOG_STD: (f32, f32) = (-5.0, 2.0);

/// One entry of a squashed-Gaussian draw a = tanh(mean + std z): what acting needs and what
/// SAC's hand-written gradient reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SquashedDraw {
    /// tanh(u) in [-1, 1].
    pub action: f32,
    /// log N(u; mean, std) - log(1 - a^2 + 1e-6): this entry's share of log pi(a | s).
    pub log_prob: f32,
    pub std: f32,
    /// d log_std / d raw, through the smooth bound.
    pub d_log_std: f32,
}

/// The squashed draw of one entry from its mean, its raw log-std output and the noise `z`
/// (0 for the deterministic action, tanh(mean)).
pub fn squashed_draw(mean: f32, raw_log_std: f32, z: f32) -> SquashedDraw {
    let (lo, hi) = SQUASHED_LOG_STD;
    let t = raw_log_std.tanh();
    let log_std = lo + 0.5 * (hi - lo) * (t + 1.0);
    let std = log_std.exp();
    let action = (mean + std * z).tanh();
    let log_prob =
        -0.5 * z * z - log_std - 0.5 * LN_2PI as f32 - (1.0 - action * action + 1e-6).ln();
    SquashedDraw {
        action,
        log_prob,
        std,
        d_log_std: 0.5 * (hi - lo) * (1.0 - t * t),
    }
}

/// Samples (or takes the most likely) index of a categorical row; returns it with its
/// log-probability.
pub fn sample_categorical(logits: &[f32], deterministic: bool, rng: &mut impl Rng) -> (usize, f64) {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
    let log_z = max
        + logits
            .iter()
            .map(|&x| (x as f64 - max).exp())
            .sum::<f64>()
            .ln();
    let index = if deterministic {
        logits
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i)
    } else {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let mut chosen = logits.len() - 1;
        for (i, &x) in logits.iter().enumerate() {
            acc += (x as f64 - log_z).exp();
            if u < acc {
                chosen = i;
                break;
            }
        }
        chosen
    };
    (index, logits[index] as f64 - log_z)
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};
    use rand::SeedableRng;

    use super::*;

    fn t2(v: Vec<f32>, shape: [usize; 2], d: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, shape), d)
    }

    #[test]
    fn burn_and_rust_gaussian_log_probs_agree() {
        let d = Device::flex();
        let mean = vec![0.3f32, -1.0, 0.5, 2.0];
        let log_std = vec![-0.5f32, 0.2];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
        let mut actions = [0.0; 4];
        let lp0 = sample_gaussian(&mean[..2], &log_std, false, &mut rng, &mut actions[..2]);
        let lp1 = sample_gaussian(&mean[2..], &log_std, false, &mut rng, &mut actions[2..]);
        let a32: Vec<f32> = actions.iter().map(|&x| x as f32).collect();
        let (lp, ent) = gaussian_log_prob_entropy(
            t2(mean, [2, 2], &d),
            Tensor::from_data(TensorData::new(log_std.clone(), [2]), &d),
            t2(a32, [2, 2], &d),
        );
        let lp: Vec<f32> = lp.into_data().try_to_vec::<f32>().unwrap();
        assert!((lp[0] as f64 - lp0).abs() < 1e-4, "{lp:?} vs {lp0}");
        assert!((lp[1] as f64 - lp1).abs() < 1e-4, "{lp:?} vs {lp1}");
        let ent: Vec<f32> = ent.into_data().try_to_vec::<f32>().unwrap();
        let expected = (-0.5 + 0.2) + 1.0 * (1.0 + LN_2PI);
        assert!((ent[0] as f64 - expected).abs() < 1e-5 && ent[0] == ent[1]);
    }

    #[test]
    fn burn_and_rust_categorical_log_probs_agree() {
        let d = Device::flex();
        let logits = vec![0.1f32, 2.0, -1.0];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let (i, lp) = sample_categorical(&logits, false, &mut rng);
        let mut one_hot = vec![0f32; 3];
        one_hot[i] = 1.0;
        let (lpb, ent) =
            categorical_log_prob_entropy(t2(logits.clone(), [1, 3], &d), t2(one_hot, [1, 3], &d));
        let lpb: Vec<f32> = lpb.into_data().try_to_vec::<f32>().unwrap();
        assert!((lpb[0] as f64 - lp).abs() < 1e-5);
        let p: Vec<f64> = {
            let z: f64 = logits.iter().map(|&x| (x as f64).exp()).sum();
            logits.iter().map(|&x| (x as f64).exp() / z).collect()
        };
        let h: f64 = -p.iter().map(|p| p * p.ln()).sum::<f64>();
        let ent: Vec<f32> = ent.into_data().try_to_vec::<f32>().unwrap();
        assert!((ent[0] as f64 - h).abs() < 1e-5);
        assert_eq!(sample_categorical(&logits, true, &mut rng).0, 1);
        // Sampling follows the probabilities.
        let mut counts = [0usize; 3];
        for _ in 0..20_000 {
            counts[sample_categorical(&logits, false, &mut rng).0] += 1;
        }
        for (c, p) in counts.iter().zip(&p) {
            assert!((*c as f64 / 20_000.0 - p).abs() < 0.02, "{counts:?} {p:?}");
        }
    }
}
