//! Local kernel adaptation: the paper's Section III-C and Algorithm 1.
//!
//! 1. Gradients `∇y` at every training point from a least-squares plane through the raw
//!    samples within `gradient_radius` (a wide window, about 2.5 spacings, so that the
//!    plane averages out the measurement noise that a fit to the 4 nearest neighbours
//!    would follow). They are computed once.
//! 2. `EST(x_i)`: the average of `∇y ∇yᵀ` over neighbours weighted by the current kernel
//!    `Σ_i` (eq. 6).
//! 3. A rule maps the tensor to a target kernel `Σ_i*` (Direct Inverse, Bounded Linear,
//!    Bounded Inverse). The small axis goes along the eigenvector of the largest
//!    eigenvalue — across the edge, along the strongest ascent.
//! 4. `Σ_i <- η_i Σ_i* + (1 - η_i) Σ_i`, with the learning rate `η_i` from the
//!    leave-one-out data fit and the kernel complexity. Repeat until no kernel moves by
//!    more than `tolerance` (relative, Frobenius) or `max_iterations`. Without
//!    [`AdaptationParams::loo_first_step`] the first step takes every point as well fitted,
//!    so the starting kernels are never factorised.

use std::sync::Arc;

use faer::Par;
use kerrain_geom::{GridIndex, PlaneFit, Sym2, Xy};
use serde::{Deserialize, Serialize};

use crate::nonstationary::{KernelField, NonStationaryCov};
use crate::posterior::Posterior;
use crate::solver::{Factorization, SolverKind};
use crate::sparse::{SparseFactor, SparsePattern};
use crate::stationary::SeHyper;
use crate::taper::Tapered;
use crate::GpError;

/// The paper's three adaptation rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdaptationRule {
    /// `Σ = EST⁻¹`, its eigenvalues clamped to `[min_std², max_std²]` so flat ground
    /// (a vanishing tensor) gives a large finite kernel.
    DirectInverse,
    /// `a_k = λ̄_k σ_min² + (1 - λ̄_k) σ_max²`.
    BoundedLinear,
    /// `a_k = σ_max² σ_min² / (λ̄_k σ_max² + (1 - λ̄_k) σ_min²)`.
    BoundedInverse,
}

/// `η = 1 / (1 + exp(slope · (df · c - offset)))`: the paper's "modified sigmoid"
/// `sigmoid(-df · c; δ)` with `δ = (slope, offset)`. `df ∈ (0, 1]` is the normalised
/// leave-one-out likelihood of `y_i` and `c = |Σ_0| / |Σ_i|` the kernel complexity
/// `1/|Σ_i|` relative to the initial (stationary) kernel, which makes `δ` unit-free.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningRate {
    pub slope: f64,
    pub offset: f64,
}

impl Default for LearningRate {
    fn default() -> Self {
        // Chosen on the paper's artificial terrain, as the paper did ("determined
        // empirically"), by `kerrain experiment paper-fig3` over slope {2, 3, 5, 10} x
        // offset {0.2 .. 2} (docs/results/learning-rate.md): a badly fitted point
        // (df -> 0) moves 95 % of the way, a well fitted stationary one (df c = 1) 73 %,
        // and kernels that shrank to a third of their area (c = 3) about 5 %.
        Self {
            slope: 2.0,
            offset: 1.5,
        }
    }
}

impl LearningRate {
    pub fn eta(&self, df: f64, complexity: f64) -> f64 {
        1.0 / (1.0 + (self.slope * (df * complexity - self.offset)).exp())
    }
}

