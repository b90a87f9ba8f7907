//! Vertical accuracy and calibration of a map at checkpoints (report.json `check`).
//!
//! Accuracy as DEM producers report it (ASPRS Positional Accuracy Standards, Edition 2:
//! RMSE on at least [`MIN_POINTS`] checkpoints, no 95 % multiplier; LE90, the 90th
//! percentile of |error|), and calibration of the predictive variance of a new measurement
//! (the map's variance plus the measurement noise): observed coverage of the nominal
//! central intervals of a Gaussian, the RMS of standardised errors (1 when calibrated) and
//! the continuous ranked probability score (CRPS, in metres). The same figures per band of
//! distance to the nearest training point, in point spacings.

use std::collections::BTreeMap;

use serde::Serialize;

/// Nominal probabilities of the central intervals whose coverage is reported.
pub const NOMINAL: [f64; 5] = [0.5, 0.68, 0.9, 0.95, 0.99];

/// Half-widths of those intervals in standard deviations: `Φ⁻¹((1 + p) / 2)`.
const HALF_WIDTH_SD: [f64; 5] = [
    0.674_489_750_196_081_7,
    0.994_457_883_209_753,
    1.644_853_626_951_472_2,
    1.959_963_984_540_054,
    2.575_829_303_548_900_4,
];

/// Fewer scored checkpoints than this get a warning (the ASPRS minimum).
pub const MIN_POINTS: usize = 30;

/// Bands of distance to the nearest training point, in point spacings: `[from, to)`.
pub const DISTANCE_BANDS: [(f64, f64); 4] =
    [(0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, f64::INFINITY)];

/// Accuracy and calibration of one set of checkpoints. NaN (JSON `null`) where undefined:
/// everything without points, the calibration figures without a variance.
#[derive(Clone, Debug, Serialize)]
pub struct Accuracy {
    pub scored: usize,
    pub rmse: f64,
    pub mae: f64,
    /// Mean of map minus checkpoint.
    pub bias: f64,
    pub le90: f64,
    pub le95: f64,
    pub max_abs: f64,
    /// Observed fraction inside each nominal interval, keyed by its probability (`"0.95"`).
    pub coverage: BTreeMap<String, f64>,
    /// RMS of error / predictive standard deviation.
    pub rmsse: f64,
    /// Mean CRPS of the Gaussian predictive distribution (m).
    pub crps: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// [`Accuracy`] of the checkpoints in one band of distance to the data.
#[derive(Clone, Debug, Serialize)]
pub struct DistanceBand {
    /// `[from, to)` in point spacings; `to` is `null` for the last, open band.
    pub spacings: [Option<f64>; 2],
    #[serde(flatten)]
    pub accuracy: Accuracy,
}

/// Accuracy of `errors` (map minus checkpoint) whose predictive variances (of a new
/// measurement) are `variances` (NaN when unknown).
pub fn accuracy(errors: &[f64], variances: &[f64]) -> Accuracy {
    assert_eq!(errors.len(), variances.len(), "one variance per error");
    let n = errors.len();
    let mean = |f: &dyn Fn(usize) -> f64| {
        if n == 0 {
            f64::NAN
        } else {
            (0..n).map(f).sum::<f64>() / n as f64
        }
    };
    let mut abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
    abs.sort_by(f64::total_cmp);
    // NaN stays NaN (f64::max would drop it).
    let sd = |i: usize| variances[i].clamp(0.0, f64::INFINITY).sqrt();
    let coverage = NOMINAL
        .iter()
        .zip(HALF_WIDTH_SD)
        .map(|(p, k)| {
            let inside = mean(&|i| (errors[i].abs() <= k * sd(i)) as u8 as f64);
            let unknown = variances.iter().any(|v| v.is_nan());
            (format!("{p}"), if unknown { f64::NAN } else { inside })
        })
        .collect();
    let warning = (n < MIN_POINTS).then(|| {
        format!("{n} checkpoints scored, fewer than the {MIN_POINTS} an accuracy statement needs")
    });
    Accuracy {
        scored: n,
        rmse: mean(&|i| errors[i] * errors[i]).sqrt(),
        mae: mean(&|i| errors[i].abs()),
        bias: mean(&|i| errors[i]),
        le90: quantile(&abs, 0.9),
        le95: quantile(&abs, 0.95),
        max_abs: abs.last().copied().unwrap_or(f64::NAN),
        coverage,
        rmsse: mean(&|i| errors[i] * errors[i] / variances[i]).sqrt(),
        crps: mean(&|i| crps_gaussian(errors[i], sd(i))),
        warning,
    }
}

/// [`accuracy`] per band of [`DISTANCE_BANDS`], `distances` in point spacings.
pub fn by_distance(errors: &[f64], variances: &[f64], distances: &[f64]) -> Vec<DistanceBand> {
    assert_eq!(errors.len(), distances.len(), "one distance per error");
    DISTANCE_BANDS
        .iter()
        .map(|&(from, to)| {
            let (e, v): (Vec<f64>, Vec<f64>) = (0..errors.len())
                .filter(|&i| from <= distances[i] && distances[i] < to)
                .map(|i| (errors[i], variances[i]))
                .unzip();
            DistanceBand {
                spacings: [Some(from), to.is_finite().then_some(to)],
                accuracy: accuracy(&e, &v),
            }
        })
        .collect()
}

/// The `p`-quantile of sorted values, linear between order statistics (position
/// `p (n - 1)`, numpy's default).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let at = p * (sorted.len() - 1) as f64;
    let (lo, frac) = (at.floor() as usize, at.fract());
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + frac * (sorted[hi] - sorted[lo])
}

