//! `e^x` inlined for the kernels' inner loops.
//!
//! Every covariance entry, structure-tensor weight and cross-covariance is one `exp`, so
//! libm's out-of-line call would be a large share of a run. This one inlines into the
//! loops: `x = (k + j / 256) ln 2 + r` with `|r| <= ln 2 / 512`, a degree-5 Taylor
//! polynomial for `e^r`, a table entry for `2^(j / 256)` and `2^k` from the exponent bits.

use std::sync::LazyLock;

/// Table entries per octave: `x = (k + j / N) ln 2 + r` with `|r| <= ln 2 / 2N`.
const N: usize = 256;
const N_LOG2_E: f64 = N as f64 * std::f64::consts::LOG2_E;
/// `ln 2 / N` split in two (fdlibm's `ln 2` split, scaled by the power of two `1 / N`):
/// `LN2_HI` has 21 trailing zero bits, so `n * LN2_N_HI` is exact for the `n` in range.
const LN2_N_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000) / N as f64;
const LN2_N_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76) / N as f64;
/// Adding and subtracting `1.5 * 2^52` rounds to the nearest integer.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `2^(j / N)`, `j = 0 .. N`, correctly rounded (from the standard library's `exp2`).
static TWO_POW: LazyLock<[f64; N]> =
    LazyLock::new(|| std::array::from_fn(|j| (j as f64 / N as f64).exp2()));

/// `e^x` within a few ulp of `f64::exp`; results below `e^-708` (subnormal) are 0 —
/// kernel values that small are below any noise variance. `e^r` on `|r| <= ln 2 / 512`
/// by its degree-5 Taylor polynomial (truncation below 1e-20 relative), times a table
/// entry and `2^k` from the exponent bits: about half the multiply-adds of a
/// polynomial over the whole octave (which needs degree 13 for the same accuracy).
#[inline]
pub fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x < -708.0 {
        return 0.0;
    }
    if x > 709.0 {
        return f64::INFINITY;
    }
    let n = (x * N_LOG2_E + ROUND) - ROUND;
    let r = (x - n * LN2_N_HI) - n * LN2_N_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0)))));
    let n = n as i64;
    let (k, j) = (n.div_euclid(N as i64), n.rem_euclid(N as i64) as usize);
    // k is in [-1022, 1022]: 2^k is a normal number.
    p * TWO_POW[j] * f64::from_bits(((k + 1023) as u64) << 52)
}

#[cfg(test)]
mod tests {
    use super::exp;

    #[test]
    fn agrees_with_the_standard_library() {
        let mut worst: f64 = 0.0;
        for i in 0..=200_000 {
            let x = -708.0 + 1417.0 * i as f64 / 200_000.0;
            let (a, b) = (exp(x), x.exp());
            worst = worst.max((a - b).abs() / b);
        }
        assert!(worst < 4e-16, "max relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-800.0), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
    }
}
