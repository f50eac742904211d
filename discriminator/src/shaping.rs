//! The shaping term of POfD, -log D, computed from logits so it is finite everywhere (the
//! shaped reward that adds it to the environment's is the learner's `reward` module).

use burn::tensor::Tensor;

/// `log(1 + exp(x))` as `max(x, 0) + log(1 + exp(-|x|))`: no overflow for large |x|.
pub fn softplus<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let positive = x.clone().clamp_min(0.0);
    positive + x.abs().neg().exp().add_scalar(1.0).log()
}

/// Scalar version of [`softplus`], for rewards computed outside burn.
pub fn softplus_f64(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// `-log D = -log sigmoid(logit) = softplus(-logit)`: the bonus of a pair before lambda1,
/// large where D takes the pair for the demonstration's (D near 0).
pub fn minus_log_d(logit: f64) -> f64 {
    softplus_f64(-logit)
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};

    use super::*;

    #[test]
    fn shaping_is_finite_for_extreme_logits_and_matches_minus_log_d() {
        for logit in [-1e4, -50.0, -1.0, 0.0, 1.0, 50.0, 1e4] {
            let r = minus_log_d(logit);
            assert!(r.is_finite(), "logit {logit}: {r}");
            let d = 1.0 / (1.0 + (-logit).exp());
            if d > 1e-300 && d < 1.0 {
                assert!(
                    (r - (-d.ln())).abs() < 1e-9 * r.abs().max(1.0),
                    "logit {logit}"
                );
            }
        }
        assert_eq!(minus_log_d(1e4), 0.0, "policy-like: no bonus");
        assert_eq!(minus_log_d(-1e4), 1e4, "expert-like: -log D = -logit");
        let device = Device::flex();
        let x = Tensor::<1>::from_data(TensorData::new(vec![-1e4f32, 0.0, 1e4], [3]), &device);
        let y: Vec<f32> = softplus(x).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(y[0], 0.0);
        assert!((y[1] - std::f32::consts::LN_2).abs() < 1e-6);
        assert_eq!(y[2], 1e4);
    }
}
