//! The two-scale model (`--method adaptive`, [`crate::Method::TwoScale`]): a coarse GP
//! that carries the terrain across gaps and slopes, the paper's adaptive GP near the data,
//! and a blend of the two whose weights and variances are fitted on artificial gaps cut
//! into the training set. The parts, one module each:
//!
//! 1. [`knots`]: one knot per block of `two_scale.block` spacings, at the block's mean
//!    position and median height (robust to a few outliers per block).
//! 2. [`coarse`]: a least-squares plane through the knots and a stationary GP on their
//!    plane residuals, conditioned per window on large maps and read off a lattice.
//! 3. The fine model, `two_scale.fine` (Bounded Linear) on the heights: its posterior mean
//!    at the training points is the denoised terrain `ŷ` (crate root, `FittedGp`).
//! 4. [`blend`]: `mean = (1 - w(d)) · TIN(ŷ) + w(d) · trend`, `d` the distance to the data
//!    and `trend`, per distance bin, the coarse trend or TIN(ŷ) bent by it,
//!    `TIN(ŷ) + coarse - TIN(coarse at the data)`; weight and trend per bin, and the
//!    variance of a new measurement per bin and disagreement `δ = TIN - coarse`, fitted on
//!    the errors that [`gaps`] measures where it removed points (random ones, discs,
//!    strips like scan shadows). At the data the variance starts from the fine GP's.
//! 5. Gaps wider than a tile sees: a tile joins the map's points thinned to one per spacing
//!    from beyond its buffer, and deep in the gap TIN through those alone takes over, so
//!    every cell of the footprint gets a value and neighbouring tiles agree ([`predict`];
//!    [`vertices`] picks those points, [`thinned`] looks them up by box).
//!
//! What is learned here is learned once per map ([`learn`]) and shared by its tiles; the
//! tuning constants are in [`params`]. Everything is seeded.

mod blend;
mod coarse;
mod field;
mod gaps;
mod knots;
mod learning;
mod params;
mod table;
mod thinned;
mod vertices;

pub use thinned::ThinnedPoints;
use vertices::{Reach, Vertices};

use std::sync::{Arc, OnceLock};

use faer::Par;
use kerrain_geom::{GridIndex, Xy};
use kerrain_interp::Tin;

use blend::GapBlend;
use field::CoarseField;
pub(crate) use knots::KnotColumns;
pub(crate) use learning::{learn, learn_from_map, learn_from_points, survey, TrendTable};
pub(crate) use params::CALIBRATION_POINTS;
use params::*;
pub use table::{DetachedTable, KeepTable, TrendNodes};

use crate::{
    FittedGp, ModelConfig, ModelError, ModelOutput, Progress, TrainingSet, TwoScaleParts, Wanted,
};

/// Thinned points detached from a fit ([`crate::GlobalFit::learn_detaching_thinned`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Detached {
    pub count: u64,
    pub hash: u64,
}

/// What the default model learns once from the whole map: the coarse trend and the gap
/// blend. Tiles share it, so they differ only in the fine GP on their own points.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct TwoScaleFit {
    coarse: CoarseField,
    blend: GapBlend,
    /// The map's points thinned to one per block of [`GAP_POINT_BLOCK`] spacings (absolute
    /// `x, y` and median height): the data a tile reaches across a gap wider than its own
    /// buffer. Empty when detached ([`crate::GlobalFit::learn_detaching_thinned`]).
    gap_points: Vec<[f64; 3]>,
    /// `gap_points` indexed by position, built on first use (not saved: it follows from them).
    #[serde(skip)]
    gap_index: OnceLock<GridIndex>,
    /// Where the thinned points went when detached: how many and the hash their keeper
    /// gave them (saved, so that the model's hash covers them).
    detached: Option<Detached>,
    /// The detached thinned points, attached back for predicting
    /// ([`TwoScaleFit::attach_thinned`]).
    #[serde(skip)]
    attached: Option<Arc<dyn ThinnedPoints>>,
    /// The map's points cover less area than a strip one spacing wide along its extent
    /// (collinear, or nearly): artificial gaps then measure errors only along the data, and
    /// the variance also grows as if uncalibrated away from it.
    thin: bool,
}

