//! The gap blend: per distance bin, the weight of a trend against TIN and the variance of a
//! new measurement, fitted on the artificial gaps' errors.

use std::collections::BTreeMap;

use super::gaps::{GapError, GapSets};
use super::params::*;
use crate::config::TwoScaleConfig;

/// Blend weights and predictive variance as functions of the distance to the data,
/// piecewise linear between the fitted bins; beyond the last one the weights stay and the
/// variance keeps growing.
#[derive(serde::Serialize, serde::Deserialize)]
pub(super) struct GapBlend {
    /// Median distance of each fitted bin's points (m), increasing.
    pub(super) distance: Vec<f64>,
    /// Weight of the coarse trend and of the bent TIN (at most one non-zero per bin).
    pub(super) weight: Vec<[f64; 2]>,
    /// Variance of a new measurement in each fitted bin as `(δ², variance)` points,
    /// `δ` the disagreement of TIN and the coarse trend ([`calibrated_by_disagreement`]);
    /// empty for the anchor at the data.
    pub(super) var: Vec<Vec<(f64, f64)>>,
    /// `[a, b]` of the variance `a + b δ²` fitted to all of each bin's errors
    /// ([`pooled_line`]), `a` at most the variance of the bin's first group; the bin's
    /// variance is the larger of the two.
    pub(super) pooled: Vec<[f64; 2]>,
}

/// The gap blend at one query: `mean = tin + coarse (C - tin) + bent (C - TIN(C))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct BlendAt {
    pub(super) coarse: f64,
    pub(super) bent: f64,
    /// Variance of a new measurement.
    pub(super) var: f64,
}

/// The two trends a distance bin can blend with TIN.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Trend {
    /// The coarse trend.
    Coarse,
    /// `TIN(ŷ) + coarse - TIN(coarse at the data)`.
    Bent,
}

impl Trend {
    pub(super) fn error(self, g: &GapError) -> f64 {
        match self {
            Trend::Coarse => g.coarse,
            Trend::Bent => g.bent,
        }
    }
}

/// One gap group's blend of TIN with a trend at weight `w`: its squared error relative to
/// TIN's is `1 - 2 w a + w² b` (`a`, `b` from the group's sums).
#[derive(Clone, Copy)]
pub(super) struct RelativeError {
    pub(super) a: f64,
    pub(super) b: f64,
}

impl RelativeError {
    pub(super) fn at(self, w: f64) -> f64 {
        1.0 - 2.0 * w * self.a + w * w * self.b
    }
}

/// The relative error of blending TIN with `trend`, per gap group (round x shape) with at
/// least `MIN_BIN_POINTS` points in `bin`; the whole bin as one group when none is that
/// large.
pub(super) fn relative_errors(bin: &[GapError], trend: Trend) -> Vec<RelativeError> {
    let sums = |errors: &mut dyn Iterator<Item = &GapError>| {
        let (mut tin, mut cross, mut apart) = (0.0, 0.0, 0.0);
        for g in errors {
            let (et, ep) = (g.tin, trend.error(g));
            tin += et * et;
            cross += et * (et - ep);
            apart += (et - ep).powi(2);
        }
        let tin = tin.max(f64::MIN_POSITIVE);
        RelativeError {
            a: cross / tin,
            b: apart / tin,
        }
    };
    let mut groups: BTreeMap<usize, Vec<&GapError>> = BTreeMap::new();
    for g in bin {
        groups.entry(g.group).or_default().push(g);
    }
    let per_group: Vec<RelativeError> = groups
        .values()
        .filter(|members| members.len() >= MIN_BIN_POINTS)
        .map(|members| sums(&mut members.iter().copied()))
        .collect();
    if per_group.is_empty() {
        vec![sums(&mut bin.iter())]
    } else {
        per_group
    }
}

