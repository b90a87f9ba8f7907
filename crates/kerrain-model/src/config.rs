//! Model configuration: the `[stationary]`, `[adaptation]` and `[prediction]` tables of
//! a model file such as `configs/paper-synthetic.toml`. Unknown keys are rejected.
//! Lengths are metres unless the name says "spacings" (multiples of the training set's
//! median nearest-neighbour distance `s`).

use kerrain_gp::{LearningRate, SeHyper};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    #[serde(default)]
    pub stationary: StationaryConfig,
    #[serde(default)]
    pub adaptation: AdaptationConfig,
    #[serde(default)]
    pub prediction: PredictionConfig,
    #[serde(default)]
    pub solver: SolverConfig,
    #[serde(default)]
    pub two_scale: TwoScaleConfig,
}

/// Most disagreement groups a bin may be split into (`two_scale.disagreement_groups`).
const MAX_DISAGREEMENT_GROUPS: usize = 64;

/// The two-scale model (`--method adaptive`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwoScaleConfig {
    /// Side of the blocks whose medians are the coarse trend's knots (spacings). 4.5: chosen
    /// leave one dataset out, every fold of the real splits picks it
    /// (docs/results/loo-defaults.md).
    pub block: f64,
    /// The paper's GP method that models the detail near the data (and denoises it).
    #[serde(with = "method_name")]
    pub fine: crate::Method,
    /// Variances from the errors measured on artificial gaps (true), or the fine GP's own
    /// (false: only to measure what the calibration changes).
    pub gap_variance: bool,
    /// The fine GP's kernels start from the stationary kernel clamped to
    /// `[sigma_min, sigma_max]` (the paper's methods start unclamped; see
    /// `kerrain_gp::adapt::AdaptationParams::bounded_start`).
    pub bounded_start: bool,
    /// The fine GP's adaptation iterations (the paper's methods: `adaptation.max_iterations`).
    /// 1: a second changes the real splits' ratios by at most 0.002 and costs a
    /// factorisation and a selected inversion of every tile
    /// (docs/results/default-model/design-history.md).
    pub iterations: usize,
    /// The fine GP's first adaptation step weighs its learning rates by the leave-one-out
    /// fit of the starting kernels, as the paper's methods do. Off: every kernel moves the
    /// well-fitted point's rate (`kerrain_gp::AdaptationParams::loo_first_step`), and the
    /// starting model is never factorised. Off changes the real splits' MSE by under 0.1 %
    /// and saves a factorisation and a selected inversion per tile, a third of the tiles'
    /// time (docs/results/performance.md).
    pub loo_first_step: bool,
    /// The fine GP's taper radius in units of `sigma_max` with the sparse solver, unless
    /// `solver.taper_factor` sets one for every method (the paper's methods:
    /// [`SolverConfig::TAPER_FACTOR`]). The fine GP only denoises near the data (TIN and the
    /// trend carry the gaps). 1.25: chosen leave one dataset out among 0.75-2 (the folds
    /// pick 1.25, 1.5 or 2, all six splits 1.25, and every value's ratios are within 0.004
    /// of one another; docs/results/loo-defaults.md); the factor's fill, and so the tiles'
    /// time, falls with it (docs/results/performance.md).
    pub taper_factor: f64,
    /// Seed of the artificial gaps and calibration windows the blend is fitted on. Another
    /// seed draws other gaps: the spread of a map's figures over seeds is how much of them
    /// is the draw (`scripts/seed-spread.sh`, docs/results/whole-map.md).
    pub gap_seed: u64,
    /// The largest weight of a trend against TIN in the gap blend, in `(0, 1]`. 0.5: chosen
    /// leave one dataset out on the real splits, in four of the six folds (topography's and
    /// jacksboro's pick 0.75; docs/results/loo-defaults.md).
    pub max_weight: f64,
    /// The fraction of the artificial gaps' errors that 2 predicted standard deviations
    /// cover, in each disagreement group and by the pooled line (`[0.5, 1)`). A bin's
    /// variance is the larger of the two, so it covers more than either. 0.95: left one
    /// dataset out by the held-out coverage's distance from 0.95 the folds pick 0.93 or
    /// 0.95, and all six splits 0.95 by a near tie with 0.93; by the mean NLPD five folds
    /// pick 0.97, which covers three splits 0.98 or more (docs/results/loo-defaults.md).
    pub covered: f64,
    /// No distance bin's calibrated variance is below this fraction of the bin's mean
    /// squared artificial-gap error, in `(0, 1)`: a group of small errors (flat ground)
    /// beside a bin's large ones (walls) must not predict certainty. 0.01: left one dataset
    /// out, the held-out coverage picks 0.001 in every fold, by lone-star's alone (0.972
    /// against 0.974) at the cost of its NLPD (0.76 -> 2.4), and the mean NLPD picks 0.03;
    /// at 0.001 the synthetic campus's smallest-sd fifth falls below 0.85 with one learning
    /// seed (docs/results/loo-defaults.md, docs/results/whole-map.md).
    pub variance_floor: f64,
    /// Groups of a distance bin's artificial-gap errors by the disagreement of TIN and the
    /// coarse trend, each calibrated on its own (at least one; fewer where a bin has too
    /// few errors). 4: the coverage's distance from 0.95 over all six splits picks it,
    /// narrowly against 2; left one dataset out the folds pick 1, 2 or 4 (two of six pick
    /// 4), and the mean NLPD picks 2 (docs/results/loo-defaults.md).
    pub disagreement_groups: usize,
    /// Radius of the largest artificial gap the blend's weights are fitted on, as a fraction
    /// of the calibrated set's bounding-box diagonal, in `(0, 0.5]` (the smallest is 2
    /// spacings). 0.2: chosen leave one dataset out, in every fold
    /// (docs/results/loo-defaults.md).
    pub largest_gap: f64,
    /// The same for the gaps the variances are calibrated on (a second set of gaps, cut
    /// where it differs from `largest_gap`; a distance bin these gaps do not fill is
    /// calibrated on the weights' errors). 0.06: on the largest gaps a bin's errors are
    /// ruled by ground far from any wall, and the variance's growth with the disagreement
    /// falls with them (docs/results/whole-map.md); chosen leave one dataset out by the
    /// held-out coverage (docs/results/loo-defaults.md).
    pub largest_variance_gap: f64,
}

