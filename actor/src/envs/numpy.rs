//! numpy's summation order, reproduced: gymnasium computes control costs with
//! `np.sum(np.square(a))`, and bit equality with it needs the same association of additions.

/// `np.sum(values)` of a contiguous float64 array: numpy's pairwise summation (8 accumulators
/// for blocks of up to 128, recursive halving above).
pub fn sum(values: &[f64]) -> f64 {
    pairwise(values)
}

/// `np.sum(np.square(a))`.
pub fn sum_of_squares(a: &[f64]) -> f64 {
    if a.len() < 8 {
        // The common case (nu < 8), without the buffer.
        return a.iter().fold(0.0, |acc, x| acc + x * x);
    }
    let squares: Vec<f64> = a.iter().map(|x| x * x).collect();
    pairwise(&squares)
}

fn pairwise(a: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = a.len();
    if n < 8 {
        a.iter().fold(0.0, |acc, x| acc + x)
    } else if n <= BLOCK {
        let mut r = [0.0; 8];
        r.copy_from_slice(&a[..8]);
        let whole = n - n % 8;
        for chunk in a[8..whole].chunks_exact(8) {
            for (acc, x) in r.iter_mut().zip(chunk) {
                *acc += x;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &a[whole..] {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise(&a[..n2]) + pairwise(&a[n2..])
    }
}

/// `np.linalg.norm(v)` of a short vector: `sqrt(v.dot(v))`, where BLAS's dot accumulates
/// with fused multiply-adds (`acc = fma(x_i, x_i, acc)` from `x_0 * x_0`); checked against
/// every distance in the conformance data.
pub fn norm(v: &[f64]) -> f64 {
    match v.split_first() {
        None => 0.0,
        Some((first, rest)) => rest
            .iter()
            .fold(first * first, |acc, x| x.mul_add(*x, acc))
            .sqrt(),
    }
}

/// Python's `x ** 2` (on a float or a numpy scalar): libm's `pow(x, 2.0)`, which is not always
/// the correctly rounded `x * x`. The exponent goes through `black_box` so the compiler
/// cannot turn the call into a multiplication.
pub fn pow2(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairwise_groups_like_numpy() {
        // 1e16 + 1 + ... loses the ones when summed left to right; numpy's 8 accumulators
        // keep them apart until the final tree, so the association is observable.
        let mut v = vec![1.0; 17];
        v[0] = 1e16;
        let sequential = v.iter().fold(0.0, |a, x| a + x);
        assert_eq!(sequential, 1e16);
        // r0 = 1e16 + 1 (rounds to 1e16), r1..r7 = 2 each; tree: (1e16+2)+(4)+(4+4) + 1
        assert_eq!(sum(&v), 1e16 + 16.0);
    }

    #[test]
    fn small_sums_are_sequential() {
        assert_eq!(sum_of_squares(&[1.0, 2.0, 3.0]), 14.0);
        assert_eq!(norm(&[3.0, 4.0]), 5.0);
        assert_eq!(norm(&[]), 0.0);
    }
}