/// `trend`'s weight in one distance bin (in `[0, max_weight]`) and the blend's error
/// relative to TIN's there: the weight minimises the geometric mean over gap groups of the
/// blend's squared error relative to TIN's — the statistic the real splits are scored by —
/// so each group counts the same whatever the size of its errors, and a weight that halves
/// one group's error while doubling another's gains nothing. Pooled least squares is ruled
/// by the one group with the largest errors (jacksboro: 1.40 times TIN's MSE on the test),
/// and the median of the groups' own optima ignores what a weight costs where it is wrong
/// (jacksboro, 6-12 spacings: optima from -0.37 to 3.2, median 0.36, a third worse than
/// TIN on the test gaps there).
pub(super) fn balanced_weight(bin: &[GapError], trend: Trend, max_weight: f64) -> (f64, f64) {
    let groups = relative_errors(bin, trend);
    let error = |w: f64| {
        let logs: f64 = groups.iter().map(|g| g.at(w).max(1e-12).ln()).sum();
        (logs / groups.len() as f64).exp()
    };
    (0..=WEIGHT_STEPS)
        .map(|k| max_weight * k as f64 / WEIGHT_STEPS as f64)
        .map(|w| (w, error(w)))
        .fold(
            (0.0, f64::INFINITY),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

impl GapBlend {
    /// Fitted with weights up to `two_scale.max_weight` on `sets.weights` and variances
    /// whose 2 sd cover `two_scale.covered` of the errors of `sets.for_variances()` (a distance
    /// bin too small there: of the weights' errors), in `two_scale.disagreement_groups`
    /// groups, at least `two_scale.variance_floor` of a bin's mean squared error. A bin sits
    /// at the median distance of the weights' errors in it, its variance too (the smaller
    /// gaps' errors lie nearer the data within the bin).
    pub(super) fn fit(sets: &GapSets, t: &TwoScaleConfig) -> Self {
        let (max_weight, covered) = (t.max_weight, t.covered);
        let mut out = Self::empty();
        let fitted = sets.weights.bins.iter().enumerate();
        for (k, bin) in fitted.filter(|(_, b)| b.len() >= MIN_BIN_POINTS) {
            let calibrated = match &sets.for_variances().bins[k] {
                v if v.len() >= MIN_BIN_POINTS => v,
                _ => bin,
            };
            // The trend that brings the blend's error furthest below TIN's (the coarse
            // trend on a tie: nothing to bend).
            let [coarse, bent] = [Trend::Coarse, Trend::Bent].map(|trend| {
                let (w, error) = balanced_weight(bin, trend, max_weight);
                (error, w, trend)
            });
            let (_, w, trend) = if bent.0 < coarse.0 { bent } else { coarse };
            // (δ², e²) per gap point, δ = TIN - coarse: where the data and the coarse trend
            // disagree the blend is less sure.
            let mut pairs: Vec<(f64, f64)> = calibrated
                .iter()
                .map(|g| {
                    let e = (1.0 - w) * g.tin + w * trend.error(g);
                    ((g.tin - g.coarse).powi(2), e * e)
                })
                .collect();
            let mut ds: Vec<f64> = bin.iter().map(|g| g.distance).collect();
            ds.sort_by(f64::total_cmp);
            out.distance.push(ds[ds.len() / 2]);
            out.weight.push(match trend {
                Trend::Coarse => [w, 0.0],
                Trend::Bent => [0.0, w],
            });
            // The pooled line extends the variance's growth with the disagreement; where
            // TIN and the trend agree it never exceeds what the group of the smallest
            // disagreements measured: errors the disagreement does not explain (walls one
            // spacing from the data) raise the line's intercept, and with it the variance
            // of every cell of flat ground. The cap lowers the whole line (its slope kept),
            // so it no longer covers `covered` of the bin's errors on its own.
            let [a, b] = pooled_line(&pairs, covered);
            let groups = calibrated_by_disagreement(&mut pairs, t);
            out.pooled.push([a.min(groups[0].1), b]);
            out.var.push(groups);
        }
        out
    }

    /// Only the anchor at the data: a training point is predicted by its denoised
    /// height (weight 0) with the fine GP's variance.
    pub(super) fn empty() -> Self {
        Self {
            distance: vec![0.0],
            weight: vec![[0.0; 2]],
            var: vec![Vec::new()],
            pooled: vec![[0.0; 2]],
        }
    }

    /// Whether any bin blends with the bent TIN (which needs the coarse trend at the data).
    pub(super) fn bends(&self) -> bool {
        self.weight.iter().any(|w| w[1] > 0.0)
    }

    /// Whether any distance bin was fitted (too few points or no gaps: none).
    pub(super) fn is_fitted(&self) -> bool {
        self.distance.len() > 1
    }

    /// The variance of a new measurement in fitted bin `k` (from 1) at disagreement `delta`.
    fn var_in(&self, k: usize, delta: f64) -> f64 {
        let [a, b] = self.pooled[k];
        let d2 = delta * delta;
        interpolate(&self.var[k], d2).max(a + b * d2)
    }

    /// Blend weights and variance of a new measurement at distance `d` from the data,
    /// where TIN and the coarse trend differ by `delta`. `at_data` is the variance at a
    /// training point (the fine GP's, with noise): the GP's variance is used at the data
    /// and the measured gap errors from the first fitted distance on, linearly in between.
    /// Beyond the largest artificial gap the variance keeps growing, at least linearly
    /// through the origin (`var(d) / d` never falls below its value at the last bin): a
    /// gap twice as wide as any measured is never more certain than the widest one.
    pub(super) fn at(&self, d: f64, delta: f64, at_data: f64) -> BlendAt {
        let n = self.distance.len();
        let blend = |w: [f64; 2], var: f64| BlendAt {
            coarse: w[0],
            bent: w[1],
            var,
        };
        if n <= 1 {
            return blend([0.0; 2], at_data);
        }
        // At the data the fine GP's own variance: capping it by the errors measured one
        // spacing away made noisy data over-confident (paper terrain, sigma 0.5: 2-sigma
        // coverage 0.30), because those errors are mostly the noise itself.
        let var = |k: usize| {
            if k == 0 {
                at_data
            } else {
                self.var_in(k, delta)
            }
        };
        if d.is_nan() || d <= 0.0 {
            // At the data (or an undefined distance): the fine GP's variance.
            return blend(self.weight[0], at_data);
        }
        let k = self.distance.partition_point(|&x| x <= d).max(1);
        if k == n {
            let last = var(n - 1);
            let (d_last, d_prev) = (self.distance[n - 1], self.distance[n - 2]);
            let segment = if d_last > d_prev {
                (last - var(n - 2)) / (d_last - d_prev)
            } else {
                0.0
            };
            let slope = segment.max(last / d_last.max(f64::MIN_POSITIVE));
            return blend(self.weight[n - 1], last + slope * (d - d_last));
        }
        let width = self.distance[k] - self.distance[k - 1];
        let t = if width > 0.0 {
            (d - self.distance[k - 1]) / width
        } else {
            1.0
        };
        let (w0, w1) = (self.weight[k - 1], self.weight[k]);
        blend(
            [0, 1].map(|j| w0[j] + t * (w1[j] - w0[j])),
            var(k - 1) + t * (var(k) - var(k - 1)),
        )
    }

    /// The variance of a new measurement in the first fitted bin where TIN and the coarse
    /// trend agree: what a point near the data but without a fine GP of its own gets.
    pub(super) fn near_data_var(&self) -> Option<f64> {
        self.is_fitted().then(|| self.var_in(1, 0.0))
    }

    pub(super) fn describe(&self, spacing: f64) -> String {
        let parts: Vec<String> = (1..self.distance.len())
            .map(|i| {
                let [coarse, bent] = self.weight[i];
                let w = if bent > 0.0 {
                    format!("w {bent:.2} bent")
                } else {
                    format!("w {coarse:.2}")
                };
                let vars: Vec<String> = self.var[i]
                    .iter()
                    .map(|(d2, v)| format!("{v:.3} at delta {:.2}", d2.sqrt()))
                    .collect();
                format!(
                    "d {:.1} s: {w}, var {}",
                    self.distance[i] / spacing,
                    vars.join(" / ")
                )
            })
            .collect();
        format!("gap blend [{}]", parts.join("; "))
    }
}

/// `[a, b]` of `e² ≈ a + b δ²` by least squares over a bin's `(δ², e²)` pairs (`a, b >= 0`),
/// then both scaled so that 2 standard deviations cover `covered` of the bin's errors:
/// gap errors mix many small and a few large ones, and at the least-squares variance
/// 2-sigma intervals covered 0.88 of autzen's test points.
fn pooled_line(pairs: &[(f64, f64)], covered: f64) -> [f64; 2] {
    let m = pairs.len() as f64;
    let (md, me) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / m,
        pairs.iter().map(|p| p.1).sum::<f64>() / m,
    );
    let cov = pairs.iter().map(|p| (p.1 - me) * (p.0 - md)).sum::<f64>() / m;
    let vd = pairs.iter().map(|p| (p.0 - md).powi(2)).sum::<f64>() / m;
    let mut b = if vd > 0.0 { (cov / vd).max(0.0) } else { 0.0 };
    let mut a = me - b * md;
    if a < 0.0 {
        a = 0.0;
        let d4 = pairs.iter().map(|p| p.0 * p.0).sum::<f64>();
        b = if d4 > 0.0 {
            pairs.iter().map(|p| p.1 * p.0).sum::<f64>() / d4
        } else {
            0.0
        };
    }
    let mut spread: Vec<f64> = pairs
        .iter()
        .filter(|p| a + b * p.0 > 0.0)
        .map(|p| p.1 / (a + b * p.0))
        .collect();
    if !spread.is_empty() {
        spread.sort_by(f64::total_cmp);
        let q = spread[((covered * spread.len() as f64) as usize).min(spread.len() - 1)];
        let scale = q / (COVERED_SDS * COVERED_SDS);
        a *= scale;
        b *= scale;
    }
    [a, b]
}

/// A bin's variance of a new measurement as a function of the squared disagreement `δ²`:
/// the bin's `(δ², e²)` pairs in `two_scale.disagreement_groups` groups of equal size by `δ²`
/// (fewer when the bin is small, each at least [`MIN_BIN_POINTS`]); in each group the
/// variance at which 2 standard deviations cover `two_scale.covered` of its errors, at the group's
/// median `δ²`, made non-decreasing in `δ²`. Calibrating each group on its own keeps the
/// intervals honest where the disagreement is small (flat ground near the data) as well as
/// where it is large; one least-squares line through all of a bin's errors put most of
/// the variance on the disagreement and left flat ground with almost none (the bin's
/// variance is the larger of this and [`pooled_line`], which holds where test gaps differ
/// from the artificial ones as a whole, as autzen's river-bank shadows do). No variance is
/// below `two_scale.variance_floor` of the bin's mean squared error.
fn calibrated_by_disagreement(pairs: &mut [(f64, f64)], t: &TwoScaleConfig) -> Vec<(f64, f64)> {
    let covered = t.covered;
    // Stable: pairs of equal disagreement keep their (seeded, deterministic) order, so a
    // group is not biased towards small or large errors.
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let groups = (pairs.len() / MIN_BIN_POINTS).clamp(1, t.disagreement_groups);
    let mse = pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64;
    let floor = (t.variance_floor * mse).max(f64::MIN_POSITIVE);
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(groups);
    for g in 0..groups {
        let group = &pairs[g * pairs.len() / groups..(g + 1) * pairs.len() / groups];
        let mut e2: Vec<f64> = group.iter().map(|p| p.1).collect();
        e2.sort_by(f64::total_cmp);
        let q = e2[((covered * e2.len() as f64) as usize).min(e2.len() - 1)];
        let v = (q / (COVERED_SDS * COVERED_SDS)).max(floor);
        let v = out.last().map_or(v, |&(_, prev)| v.max(prev));
        out.push((group[group.len() / 2].0, v));
    }
    out
}

/// Piecewise-linear interpolation through `(x, y)` points sorted by `x`, constant beyond
/// the ends.
fn interpolate(points: &[(f64, f64)], x: f64) -> f64 {
    let k = points.partition_point(|p| p.0 <= x);
    if k == 0 {
        return points[0].1;
    }
    if k == points.len() {
        return points[k - 1].1;
    }
    let ((x0, y0), (x1, y1)) = (points[k - 1], points[k]);
    if x1 > x0 {
        y0 + (x - x0) / (x1 - x0) * (y1 - y0)
    } else {
        y1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults of `two_scale.max_weight` and `two_scale.covered`.
    const MAX_WEIGHT: f64 = 0.5;
    const COVERED: f64 = 0.95;

    use TwoScaleConfig as Config;

    fn defaults() -> Config {
        Config::default()
    }

    #[test]
    fn gap_blend_starts_at_the_data_and_keeps_growing_past_the_last_bin() {
        let blend = GapBlend {
            distance: vec![0.0, 1.0, 3.0],
            weight: vec![[0.0; 2], [0.2, 0.0], [0.0, 0.5]],
            var: vec![vec![], vec![(0.0, 0.1)], vec![(0.0, 0.3), (1.0, 1.3)]],
            pooled: vec![[0.0; 2]; 3],
        };
        let at = |coarse, bent, var| BlendAt { coarse, bent, var };
        let close = |a: BlendAt, b: BlendAt| {
            (a.coarse - b.coarse).abs() < 1e-12
                && (a.bent - b.bent).abs() < 1e-12
                && (a.var - b.var).abs() < 1e-12
        };
        assert_eq!(blend.at(0.0, 0.0, 0.05), at(0.0, 0.0, 0.05));
        assert_eq!(blend.at(0.0, 0.0, 0.5), at(0.0, 0.0, 0.5));
        assert!(close(blend.at(0.5, 0.0, 0.05), at(0.1, 0.0, 0.075)));
        // Between a coarse bin and a bent one both weights ramp.
        assert!(close(blend.at(2.0, 0.5, 0.05), at(0.1, 0.25, 0.2 + 0.125)));
        assert!(close(blend.at(5.0, 0.0, 0.05), at(0.0, 0.5, 0.5)));
        // A last bin below the one before still grows, at least linearly through 0.
        let falling = GapBlend {
            var: vec![vec![], vec![(0.0, 0.4)], vec![(0.0, 0.3)]],
            ..GapBlend::empty()
        };
        let falling = GapBlend {
            distance: vec![0.0, 1.0, 3.0],
            weight: vec![[0.0; 2]; 3],
            pooled: vec![[0.0; 2]; 3],
            ..falling
        };
        assert!(close(falling.at(6.0, 0.0, 0.05), at(0.0, 0.0, 0.6)));
        assert!(falling.at(60.0, 0.0, 0.05).var > falling.at(30.0, 0.0, 0.05).var);
        assert!(blend.bends());
        assert_eq!(GapBlend::empty().at(3.0, 1.0, 0.2), at(0.0, 0.0, 0.2));
        assert!(!GapBlend::empty().bends());
    }

    #[test]
    fn each_disagreement_group_is_calibrated_on_its_own() {
        // Small errors where TIN and the trend agree, large ones where they disagree: a
        // single line through all of them would leave the first group with almost no
        // variance.
        let mut pairs: Vec<(f64, f64)> = (0..400)
            .map(|k| {
                let delta2 = if k < 200 { 0.0 } else { 4.0 };
                let e = if k < 200 { 0.01 } else { 1.0 } * ((k % 20) as f64 - 9.5) / 9.5;
                (delta2, e * e)
            })
            .collect();
        let var = calibrated_by_disagreement(&mut pairs, &defaults());
        assert_eq!(var.len(), defaults().disagreement_groups);
        assert!(var.windows(2).all(|w| w[0].1 <= w[1].1));
        for &(delta2, v) in &var {
            let group: Vec<f64> = pairs
                .iter()
                .filter(|p| p.0 == delta2)
                .map(|p| p.1)
                .collect();
            let inside = group.iter().filter(|&&e2| e2 <= 4.0 * v).count() as f64;
            assert!(
                inside / group.len() as f64 >= COVERED,
                "delta² {delta2}: v {v}"
            );
        }
        assert!(var[0].1 < 0.01 && var[3].1 > 0.1, "{var:?}");
        assert!((interpolate(&var, -1.0) - var[0].1).abs() < 1e-15);
    }

    #[test]
    fn the_pooled_line_does_not_raise_the_variance_where_tin_and_trend_agree() {
        // One bin: most errors small where TIN and the trend agree, one in 25 of them
        // large (walls, which the disagreement does not explain), and errors that grow with
        // the disagreement.
        let mut bin = Vec::new();
        for k in 0..400 {
            let wiggle = if k % 2 == 0 { 1.0 } else { -1.0 };
            // TIN - trend is 0.01 at the walls too: the trend follows them.
            let (tin, coarse) = if k < 300 {
                let e = if k % 25 == 0 { 2.0 } else { 0.01 };
                (e * wiggle, (e - 0.01) * wiggle)
            } else {
                let delta = 0.005 * (k - 300) as f64;
                (delta * wiggle, 0.0)
            };
            bin.push(GapError {
                distance: 1.0,
                tin,
                coarse,
                bent: tin,
                group: k % 3,
            });
        }
        let mut sets = GapSets::new(&defaults());
        sets.weights.bins[0] = bin;
        let only_tin = Config {
            max_weight: 0.0,
            ..defaults()
        };
        let blend = GapBlend::fit(&sets, &only_tin);
        let [a, b] = blend.pooled[1];
        let first = blend.var[1][0].1;
        assert!(a <= first && b > 0.0, "{a} {b} {first}");
        // Where TIN and the trend agree: the first group's variance.
        assert_eq!(blend.var_in(1, 0.0), first);
        // Without the cap the walls' share would set the variance of flat ground; the
        // line's slope is kept.
        let mut pairs: Vec<(f64, f64)> = sets.weights.bins[0]
            .iter()
            .map(|g| ((g.tin - g.coarse).powi(2), g.tin * g.tin))
            .collect();
        let uncapped = pooled_line(&pairs, COVERED);
        assert!(
            uncapped[0] > 10.0 * first && uncapped[1] == b,
            "{uncapped:?}"
        );
        assert_eq!(
            calibrated_by_disagreement(&mut pairs, &defaults())[0].1,
            first
        );
    }

    #[test]
    fn every_gap_group_counts_the_same_in_the_weight() {
        // Groups 0-2: TIN nearly exact, the trend off (optimum 0); group 3: huge errors
        // that the trend fixes (optimum 1), which would rule a pooled fit.
        let mut bin = Vec::new();
        for group in 0..4 {
            for k in 0..30 {
                let wiggle = if k % 2 == 0 { 1.0 } else { -1.0 };
                let (tin, coarse) = if group < 3 {
                    (0.01 * wiggle, 0.5 * wiggle)
                } else {
                    (50.0 * wiggle, 0.0)
                };
                bin.push(GapError {
                    distance: 1.0,
                    tin,
                    coarse,
                    bent: tin,
                    group,
                });
            }
        }
        let defaults = defaults();
        assert_eq!(
            (
                defaults.max_weight,
                defaults.covered,
                defaults.disagreement_groups
            ),
            (MAX_WEIGHT, COVERED, 4)
        );
        let (w, error) = balanced_weight(&bin, Trend::Coarse, MAX_WEIGHT);
        assert!(w < 0.05, "{w}");
        assert!((error - 1.0).abs() < 0.05, "{error}");
        // The bent TIN equal to TIN changes nothing.
        assert_eq!(balanced_weight(&bin, Trend::Bent, MAX_WEIGHT), (0.0, 1.0));
        // Too few points per group: the pooled optimum (ruled by group 3), capped.
        let few: Vec<GapError> = bin.iter().step_by(4).copied().collect();
        assert_eq!(
            balanced_weight(&few, Trend::Coarse, MAX_WEIGHT).0,
            MAX_WEIGHT
        );
        // Groups where the trend is TIN do not dilute the weight of one that it fixes.
        let fixes = |group| GapError {
            distance: 1.0,
            tin: 1.0,
            coarse: 0.0,
            bent: 1.0,
            group,
        };
        let mut bin: Vec<GapError> = (0..30).map(|_| fixes(0)).collect();
        for group in 1..4 {
            bin.extend((0..30).map(|_| GapError {
                coarse: 1.0,
                ..fixes(group)
            }));
        }
        let (w, error) = balanced_weight(&bin, Trend::Coarse, MAX_WEIGHT);
        assert_eq!(w, MAX_WEIGHT);
        assert!((error - 0.25f64.powf(0.25)).abs() < 1e-12, "{error}");
    }

    #[test]
    fn weights_come_from_the_weights_gaps_and_variances_from_the_variance_gaps() {
        let errors = |tin: f64, coarse: f64| -> Vec<GapError> {
            (0..90)
                .map(|k| {
                    let wiggle = if k % 2 == 0 { 1.0 } else { -1.0 };
                    GapError {
                        distance: 1.0,
                        tin: tin * wiggle,
                        coarse: coarse * wiggle,
                        bent: tin * wiggle,
                        group: k % 3,
                    }
                })
                .collect()
        };
        let one = Config {
            largest_variance_gap: defaults().largest_gap,
            ..defaults()
        };
        assert!(
            GapSets::new(&one).own_variance.is_none(),
            "equal sizes: one set"
        );
        let mut sets = GapSets::new(&defaults());
        // Where the weights are fitted the coarse trend is exact; where the variances are
        // calibrated TIN and the trend both miss by 0.1.
        sets.weights.bins[0] = errors(1.0, 0.0);
        sets.own_variance.as_mut().expect("two sizes of gaps").bins[0] = errors(0.1, 0.1);
        let blend = GapBlend::fit(&sets, &defaults());
        assert_eq!(blend.weight[1], [MAX_WEIGHT, 0.0]);
        let var = blend.var_in(1, 0.0);
        assert!((var - 0.01 / 4.0).abs() < 1e-12, "{var}");
        // A bin the variance gaps do not reach is calibrated on the weights' errors.
        sets.own_variance.as_mut().unwrap().bins[0].clear();
        let var = GapBlend::fit(&sets, &defaults()).var_in(1, 0.0);
        assert!((var - 0.25 / 4.0).abs() < 1e-12, "{var}");
    }
}