impl Default for TwoScaleConfig {
    fn default() -> Self {
        Self {
            block: 4.5,
            fine: crate::Method::BoundedLinear,
            gap_variance: true,
            bounded_start: true,
            iterations: 1,
            loo_first_step: false,
            taper_factor: 1.25,
            gap_seed: 0,
            max_weight: 0.5,
            covered: 0.95,
            variance_floor: 0.01,
            disagreement_groups: 4,
            largest_gap: 0.2,
            largest_variance_gap: 0.06,
        }
    }
}

pub(crate) mod method_name {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(m: &crate::Method, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(m.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<crate::Method, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// How the covariance is factorised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverChoice {
    /// Dense Cholesky: exact, the reference; untapered unless `taper_factor` is set.
    Dense,
    /// Tapered covariance, supernodal sparse Cholesky.
    #[default]
    Sparse,
}

/// How predictive variances are computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VarianceMode {
    /// Exact for the factorised model (one solve per query). Default for `dense`.
    Exact,
    /// Local conditioning on the points near each block of queries (needs a taper).
    /// Default for `sparse`.
    Local,
    /// `exact` for the dense solver, `local` for the sparse one.
    #[default]
    Auto,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    pub kind: SolverChoice,
    /// Taper radius `R = taper_factor * sigma_max`: the bounded rules keep every adapted
    /// kernel's standard deviation at or below `sigma_max`, so `R` bounds the reach of
    /// the adapted model (and sizes tile buffers). Wider kernels — a stationary fit with
    /// length-scales beyond `sigma_max` — are truncated by the taper; docs/results/sparse.md
    /// measures what that costs. Default [`SolverConfig::TAPER_FACTOR`] for `sparse`;
    /// none (untapered) for `dense`.
    pub taper_factor: Option<f64>,
    pub variance: VarianceMode,
    /// Local variances condition on points within `local_margin * R` of a block.
    /// 0.5: max relative excess over the exact variance 1.6e-4 at a third of the cost of
    /// 1.0 (`kerrain bench sparse --margin M`, docs/results/sparse-bench.md).
    pub local_margin: f64,
    /// Side of a local-variance block of queries, in units of R.
    pub local_block: f64,
}

impl SolverConfig {
    /// Chosen from the tapering-error measurement in docs/results/sparse.md.
    pub const TAPER_FACTOR: f64 = 3.0;