/// The default model at `queries` (absolute): the fine GP `fine` (fitted on `train`)
/// blended with the map's coarse trend by `fit`'s gap blend.
///
/// When `train` is a part of the map (a tile), a query farther than the support radius
/// from every point of the part lies in a gap wider than the part can see: the part's
/// points are then joined by the map's thinned points outside the part's bounding box
/// ([`TwoScaleFit::gap_points`]), so that TIN spans the gap from its far side, and the
/// distance to the data there is measured to those points too (block means: off by at most
/// a block's diagonal, in gaps wider than the support radius). From one to two support
/// radii into such a gap, TIN through the thinned points alone takes over: every tile that
/// reaches the gap then interpolates between the same vertices.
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
    let reach = cfg.support_radius(crate::Method::TwoScale, train.spacing);
    // The nearest training point; on a part, only within the reach: a query with none is
    // deep in a gap (its nearest vertex is looked up among all of them below).
    let nearest: Vec<(usize, f64)> = local
        .iter()
        .map(|&q| {
            let found = if train.part {
                train.index.nearest_within(q, reach)
            } else {
                train.index.nearest(q)
            };
            found.unwrap_or((usize::MAX, f64::INFINITY))
        })
        .collect();
    // The gap blend starts at the data from the fine GP's variance at the training points
    // (exact, one selected inversion), carried between them by TIN, and grows with the
    // distance to the calibrated gap errors; the fine GP's mean is never needed (TIN
    // carries the detail). Without the gap variance the fine GP's own variance at every
    // query.
    let at_data = fine.variance_at_data();
    let (mut out, gp_var) = if cfg.two_scale.gap_variance {
        (fine.diagnostics(), None)
    } else {
        let mut out = fine.predict(queries, Wanted::Variance);
        let var = out.var.take().expect("GP methods have variances");
        (out, Some(var))
    };
    let points: Vec<[f64; 3]> = (0..train.len())
        .map(|i| {
            let [x, y, _] = train.point(i);
            [x, y, denoised[i]]
        })
        .collect();
    // The latent variance at a training point: the fine GP's, but at most the noise the
    // blend uses. Where the learned noise is far above the errors the artificial gaps
    // measure (trees and walls in the learning sample), the GP's own variance at the data
    // is as inflated as its noise.
    let data_cap = fit.effective_noise(noise_var);
    let at_data: Vec<f64> = at_data.iter().map(|&v| v.min(data_cap)).collect();
    let deep_queries: Vec<Xy> = queries
        .iter()
        .zip(&nearest)
        .filter(|(_, &(j, _))| train.part && j == usize::MAX)
        .map(|(q, _)| *q)
        .collect();
    let vertices = Vertices::of(
        fit,
        &points,
        &at_data,
        &deep_queries,
        if train.part {
            Reach::Part(reach)
        } else {
            Reach::Own
        },
        Some((train.origin, train.spacing)),
    )?;
    let mut blended = fit.blend_at(&vertices, queries, &nearest, noise_var, train.extent)?;
    if let Some(var) = gp_var {
        blended.var = var;
    }
    out.mean = blended.mean;
    out.var = Some(blended.var);
    out.parts = Some(blended.parts);
    if cfg.two_scale.gap_variance {
        out.noise_var = Some(fit.effective_noise(noise_var));
    }
    Ok(out)
}

