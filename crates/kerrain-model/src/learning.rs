//! Learning the stationary hyperparameters: on all points, or on seeded patches of the
//! data's own density, leaving out a patch whose own noise is an outlier.

use kerrain_geom::Xy;
use kerrain_gp::stationary::{
    fit_stationary, lml_from_factor, seeded_subset, StationaryFitOptions,
};
use kerrain_gp::{SeCov, SolverKind, StationaryFit};

use crate::survey::{Canonical, Neighbourhood};
use crate::{LearningSample, ModelConfig, ModelError, Par, TrainingSet};

/// Learns the stationary hyperparameters (or takes the configured fixed ones).
pub fn learn_stationary(
    train: &TrainingSet,
    cfg: &ModelConfig,
    par: Par,
) -> Result<StationaryFit, ModelError> {
    learn_stationary_on(train, train.spacing, train.mean, cfg, par)
}

/// [`learn_stationary`] from a map's canonical `points` of the given spacing and mean
/// height: what it reads of them is the learning sample.
pub(crate) fn learn_stationary_on(
    points: &dyn Canonical,
    spacing: f64,
    mean: f64,
    cfg: &ModelConfig,
    par: Par,
) -> Result<StationaryFit, ModelError> {
    let max_points = cfg.stationary.max_points;
    let defaults = StationaryFitOptions::default();
    let opts = StationaryFitOptions {
        max_points,
        seed: defaults.seed.wrapping_add(cfg.stationary.seed),
        ..defaults
    };
    let centred = |sample: &[(Xy, f64)]| -> (Vec<Xy>, Vec<f64>) {
        sample.iter().map(|&(p, z)| (p, z - mean)).unzip()
    };
    // The seeded subset `fit_stationary` learns on when handed every point.
    let subset = || points.at(&seeded_subset(points.len(), max_points, opts.seed));
    if let Some(hyper) = cfg.stationary.fixed {
        // The likelihood of the fixed hyperparameters on that subset.
        let (xy, y) = centred(&subset()?);
        let cov = SeCov { xy: &xy, hyper };
        let factor = SolverKind::Dense.factorize(&cov, Par::Seq)?;
        return Ok(StationaryFit {
            hyper,
            lml: lml_from_factor(factor.as_ref(), &y).0,
            points_used: xy.len(),
            evaluations: 1,
        });
    }
    if cfg.stationary.sample == LearningSample::Patches && points.len() > max_points {
        // Patches are learned as independent GPs (a composite likelihood): they lie far
        // apart next to the length-scales, and 4 blocks of 250 cost a sixteenth of one
        // GP on 1000 points per evaluation, for the same ratios on the real splits to the
        // third decimal (docs/MODEL.md, "Stationary GP").
        let patches: Vec<(Vec<Xy>, Vec<f64>)> = patches(
            points,
            LEARNING_PATCHES,
            max_points / LEARNING_PATCHES,
            PATCH_SEED.wrapping_add(cfg.stationary.seed),
        )?
        .iter()
        .map(|patch| {
            let sample: Vec<(Xy, f64)> = patch.iter().map(|&(_, p, z)| (p, z)).collect();
            centred(&sample)
        })
        .collect();
        // A patch whose own noise is far above the others' (a canopy's returns, a wall)
        // would set the noise of the whole map: such patches are left out.
        let noise_sd: Vec<f64> = patches
            .iter()
            .map(|(pxy, py)| {
                fit_stationary(pxy, py, spacing, &opts, par).map(|f| f.hyper.noise_var.sqrt())
            })
            .collect::<Result<_, _>>()?;
        let mut sorted = noise_sd.clone();
        sorted.sort_by(f64::total_cmp);
        let typical = sorted[(sorted.len() - 1) / 2];
        let kept: Vec<&(Vec<Xy>, Vec<f64>)> = patches
            .iter()
            .zip(&noise_sd)
            .filter(|(_, &sd)| sd <= PATCH_NOISE_RATIO * typical)
            .map(|(p, _)| p)
            .collect();
        let sxy: Vec<Xy> = kept.iter().flat_map(|p| p.0.iter().copied()).collect();
        let sy: Vec<f64> = kept.iter().flat_map(|p| p.1.iter().copied()).collect();
        let opts = StationaryFitOptions {
            blocks: kept.iter().map(|p| p.1.len()).collect(),
            ..opts
        };
        return Ok(fit_stationary(&sxy, &sy, spacing, &opts, par)?);
    }
    let (xy, y) = centred(&subset()?);
    Ok(fit_stationary(&xy, &y, spacing, &opts, par)?)
}

/// Patches of the `patches` learning sample (also of the coarse trend's knots).
pub(crate) const LEARNING_PATCHES: usize = 4;

/// A learning patch whose own noise sd is more than this many times the lower median of
/// the patches' is left out of the learning (set a priori, not fitted to a score): on the
/// synthetic campus at 1/10 two of four patches held a canopy's returns and learned 2.2
/// and 2.5 m against 0.02 m (docs/results/whole-map.md).
pub(crate) const PATCH_NOISE_RATIO: f64 = 4.0;

/// The `k` points nearest to each of `count` points of `points` chosen with `seed`, each
/// patch in canonical order: rank, local `x, y` and height of each member.
pub(crate) fn patches(
    points: &dyn Canonical,
    count: usize,
    k: usize,
    seed: u64,
) -> Result<Vec<Neighbourhood>, ModelError> {
    points
        .at(&seeded_subset(points.len(), count, seed))?
        .into_iter()
        .map(|(centre, _)| points.nearest(centre, k))
        .collect()
}

const PATCH_SEED: u64 = 0x7061_7463;
