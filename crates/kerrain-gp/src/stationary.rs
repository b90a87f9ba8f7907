//! The stationary squared-exponential GP: kernel, log marginal likelihood with analytic
//! gradient, and multi-start L-BFGS learning.
//!
//! `k(x, x') = sf² exp(-½ Σ_k (x_k - x'_k)² / l_k²)`. The paper's eq. 2 divides by `l_k`;
//! we read that as the usual squared length-scale (RW06 eq. 5.1), which is what the
//! paper's sigma_min / sigma_max (standard deviations) and sklearn's RBF mean.

use faer::Par;
use kerrain_geom::{Sym2, Xy};
use serde::{Deserialize, Serialize};

use crate::optimize::{minimize, LbfgsOptions};
use crate::solver::{Covariance, Factorization, SolverKind};
use crate::GpError;

/// Hyperparameters of the stationary kernel plus noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeHyper {
    /// sf², the prior variance of the terrain height (m²).
    pub signal_var: f64,
    /// l1, l2 along x and y (m).
    pub length_scales: [f64; 2],
    /// sigma_n², the measurement noise variance (m²).
    pub noise_var: f64,
}

impl SeHyper {
    /// The kernel matrix `diag(l1², l2²)` these length-scales correspond to.
    pub fn sigma(&self) -> Sym2 {
        Sym2::diag(self.length_scales[0].powi(2), self.length_scales[1].powi(2))
    }

    pub fn k(&self, d: [f64; 2]) -> f64 {
        self.kernel().at(d)
    }

    /// The kernel with its constants worked out once, for loops over many pairs.
    pub fn kernel(&self) -> SeKernel {
        let [l1, l2] = self.length_scales;
        SeKernel {
            signal_var: self.signal_var,
            scale: [-0.5 / (l1 * l1), -0.5 / (l2 * l2)],
        }
    }

    fn validate(&self) -> Result<(), GpError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.signal_var) || !ok(self.length_scales[0]) || !ok(self.length_scales[1]) {
            return Err(GpError::InvalidParameter {
                name: "hyperparameters",
                reason: format!(
                    "signal variance and length-scales must be positive and finite: {self:?}"
                ),
            });
        }
        if !(self.noise_var.is_finite() && self.noise_var >= 0.0) {
            return Err(GpError::InvalidParameter {
                name: "noise_var",
                reason: format!("must be >= 0 and finite, got {}", self.noise_var),
            });
        }
        Ok(())
    }
}

/// [`SeHyper::k`] as `sf² exp(s_1 d_1² + s_2 d_2²)` with `s_k = -1 / (2 l_k²)`.
#[derive(Clone, Copy, Debug)]
pub struct SeKernel {
    signal_var: f64,
    scale: [f64; 2],
}

impl SeKernel {
    #[inline]
    pub fn at(&self, d: [f64; 2]) -> f64 {
        let [s1, s2] = self.scale;
        self.signal_var * crate::exp::exp(s1 * d[0] * d[0] + s2 * d[1] * d[1])
    }

    /// `(d_k / l_k)²` for both axes.
    #[inline]
    fn scaled_squares(&self, d: [f64; 2]) -> [f64; 2] {
        [
            -2.0 * self.scale[0] * d[0] * d[0],
            -2.0 * self.scale[1] * d[1] * d[1],
        ]
    }
}

/// The stationary covariance over a set of training locations.
pub struct SeCov<'a> {
    pub xy: &'a [Xy],
    pub hyper: SeHyper,
}

impl Covariance for SeCov<'_> {
    fn len(&self) -> usize {
        self.xy.len()
    }
    fn k(&self, i: usize, j: usize) -> f64 {
        let (a, b) = (self.xy[i], self.xy[j]);
        self.hyper.k([a[0] - b[0], a[1] - b[1]])
    }
    fn column(&self, j: usize, out: &mut [f64]) {
        let kernel = self.hyper.kernel();
        let b = self.xy[j];
        for (o, a) in out.iter_mut().zip(&self.xy[j..]) {
            *o = kernel.at([a[0] - b[0], a[1] - b[1]]);
        }
    }
    fn noise_var(&self) -> f64 {
        self.hyper.noise_var
    }
}

