//! Learning the stationary hyperparameters: on all points, or on seeded patches of the
//! data's own density, leaving out a patch whose own noise is an outlier.

use kerrain_geom::{GridIndex, Xy};
use kerrain_gp::stationary::{
    fit_stationary, lml_from_factor, seeded_subset, StationaryFitOptions,
};
use kerrain_gp::{SeCov, SolverKind, StationaryFit};

use crate::{LearningSample, ModelConfig, ModelError, Par, TrainingSet};

/// Learns the stationary hyperparameters (or takes the configured fixed ones).
pub fn learn_stationary(
    train: &TrainingSet,
    cfg: &ModelConfig,
    par: Par,
) -> Result<StationaryFit, ModelError> {
    let xy = train.index.points();
    let y = train.centred();
    if let Some(hyper) = cfg.stationary.fixed {
        let cov = SeCov { xy, hyper };
        let factor = SolverKind::Dense.factorize(&cov, Par::Seq)?;
        return Ok(StationaryFit {
            hyper,
            lml: lml_from_factor(factor.as_ref(), &y).0,
            points_used: xy.len(),
            evaluations: 1,
        });
    }
    let max_points = cfg.stationary.max_points;
    let defaults = StationaryFitOptions::default();
    let opts = StationaryFitOptions {
        max_points,
        seed: defaults.seed.wrapping_add(cfg.stationary.seed),
        ..defaults
    };
    if cfg.stationary.sample == LearningSample::Patches && xy.len() > max_points {
        // Patches are learned as independent GPs (a composite likelihood): they lie far
        // apart next to the length-scales, and 4 blocks of 250 cost a sixteenth of one
        // GP on 1000 points per evaluation, for the same ratios on the real splits to the
        // third decimal (docs/MODEL.md, "Stationary GP").
        let patches = patches(
            &train.index,
            LEARNING_PATCHES,
            max_points / LEARNING_PATCHES,
            PATCH_SEED.wrapping_add(cfg.stationary.seed),
        );
        // A patch whose own noise is far above the others' (a canopy's returns, a wall)
        // would set the noise of the whole map: such patches are left out.
        let noise_sd: Vec<f64> = patches
            .iter()
            .map(|patch| {
                let (pxy, py): (Vec<Xy>, Vec<f64>) = patch.iter().map(|&i| (xy[i], y[i])).unzip();
                fit_stationary(&pxy, &py, train.spacing, &opts, par)
                    .map(|f| f.hyper.noise_var.sqrt())
            })
            .collect::<Result<_, _>>()?;
        let mut sorted = noise_sd.clone();
        sorted.sort_by(f64::total_cmp);
        let typical = sorted[(sorted.len() - 1) / 2];
        let kept: Vec<&Vec<usize>> = patches
            .iter()
            .zip(&noise_sd)
            .filter(|(_, &sd)| sd <= PATCH_NOISE_RATIO * typical)
            .map(|(p, _)| p)
            .collect();
        let (sxy, sy): (Vec<Xy>, Vec<f64>) = kept
            .iter()
            .copied()
            .flatten()
            .map(|&i| (xy[i], y[i]))
            .unzip();
        let opts = StationaryFitOptions {
            blocks: kept.iter().map(|p| p.len()).collect(),
            ..opts
        };
        return Ok(fit_stationary(&sxy, &sy, train.spacing, &opts, par)?);
    }
    Ok(fit_stationary(xy, &y, train.spacing, &opts, par)?)
}

/// Patches of the `patches` learning sample (also of the coarse trend's knots).
pub(crate) const LEARNING_PATCHES: usize = 4;

/// A learning patch whose own noise sd is more than this many times the lower median of
/// the patches' is left out of the learning (set a priori, not fitted to a score): on the
/// synthetic campus at 1/10 two of four patches held a canopy's returns and learned 2.2
/// and 2.5 m against 0.02 m (docs/results/whole-map.md).
pub(crate) const PATCH_NOISE_RATIO: f64 = 4.0;

/// The `k` points nearest to each of `count` points of `index` chosen with `seed`, each
/// patch sorted.
pub(crate) fn patches(index: &GridIndex, count: usize, k: usize, seed: u64) -> Vec<Vec<usize>> {
    let xy = index.points();
    let mut nearest = Vec::new();
    seeded_subset(xy.len(), count, seed)
        .into_iter()
        .map(|c| {
            index.k_nearest(xy[c], k, &mut nearest);
            let mut members: Vec<usize> = nearest.iter().map(|&(i, _)| i).collect();
            members.sort_unstable();
            members
        })
        .collect()
}

const PATCH_SEED: u64 = 0x7061_7463;