/// Parameters of the adaptation loop. Lengths in metres.
#[derive(Clone, Debug)]
pub struct AdaptationParams {
    pub rule: AdaptationRule,
    pub sigma_min: f64,
    pub sigma_max: f64,
    pub max_iterations: usize,
    pub tolerance: f64,
    pub gradient_radius: f64,
    pub learning_rate: LearningRate,
    /// Direct Inverse only: bounds on kernel standard deviations (its rule has none).
    pub min_std: f64,
    pub max_std: f64,
    /// Start from the stationary kernel with its axes clamped to `[sigma_min, sigma_max]`
    /// (bounded rules), not from the stationary kernel itself. The paper starts from the
    /// latter; a learned length-scale far beyond `sigma_max` (tens of metres against a
    /// `sigma_max` under one) is cut by the taper anyway, and while it shrinks over the
    /// iterations every structure tensor averages over metres of neighbours.
    pub bounded_start: bool,
    /// The first step's learning rates from the leave-one-out fit of the starting kernels,
    /// as in the paper (a factorisation and a selected inversion of the starting model).
    /// Off: the first step takes every point as well fitted (`df = 1`); from a uniform
    /// start (`c = 1`) every kernel then moves `η(1, 1)` of the way. The fit only moves
    /// `η` within `[η(1, 1), η(0, 1)]` there (0.73-0.95 with the default rate); later
    /// steps weigh it as the paper does.
    pub loo_first_step: bool,
}

impl AdaptationParams {
    pub fn validate(&self) -> Result<(), GpError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(GpError::InvalidParameter {
                    name,
                    reason: format!("must be positive and finite, got {v}"),
                })
            }
        };
        pos("sigma_min", self.sigma_min)?;
        pos("sigma_max", self.sigma_max)?;
        pos("gradient_radius", self.gradient_radius)?;
        pos("min_std", self.min_std)?;
        pos("max_std", self.max_std)?;
        if self.sigma_min > self.sigma_max {
            return Err(GpError::InvalidParameter {
                name: "sigma_min",
                reason: format!(
                    "sigma_min {} exceeds sigma_max {}",
                    self.sigma_min, self.sigma_max
                ),
            });
        }
        Ok(())
    }
}

/// What one iteration did.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationStats {
    pub mean_eta: f64,
    pub max_relative_change: f64,
}

/// The history of an adaptation run.
#[derive(Clone, Debug, Default)]
pub struct AdaptationTrace {
    pub iterations: Vec<IterationStats>,
    pub converged: bool,
    /// Learning rates of each iteration, per training point.
    pub etas: Vec<Vec<f64>>,
}

/// The adapted model, ready to predict.
pub struct Adapted {
    pub field: KernelField,
    pub trace: AdaptationTrace,
    pub posterior: Posterior,
}

/// Factorises the non-stationary model over fixed points for one kernel field after
/// another: tapered when `taper_radius` is given, and with the sparse solver on one
/// [`SparsePattern`] for all of them (the pattern depends on the points and the taper only)
/// — densely where the pattern is not supernodal.
pub struct FieldSolver {
    solver: SolverKind,
    taper_radius: Option<f64>,
    pattern: Option<Arc<SparsePattern>>,
}

impl FieldSolver {
    pub fn new(xy: &[Xy], solver: SolverKind, taper_radius: Option<f64>) -> Result<Self, GpError> {
        let pattern = match taper_radius {
            Some(r) if solver == SolverKind::Sparse => match SparsePattern::new(xy, r) {
                Ok(p) => Some(Arc::new(p)),
                Err(GpError::NotSupernodal) => None,
                Err(e) => return Err(e),
            },
            _ => None,
        };
        Ok(Self {
            solver,
            taper_radius,
            pattern,
        })
    }

    /// The posterior with kernels `field` (one per point of `xy`, the points given to
    /// [`FieldSolver::new`]).
    pub fn factorize(
        &self,
        xy: &[Xy],
        field: &KernelField,
        hyper: &SeHyper,
        y: &[f64],
        par: Par,
    ) -> Result<Posterior, GpError> {
        let cov = NonStationaryCov::new(xy, field, hyper.signal_var, hyper.noise_var);
        let factor: Box<dyn Factorization> = match (self.taper_radius, &self.pattern) {
            (Some(r), Some(pattern)) => Box::new(SparseFactor::on_pattern(
                &Tapered::new(&cov, xy, r),
                pattern.clone(),
                par,
            )?),
            (Some(r), None) => SolverKind::Dense.factorize(&Tapered::new(&cov, xy, r), par)?,
            (None, _) => self.solver.factorize(&cov, par)?,
        };
        Ok(Posterior::new(factor, y))
    }
}