/// The default model where a part of the map has too few points for a fine GP of its own
/// (fewer than 3, or all at one spot): the map's thinned points and the part's own points carry the
/// blend, each point with the first distance bin's variance.
pub(crate) fn predict_without_fine(
    fit: &TwoScaleFit,
    points: &[[f64; 3]],
    queries: &[Xy],
    noise_var: f64,
    extent: f64,
    reach: f64,
) -> Result<ModelOutput, ModelError> {
    let at_data = vec![
        fit.blend
            .near_data_var()
            .map_or(noise_var, |v| (v - noise_var).max(0.0));
        points.len()
    ];
    let vertices = Vertices::of(fit, points, &at_data, queries, Reach::Part(reach), None)?;
    let nearest = vec![(usize::MAX, f64::INFINITY); queries.len()];
    let blended = fit.blend_at(&vertices, queries, &nearest, noise_var, extent)?;
    Ok(ModelOutput {
        mean: blended.mean,
        var: Some(blended.var),
        noise_var: Some(fit.effective_noise(noise_var)),
        gp: None,
        parts: Some(blended.parts),
    })
}

/// TIN at queries, TIN through the coarse trend at the vertices (where the blend bends) and
/// TIN's latent variance ([`TwoScaleFit::tin_and_linear`]).
struct TinAt {
    tin: Vec<f64>,
    linear: Option<Vec<f64>>,
    var: Vec<f64>,
}

/// The blend's output at a set of queries.
struct Blended {
    mean: Vec<f64>,
    var: Vec<f64>,
    parts: TwoScaleParts,
}

impl TwoScaleFit {
    /// The coarse trend's lattice evaluated once over the absolute box `lo..hi` (the map's
    /// data and raster): its windows give way to a table of nodes (see
    /// [`CoarseField::tabulate`]).
    pub(crate) fn tabulate_trend(&mut self, lo: Xy, hi: Xy, par: Par) {
        self.coarse.tabulate(lo, hi, par);
    }

    pub(crate) fn detached_table(&self) -> Option<DetachedTable> {
        self.coarse.detached_table()
    }

    pub(crate) fn attach_table(&mut self, source: Arc<dyn TrendNodes>) -> Result<(), ModelError> {
        self.coarse.attach_table(source)
    }

    /// How many thinned points were detached and their hash, if they were.
    pub(crate) fn detached_thinned(&self) -> Option<Detached> {
        self.detached
    }

    /// The detached thinned points, read from `source` (which must hold as many).
    pub(crate) fn attach_thinned(
        &mut self,
        source: Arc<dyn ThinnedPoints>,
    ) -> Result<(), ModelError> {
        match self.detached {
            Some(d) if d.count == source.len() as u64 => {
                self.attached = Some(source);
                Ok(())
            }
            Some(d) => Err(ModelError::Thinned(format!(
                "{} thinned points, the model detached {}",
                source.len(),
                d.count
            ))),
            None => Err(ModelError::Thinned(
                "the model holds its thinned points itself".into(),
            )),
        }
    }

    /// The noise in the gap blend's variances of a new measurement: the learned one, but
    /// never above what the artificial gaps measured one spacing from the data where TIN
    /// and the coarse trend agree (noise and error together). A new measurement's variance
    /// is the latent one plus this.
    pub(crate) fn effective_noise(&self, noise_var: f64) -> f64 {
        noise_var.min(self.blend.near_data_var().unwrap_or(f64::INFINITY))
    }

    /// TIN over `triangulated` (built on the absolute `vertices`, with latent variances
    /// `var`) at the local `queries`: its value, TIN through the coarse trend at the
    /// vertices where the blend bends, and its latent variance
    /// ([`Tin::predict_with_variance`]), each query located once for all.
    fn tin_and_linear(
        &self,
        triangulated: &Tin,
        vertices: &[[f64; 3]],
        var: &[f64],
        queries: &[Xy],
    ) -> Result<TinAt, ModelError> {
        let coarse = if self.blend.bends() {
            let at: Vec<Xy> = vertices.iter().map(|p| [p[0], p[1]]).collect();
            Some(self.coarse.at_all(&at)?)
        } else {
            None
        };
        let (tin, linear, var) =
            triangulated.predict_with_variance(coarse.as_deref(), var, queries);
        Ok(TinAt { tin, linear, var })
    }