    /// The taper radius for kernels bounded by `sigma_max`, if tapered.
    pub fn taper_radius(&self, sigma_max: f64) -> Option<f64> {
        match (self.kind, self.taper_factor) {
            (_, Some(c)) => Some(c * sigma_max),
            (SolverChoice::Sparse, None) => Some(Self::TAPER_FACTOR * sigma_max),
            (SolverChoice::Dense, None) => None,
        }
    }

    pub fn local_variance(&self) -> bool {
        match self.variance {
            VarianceMode::Exact => false,
            VarianceMode::Local => true,
            VarianceMode::Auto => self.kind == SolverChoice::Sparse,
        }
    }
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            kind: SolverChoice::Sparse,
            taper_factor: None,
            variance: VarianceMode::Auto,
            local_margin: 0.5,
            local_block: 0.25,
        }
    }
}

/// Learning the stationary GP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StationaryConfig {
    /// Learn hyperparameters on at most this many points (chosen by `sample`).
    /// 1000: as accurate as all points on a real crop at a fifth of the time
    /// (docs/results/subsample.md).
    pub max_points: usize,
    /// How the `max_points` are chosen from a larger set.
    pub sample: LearningSample,
    /// Skip learning and use these (`signal_var`, `length_scales`, `noise_var`).
    pub fixed: Option<SeHyper>,
    /// Seed of the learning sample (the patches' centres, or the random subset). Another
    /// seed learns on other points: the spread of a map's figures over seeds is how much
    /// of them is the draw (docs/results/whole-map.md).
    pub seed: u64,
}

impl Default for StationaryConfig {
    fn default() -> Self {
        Self {
            max_points: 1000,
            sample: LearningSample::default(),
            fixed: None,
            seed: 0,
        }
    }
}

/// Which points of a large set the stationary hyperparameters are learned on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LearningSample {
    /// A seeded random subset: at a map's scale, points far apart, so the fit sees
    /// coarser structure than one tile of the map does (a fine noise large enough to
    /// smooth kerbs away).
    Random,
    /// The nearest points around 4 seeded centres: the point density of the data itself.
    #[default]
    Patches,
}

/// Algorithm 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptationConfig {
    /// Smallest kernel standard deviation (m). Default `0.001 s`.
    pub sigma_min: Option<f64>,
    /// Largest kernel standard deviation (m). Default `5 s`.
    pub sigma_max: Option<f64>,
    pub max_iterations: usize,
    /// Stop when no kernel changes by more than this (relative Frobenius norm).
    pub tolerance: f64,
    /// Radius of the plane fit for gradients (spacings).
    pub gradient_window: f64,
    pub learning_rate: LearningRate,
}

impl AdaptationConfig {
    /// The default bounds are the paper's artificial-terrain settings (sigma_min 0.001,
    /// sigma_max 5 on a unit grid) expressed in point spacings, so `predict` behaves the
    /// same on data of any scale.
    pub const SIGMA_MIN_SPACINGS: f64 = 0.001;
    pub const SIGMA_MAX_SPACINGS: f64 = 5.0;
}

