//! The two-scale model (`--method adaptive`): a coarse GP that carries the terrain
//! across gaps and slopes, the adaptive GP near the data, and a blend of the two whose
//! weights and variances are fitted on artificial gaps cut into the training set.
//!
//! 1. Coarse trend: knots at the median height of blocks of `two_scale.block` spacings
//!    (robust to a few outliers per block), a least-squares plane through them, and a
//!    stationary GP on the knots' plane residuals (hyperparameters learned on the knots;
//!    conditioned per window on large maps, [`CoarseField`]).
//! 2. Fine model: `two_scale.fine` (Bounded Linear) on the heights; its posterior mean at
//!    the training points is the denoised terrain `ŷ`.
//! 3. Blend: `mean = (1 - w(d)) · TIN(ŷ) + w(d) · trend`, where `d` is the distance to the
//!    nearest training point and `trend`, per distance bin, is the better on the artificial
//!    gaps of two: the coarse trend itself, or TIN(ŷ) bent by the coarse trend's own
//!    departure from linearity, `TIN(ŷ) + coarse - TIN(coarse at the data)` (the trend's
//!    shape without its offsets from the data: block medians flatten ridges). Near data the
//!    piecewise-linear surface through `ŷ` is hard to beat (dense ground lidar is almost
//!    linear between points); deep in gaps a smooth curved trend often beats a flat
//!    triangle, and sometimes does not (DESIGN-NOTES §4) — so `w(d)` and the choice are
//!    fitted, not assumed ([`balanced_weight`], [`GapBlend::fit`]).
//! 4. Calibration: on the same artificial gaps, per distance bin, the blend's squared
//!    error `e² ≈ a + b δ²` (δ = TIN − coarse) gives the variance of a new measurement
//!    there; at the data the fine GP's own variance.
//!
//! The artificial gaps: `GAP_ROUNDS` rounds of 10 % of the points at random plus
//! `GAP_DISCS` discs and strips with radii from 2 spacings to 6 % of the set's bounding-box
//! diagonal; the remaining points predict the removed ones with TIN and the coarse trend
//! (re-conditioned, same hyperparameters). What is learned here is learned once per map
//! ([`learn`]) and shared by its tiles ([`predict`]). Everything is seeded.

use std::collections::{BTreeMap, HashMap};

use faer::Par;
use kerrain_geom::{GridIndex, Xy};
use kerrain_gp::stationary::{fit_stationary, seeded_subset, StationaryFit, StationaryFitOptions};
use kerrain_gp::{Posterior, SeCov, SeHyper, SolverKind};
use kerrain_interp::{Interpolator, Tin};

use crate::{
    FittedGp, ModelConfig, ModelError, ModelOutput, Progress, Silent, TrainingSet, TwoScaleParts,
    Wanted,
};

/// Distance bins (in spacings) of the gap blend.
const BIN_EDGES: [f64; 7] = [0.0, 1.5, 3.0, 6.0, 12.0, 24.0, f64::INFINITY];
/// Fewest artificial-gap points a bin needs to be fitted.
const MIN_BIN_POINTS: usize = 20;
const GAP_DISCS: usize = 16;
/// Independent rounds of artificial gaps (different seeds), pooled.
const GAP_ROUNDS: usize = 4;
const GAP_SEED: u64 = 0x6761_7073;
const MAX_WEIGHT: f64 = 0.5;
/// Weights tried in `[0, MAX_WEIGHT]` ([`balanced_weight`]).
const WEIGHT_STEPS: usize = 50;
/// Fraction of a distance bin's artificial-gap errors within 2 predicted standard deviations.
const COVERED: f64 = 0.95;
/// The gap blend is calibrated on all training points up to this many (where the fine GP
/// fitted on all of them is reused for prediction), else on `CALIBRATION_WINDOWS` windows of
/// the `CALIBRATION_WINDOW_POINTS` points nearest to seeded centres: the fine GP's factor is
/// nearly dense within its taper radius, so its cost grows with the cube of a window's
/// points (campus at 1/10, `scripts/bench-campus.sh 0.1`: 4 windows of 10,000 took 274 s, 8 of
/// 2,500 take 8 s, from the progress lines' timestamps).
const CALIBRATION_POINTS: usize = 40_000;
const CALIBRATION_WINDOWS: usize = 8;
const CALIBRATION_WINDOW_POINTS: usize = 2_500;
/// Knots up to which the coarse GP is conditioned on all of them at once; beyond, on
/// windows of `COARSE_WINDOW_BLOCKS` blocks, blended over `COARSE_RAMP_BLOCKS` either side
/// of their edges and conditioned on the knots within a further `COARSE_MARGIN_BLOCKS`.
const COARSE_KNOTS: usize = 3_000;
/// Knots the coarse hyperparameters' multi-start search runs on before the best start
/// is refined on the stationary learner's `max_points` ([`CoarseTrend::learn`]).
const COARSE_SCOUT_KNOTS: usize = 250;
const COARSE_WINDOW_BLOCKS: f64 = 16.0;
const COARSE_RAMP_BLOCKS: f64 = 2.0;
const COARSE_MARGIN_BLOCKS: f64 = 4.0;
/// Lattice nodes per coarse length-scale (the shorter one) of [`CoarseField::at_all`].
const LATTICE_PER_LENGTH: f64 = 8.0;
/// Side (nodes) of the chunks the lattice is evaluated in.
const LATTICE_CHUNK: usize = 16;

/// What the default model learns once from the whole map: the coarse trend and the gap
/// blend. Tiles share it, so they differ only in the fine GP on their own points.
pub(crate) struct TwoScaleFit {
    coarse: CoarseField,
    blend: GapBlend,
}