    /// The blend at absolute `queries` over `vertices`. `nearest`: the nearest training
    /// point and its distance per query, `(usize::MAX, inf)` where it must be looked up
    /// among all vertices (gaps). `extent`: the map's bounding-box diagonal, the length
    /// over which an uncalibrated variance grows by the heights' variance.
    fn blend_at(
        &self,
        vertices: &Vertices,
        queries: &[Xy],
        nearest: &[(usize, f64)],
        noise_var: f64,
        extent: f64,
    ) -> Result<Blended, ModelError> {
        let n = vertices.xyz.len();
        let (origin, cell) = vertices.frame.unwrap_or_else(|| {
            let (lo, hi) = kerrain_geom::bounds(&vertices.xyz);
            // About one vertex per cell of the index.
            let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
            let cell = (area / n.max(1) as f64).sqrt().max(1e-6);
            ([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])], cell)
        });
        let local = |p: &[f64]| [p[0] - origin[0], p[1] - origin[1]];
        let xy: Vec<Xy> = vertices.xyz.iter().map(|p| local(p)).collect();
        let z: Vec<f64> = vertices.xyz.iter().map(|p| p[2]).collect();
        let index = GridIndex::new(&xy, cell);
        let qs: Vec<Xy> = queries.iter().map(|q| local(q)).collect();
        let triangulated = Tin::new(&index, &z);
        let coarse_q = self.coarse.at_all(queries)?;
        // The noise in the gap blend's variances of a new measurement: the learned one, but
        // never above what the artificial gaps measured one spacing from the data where TIN
        // and the coarse trend agree (noise and error together).
        let noise = self.effective_noise(noise_var);
        // With TIN, TIN through the coarse trend at the data (for the bent TIN, if any bin
        // uses it) and TIN's latent variance through the vertices': the part's points' own,
        // the noise at the thinned points (their heights are measurements).
        let vertex_var: Vec<f64> = (0..n)
            .map(|j| vertices.at_data.get(j).copied().unwrap_or(noise))
            .collect();
        let TinAt {
            mut tin,
            linear: mut linear_coarse,
            var: tin_var,
        } = self.tin_and_linear(&triangulated, &vertices.xyz, &vertex_var, &qs)?;
        let nearest: Vec<(usize, f64)> = qs
            .iter()
            .zip(nearest)
            .map(|(&q, &found)| match found {
                (usize::MAX, _) => triangulated
                    .nearest(q)
                    .unwrap_or((usize::MAX, f64::INFINITY)),
                found => found,
            })
            .collect();
        // From one to two support radii into a gap, TIN through the thinned points alone
        // takes over.
        let reach = vertices.reach;
        let deep: Vec<(usize, f64)> = nearest
            .iter()
            .enumerate()
            .map(|(i, &(_, d))| (i, ((d - reach) / reach).clamp(0.0, 1.0)))
            .filter(|&(_, lambda)| lambda > 0.0)
            .collect();
        // Where the gap's vertices are the vertices themselves (a part with no points of its
        // own), the gap TIN is the TIN above and blending it in changes nothing.
        if !deep.is_empty()
            && vertices.gap_vertices.len() >= 3
            && vertices.gap_vertices != vertices.xyz
        {
            let gk: Vec<Xy> = vertices.gap_vertices.iter().map(|p| local(p)).collect();
            let gz: Vec<f64> = vertices.gap_vertices.iter().map(|p| p[2]).collect();
            let (lo, hi) = kerrain_geom::bounds(&gk);
            let cell = (((hi[0] - lo[0]) * (hi[1] - lo[1])) / gk.len() as f64)
                .sqrt()
                .max(1e-6);
            let gindex = GridIndex::new(&gk, cell);
            let at: Vec<Xy> = deep.iter().map(|&(i, _)| qs[i]).collect();
            let gap_tin = Tin::new(&gindex, &gz);
            // Only the gap TIN's heights are used (deep in gaps the blend's bins give the
            // variance), so any vertex variance does; the noise keeps the call the same.
            let TinAt {
                tin: far,
                linear: far_linear,
                ..
            } = self.tin_and_linear(
                &gap_tin,
                &vertices.gap_vertices,
                &vec![noise; vertices.gap_vertices.len()],
                &at,
            )?;
            for (&(i, lambda), v) in deep.iter().zip(&far) {
                tin[i] += lambda * (v - tin[i]);
            }
            if let (Some(linear), Some(far)) = (&mut linear_coarse, far_linear) {
                for (&(i, lambda), v) in deep.iter().zip(&far) {
                    linear[i] += lambda * (v - linear[i]);
                }
            }
        }
        let spread = {
            let m = z.iter().sum::<f64>() / n.max(1) as f64;
            z.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n.max(1) as f64
        };
        let mut mean = Vec::with_capacity(qs.len());
        let mut var = Vec::with_capacity(qs.len());
        let mut weight = Vec::with_capacity(qs.len());
        let mut distance = Vec::with_capacity(qs.len());
        for (i, &(_, d)) in nearest.iter().enumerate() {
            // TIN's latent variance through the vertices' (none outside the hull of an
            // empty part).
            let data_var = if tin_var[i].is_finite() {
                tin_var[i]
            } else {
                0.0
            };
            let blend = self.blend.at(d, tin[i] - coarse_q[i], data_var + noise);
            weight.push(blend.coarse + blend.bent);
            let mut m = tin[i] + blend.coarse * (coarse_q[i] - tin[i]);
            if let Some(linear) = &linear_coarse {
                m += blend.bent * (coarse_q[i] - linear[i]);
            }
            mean.push(m);
            // Too few points (or too thin a footprint) to calibrate on artificial gaps: the
            // heights' own variance, reached at the map's extent, linearly in the distance.
            let uncalibrated = if self.blend.is_fitted() && !self.thin {
                0.0
            } else {
                spread.max(noise_var) * d / extent.max(f64::MIN_POSITIVE)
            };
            // Never below TIN's latent variance through the data's (above), nor zero.
            let floor = data_var.max(MIN_LATENT_VARIANCE * noise_var.max(spread));
            var.push((blend.var - noise + uncalibrated).max(floor));
            distance.push(d);
        }
        Ok(Blended {
            mean,
            var,
            parts: TwoScaleParts {
                coarse: coarse_q,
                tin,
                weight,
                distance,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{predict, Method, Silent};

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
        let ours = predict(&set, None, &queries, Method::TwoScale, &cfg).unwrap();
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

    /// Thinned points by brute force: every query scans them all.
    struct Scan(Vec<[f64; 3]>);

    impl ThinnedPoints for Scan {
        fn len(&self) -> usize {
            self.0.len()
        }

        fn in_box(&self, lo: Xy, hi: Xy) -> Result<Vec<[f64; 3]>, ModelError> {
            Ok(self
                .0
                .iter()
                .filter(|p| p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1])
                .copied()
                .collect())
        }

        fn count_in_box(&self, lo: Xy, hi: Xy) -> Result<usize, ModelError> {
            Ok(self.in_box(lo, hi)?.len())
        }
    }

    /// A part of the map predicts the same bits with the thinned points held in the fit as
    /// with them detached and read back through another source; detached and not attached
    /// back, or attached from a source of another size, it is refused.
    #[test]
    fn detached_thinned_points_read_back_predict_the_same_bits() {
        let (train, gap) = curved_with_gap();
        let set = TrainingSet::new(&train).unwrap();
        let cfg = ModelConfig::default();
        let held =
            crate::GlobalFit::learn(&set, Method::TwoScale, &cfg, &Silent, Par::Seq).unwrap();
        let mut keep = crate::survey::tests::Collect(Vec::new());
        let mut detached = crate::GlobalFit::learn_detaching_thinned(
            TrainingSet::new(&train).unwrap(),
            Method::TwoScale,
            &cfg,
            &Silent,
            Par::Seq,
            &mut keep,
        )
        .unwrap();
        let kept = keep.0;
        assert_eq!(
            detached.detached_thinned(),
            Some(Detached {
                count: kept.len() as u64,
                hash: 7
            })
        );
        // A tile: the points west of the gap's centre; queries across the gap and beyond.
        let part: Vec<[f64; 3]> = train.iter().filter(|p| p[0] < 500_016.0).copied().collect();
        let queries: Vec<Xy> = gap
            .iter()
            .map(|p| [p[0], p[1]])
            .chain((0..30).map(|k| [500_000.0 + k as f64 * 1.3, 4_000_035.5]))
            .collect();
        let part_set = held.part(&part).unwrap();
        let ours = |fit: &crate::GlobalFit| {
            predict(&part_set, Some(fit), &queries, Method::TwoScale, &cfg)
        };
        assert!(matches!(ours(&detached), Err(ModelError::Thinned(_))));
        let wrong = Scan(kept[1..].to_vec());
        assert!(detached.attach_thinned(Arc::new(wrong)).is_err());
        let raised: Vec<[f64; 3]> = kept.iter().map(|p| [p[0], p[1], p[2] + 1.0]).collect();
        detached.attach_thinned(Arc::new(Scan(kept))).unwrap();
        let (a, b) = (ours(&held).unwrap(), ours(&detached).unwrap());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.mean), bits(&b.mean));
        assert_eq!(bits(a.var.as_ref().unwrap()), bits(b.var.as_ref().unwrap()));
        // The part reads its source: other heights there, another map.
        detached.attach_thinned(Arc::new(Scan(raised))).unwrap();
        assert_ne!(bits(&ours(&detached).unwrap().mean), bits(&a.mean));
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
        // `variance_at_data` is in the set's own (canonical) order.
        let queries: Vec<Xy> = (0..set.len())
            .map(|i| {
                let p = set.point(i);
                [p[0], p[1]]
            })
            .collect();
        let exact = fit().predict(&queries, Wanted::Variance).var.unwrap();
        let noise = stationary.hyper.noise_var;
        // The solves cancel sigma_f² (3.6e6 times the noise here) down to the variance: 6e-9
        // of the noise apart.
        for (i, (a, e)) in at_data.iter().zip(&exact).enumerate() {
            assert!((a - e).abs() < 1e-6 * noise, "point {i}: {a:e} vs {e:e}");
        }
        assert!(at_data.iter().all(|v| *v > 0.0 && *v < noise));
    }

    /// Valid but awkward inputs get a finite answer whose variance grows with the distance
    /// to the data: a query 1,000 km from a 10 m square (the coarse lattice must not span
    /// the space between), and points on one line.
    #[test]
    fn far_queries_and_collinear_points_get_variances_that_grow_away_from_the_data() {
        let square: Vec<[f64; 3]> = (0..200)
            .map(|k| {
                let (x, y) = ((k % 14) as f64 * 0.7, (k / 14) as f64 * 0.7);
                [x, y, 0.1 * (k as f64 * 0.37).sin()]
            })
            .collect();
        let line: Vec<[f64; 3]> = (0..300)
            .map(|k| [10.0, k as f64 * 0.33, 0.5 * (k as f64 * 1.7).sin()])
            .collect();
        let three = vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]];
        let cfg = ModelConfig::default();
        for (points, queries) in [
            (
                &square,
                vec![[5.0, 5.0], [50.0, 5.0], [1e4, 5.0], [1e6, 5.0]],
            ),
            (
                &line,
                vec![[10.0, 50.0], [12.0, 50.0], [20.0, 50.0], [60.0, 50.0]],
            ),
            (
                &three,
                vec![[1.0, 1.0], [1.0, 5.0], [40.0, 0.0], [400.0, 0.0]],
            ),
        ] {
            let set = TrainingSet::new(points).unwrap();
            let out = predict(&set, None, &queries, Method::TwoScale, &cfg).unwrap();
            let var = out.var.unwrap();
            assert!(
                out.mean.iter().chain(&var).all(|v| v.is_finite()),
                "{var:?}"
            );
            assert!(var.windows(2).all(|w| w[0] < w[1]), "{queries:?}: {var:?}");
        }
    }
}