impl Default for AdaptationConfig {
    fn default() -> Self {
        Self {
            sigma_min: None,
            sigma_max: None,
            max_iterations: 5,
            tolerance: 0.01,
            gradient_window: 2.5,
            learning_rate: LearningRate::default(),
        }
    }
}

/// Prediction at unseen points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictionConfig {
    /// Std of the Gaussian weights that average training kernels at a query (spacings).
    pub kernel_averaging_std: f64,
}

impl PredictionConfig {
    /// A query closer than this to a training point takes its kernel (spacings).
    pub const COINCIDE_SPACINGS: f64 = 1e-6;
}

impl Default for PredictionConfig {
    fn default() -> Self {
        Self {
            kernel_averaging_std: 1.5,
        }
    }
}

/// A configuration value that cannot be used, by its dotted key.
#[derive(Debug, thiserror::Error)]
#[error("invalid `{key}`: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: String,
}

impl ModelConfig {
    /// The taper radius of `method`'s kernels bounded by `sigma_max`, if tapered: the
    /// solver's rule, except the default model's fine GP with the sparse solver and no
    /// `solver.taper_factor`, which takes `two_scale.taper_factor`.
    pub fn taper_radius(&self, method: crate::Method, sigma_max: f64) -> Option<f64> {
        let fine_default = method == crate::Method::TwoScale
            && self.solver.kind == SolverChoice::Sparse
            && self.solver.taper_factor.is_none();
        if fine_default {
            Some(self.two_scale.taper_factor * sigma_max)
        } else {
            self.solver.taper_radius(sigma_max)
        }
    }

    /// The support radius of `method` on points of median spacing `spacing`: the taper
    /// radius of its kernels, beyond which no point weighs on a prediction (the buffer a
    /// tile needs around its window). Untapered kernels count as tapered at
    /// [`SolverConfig::TAPER_FACTOR`] `sigma_max`.
    pub fn support_radius(&self, method: crate::Method, spacing: f64) -> f64 {
        let sigma_max = self
            .adaptation
            .sigma_max
            .unwrap_or(AdaptationConfig::SIGMA_MAX_SPACINGS * spacing);
        self.taper_radius(method, sigma_max)
            .unwrap_or(SolverConfig::TAPER_FACTOR * sigma_max)
    }