/// CRPS of `N(0, sd²)` at `error`: `sd (z (2Φ(z) - 1) + 2φ(z) - 1/√π)`, `z = error / sd`
/// (Gneiting and Raftery 2007); `|error|` when `sd` is 0, NaN when it is NaN.
pub fn crps_gaussian(error: f64, sd: f64) -> f64 {
    if sd == 0.0 {
        return error.abs();
    }
    let z = error / sd;
    let pdf = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
    sd * (z * (2.0 * normal_cdf(z) - 1.0) + 2.0 * pdf - 1.0 / std::f64::consts::PI.sqrt())
}

/// The standard normal CDF, from erfc (relative error below 1.2e-7: Numerical Recipes'
/// Chebyshev fit).
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = [
        -1.265_512_23,
        1.000_023_68,
        0.374_091_96,
        0.096_784_18,
        -0.186_288_06,
        0.278_868_07,
        -1.135_203_98,
        1.488_515_87,
        -0.822_152_23,
        0.170_872_77,
    ];
    let sum = poly.iter().rev().fold(0.0, |acc, c| c + t * acc);
    let r = t * (-z * z + sum).exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_widths_are_the_nominal_normal_quantiles() {
        for (p, k) in NOMINAL.iter().zip(HALF_WIDTH_SD) {
            let got = normal_cdf(k) - normal_cdf(-k);
            assert!((got - p).abs() < 1e-6, "{p}: {got}");
        }
    }

    #[test]
    fn figures_by_hand() {
        let e = [1.0, -2.0, 3.0, -4.0];
        let v = [1.0, 1.0, 4.0, 4.0];
        let a = accuracy(&e, &v);
        assert_eq!(a.scored, 4);
        assert!((a.rmse - 7.5f64.sqrt()).abs() < 1e-12);
        assert_eq!((a.mae, a.bias, a.max_abs), (2.5, -0.5, 4.0));
        // |e| sorted 1 2 3 4: position 0.9 * 3 = 2.7.
        assert!((a.le90 - 3.7).abs() < 1e-12);
        // Inside ±1.96 sd: 1 (sd 1), 3 (sd 2); not 2 (sd 1), 4 (sd 2).
        assert_eq!(a.coverage["0.95"], 0.5);
        assert_eq!(a.coverage["0.99"], 1.0);
        assert_eq!(a.coverage["0.5"], 0.0);
        assert!((a.rmsse - ((1.0 + 4.0 + 2.25 + 4.0) / 4.0f64).sqrt()).abs() < 1e-12);
        assert!(a.warning.is_some());
        // CRPS of a point forecast is |error|; of N(0, 1) at 0 it is 2φ(0) - 1/√π.
        assert_eq!(crps_gaussian(-2.0, 0.0), 2.0);
        let c0 = crps_gaussian(0.0, 1.0);
        assert!((c0 - 0.233_694_977_3).abs() < 1e-7, "{c0}");
        let unknown = accuracy(&e, &[f64::NAN; 4]);
        assert!(
            unknown.coverage["0.5"].is_nan() && unknown.rmsse.is_nan() && unknown.crps.is_nan()
        );
        assert!(accuracy(&[], &[]).rmse.is_nan());
    }

    #[test]
    fn bands_split_by_distance() {
        let e = [1.0, 2.0, 3.0, 4.0, 5.0];
        let bands = by_distance(&e, &[1.0; 5], &[0.5, 0.99, 1.0, 9.0, 50.0]);
        let counts: Vec<usize> = bands.iter().map(|b| b.accuracy.scored).collect();
        assert_eq!(counts, [2, 1, 1, 1]);
        assert_eq!(bands[3].spacings, [Some(10.0), None]);
    }
}