/// Least-squares plane gradients at every point of `index` (targets `y`). Where the
/// neighbourhood is too small or collinear the window doubles (twice); then `[0, 0]`.
pub fn local_gradients(index: &GridIndex, y: &[f64], radius: f64) -> Vec<[f64; 2]> {
    let pts = index.points();
    let mut out = Vec::with_capacity(pts.len());
    for &p in pts {
        let mut g = [0.0, 0.0];
        let mut r = radius;
        for _ in 0..3 {
            // Offsets from `p`, so that the sums stay small.
            let fit = PlaneFit::new(|add| {
                index.for_each_within(p, r, |j, _| {
                    add(pts[j][0] - p[0], pts[j][1] - p[1], y[j]);
                })
            });
            let det = fit.det();
            // Collinear (or coincident) neighbourhoods have no plane.
            if fit.n >= 3.0 && det > 1e-9 * (fit.sxx + fit.syy).powi(2) && det > 0.0 {
                g = fit.slopes();
                break;
            }
            r *= 2.0;
        }
        out.push(g);
    }
    out
}

/// `EST(x_i)`: the `Σ_i`-weighted average of `g gᵀ` over neighbours within `cutoff`.
pub fn structure_tensor(
    index: &GridIndex,
    grads: &[[f64; 2]],
    i: usize,
    sigma: &Sym2,
    cutoff: f64,
) -> Sym2 {
    let p = index.points()[i];
    let Some(inv) = sigma.inverse() else {
        return Sym2::outer(grads[i]);
    };
    let radius = (3.0 * sigma.eigen().lambda1.max(0.0).sqrt()).min(cutoff);
    let mut sum = Sym2::default();
    let mut wsum = 0.0;
    index.for_each_within(p, radius, |j, _| {
        let d = [index.points()[j][0] - p[0], index.points()[j][1] - p[1]];
        let q = inv.quad(d);
        // The radius cuts at 3 standard deviations along the kernel's long axis; cut at 3
        // in every direction too (weights below e^-4.5). A long thin kernel (a length-scale
        // of metres by centimetres) otherwise sums thousands of negligible weights, and
        // this loop dominates the run time.
        if q > 9.0 {
            return;
        }
        let w = crate::exp::exp(-0.5 * q);
        sum = sum.add(&Sym2::outer(grads[j]).scale(w));
        wsum += w;
    });
    if wsum > 0.0 {
        sum.scale(1.0 / wsum)
    } else {
        Sym2::outer(grads[i])
    }
}

/// [`structure_tensor`] at every point. Where every kernel is the same (the first
/// iteration, from the stationary kernel) the weights are symmetric, `w_ij = w_ji`, so
/// each pair is weighed once for both of its points: half the exponentials, the same
/// tensors up to the order of the sums.
pub fn structure_tensors(
    index: &GridIndex,
    grads: &[[f64; 2]],
    sigmas: &[Sym2],
    cutoff: f64,
) -> Vec<Sym2> {
    let per_point = || {
        (0..sigmas.len())
            .map(|i| structure_tensor(index, grads, i, &sigmas[i], cutoff))
            .collect()
    };
    let Some(&sigma) = sigmas.first() else {
        return Vec::new();
    };
    let Some(inv) = sigma.inverse() else {
        return per_point();
    };
    if sigmas.iter().any(|s| *s != sigma) {
        return per_point();
    }
    let radius = (3.0 * sigma.eigen().lambda1.max(0.0).sqrt()).min(cutoff);
    let pts = index.points();
    let outer: Vec<Sym2> = grads.iter().map(|&g| Sym2::outer(g)).collect();
    // The point itself weighs 1 (q = 0); pairs j > i are added to both ends. Points sorted
    // by x (a training set's order) have every j > i in the cells from i's column on.
    let sorted = pts.windows(2).all(|w| w[0][0] <= w[1][0]);
    let mut sum = outer.clone();
    let mut wsum = vec![1.0; pts.len()];
    for (i, &p) in pts.iter().enumerate() {
        let mut pair = |j: usize, _| {
            if j <= i {
                return;
            }
            let q = inv.quad([pts[j][0] - p[0], pts[j][1] - p[1]]);
            if q > 9.0 {
                return;
            }
            let w = crate::exp::exp(-0.5 * q);
            sum[i] = sum[i].add(&outer[j].scale(w));
            sum[j] = sum[j].add(&outer[i].scale(w));
            wsum[i] += w;
            wsum[j] += w;
        };
        if sorted {
            index.for_each_within_rightwards(p, radius, &mut pair);
        } else {
            index.for_each_within(p, radius, &mut pair);
        }
    }
    sum.iter()
        .zip(&wsum)
        .map(|(s, w)| s.scale(1.0 / w))
        .collect()
}