/// Learns the coarse trend and the gap blend from `train` (the whole map). The blend is
/// calibrated on all of `train` up to [`CALIBRATION_POINTS`], else on windows around
/// seeded points; in the first case the fine GP fitted on all of `train` is handed back
/// for reuse.
pub(crate) fn learn<'t>(
    train: &'t TrainingSet,
    stationary: &StationaryFit,
    cfg: &'t ModelConfig,
    progress: &dyn Progress,
    par: Par,
) -> Result<(TwoScaleFit, Option<FittedGp<'t>>), ModelError> {
    let block = cfg.two_scale.block * train.spacing;
    let (knots, knot_z) = block_knots(train.index.points(), &train.z, block);
    progress.message(&format!(
        "adaptive: coarse trend over {} knots",
        knots.len()
    ));
    let (hyper, evaluations) = CoarseTrend::learn(&knots, &knot_z, block, par)?;
    progress.message(&format!(
        "adaptive: coarse hyperparameters learned ({evaluations} likelihood evaluations); conditioning the trend"
    ));
    let coarse = CoarseField::condition(train.origin, &knots, &knot_z, hyper, block, par)?;
    let mut bins = GapBins::new();
    let mut whole = None;
    if train.len() <= CALIBRATION_POINTS {
        let fine = FittedGp::fit_fine(train, stationary, cfg, progress)?;
        bins.collect(train, &fine.denoised(), block, &hyper)?;
        whole = Some(fine);
    } else {
        let windows = crate::patches(
            &train.index,
            CALIBRATION_WINDOWS,
            CALIBRATION_WINDOW_POINTS,
            GAP_SEED,
        );
        progress.message(&format!(
            "adaptive: calibrating the gap blend on {} windows of {CALIBRATION_WINDOW_POINTS} points",
            windows.len(),
        ));
        // Each window's gap errors on their own, pooled in window order.
        let collected = kerrain_gp::par_map(par, &windows, |members| {
            let points: Vec<[f64; 3]> = members.iter().map(|&i| train.absolute(i)).collect();
            let part = TrainingSet::part_of(&points, &train.frame())?;
            let fine = FittedGp::fit_fine(&part, stationary, cfg, &Silent)?;
            let mut window_bins = GapBins::new();
            window_bins.collect(&part, &fine.denoised(), block, &hyper)?;
            Ok::<_, ModelError>(window_bins)
        });
        for window_bins in collected {
            bins.append(window_bins?);
        }
    }
    let blend = GapBlend::fit(&bins);
    progress.message(&format!(
        "adaptive: coarse GP sd {:.3} m, length-scales {:.2} / {:.2} m, noise sd {:.3} m, {} window(s); {}",
        hyper.signal_var.sqrt(),
        hyper.length_scales[0],
        hyper.length_scales[1],
        hyper.noise_var.sqrt(),
        coarse.windows.len(),
        blend.describe(train.spacing)
    ));
    Ok((TwoScaleFit { coarse, blend }, whole))
}

/// The default model at `queries` (absolute): the fine GP `fine` (fitted on `train`)
/// blended with the map's coarse trend by `fit`'s gap blend.
pub(crate) fn predict(
    train: &TrainingSet,
    fit: &TwoScaleFit,
    fine: FittedGp<'_>,
    queries: &[Xy],
    cfg: &ModelConfig,
    progress: &dyn Progress,
) -> Result<ModelOutput, ModelError> {
    let noise_var = fine.noise_var();
    let denoised = fine.denoised();
    progress.message(&format!("adaptive: predicting {} points", queries.len()));
    let local: Vec<Xy> = queries.iter().map(|&q| train.local(q)).collect();
    let nearest: Vec<(usize, f64)> = local
        .iter()
        .map(|&q| train.index.nearest(q).unwrap_or((0, 0.0)))
        .collect();
    // The gap blend starts at the data from the fine GP's variance at the nearest training
    // point (exact, one selected inversion) and grows with the distance to the calibrated
    // gap errors; the fine GP's mean is never needed (TIN carries the detail). Without
    // the gap variance the fine GP's own variance at every query.
    let (mut out, mut var) = if cfg.two_scale.gap_variance {
        let at_data = fine.variance_at_data();
        let var = nearest.iter().map(|&(j, _)| at_data[j]).collect();
        (fine.diagnostics(), var)
    } else {
        let mut out = fine.predict(queries, Wanted::Variance);
        let var = out.var.take().expect("GP methods have variances");
        (out, var)
    };
    let tin = Tin::new(&train.index, &denoised).predict(&local);
    let coarse_q = fit.coarse.at_all(queries);
    // TIN through the coarse trend at the data, for the bent TIN (if any bin uses it).
    let linear_coarse = fit.blend.bends().then(|| {
        let at_data: Vec<Xy> = (0..train.len())
            .map(|i| {
                let [x, y, _] = train.absolute(i);
                [x, y]
            })
            .collect();
        Tin::new(&train.index, &fit.coarse.at_all(&at_data)).predict(&local)
    });
    let mut mean = Vec::with_capacity(local.len());
    let mut weight = Vec::with_capacity(local.len());
    for i in 0..local.len() {
        let blend = fit
            .blend
            .at(nearest[i].1, tin[i] - coarse_q[i], var[i] + noise_var);
        weight.push(blend.coarse + blend.bent);
        let mut m = tin[i] + blend.coarse * (coarse_q[i] - tin[i]);
        if let Some(linear) = &linear_coarse {
            m += blend.bent * (coarse_q[i] - linear[i]);
        }
        mean.push(m);
        if cfg.two_scale.gap_variance {
            var[i] = (blend.var - noise_var).max(0.0);
        }
    }
    out.mean = mean;
    out.var = Some(var);
    out.parts = Some(TwoScaleParts {
        coarse: coarse_q,
        tin,
        weight,
    });
    Ok(out)
}

/// One knot per occupied block of side `block`: the block's mean x, y and median z.
fn block_knots(xy: &[Xy], z: &[f64], block: f64) -> (Vec<Xy>, Vec<f64>) {
    let mut cells: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, p) in xy.iter().enumerate() {
        cells
            .entry(((p[0] / block).floor() as i64, (p[1] / block).floor() as i64))
            .or_default()
            .push(i);
    }
    cells
        .values()
        .map(|members| {
            let n = members.len() as f64;
            let cx = members.iter().map(|&i| xy[i][0]).sum::<f64>() / n;
            let cy = members.iter().map(|&i| xy[i][1]).sum::<f64>() / n;
            let mut zs: Vec<f64> = members.iter().map(|&i| z[i]).collect();
            zs.sort_by(f64::total_cmp);
            let m = zs.len();
            let median = if m % 2 == 1 {
                zs[m / 2]
            } else {
                0.5 * (zs[m / 2 - 1] + zs[m / 2])
            };
            ([cx, cy], median)
        })
        .unzip()
}

/// Least-squares plane `z = c0 + c1 x + c2 y`; a constant when the points are collinear.
fn fit_plane(xy: &[Xy], z: &[f64]) -> [f64; 3] {
    let n = xy.len() as f64;
    let (mx, my) = (
        xy.iter().map(|p| p[0]).sum::<f64>() / n,
        xy.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    let mz = z.iter().sum::<f64>() / n;
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, &v) in xy.iter().zip(z) {
        let (dx, dy, dz) = (p[0] - mx, p[1] - my, v - mz);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxz += dx * dz;
        syz += dy * dz;
    }
    let det = sxx * syy - sxy * sxy;
    if det <= 1e-12 * (sxx * syy).max(f64::MIN_POSITIVE) {
        return [mz, 0.0, 0.0];
    }
    let a = (sxz * syy - syz * sxy) / det;
    let b = (syz * sxx - sxz * sxy) / det;
    [mz - a * mx - b * my, a, b]
}

/// A plane plus a stationary GP conditioned on the knots.
struct CoarseTrend {
    index: GridIndex,
    plane: [f64; 3],
    hyper: SeHyper,
    alpha: Vec<f64>,
    reach: f64,
}