/// Log marginal likelihood `log p(y | X, theta)` of centred targets, from a factorisation.
pub fn lml_from_factor(factor: &dyn Factorization, y: &[f64]) -> (f64, Vec<f64>) {
    let mut alpha = y.to_vec();
    factor.solve_in_place(&mut alpha);
    (lml_of(y, &alpha, factor.log_det()), alpha)
}

/// The log marginal likelihood of `y` from `alpha = K⁻¹ y` and `log |K|`.
pub(crate) fn lml_of(y: &[f64], alpha: &[f64], log_det: f64) -> f64 {
    let fit: f64 = y.iter().zip(alpha).map(|(a, b)| a * b).sum();
    let n = y.len() as f64;
    -0.5 * fit - 0.5 * log_det - 0.5 * n * (2.0 * std::f64::consts::PI).ln()
}

/// Unconstrained parameters `[ln sf, t1, t2, ln sn]` ↔ hyperparameters.
///
/// The noise variance is `sn² + noise_floor`, so it never reaches zero (keeps K SPD on
/// noise-free or duplicated data). Length-scales live in `[lo, hi]` through
/// `ln l = ln lo + (ln hi - ln lo) sigmoid(t)`: interior optima are unchanged, but the
/// degenerate optimum "l -> 0 along one axis, l -> inf along the other" of tiny data
/// sets is bounded (sklearn bounds its kernels the same way, with fixed limits).
#[derive(Clone, Copy, Debug)]
pub struct LogParams {
    pub noise_floor: f64,
    pub length_bounds: [f64; 2],
}

fn sigmoid(t: f64) -> f64 {
    1.0 / (1.0 + (-t).exp())
}

impl LogParams {
    fn log_span(&self) -> (f64, f64) {
        let lo = self.length_bounds[0].ln();
        (lo, self.length_bounds[1].ln() - lo)
    }

    fn length(&self, t: f64) -> f64 {
        let (lo, span) = self.log_span();
        (lo + span * sigmoid(t)).exp()
    }

    /// `d ln l / d t`.
    fn dlog_length(&self, t: f64) -> f64 {
        let s = sigmoid(t);
        self.log_span().1 * s * (1.0 - s)
    }

    pub fn hyper(&self, t: &[f64]) -> SeHyper {
        SeHyper {
            signal_var: (2.0 * t[0]).exp(),
            length_scales: [self.length(t[1]), self.length(t[2])],
            noise_var: (2.0 * t[3]).exp() + self.noise_floor,
        }
    }

    pub fn theta(&self, h: &SeHyper) -> [f64; 4] {
        let (lo, span) = self.log_span();
        let t = |l: f64| {
            let s = ((l.ln() - lo) / span).clamp(1e-9, 1.0 - 1e-9);
            (s / (1.0 - s)).ln()
        };
        [
            0.5 * h.signal_var.ln(),
            t(h.length_scales[0]),
            t(h.length_scales[1]),
            0.5 * (h.noise_var - self.noise_floor)
                .max(self.noise_floor.max(1e-300))
                .ln(),
        ]
    }
}

/// LML and its gradient with respect to the log parameters (dense, exact).
pub fn lml_and_gradient(
    xy: &[Xy],
    y: &[f64],
    theta: &[f64],
    params: LogParams,
    par: Par,
) -> Result<(f64, [f64; 4]), GpError> {
    let hyper = params.hyper(theta);
    let cov = SeCov { xy, hyper };
    let factor = SolverKind::Dense.factorize(&cov, par)?;
    let (lml, alpha) = lml_from_factor(factor.as_ref(), y);
    let kernel = hyper.kernel();
    let mut grad = [0.0; 4];
    let sn2_free = (2.0 * theta[3]).exp();
    let (dl1, dl2) = (params.dlog_length(theta[1]), params.dlog_length(theta[2]));
    factor.for_each_inverse_entry(&mut |i, j, kinv| {
        let w = alpha[i] * alpha[j] - kinv;
        let w = if i == j { 0.5 * w } else { w }; // the pair stands for (i,j) and (j,i)
        let dx = xy[i][0] - xy[j][0];
        let dy = xy[i][1] - xy[j][1];
        let kf = kernel.at([dx, dy]);
        let [sx, sy] = kernel.scaled_squares([dx, dy]);
        grad[0] += w * 2.0 * kf;
        grad[1] += w * kf * sx * dl1;
        grad[2] += w * kf * sy * dl2;
        if i == j {
            grad[3] += w * 2.0 * sn2_free;
        }
    });
    Ok((lml, grad))
}