/// The target kernel `Σ*` a rule derives from a structure tensor.
pub fn apply_rule(est: &Sym2, params: &AdaptationParams) -> Sym2 {
    let e = est.eigen();
    let l1 = e.lambda1.max(0.0);
    let l2 = e.lambda2.max(0.0);
    match params.rule {
        AdaptationRule::DirectInverse => {
            let (lo, hi) = (params.min_std.powi(2), params.max_std.powi(2));
            // 1/λ with λ -> 0 is clamped, not infinite.
            let inv = |l: f64| if l > 0.0 { (1.0 / l).clamp(lo, hi) } else { hi };
            Sym2::from_axes(e.theta, inv(l1), inv(l2))
        }
        rule => {
            let sum = l1 + l2;
            // A vanishing tensor (flat ground) has no preferred direction: isotropic.
            let (b1, b2) = if sum > 0.0 && sum.is_finite() {
                (l1 / sum, l2 / sum)
            } else {
                (0.5, 0.5)
            };
            let (s2min, s2max) = (params.sigma_min.powi(2), params.sigma_max.powi(2));
            let axis = |b: f64| match rule {
                AdaptationRule::BoundedLinear => b * s2min + (1.0 - b) * s2max,
                _ => s2max * s2min / (b * s2max + (1.0 - b) * s2min),
            };
            Sym2::from_axes(e.theta, axis(b1), axis(b2))
        }
    }
}