impl CoarseTrend {
    /// Hyperparameters of the GP on the knots' plane residuals, and how many likelihood
    /// evaluations learning them took.
    fn learn(
        knots: &[Xy],
        z: &[f64],
        block: f64,
        par: Par,
    ) -> Result<(SeHyper, usize), ModelError> {
        if knots.len() < 3 {
            let flat = SeHyper {
                signal_var: 1e-12,
                length_scales: [block, block],
                noise_var: 1e-12,
            };
            return Ok((flat, 0));
        }
        let plane = fit_plane(knots, z);
        let r: Vec<f64> = knots
            .iter()
            .zip(z)
            .map(|(p, v)| v - plane[0] - plane[1] * p[0] - plane[2] * p[1])
            .collect();
        // Every start on a scouting subset, then only the best one on the full subset:
        // each likelihood evaluation costs the cube of the points, and most evaluations
        // of a multi-start search are spent in basins that lose (campus: 187 evaluations
        // on 1000 knots took 16 s of a 93 s run).
        let scout = StationaryFitOptions {
            max_points: COARSE_SCOUT_KNOTS,
            ..Default::default()
        };
        let first = fit_stationary(knots, &r, block, &scout, par)?;
        if knots.len() <= COARSE_SCOUT_KNOTS {
            return Ok((first.hyper, first.evaluations));
        }
        // The scouting subset is the first part of this one (the same seeded shuffle).
        let refine = StationaryFitOptions {
            starts: vec![first.hyper],
            ..Default::default()
        };
        let fit = fit_stationary(knots, &r, block, &refine, par)?;
        Ok((fit.hyper, first.evaluations + fit.evaluations))
    }

    /// The plane through the knots plus the GP conditioned on their plane residuals.
    fn condition(knots: &[Xy], z: &[f64], hyper: SeHyper) -> Result<Self, ModelError> {
        Self::condition_on_plane(knots, z, hyper, knot_plane(knots, z))
    }

    fn condition_on_plane(
        knots: &[Xy],
        z: &[f64],
        hyper: SeHyper,
        plane: [f64; 3],
    ) -> Result<Self, ModelError> {
        let r: Vec<f64> = knots
            .iter()
            .zip(z)
            .map(|(p, v)| v - plane_at(&plane, *p))
            .collect();
        let factor = SolverKind::Dense.factorize(&SeCov { xy: knots, hyper }, Par::Seq)?;
        let alpha = Posterior::new(factor, &r).alpha().to_vec();
        // exp(-½ 6²) ≈ 1.5e-8 of the signal: beyond 6 length-scales a knot is ignored.
        let reach = 6.0 * hyper.length_scales[0].max(hyper.length_scales[1]);
        let cell = reach.max(1e-9);
        Ok(Self {
            index: GridIndex::new(knots, cell),
            plane,
            hyper,
            alpha,
            reach,
        })
    }

    fn at(&self, q: Xy) -> f64 {
        let pts = self.index.points();
        let mut gp = 0.0;
        self.index.for_each_within(q, self.reach, |j, _| {
            gp += self.hyper.k([q[0] - pts[j][0], q[1] - pts[j][1]]) * self.alpha[j];
        });
        plane_at(&self.plane, q) + gp
    }

    fn at_all(&self, qs: &[Xy]) -> Vec<f64> {
        qs.iter().map(|&q| self.at(q)).collect()
    }

    /// The trend at every node `(us[a], vs[b])` of a lattice (local frame), row-major by
    /// `b`. The squared-exponential kernel factorises over the axes, so the knots' sum is
    /// `Ex diag(alpha) Eyᵀ`: one exponential per knot and lattice line instead of one per
    /// knot and node. Every knot counts (no reach: beyond it each adds less than 1.5e-8
    /// of the signal variance per unit of its weight).
    fn on_lattice(&self, us: &[f64], vs: &[f64]) -> Vec<f64> {
        let pts = self.index.points();
        let [l1, l2] = self.hyper.length_scales;
        let factors = |ts: &[f64], axis: usize, l: f64, weights: Option<&[f64]>| {
            let c = -0.5 / (l * l);
            let mut e = Vec::with_capacity(ts.len() * pts.len());
            for &t in ts {
                e.extend(pts.iter().enumerate().map(|(j, p)| {
                    let w = weights.map_or(1.0, |a| a[j]);
                    w * kerrain_gp::exp::exp(c * (t - p[axis]).powi(2))
                }));
            }
            e
        };
        let n = pts.len();
        let ex = factors(us, 0, l1, Some(&self.alpha));
        let ey = factors(vs, 1, l2, None);
        let mut out = Vec::with_capacity(us.len() * vs.len());
        for (b, &v) in vs.iter().enumerate() {
            let row_y = &ey[b * n..(b + 1) * n];
            for (a, &u) in us.iter().enumerate() {
                let row_x = &ex[a * n..(a + 1) * n];
                let sum: f64 = row_x.iter().zip(row_y).map(|(x, y)| x * y).sum();
                out.push(plane_at(&self.plane, [u, v]) + self.hyper.signal_var * sum);
            }
        }
        out
    }
}

/// The least-squares plane through the knots; their mean height when fewer than 3.
fn knot_plane(knots: &[Xy], z: &[f64]) -> [f64; 3] {
    if knots.len() >= 3 {
        fit_plane(knots, z)
    } else {
        [z.iter().sum::<f64>() / z.len().max(1) as f64, 0.0, 0.0]
    }
}

fn plane_at(plane: &[f64; 3], q: Xy) -> f64 {
    plane[0] + plane[1] * q[0] + plane[2] * q[1]
}

/// The coarse trend of a whole map: one plane through all knots, and the GP on its
/// residuals conditioned on all knots at once up to [`COARSE_KNOTS`]; beyond that, on a
/// lattice of square windows, each conditioned on the knots within a margin of it and
/// blended with its neighbours by weights that ramp linearly across a band around the
/// window edges (a partition of unity). The lattice follows the knots, never a tiling,
/// so every tile of a run sees the same trend.
struct CoarseField {
    /// Absolute position of the knots' frame origin.
    origin: Xy,
    /// Lower-left corner of the lattice, window side and ramp half-width (m).
    corner: Xy,
    size: f64,
    ramp: f64,
    cols: usize,
    rows: usize,
    plane: [f64; 3],
    /// Row-major; `None` where no knot is near (the plane alone).
    windows: Vec<Option<CoarseTrend>>,
    /// Spacing of the lattice the trend is interpolated from (m), see [`CoarseField::at_all`].
    step: f64,
}

