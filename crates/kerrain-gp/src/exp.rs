//! `e^x` inlined for the kernels' inner loops.
//!
//! Every covariance entry, structure-tensor weight and cross-covariance is one `exp`;
//! through libm's out-of-line call they were a third of a campus run (perf, scale 0.1:
//! `__ieee754_exp_fma` 21 %, its `exp` wrapper 16 %). This one inlines into the loops:
//! `x = k ln 2 + r` with `|r| <= ln 2 / 2`, a degree-13 Taylor polynomial for `e^r`
//! (truncation below 1e-17 relative) and `2^k` from the exponent bits.

const LOG2_E: f64 = std::f64::consts::LOG2_E;
/// `ln 2` split in two (fdlibm's): `LN2_HI` has 21 trailing zero bits, so `k * LN2_HI`
/// is exact for the `k` in range.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// Adding and subtracting `1.5 * 2^52` rounds to the nearest integer.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `e^x` within a few ulp of `f64::exp`; results below `e^-708` (subnormal) are 0 —
/// kernel values that small are below any noise variance.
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
    let k = (x * LOG2_E + ROUND) - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Horner over 1/n!, n = 13 .. 0.
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // k is in [-1022, 1023]: 2^k is a normal number.
    p * f64::from_bits(((k as i64 + 1023) as u64) << 52)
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