/// Runs Algorithm 1 from the stationary kernel `hyper`; `y` centred. `index` holds the
/// training locations (its point order is the order of `y`). With `taper_radius` the
/// covariance is tapered (required by the sparse solver). `report` sees each finished
/// iteration (for progress output).
#[allow(clippy::too_many_arguments)]
pub fn adapt_kernels(
    index: &GridIndex,
    y: &[f64],
    hyper: &SeHyper,
    params: &AdaptationParams,
    solver: SolverKind,
    taper_radius: Option<f64>,
    par: Par,
    report: &dyn Fn(&IterationStats),
) -> Result<Adapted, GpError> {
    params.validate()?;
    let xy: &[Xy] = index.points();
    let n = xy.len();
    let grads = local_gradients(index, y, params.gradient_radius);
    let sigma0 = if params.bounded_start && params.rule != AdaptationRule::DirectInverse {
        let clamp = |l: f64| l.clamp(params.sigma_min, params.sigma_max).powi(2);
        Sym2::diag(clamp(hyper.length_scales[0]), clamp(hyper.length_scales[1]))
    } else {
        hyper.sigma()
    };
    let det0 = sigma0.det();
    let mut field = KernelField::uniform(n, sigma0);
    let mut trace = AdaptationTrace::default();
    // The EST window follows each kernel (3 std); this caps it so Direct Inverse's
    // unbounded kernels (up to `max_std`) cannot make it span the whole data set.
    let cutoff = 3.0
        * params
            .max_std
            .min(10.0 * params.sigma_max)
            .max(params.sigma_max);
    // Structure tensors sum within 3 kernel standard deviations (up to 3 sigma_max, 15
    // spacings by default): on cells of a spacing that visits about a thousand cells per
    // point, on cells of sigma_max about fifty.
    let tensor_index = GridIndex::new(xy, params.sigma_max);
    let field_solver = FieldSolver::new(xy, solver, taper_radius)?;
    let factorize = |field: &KernelField| field_solver.factorize(xy, field, hyper, y, par);
    // The model each step starts from, where its leave-one-out fit is wanted.
    let mut posterior = if params.loo_first_step || params.max_iterations == 0 {
        Some(factorize(&field)?)
    } else {
        None
    };
    for _ in 0..params.max_iterations {
        let loo = posterior.as_ref().map(|p| p.leave_one_out(y));
        let mut etas = Vec::with_capacity(n);
        let mut next = Vec::with_capacity(n);
        let mut max_change: f64 = 0.0;
        let tensors = structure_tensors(&tensor_index, &grads, &field.sigmas, cutoff);
        for (i, est) in tensors.iter().enumerate() {
            let df = loo.as_ref().map_or(1.0, |(mean, var)| {
                (-0.5 * (y[i] - mean[i]).powi(2) / var[i]).exp()
            });
            let complexity = det0 / field.sigmas[i].det();
            let eta = params.learning_rate.eta(df, complexity);
            let target = apply_rule(est, params);
            let old = field.sigmas[i];
            let new = target.scale(eta).add(&old.scale(1.0 - eta));
            max_change = max_change.max(new.add(&old.scale(-1.0)).norm() / old.norm());
            etas.push(eta);
            next.push(new);
        }
        let stats = IterationStats {
            mean_eta: etas.iter().sum::<f64>() / n as f64,
            max_relative_change: max_change,
        };
        report(&stats);
        trace.iterations.push(stats);
        trace.etas.push(etas);
        field.sigmas = next;
        // The old factor goes first: a tile never holds two.
        drop(posterior.take());
        posterior = Some(factorize(&field)?);
        if max_change < params.tolerance {
            trace.converged = true;
            break;
        }
    }
    Ok(Adapted {
        field,
        trace,
        posterior: posterior.expect("factorised at the start or by the last step"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(rule: AdaptationRule) -> AdaptationParams {
        AdaptationParams {
            rule,
            sigma_min: 0.1,
            sigma_max: 2.0,
            max_iterations: 3,
            tolerance: 1e-3,
            gradient_radius: 2.5,
            learning_rate: LearningRate::default(),
            min_std: 0.01,
            max_std: 10.0,
            bounded_start: false,
            loo_first_step: true,
        }
    }

    #[test]
    fn rules_on_degenerate_tensors_have_no_nan() {
        for rule in [
            AdaptationRule::DirectInverse,
            AdaptationRule::BoundedLinear,
            AdaptationRule::BoundedInverse,
        ] {
            for est in [
                Sym2::default(),
                Sym2::diag(1.0, 1.0),
                Sym2::outer([0.0, 3.0]),
                Sym2::outer([1e-200, 0.0]),
            ] {
                let s = apply_rule(&est, &params(rule));
                assert!(s.is_finite() && s.det() > 0.0, "{rule:?} {est:?} -> {s:?}");
            }
        }
    }

    #[test]
    fn bounded_linear_puts_the_small_axis_across_the_edge() {
        let p = params(AdaptationRule::BoundedLinear);
        // A step along x: gradients point along x.
        let s = apply_rule(&Sym2::outer([5.0, 0.0]), &p);
        assert!((s.a - p.sigma_min.powi(2)).abs() < 1e-12);
        assert!((s.c - p.sigma_max.powi(2)).abs() < 1e-12);
        // Flat: isotropic, halfway between the bounds in variance.
        let f = apply_rule(&Sym2::default(), &p);
        let mid = 0.5 * (p.sigma_min.powi(2) + p.sigma_max.powi(2));
        assert!((f.a - mid).abs() < 1e-12 && (f.c - mid).abs() < 1e-12 && f.b == 0.0);
        // Bounded inverse stays inside the bounds too.
        let bi = apply_rule(
            &Sym2::outer([1.0, 1.0]),
            &params(AdaptationRule::BoundedInverse),
        );
        let e = bi.eigen();
        assert!(
            e.lambda2 >= p.sigma_min.powi(2) * (1.0 - 1e-12)
                && e.lambda1 <= p.sigma_max.powi(2) * (1.0 + 1e-12)
        );
    }

    /// The pairwise sums of a uniform field give each point's own windowed average.
    #[test]
    fn symmetric_tensors_of_a_uniform_field_are_the_per_point_ones() {
        let pts: Vec<Xy> = (0..900)
            .map(|i| {
                let (a, b) = ((i % 30) as f64, (i / 30) as f64);
                [
                    0.2 * a + 0.03 * (b * 1.3).sin(),
                    0.2 * b + 0.03 * (a * 0.7).cos(),
                ]
            })
            .collect();
        let y: Vec<f64> = pts
            .iter()
            .map(|p| (2.0 * p[0]).sin() + (p[0] - 3.0).max(0.0) * p[1])
            .collect();
        let grads = local_gradients(&GridIndex::new(&pts, 0.2), &y, 0.5);
        let index = GridIndex::new(&pts, 1.0);
        for sigma in [Sym2::diag(0.16, 0.09), Sym2::new(0.3, 0.1, 0.2)] {
            let field = vec![sigma; pts.len()];
            // A cutoff below the 3-std radius, to check the cut as well.
            for cutoff in [10.0, 1.2] {
                let pairwise = structure_tensors(&index, &grads, &field, cutoff);
                for (i, t) in pairwise.iter().enumerate() {
                    let own = structure_tensor(&index, &grads, i, &sigma, cutoff);
                    let scale = own.norm().max(1e-12);
                    assert!(
                        t.add(&own.scale(-1.0)).norm() < 1e-12 * scale,
                        "{i}: {t:?} vs {own:?}"
                    );
                }
            }
        }
        // Sorted by x, the pairs are found from each point's column rightwards only.
        let mut by_x: Vec<(Xy, [f64; 2])> = pts.iter().copied().zip(grads.clone()).collect();
        by_x.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
        let (sorted, sorted_grads): (Vec<Xy>, Vec<[f64; 2]>) = by_x.into_iter().unzip();
        let index_x = GridIndex::new(&sorted, 1.0);
        let sigma = Sym2::new(0.3, 0.1, 0.2);
        let pairwise = structure_tensors(&index_x, &sorted_grads, &vec![sigma; pts.len()], 10.0);
        for (i, t) in pairwise.iter().enumerate() {
            let own = structure_tensor(&index_x, &sorted_grads, i, &sigma, 10.0);
            assert!(t.add(&own.scale(-1.0)).norm() < 1e-12 * own.norm().max(1e-12));
        }
        // A non-uniform field takes the per-point path (same values by construction).
        let mut field = vec![Sym2::diag(0.16, 0.09); pts.len()];
        field[7] = Sym2::diag(0.01, 0.04);
        let mixed = structure_tensors(&index, &grads, &field, 10.0);
        assert_eq!(
            mixed[7],
            structure_tensor(&index, &grads, 7, &field[7], 10.0)
        );
    }

    #[test]
    fn gradients_of_a_plane_are_exact() {
        let pts: Vec<Xy> = (0..100)
            .map(|i| [(i % 10) as f64, (i / 10) as f64])
            .collect();
        let y: Vec<f64> = pts.iter().map(|p| 0.5 * p[0] - 0.25 * p[1] + 3.0).collect();
        let index = GridIndex::new(&pts, 1.0);
        for g in local_gradients(&index, &y, 2.5) {
            assert!((g[0] - 0.5).abs() < 1e-12 && (g[1] + 0.25).abs() < 1e-12);
        }
        // Collinear points: no plane, no NaN.
        let line: Vec<Xy> = (0..10).map(|i| [i as f64, 2.0 * i as f64]).collect();
        let yl: Vec<f64> = (0..10).map(|i| i as f64).collect();
        for g in local_gradients(&GridIndex::new(&line, 1.0), &yl, 2.5) {
            assert_eq!(g, [0.0, 0.0]);
        }
    }

    #[test]
    fn learning_rate_is_high_for_bad_fit_and_low_for_good_fit() {
        let lr = LearningRate::default();
        assert!(lr.eta(0.0, 1.0) > 0.9);
        assert!(lr.eta(1.0, 1.0) < lr.eta(0.2, 1.0));
        assert!(lr.eta(1.0, 3.0) < 0.1);
        assert!(lr.eta(0.5, 100.0) < 1e-10);
    }
}