impl CoarseField {
    fn condition(
        origin: Xy,
        knots: &[Xy],
        z: &[f64],
        hyper: SeHyper,
        block: f64,
        par: Par,
    ) -> Result<Self, ModelError> {
        let plane = knot_plane(knots, z);
        let (lo, hi) = kerrain_geom::bounds(knots);
        let step = hyper.length_scales[0].min(hyper.length_scales[1]) / LATTICE_PER_LENGTH;
        if knots.len() <= COARSE_KNOTS {
            return Ok(Self {
                origin,
                corner: lo,
                size: f64::INFINITY,
                ramp: 0.0,
                cols: 1,
                rows: 1,
                plane,
                windows: vec![Some(CoarseTrend::condition_on_plane(
                    knots, z, hyper, plane,
                )?)],
                step,
            });
        }
        let size = COARSE_WINDOW_BLOCKS * block;
        let (ramp, margin) = (COARSE_RAMP_BLOCKS * block, COARSE_MARGIN_BLOCKS * block);
        let cols = (((hi[0] - lo[0]) / size).ceil() as usize).max(1);
        let rows = (((hi[1] - lo[1]) / size).ceil() as usize).max(1);
        let index = GridIndex::new(knots, size);
        let cells: Vec<(usize, usize)> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, c)))
            .collect();
        let windows = kerrain_gp::par_map(par, &cells, |&(r, c)| {
            let (x0, y0) = (lo[0] + c as f64 * size, lo[1] + r as f64 * size);
            let reach = ramp + margin;
            let centre = [x0 + 0.5 * size, y0 + 0.5 * size];
            let mut members = Vec::new();
            index.for_each_within(
                centre,
                (0.5 * size + reach) * std::f64::consts::SQRT_2,
                |j, _| {
                    let p = knots[j];
                    if p[0] >= x0 - reach
                        && p[0] <= x0 + size + reach
                        && p[1] >= y0 - reach
                        && p[1] <= y0 + size + reach
                    {
                        members.push(j);
                    }
                },
            );
            members.sort_unstable();
            if members.is_empty() {
                return Ok(None);
            }
            let (wk, wz): (Vec<Xy>, Vec<f64>) = members.iter().map(|&j| (knots[j], z[j])).unzip();
            CoarseTrend::condition_on_plane(&wk, &wz, hyper, plane).map(Some)
        })
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            origin,
            corner: lo,
            size,
            ramp,
            cols,
            rows,
            plane,
            windows,
            step,
        })
    }

    /// The trend at absolute `qs`: bilinear between its values on a lattice of spacing
    /// `step` anchored at the lattice corner (the same nodes for every tile, so tiles
    /// agree). The trend is smooth at that scale — interpolation error at most
    /// `step² / 8` times its curvature, about `sd / 512` for the SE kernel — and a tile's
    /// 10 cm cells then need one node per few dozen cells. Nodes are evaluated in chunks
    /// of [`LATTICE_CHUNK`]² ([`CoarseField::fill_chunk`]); a node's value depends on its
    /// position alone, never on which chunk or tile asked for it.
    fn at_all(&self, qs: &[Xy]) -> Vec<f64> {
        if qs.is_empty() {
            return Vec::new();
        }
        let cells: Vec<((i64, i64), (f64, f64))> = qs
            .iter()
            .map(|&q| {
                let (u, v) = (
                    (q[0] - self.origin[0] - self.corner[0]) / self.step,
                    (q[1] - self.origin[1] - self.corner[1]) / self.step,
                );
                let (i, j) = (u.floor(), v.floor());
                ((i as i64, j as i64), (u - i, v - j))
            })
            .collect();
        // Nodes and chunks as dense arrays over the queries' bounding box of nodes (a
        // tile's: one node per few dozen cells).
        let (mut i_lo, mut i_hi, mut j_lo, mut j_hi) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for &((i, j), _) in &cells {
            (i_lo, i_hi, j_lo, j_hi) = (i_lo.min(i), i_hi.max(i + 1), j_lo.min(j), j_hi.max(j + 1));
        }
        let node_cols = (i_hi - i_lo + 1) as usize;
        let node_at = |i: i64, j: i64| (j - j_lo) as usize * node_cols + (i - i_lo) as usize;
        let chunk_size = LATTICE_CHUNK as i64;
        let (ci_lo, cj_lo) = (i_lo.div_euclid(chunk_size), j_lo.div_euclid(chunk_size));
        let chunk_cols = (i_hi.div_euclid(chunk_size) - ci_lo + 1) as usize;
        let chunk_rows = (j_hi.div_euclid(chunk_size) - cj_lo + 1) as usize;
        // The bounding box of the nodes each chunk must provide.
        let mut chunks: Vec<Option<[i64; 4]>> = vec![None; chunk_cols * chunk_rows];
        for &((i, j), _) in &cells {
            for (ni, nj) in [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)] {
                let c = (nj.div_euclid(chunk_size) - cj_lo) as usize * chunk_cols
                    + (ni.div_euclid(chunk_size) - ci_lo) as usize;
                let b = chunks[c].get_or_insert([ni, ni, nj, nj]);
                *b = [b[0].min(ni), b[1].max(ni), b[2].min(nj), b[3].max(nj)];
            }
        }
        let mut nodes = vec![f64::NAN; node_cols * (j_hi - j_lo + 1) as usize];
        for bounds in chunks.iter().flatten() {
            self.fill_chunk(*bounds, &mut |i, j, value| nodes[node_at(i, j)] = value);
        }
        cells
            .iter()
            .map(|&((i, j), (tu, tv))| {
                let n = |a, b| nodes[node_at(i + a, j + b)];
                (1.0 - tv) * ((1.0 - tu) * n(0, 0) + tu * n(1, 0))
                    + tv * ((1.0 - tu) * n(0, 1) + tu * n(1, 1))
            })
            .collect()
    }

    /// The trend at lattice nodes `i0..=i1` x `j0..=j1`: each window that weighs on some of
    /// them is evaluated on those at once ([`CoarseTrend::on_lattice`]), then every node
    /// sums its windows by their ramp weights in a fixed order.
    fn fill_chunk(&self, [i0, i1, j0, j1]: [i64; 4], node: &mut dyn FnMut(i64, i64, f64)) {
        // Node positions in the knots' frame, relative to the lattice corner.
        let us: Vec<f64> = (i0..=i1).map(|i| i as f64 * self.step).collect();
        let vs: Vec<f64> = (j0..=j1).map(|j| j as f64 * self.step).collect();
        let local = |t: f64, k: usize| self.corner[k] + t;
        let wx: Vec<_> = us
            .iter()
            .map(|&u| ramp_weights(u, self.cols, self.size, self.ramp))
            .collect();
        let wy: Vec<_> = vs
            .iter()
            .map(|&v| ramp_weights(v, self.rows, self.size, self.ramp))
            .collect();
        // Each lattice column (row) of windows weighs on an interval of the box's columns
        // (rows); a window is evaluated on its own part of the box only.
        let spans = |weights: &[[(usize, f64); 2]]| {
            let mut span: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
            for (a, w) in weights.iter().enumerate() {
                for &(k, _) in w.iter().filter(|w| w.1 > 0.0) {
                    let e = span.entry(k).or_insert((a, a));
                    *e = (e.0.min(a), e.1.max(a));
                }
            }
            span
        };
        let (col_spans, row_spans) = (spans(&wx), spans(&wy));
        let (lu, lv): (Vec<f64>, Vec<f64>) = (
            us.iter().map(|&u| local(u, 0)).collect(),
            vs.iter().map(|&v| local(v, 1)).collect(),
        );
        // Window -> (first column, first row, width, values row-major).
        let mut values: HashMap<usize, (usize, usize, usize, Vec<f64>)> = HashMap::new();
        for (&r, &(b0, b1)) in &row_spans {
            for (&c, &(a0, a1)) in &col_spans {
                let (su, sv) = (&lu[a0..=a1], &lv[b0..=b1]);
                let grid = match &self.windows[r * self.cols + c] {
                    Some(trend) => trend.on_lattice(su, sv),
                    None => sv
                        .iter()
                        .flat_map(|&v| su.iter().map(move |&u| plane_at(&self.plane, [u, v])))
                        .collect(),
                };
                values.insert(r * self.cols + c, (a0, b0, a1 - a0 + 1, grid));
            }
        }
        for (b, y) in wy.iter().enumerate() {
            for (a, x) in wx.iter().enumerate() {
                let mut sum = 0.0;
                for &(r, vy) in y.iter().filter(|w| w.1 > 0.0) {
                    for &(c, vx) in x.iter().filter(|w| w.1 > 0.0) {
                        let (a0, b0, width, grid) = &values[&(r * self.cols + c)];
                        sum += vx * vy * grid[(b - b0) * width + a - a0];
                    }
                }
                node(i0 + a as i64, j0 + b as i64, sum);
            }
        }
    }

    /// The trend at absolute `q`, exactly.
    #[cfg(test)]
    fn exact_at(&self, q: Xy) -> f64 {
        let q = [q[0] - self.origin[0], q[1] - self.origin[1]];
        let wx = ramp_weights(q[0] - self.corner[0], self.cols, self.size, self.ramp);
        let wy = ramp_weights(q[1] - self.corner[1], self.rows, self.size, self.ramp);
        let mut sum = 0.0;
        for &(r, vy) in wy.iter().filter(|w| w.1 > 0.0) {
            for &(c, vx) in wx.iter().filter(|w| w.1 > 0.0) {
                sum += vx
                    * vy
                    * self.windows[r * self.cols + c]
                        .as_ref()
                        .map_or_else(|| plane_at(&self.plane, q), |w| w.at(q));
            }
        }
        sum
    }
}

