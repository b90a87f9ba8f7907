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

mod blend;
mod coarse;
mod gaps;
mod knots;
mod params;

use faer::Par;
use kerrain_geom::Xy;
use kerrain_gp::stationary::StationaryFit;
use kerrain_interp::{Interpolator, Tin};

use blend::GapBlend;
use coarse::{CoarseField, CoarseTrend};
use gaps::GapBins;
use knots::block_knots;
use params::*;

use crate::{
    FittedGp, ModelConfig, ModelError, ModelOutput, Progress, Silent, TrainingSet, TwoScaleParts,
    Wanted,
};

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
}