/// How to learn the stationary hyperparameters.
#[derive(Clone, Debug)]
pub struct StationaryFitOptions {
    /// Starting points; empty means the data-derived defaults of [`default_starts`].
    pub starts: Vec<SeHyper>,
    /// Learn on at most this many points (a seeded random subset beyond it; not with
    /// `blocks`).
    pub max_points: usize,
    /// Lengths of consecutive blocks of the points, learned as independent GPs: the LML
    /// is the sum of the blocks' (a composite likelihood). Empty: one GP on all points.
    /// Blocks of `b` points cost `n b²` per evaluation instead of `n³`.
    pub blocks: Vec<usize>,
    /// Seed of that subset.
    pub seed: u64,
    /// Noise variance floor relative to the variance of `y`.
    pub noise_floor_rel: f64,
    /// Length-scale bounds: this many point spacings ...
    pub min_length_spacings: f64,
    /// ... to this many times the diagonal of the data's bounding box.
    pub max_length_extents: f64,
    pub lbfgs: LbfgsOptions,
}

impl Default for StationaryFitOptions {
    fn default() -> Self {
        Self {
            starts: Vec::new(),
            max_points: 1000,
            blocks: Vec::new(),
            seed: 0x6b65_7272_6169_6e00,
            noise_floor_rel: 1e-6,
            min_length_spacings: 0.1,
            max_length_extents: 100.0,
            lbfgs: LbfgsOptions::default(),
        }
    }
}

/// Learned hyperparameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StationaryFit {
    pub hyper: SeHyper,
    /// LML at `hyper` on the points used for learning.
    pub lml: f64,
    pub points_used: usize,
    pub evaluations: usize,
}

/// Starting points from the data: a mid-range isotropic start, a short and a long one,
/// and the two anisotropic ones (short-x/long-y, long-x/short-y): the LML has several
/// local optima, and one start would find whichever is nearest.
pub fn default_starts(xy: &[Xy], y: &[f64], spacing: f64) -> Vec<SeHyper> {
    let (lo, hi) = kerrain_geom::bounds(xy);
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(spacing);
    let n = y.len().max(1) as f64;
    let mean = y.iter().sum::<f64>() / n;
    let var = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).max(1e-12);
    let short = 3.0 * spacing;
    let start = |l1: f64, l2: f64, noise_frac: f64| SeHyper {
        signal_var: var,
        length_scales: [l1, l2],
        noise_var: var * noise_frac,
    };
    vec![
        start(extent / 5.0, extent / 5.0, 0.04),
        start(short, short, 0.01),
        start(short, extent / 2.0, 0.01),
        start(extent / 2.0, short, 0.01),
        start(extent, extent, 0.1),
    ]
}

/// `[min_length_spacings * spacing, max_length_extents * extent]`.
pub fn length_bounds(xy: &[Xy], spacing: f64, opts: &StationaryFitOptions) -> [f64; 2] {
    let (lo, hi) = kerrain_geom::bounds(xy);
    let extent = (hi[0] - lo[0]).hypot(hi[1] - lo[1]).max(spacing);
    [
        opts.min_length_spacings * spacing,
        opts.max_length_extents * extent,
    ]
}

/// A seeded subset of `0..n` of size `k` (partial Fisher–Yates with splitmix64), sorted.
/// Only the entries the shuffle moves are held, so the memory is `O(k)` whatever `n` (a
/// few centres drawn from a map's millions of points).
pub fn seeded_subset(n: usize, k: usize, seed: u64) -> Vec<usize> {
    if k >= n {
        return (0..n).collect();
    }
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    // `moved[j]`: what position `j` of the shuffled `0..n` holds, where not `j` itself.
    let mut moved: std::collections::HashMap<usize, usize> =
        std::collections::HashMap::with_capacity(2 * k);
    let mut idx = Vec::with_capacity(k);
    for i in 0..k {
        let j = i + (next() % (n - i) as u64) as usize;
        let at_i = moved.get(&i).copied().unwrap_or(i);
        let at_j = moved.get(&j).copied().unwrap_or(j);
        // Swap positions i and j; position i is final (later swaps start beyond it).
        moved.insert(j, at_i);
        idx.push(at_j);
    }
    idx.sort_unstable();
    idx
}