/// The windows (index, weight) covering coordinate `t` (from the lattice corner) along
/// one axis of `n` windows of side `size`: weight 1 inside a window, ramping linearly
/// from 1 to ½ over the `ramp` before each inner edge, so the weights always sum to 1.
fn ramp_weights(t: f64, n: usize, size: f64, ramp: f64) -> [(usize, f64); 2] {
    if n == 1 {
        return [(0, 1.0), (0, 0.0)];
    }
    let k = ((t / size).floor().max(0.0) as usize).min(n - 1);
    let f = t - k as f64 * size;
    if f < ramp && k > 0 {
        let w = 0.5 + 0.5 * f / ramp;
        [(k, w), (k - 1, 1.0 - w)]
    } else if f > size - ramp && k + 1 < n {
        let w = 0.5 + 0.5 * (size - f) / ramp;
        [(k, w), (k + 1, 1.0 - w)]
    } else {
        [(k, 1.0), (k, 0.0)]
    }
}

/// Blend weights and predictive variance as functions of the distance to the data,
/// piecewise linear between the fitted bins and constant beyond them.
struct GapBlend {
    /// Median distance of each fitted bin's points (m), increasing.
    distance: Vec<f64>,
    /// Weight of the coarse trend and of the bent TIN (at most one non-zero per bin).
    weight: Vec<[f64; 2]>,
    /// Variance of a new measurement at that distance (non-decreasing).
    var: Vec<f64>,
    /// Variance per squared disagreement of TIN and coarse trend.
    disagreement: Vec<f64>,
}

/// The gap blend at one query: `mean = tin + coarse (C - tin) + bent (C - TIN(C))`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct BlendAt {
    coarse: f64,
    bent: f64,
    /// Variance of a new measurement.
    var: f64,
}

/// One removed point of an artificial gap: its distance to the kept points, the errors of
/// TIN, of the coarse trend and of the bent TIN there, and its group — which round of which
/// window, and which shape (random, disc or strip) removed it.
#[derive(Clone, Copy)]
struct GapError {
    distance: f64,
    tin: f64,
    coarse: f64,
    bent: f64,
    group: usize,
}

/// The two trends a distance bin can blend with TIN.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Trend {
    /// The coarse trend.
    Coarse,
    /// `TIN(ŷ) + coarse - TIN(coarse at the data)`.
    Bent,
}

impl Trend {
    fn error(self, g: &GapError) -> f64 {
        match self {
            Trend::Coarse => g.coarse,
            Trend::Bent => g.bent,
        }
    }
}

/// Artificial-gap errors by distance bin.
struct GapBins {
    bins: Vec<Vec<GapError>>,
    /// Rounds collected so far (each with its own group ids).
    rounds: usize,
}

impl GapBins {
    /// Adds `other`'s errors after this one's, its groups renumbered after this one's.
    fn append(&mut self, other: GapBins) {
        let offset = 3 * self.rounds;
        for (mine, theirs) in self.bins.iter_mut().zip(other.bins) {
            mine.extend(theirs.into_iter().map(|g| GapError {
                group: g.group + offset,
                ..g
            }));
        }
        self.rounds += other.rounds;
    }

    fn new() -> Self {
        Self {
            bins: vec![Vec::new(); BIN_EDGES.len() - 1],
            rounds: 0,
        }
    }