    /// Checks values the TOML types allow but the model cannot use.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let err = |key, reason: String| Err(ConfigError { key, reason });
        let a = &self.adaptation;
        for (key, v) in [
            ("adaptation.sigma_min", a.sigma_min),
            ("adaptation.sigma_max", a.sigma_max),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return err(key, format!("must be a positive length in metres, got {v}"));
                }
            }
        }
        if let (Some(lo), Some(hi)) = (a.sigma_min, a.sigma_max) {
            if lo > hi {
                return err(
                    "adaptation.sigma_min",
                    format!("{lo} is larger than adaptation.sigma_max {hi}"),
                );
            }
        }
        if a.max_iterations == 0 {
            return err("adaptation.max_iterations", "must be at least 1".into());
        }
        if self.two_scale.iterations == 0 {
            return err("two_scale.iterations", "must be at least 1".into());
        }
        if a.tolerance.is_nan() || a.tolerance < 0.0 {
            return err(
                "adaptation.tolerance",
                format!("must be >= 0, got {}", a.tolerance),
            );
        }
        if !(a.gradient_window > 0.0 && a.gradient_window.is_finite()) {
            return err(
                "adaptation.gradient_window",
                format!("must be positive, got {}", a.gradient_window),
            );
        }
        if !(a.learning_rate.slope.is_finite() && a.learning_rate.offset.is_finite()) {
            return err(
                "adaptation.learning_rate",
                "slope and offset must be finite".into(),
            );
        }
        let k = self.prediction.kernel_averaging_std;
        if !(k > 0.0 && k.is_finite()) {
            return err(
                "prediction.kernel_averaging_std",
                format!("must be positive, got {k}"),
            );
        }
        if let Some(c) = self.solver.taper_factor {
            if !(c > 0.0 && c.is_finite()) {
                return err("solver.taper_factor", format!("must be positive, got {c}"));
            }
        }
        let m = self.solver.local_margin;
        if !(m >= 0.0 && m.is_finite()) {
            return err("solver.local_margin", format!("must be >= 0, got {m}"));
        }
        let b = self.solver.local_block;
        if !(b > 0.0 && b.is_finite()) {
            return err("solver.local_block", format!("must be positive, got {b}"));
        }
        if self.solver.local_variance() && self.solver.taper_radius(1.0).is_none() {
            return err(
                "solver.variance",
                "\"local\" needs a taper (set solver.taper_factor)".into(),
            );
        }
        let t = &self.two_scale;
        if !(t.block > 0.0 && t.block.is_finite()) {
            return err(
                "two_scale.block",
                format!("must be positive, got {}", t.block),
            );
        }
        if !(t.taper_factor > 0.0 && t.taper_factor.is_finite()) {
            return err(
                "two_scale.taper_factor",
                format!("must be positive, got {}", t.taper_factor),
            );
        }
        if !(t.max_weight > 0.0 && t.max_weight <= 1.0) {
            return err(
                "two_scale.max_weight",
                format!("must be in (0, 1], got {}", t.max_weight),
            );
        }
        if !(t.covered >= 0.5 && t.covered < 1.0) {
            return err(
                "two_scale.covered",
                format!("must be in [0.5, 1), got {}", t.covered),
            );
        }
        if !(t.variance_floor > 0.0 && t.variance_floor < 1.0) {
            return err(
                "two_scale.variance_floor",
                format!("must be in (0, 1), got {}", t.variance_floor),
            );
        }
        if !(1..=MAX_DISAGREEMENT_GROUPS).contains(&t.disagreement_groups) {
            return err(
                "two_scale.disagreement_groups",
                format!(
                    "must be in 1..={MAX_DISAGREEMENT_GROUPS}, got {}",
                    t.disagreement_groups
                ),
            );
        }
        for (key, v) in [
            ("two_scale.largest_gap", t.largest_gap),
            ("two_scale.largest_variance_gap", t.largest_variance_gap),
        ] {
            if !(v > 0.0 && v <= 0.5) {
                return err(key, format!("must be in (0, 0.5], got {v}"));
            }
        }
        if t.fine == crate::Method::TwoScale || !t.fine.is_gp() {
            return err(
                "two_scale.fine",
                format!("must be a GP method of the paper, got {}", t.fine.name()),
            );
        }
        if self.stationary.max_points < 3 {
            return err("stationary.max_points", "must be at least 3".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gap_blend_keys_out_of_range_are_refused_by_name() {
        let refused = |edit: fn(&mut TwoScaleConfig)| {
            let mut cfg = ModelConfig::default();
            edit(&mut cfg.two_scale);
            cfg.validate().err().map(|e| e.key)
        };
        assert_eq!(refused(|_| {}), None);
        assert_eq!(
            refused(|t| t.variance_floor = 0.0),
            Some("two_scale.variance_floor")
        );
        assert_eq!(
            refused(|t| t.variance_floor = 1.0),
            Some("two_scale.variance_floor")
        );
        assert_eq!(
            refused(|t| t.disagreement_groups = 0),
            Some("two_scale.disagreement_groups")
        );
        assert_eq!(
            refused(|t| t.disagreement_groups = MAX_DISAGREEMENT_GROUPS + 1),
            Some("two_scale.disagreement_groups")
        );
        assert_eq!(
            refused(|t| t.largest_gap = 0.6),
            Some("two_scale.largest_gap")
        );
        assert_eq!(
            refused(|t| t.largest_variance_gap = f64::NAN),
            Some("two_scale.largest_variance_gap")
        );
    }
}