/// The parallel degree of a single start's factorisations (see [`fit_stationary`]).
const INNER_DEGREE: usize = 2;

/// Learns the hyperparameters by maximising the LML from every start; keeps the best.
/// `y` must be centred by the caller.
pub fn fit_stationary(
    xy: &[Xy],
    y: &[f64],
    spacing: f64,
    opts: &StationaryFitOptions,
    par: Par,
) -> Result<StationaryFit, GpError> {
    if xy.len() < 3 {
        return Err(GpError::TooFewPoints {
            needed: 3,
            got: xy.len(),
        });
    }
    let (sx, sy): (Vec<Xy>, Vec<f64>) = if opts.blocks.is_empty() {
        let subset = seeded_subset(xy.len(), opts.max_points, opts.seed);
        subset.iter().map(|&i| (xy[i], y[i])).unzip()
    } else {
        assert_eq!(
            opts.blocks.iter().sum::<usize>(),
            xy.len(),
            "blocks cover the points"
        );
        (xy.to_vec(), y.to_vec())
    };
    let single = [sy.len()];
    let blocks = if opts.blocks.is_empty() {
        &single[..]
    } else {
        &opts.blocks[..]
    };
    let n = sy.len() as f64;
    let mean = sy.iter().sum::<f64>() / n;
    let var = sy.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let params = LogParams {
        noise_floor: opts.noise_floor_rel * var.max(1e-12),
        length_bounds: length_bounds(&sx, spacing, opts),
    };
    let starts = if opts.starts.is_empty() {
        default_starts(&sx, &sy, spacing)
    } else {
        opts.starts.clone()
    };
    for s in &starts {
        s.validate()?;
    }
    // Each start is a sequential optimisation; with `par` they run side by side, and the
    // best is chosen in start order either way (same result for any thread count). A
    // single start (the coarse trend's refinement) factorises on the pool instead, at a
    // fixed degree: faer splits the work by the degree it is given, not by the pool's
    // threads, so the bits do not depend on the thread count either.
    let inner = if starts.len() == 1 && par != Par::Seq {
        Par::rayon(INNER_DEGREE)
    } else {
        Par::Seq
    };
    let minima = crate::par_map(par, &starts, |s| {
        let objective = |t: &[f64]| {
            let (mut value, mut grad, mut first) = (0.0, vec![0.0; 4], 0);
            for &b in blocks {
                let range = first..first + b;
                let (v, g) =
                    lml_and_gradient(&sx[range.clone()], &sy[range], t, params, inner).ok()?;
                value -= v;
                grad.iter_mut().zip(g).for_each(|(a, d)| *a -= d);
                first += b;
            }
            Some((value, grad))
        };
        minimize(objective, &params.theta(s), &opts.lbfgs)
    });
    let mut best: Option<StationaryFit> = None;
    let mut evaluations = 0;
    for m in minima.into_iter().flatten() {
        evaluations += m.evaluations;
        let fit = StationaryFit {
            hyper: params.hyper(&m.x),
            lml: -m.value,
            points_used: sx.len(),
            evaluations: 0,
        };
        if best.as_ref().is_none_or(|b| fit.lml > b.lml) {
            best = Some(fit);
        }
    }
    let mut best = best
        .ok_or_else(|| GpError::Learning("the LML could not be evaluated at any start".into()))?;
    best.evaluations = evaluations;
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data() -> (Vec<Xy>, Vec<f64>) {
        let xy: Vec<Xy> = (0..60)
            .map(|i| {
                [
                    (i % 8) as f64 * 0.9 + 0.1 * (i as f64).sin(),
                    (i / 8) as f64 * 1.1,
                ]
            })
            .collect();
        let y: Vec<f64> = xy
            .iter()
            .map(|p| (0.5 * p[0]).sin() + 0.3 * p[1] + 0.05 * (7.0 * p[0]).cos())
            .collect();
        let m = y.iter().sum::<f64>() / y.len() as f64;
        (xy, y.iter().map(|v| v - m).collect())
    }

    /// Blocks far apart next to the length-scale are independent in the joint GP too: the
    /// composite likelihood then learns what one GP on all the points learns.
    #[test]
    fn far_apart_blocks_learn_what_the_joint_gp_learns() {
        let (xy, y) = data();
        let mut all_xy = xy.clone();
        all_xy.extend(xy.iter().map(|p| [p[0] + 1000.0, p[1] - 500.0]));
        let mut all_y = y.clone();
        all_y.extend(y.iter().map(|v| -v));
        let joint = fit_stationary(
            &all_xy,
            &all_y,
            1.0,
            &StationaryFitOptions::default(),
            Par::Seq,
        )
        .unwrap();
        let opts = StationaryFitOptions {
            blocks: vec![xy.len(), xy.len()],
            ..Default::default()
        };
        let blocks = fit_stationary(&all_xy, &all_y, 1.0, &opts, Par::Seq).unwrap();
        assert!(
            (joint.lml - blocks.lml).abs() < 1e-6 * joint.lml.abs(),
            "{} vs {}",
            joint.lml,
            blocks.lml
        );
        let (a, b) = (joint.hyper, blocks.hyper);
        for (u, v) in [
            (a.signal_var, b.signal_var),
            (a.length_scales[0], b.length_scales[0]),
            (a.length_scales[1], b.length_scales[1]),
            (a.noise_var, b.noise_var),
        ] {
            assert!((u - v).abs() < 1e-4 * u, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn lml_gradient_matches_central_differences() {
        let (xy, y) = data();
        let params = LogParams {
            noise_floor: 1e-8,
            length_bounds: [0.05, 500.0],
        };
        let theta = [0.1, 0.4, -0.2, -1.5];
        let (_, g) = lml_and_gradient(&xy, &y, &theta, params, Par::Seq).unwrap();
        for k in 0..4 {
            let h = 1e-5;
            let mut tp = theta;
            let mut tm = theta;
            tp[k] += h;
            tm[k] -= h;
            let fp = lml_and_gradient(&xy, &y, &tp, params, Par::Seq).unwrap().0;
            let fm = lml_and_gradient(&xy, &y, &tm, params, Par::Seq).unwrap().0;
            let fd = (fp - fm) / (2.0 * h);
            let rel = (fd - g[k]).abs() / fd.abs().max(1e-8);
            assert!(
                rel < 1e-6,
                "component {k}: analytic {} vs fd {fd} (rel {rel:e})",
                g[k]
            );
        }
    }

    #[test]
    fn fit_increases_lml_over_every_start() {
        let (xy, y) = data();
        let fit = fit_stationary(&xy, &y, 1.0, &StationaryFitOptions::default(), Par::Seq).unwrap();
        let params = LogParams {
            noise_floor: 1e-6 * y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64,
            length_bounds: length_bounds(&xy, 1.0, &StationaryFitOptions::default()),
        };
        for s in default_starts(&xy, &y, 1.0) {
            let start = lml_and_gradient(&xy, &y, &params.theta(&s), params, Par::Seq)
                .unwrap()
                .0;
            assert!(
                fit.lml >= start - 1e-9,
                "fit {} below start {start}",
                fit.lml
            );
        }
    }

    #[test]
    fn subset_is_seeded_and_sorted() {
        let a = seeded_subset(100, 10, 7);
        assert_eq!(a, seeded_subset(100, 10, 7));
        assert_ne!(a, seeded_subset(100, 10, 8));
        assert!(a.windows(2).all(|w| w[0] < w[1]));
    }

    /// The sparse shuffle draws what a shuffle of the whole `0..n` draws.
    #[test]
    fn subset_equals_the_shuffle_of_every_index() {
        let dense = |n: usize, k: usize, seed: u64| {
            let mut idx: Vec<usize> = (0..n).collect();
            let mut state = seed;
            for i in 0..k {
                state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                let j = i + ((z ^ (z >> 31)) % (n - i) as u64) as usize;
                idx.swap(i, j);
            }
            idx.truncate(k);
            idx.sort_unstable();
            idx
        };
        for (n, k, seed) in [
            (10, 9, 0),
            (100, 10, 7),
            (1000, 500, 3),
            (100_000, 4, 11),
            (5, 5, 1),
        ] {
            assert_eq!(
                seeded_subset(n, k, seed),
                dense(n, k.min(n), seed),
                "{n} {k} {seed}"
            );
        }
    }
}