    /// Cuts the artificial gaps into `train` and records the errors of TIN through the
    /// remaining `denoised` heights and of the coarse trend re-conditioned on the
    /// remaining knots (hyperparameters `hyper`).
    fn collect(
        &mut self,
        train: &TrainingSet,
        denoised: &[f64],
        block: f64,
        hyper: &SeHyper,
    ) -> Result<(), ModelError> {
        let xy = train.index.points();
        let n = xy.len();
        let s = train.spacing;
        // The largest gap follows this set's own size (a window's, not the map's).
        let (lo, hi) = kerrain_geom::bounds(xy);
        let extent = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
        let (r0, r1) = (2.0 * s, (0.06 * extent).max(2.0 * s));
        for round in 0..GAP_ROUNDS {
            let seed = GAP_SEED + 2 * round as u64;
            // 0: kept, 1: removed at random, 2: in a disc, 3: in a strip.
            let mut removed = vec![0u8; n];
            for i in seeded_subset(n, n / 10, seed) {
                removed[i] = 1;
            }
            // `seeded_subset` is sorted (file order, often spatial order): the radii are
            // permuted so that size and position are unrelated. Every other gap is a
            // strip 4 r long and r wide at a scattered heading, the shape of a scan shadow.
            for (k, &c) in seeded_subset(n, GAP_DISCS.min(n), seed + 1)
                .iter()
                .enumerate()
            {
                let step = (7 * k + round) % GAP_DISCS;
                let radius = r0 * (r1 / r0).powf(step as f64 / (GAP_DISCS - 1) as f64);
                let heading =
                    std::f64::consts::PI * ((k as f64 * 0.618_034 + round as f64 * 0.37) % 1.0);
                let (cos, sin) = (heading.cos(), heading.sin());
                let strip = k % 2 == 1;
                let reach = if strip { 2.1 * radius } else { radius };
                let centre = xy[c];
                train.index.for_each_within(centre, reach, |j, _| {
                    let (dx, dy) = (xy[j][0] - centre[0], xy[j][1] - centre[1]);
                    let inside = !strip
                        || ((dx * cos + dy * sin).abs() <= 2.0 * radius
                            && (dy * cos - dx * sin).abs() <= 0.5 * radius);
                    if inside {
                        removed[j] = if strip { 3 } else { 2 };
                    }
                });
            }
            let kept: Vec<usize> = (0..n).filter(|&i| removed[i] == 0).collect();
            let gone: Vec<usize> = (0..n).filter(|&i| removed[i] != 0).collect();
            if kept.len() < 3 || gone.is_empty() {
                continue;
            }
            let kxy: Vec<Xy> = kept.iter().map(|&i| xy[i]).collect();
            let kz: Vec<f64> = kept.iter().map(|&i| train.z[i]).collect();
            let kdenoised: Vec<f64> = kept.iter().map(|&i| denoised[i]).collect();
            let kindex = GridIndex::new(&kxy, s);
            let qxy: Vec<Xy> = gone.iter().map(|&i| xy[i]).collect();
            let tin = Tin::new(&kindex, &kdenoised).predict(&qxy);
            let (knots, knot_z) = block_knots(&kxy, &kz, block);
            let trend = CoarseTrend::condition(&knots, &knot_z, *hyper)?;
            let coarse = trend.at_all(&qxy);
            let linear_coarse = Tin::new(&kindex, &trend.at_all(&kxy)).predict(&qxy);
            for (k, &i) in gone.iter().enumerate() {
                let d = kindex.nearest(xy[i]).map_or(0.0, |(_, d)| d);
                let b = (BIN_EDGES.partition_point(|&e| e <= d / s) - 1).min(BIN_EDGES.len() - 2);
                self.bins[b].push(GapError {
                    distance: d,
                    tin: tin[k] - train.z[i],
                    coarse: coarse[k] - train.z[i],
                    bent: tin[k] + coarse[k] - linear_coarse[k] - train.z[i],
                    group: 3 * self.rounds + removed[i] as usize - 1,
                });
            }
            self.rounds += 1;
        }
        Ok(())
    }
}

/// One gap group's blend of TIN with a trend at weight `w`: its squared error relative to
/// TIN's is `1 - 2 w a + w² b` (`a`, `b` from the group's sums).
#[derive(Clone, Copy)]
struct RelativeError {
    a: f64,
    b: f64,
}

impl RelativeError {
    fn at(self, w: f64) -> f64 {
        1.0 - 2.0 * w * self.a + w * w * self.b
    }
}

/// The relative error of blending TIN with `trend`, per gap group (round x shape) with at
/// least `MIN_BIN_POINTS` points in `bin`; the whole bin as one group when none is that
/// large.
fn relative_errors(bin: &[GapError], trend: Trend) -> Vec<RelativeError> {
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

/// `trend`'s weight in one distance bin (in `[0, MAX_WEIGHT]`) and the blend's error
/// relative to TIN's there: the weight minimises the geometric mean over gap groups of the
/// blend's squared error relative to TIN's — the statistic issue 4 scores across data sets —
/// so each group counts the same whatever the size of its errors, and a weight that halves
/// one group's error while doubling another's gains nothing. Pooled least squares is ruled
/// by the one group with the largest errors (jacksboro: 1.40 times TIN's MSE on the test),
/// and the median of the groups' own optima ignores what a weight costs where it is wrong
/// (jacksboro, 6-12 spacings: optima from -0.37 to 3.2, median 0.36, a third worse than
/// TIN on the test gaps there).
fn balanced_weight(bin: &[GapError], trend: Trend) -> (f64, f64) {
    let groups = relative_errors(bin, trend);
    let error = |w: f64| {
        let logs: f64 = groups.iter().map(|g| g.at(w).max(1e-12).ln()).sum();
        (logs / groups.len() as f64).exp()
    };
    (0..=WEIGHT_STEPS)
        .map(|k| MAX_WEIGHT * k as f64 / WEIGHT_STEPS as f64)
        .map(|w| (w, error(w)))
        .fold(
            (0.0, f64::INFINITY),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

impl GapBlend {
    fn fit(bins: &GapBins) -> Self {
        let mut out = Self::empty();
        for bin in bins.bins.iter().filter(|b| b.len() >= MIN_BIN_POINTS) {
            // The trend that brings the blend's error furthest below TIN's (the coarse
            // trend on a tie: nothing to bend).
            let [coarse, bent] = [Trend::Coarse, Trend::Bent].map(|t| {
                let (w, error) = balanced_weight(bin, t);
                (error, w, t)
            });
            let (_, w, trend) = if bent.0 < coarse.0 { bent } else { coarse };
            // e² ≈ a + b δ² by least squares, δ = TIN - coarse: where the data and the
            // coarse trend disagree, the blend is less sure.
            let m = bin.len() as f64;
            let pairs: Vec<(f64, f64)> = bin
                .iter()
                .map(|g| {
                    let e = (1.0 - w) * g.tin + w * trend.error(g);
                    (e * e, (g.tin - g.coarse).powi(2))
                })
                .collect();
            let (me, md) = (
                pairs.iter().map(|p| p.0).sum::<f64>() / m,
                pairs.iter().map(|p| p.1).sum::<f64>() / m,
            );
            let cov = pairs.iter().map(|p| (p.0 - me) * (p.1 - md)).sum::<f64>() / m;
            let vd = pairs.iter().map(|p| (p.1 - md).powi(2)).sum::<f64>() / m;
            let mut b = if vd > 0.0 { (cov / vd).max(0.0) } else { 0.0 };
            let mut a = me - b * md;
            if a < 0.0 {
                a = 0.0;
                let d4 = pairs.iter().map(|p| p.1 * p.1).sum::<f64>();
                b = if d4 > 0.0 {
                    pairs.iter().map(|p| p.0 * p.1).sum::<f64>() / d4
                } else {
                    0.0
                };
            }
            // Least squares matches the mean squared error, but gap errors are a mixture
            // of small and large ones, and at the right mean 2-sigma intervals covered only
            // 0.88 of autzen's test gaps: `a` and `b` are scaled so that 2 standard
            // deviations cover `COVERED` of this bin's gap errors.
            let mut spread: Vec<f64> = pairs
                .iter()
                .filter(|p| a + b * p.1 > 0.0)
                .map(|p| p.0 / (a + b * p.1))
                .collect();
            if !spread.is_empty() {
                spread.sort_by(f64::total_cmp);
                let q = spread[((COVERED * spread.len() as f64) as usize).min(spread.len() - 1)];
                a *= q / 4.0;
                b *= q / 4.0;
            }
            let mut ds: Vec<f64> = bin.iter().map(|g| g.distance).collect();
            ds.sort_by(f64::total_cmp);
            out.distance.push(ds[ds.len() / 2]);
            out.weight.push(match trend {
                Trend::Coarse => [w, 0.0],
                Trend::Bent => [0.0, w],
            });
            out.var.push(a);
            out.disagreement.push(b);
        }
        out
    }

    /// Only the anchor at the data: a training point is predicted by its denoised
    /// height (weight 0) with the residual GP's variance (gap variance 0).
    fn empty() -> Self {
        Self {
            distance: vec![0.0],
            weight: vec![[0.0; 2]],
            var: vec![0.0],
            disagreement: vec![0.0],
        }
    }

    /// Whether any bin blends with the bent TIN (which needs the coarse trend at the data).
    fn bends(&self) -> bool {
        self.weight.iter().any(|w| w[1] > 0.0)
    }

    /// Blend weights and variance of a new measurement at distance `d` from the data,
    /// where TIN and the coarse trend differ by `delta`. `at_data` is the variance at a
    /// training point (the fine GP's, with noise): the GP's variance is used at the data
    /// and the measured gap errors from the first fitted distance on, linearly in between;
    /// beyond the largest artificial gap the last segment's growth continues.
    fn at(&self, d: f64, delta: f64, at_data: f64) -> BlendAt {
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
                self.var[k] + self.disagreement[k] * delta * delta
            }
        };
        let k = self.distance.partition_point(|&x| x <= d);
        if k == n {
            let slope =
                (self.var[n - 1] - self.var[n - 2]) / (self.distance[n - 1] - self.distance[n - 2]);
            let extra = if n > 2 { slope.max(0.0) } else { 0.0 } * (d - self.distance[n - 1]);
            return blend(self.weight[n - 1], var(n - 1) + extra);
        }
        let t = (d - self.distance[k - 1]) / (self.distance[k] - self.distance[k - 1]);
        let (w0, w1) = (self.weight[k - 1], self.weight[k]);
        blend(
            [0, 1].map(|j| w0[j] + t * (w1[j] - w0[j])),
            var(k - 1) + t * (var(k) - var(k - 1)),
        )
    }

    fn describe(&self, spacing: f64) -> String {
        let parts: Vec<String> = (1..self.distance.len())
            .map(|i| {
                let [coarse, bent] = self.weight[i];
                let w = if bent > 0.0 {
                    format!("w {bent:.2} bent")
                } else {
                    format!("w {coarse:.2}")
                };
                format!(
                    "d {:.1} s: {w}, var {:.3} + {:.2} delta²",
                    self.distance[i] / spacing,
                    self.var[i],
                    self.disagreement[i]
                )
            })
            .collect();
        format!("gap blend [{}]", parts.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{predict, Method};

    /// A smooth curved surface sampled on a jittered 1 m grid, minus a disc of radius 7 m.
    fn curved_with_gap() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let height = |x: f64, y: f64| 3.0 * (x / 9.0).sin() * (y / 11.0).cos() + 0.05 * x;
        let (mut train, mut gap) = (Vec::new(), Vec::new());
        for i in 0..40 {
            for j in 0..40 {
                let k = (i * 40 + j) as f64;
                let x = i as f64 + 0.3 * (k * 1.7).sin();
                let y = j as f64 + 0.3 * (k * 2.3).cos();
                let p = [x + 500_000.0, y + 4_000_000.0, height(x, y)];
                if (x - 20.0).hypot(y - 18.0) < 7.0 {
                    gap.push(p);
                } else {
                    train.push(p);
                }
            }
        }
        (train, gap)
    }

    #[test]
    fn beats_linear_interpolation_inside_a_gap_with_honest_variances() {
        let (train, gap) = curved_with_gap();
        let set = TrainingSet::new(&train).unwrap();
        let queries: Vec<Xy> = gap.iter().map(|p| [p[0], p[1]]).collect();
        let cfg = ModelConfig::default();
        let mse = |mean: &[f64]| {
            mean.iter()
                .zip(&gap)
                .map(|(m, p)| (m - p[2]).powi(2))
                .sum::<f64>()
                / gap.len() as f64
        };
        let tin = predict(&set, None, &queries, Method::Tin, &cfg).unwrap();
        let ours = predict(&set, None, &queries, Method::Adaptive, &cfg).unwrap();
        let (mse_tin, mse_ours) = (mse(&tin.mean), mse(&ours.mean));
        assert!(
            mse_ours < 0.8 * mse_tin,
            "adaptive {mse_ours:.4} vs TIN {mse_tin:.4} in the gap"
        );
        // Noise-free truth: the latent variance alone must cover most of the errors. (It
        // need not grow towards the middle here: on this smooth surface the coarse trend is
        // best in the middle, and TIN and trend disagree most near the edge.)
        let var = ours.var.unwrap();
        let covered = gap
            .iter()
            .zip(&ours.mean)
            .zip(&var)
            .filter(|((p, m), v)| (*m - p[2]).abs() <= 2.0 * v.sqrt())
            .count() as f64
            / gap.len() as f64;
        assert!(covered >= 0.8, "2-sigma coverage in the gap {covered:.3}");
    }

    /// The gap blend's variance at the data, `sigma_n² (1 - sigma_n² Z_ii)` from the sparse
    /// factor's selected inverse, is the fine GP's exact predictive variance at its
    /// training points (`k - kᵀ (K + sigma_n² I)⁻¹ k` by solves with the same factor).
    #[test]
    fn variances_at_the_data_are_the_exact_posterior_ones() {
        let (train, _) = curved_with_gap();
        let set = TrainingSet::new(&train).unwrap();
        let mut cfg = ModelConfig::default();
        cfg.solver.variance = crate::config::VarianceMode::Exact;
        let stationary = crate::learn_stationary(&set, &cfg, Par::Seq).unwrap();
        let fit = || FittedGp::fit_fine(&set, &stationary, &cfg, &Silent).unwrap();
        let at_data = fit().variance_at_data();
        let queries: Vec<Xy> = train.iter().map(|p| [p[0], p[1]]).collect();
        let exact = fit().predict(&queries, Wanted::Variance).var.unwrap();
        let noise = stationary.hyper.noise_var;
        // The solves cancel sigma_f² (3.6e6 times the noise here) down to the variance: 6e-9
        // of the noise apart.
        for (i, (a, e)) in at_data.iter().zip(&exact).enumerate() {
            assert!((a - e).abs() < 1e-6 * noise, "point {i}: {a:e} vs {e:e}");
        }
        assert!(at_data.iter().all(|v| *v > 0.0 && *v < noise));
    }

    #[test]
    fn gap_blend_starts_at_the_data_and_keeps_growing_past_the_last_bin() {
        let blend = GapBlend {
            distance: vec![0.0, 1.0, 3.0],
            weight: vec![[0.0; 2], [0.2, 0.0], [0.0, 0.5]],
            var: vec![0.0, 0.1, 0.3],
            disagreement: vec![0.0, 0.0, 1.0],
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
        assert!(blend.bends());
        assert_eq!(GapBlend::empty().at(3.0, 1.0, 0.2), at(0.0, 0.0, 0.2));
        assert!(!GapBlend::empty().bends());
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
        let (w, error) = balanced_weight(&bin, Trend::Coarse);
        assert!(w < 0.05, "{w}");
        assert!((error - 1.0).abs() < 0.05, "{error}");
        // The bent TIN equal to TIN changes nothing.
        assert_eq!(balanced_weight(&bin, Trend::Bent), (0.0, 1.0));
        // Too few points per group: the pooled optimum (ruled by group 3), capped.
        let few: Vec<GapError> = bin.iter().step_by(4).copied().collect();
        assert_eq!(balanced_weight(&few, Trend::Coarse).0, MAX_WEIGHT);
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
        let (w, error) = balanced_weight(&bin, Trend::Coarse);
        assert_eq!(w, MAX_WEIGHT);
        assert!((error - 0.25f64.powf(0.25)).abs() < 1e-12, "{error}");
    }

    #[test]
    fn ramp_weights_are_a_partition_of_unity() {
        for i in 0..400 {
            let t = -5.0 + 0.1 * i as f64;
            let w = ramp_weights(t, 3, 10.0, 2.0);
            assert!((w[0].1 + w[1].1 - 1.0).abs() < 1e-12, "t {t}: {w:?}");
            assert!(w.iter().all(|&(k, v)| k < 3 && (0.0..=1.0).contains(&v)));
        }
        // Continuous across an edge: just left and just right of t = 10 both give ½ / ½.
        let (l, r) = (
            ramp_weights(10.0 - 1e-9, 3, 10.0, 2.0),
            ramp_weights(10.0 + 1e-9, 3, 10.0, 2.0),
        );
        assert!((l[0].1 - 0.5).abs() < 1e-6 && (r[0].1 - 0.5).abs() < 1e-6);
    }

    /// Knots on the integer grid `side x side` with heights `height(x, y)`.
    fn knot_grid(side: usize, height: impl Fn(f64, f64) -> f64) -> (Vec<Xy>, Vec<f64>) {
        (0..side * side)
            .map(|k| {
                let (x, y) = ((k / side) as f64, (k % side) as f64);
                ([x, y], height(x, y))
            })
            .unzip()
    }

    #[test]
    fn a_windowed_coarse_trend_follows_the_single_one() {
        // 3,136 knots (over COARSE_KNOTS) on a smooth surface: the windowed field must stay
        // close to the field conditioned on all knots at once.
        let (knots, z) = knot_grid(56, |x, y| {
            2.0 * (x / 15.0).sin() + (y / 11.0).cos() + 0.01 * x
        });
        let hyper = SeHyper {
            signal_var: 1.0,
            length_scales: [6.0, 6.0],
            noise_var: 1e-4,
        };
        let windowed =
            CoarseField::condition([0.0, 0.0], &knots, &z, hyper, 1.0, Par::Seq).unwrap();
        assert!(windowed.windows.len() > 1);
        let single = CoarseTrend::condition(&knots, &z, hyper).unwrap();
        let worst = (0..200)
            .map(|k| [3.0 + 0.25 * k as f64, 5.0 + 0.23 * k as f64])
            .map(|q| (windowed.exact_at(q) - single.at(q)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.002, "windowed vs single: {worst}");
        // At the lattice nodes, across window edges and chunks, the separable evaluation
        // is the exact sum (up to the knots beyond 6 length-scales that `exact_at`
        // leaves out); a subset of the queries gets the same bits.
        let nodes: Vec<Xy> = (0..400)
            .map(|k| {
                let (i, j) = ((k % 20) * 7 + 3, (k / 20) * 7 + 1);
                let at = |t: usize, c: usize| windowed.corner[c] + t as f64 * windowed.step;
                [at(i, 0), at(j, 1)]
            })
            .collect();
        let lattice = windowed.at_all(&nodes);
        let worst = nodes
            .iter()
            .zip(&lattice)
            .map(|(&q, v)| (v - windowed.exact_at(q)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "lattice vs exact at the nodes: {worst:e}");
        assert_eq!(windowed.at_all(&nodes[150..170]), lattice[150..170]);
    }

    #[test]
    fn the_interpolated_trend_is_close_and_does_not_depend_on_the_query_set() {
        let (knots, z) = knot_grid(30, |x, y| 2.0 * (x / 5.0).sin() + (y / 4.0).cos());
        let hyper = SeHyper {
            signal_var: 1.0,
            length_scales: [3.0, 3.0],
            noise_var: 1e-4,
        };
        let field = CoarseField::condition([10.0, 20.0], &knots, &z, hyper, 1.0, Par::Seq).unwrap();
        let qs: Vec<Xy> = (0..500)
            .map(|k| [12.0 + 0.051 * k as f64, 21.0 + 0.047 * k as f64])
            .collect();
        let all = field.at_all(&qs);
        let worst = qs
            .iter()
            .zip(&all)
            .map(|(&q, v)| (v - field.exact_at(q)).abs())
            .fold(0.0, f64::max);
        assert!(
            worst > 0.0 && worst < 1.0 / 512.0,
            "interpolation error {worst}"
        );
        // A tile asks for a subset: the same values, bit for bit.
        assert_eq!(field.at_all(&qs[100..140]), all[100..140]);
    }

    #[test]
    fn knots_are_block_medians() {
        let xy = [[0.1, 0.1], [0.2, 0.3], [0.3, 0.2], [1.5, 0.5]];
        let z = [1.0, 5.0, 2.0, 7.0];
        let (k, kz) = block_knots(&xy, &z, 1.0);
        assert_eq!(kz, vec![2.0, 7.0]);
        assert!((k[0][0] - 0.2).abs() < 1e-12 && (k[1][0] - 1.5).abs() < 1e-12);
        let plane = fit_plane(
            &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            &[1.0, 3.0, 0.0, 2.0],
        );
        assert!(
            (plane[0] - 1.0).abs() < 1e-12
                && (plane[1] - 2.0).abs() < 1e-12
                && (plane[2] + 1.0).abs() < 1e-12
        );
    }
}
