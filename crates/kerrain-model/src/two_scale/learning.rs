//! Learning the default model once per map ([`learn`], [`learn_from_map`]): one sweep of the
//! map's points for the knots' sample, the footprint and the thinned points ([`survey`]),
//! then the coarse hyperparameters, the coarse trend (tabulated where a map job asks) and
//! the gap blend's calibration.

use std::sync::OnceLock;

use faer::Par;
use kerrain_geom::Xy;
use kerrain_gp::stationary::StationaryFit;

use super::blend::GapBlend;
use super::coarse::{CoarseSample, CoarseTrend};
use super::field::CoarseField;
use super::gaps::GapSets;
use super::params::*;
use super::table::KeepTable;
use super::{Detached, TwoScaleFit};
use crate::survey::{Canonical, Survey};
use crate::{FittedGp, ModelConfig, ModelError, Progress, Silent, TrainingSet};

/// Learns the coarse trend and the gap blend from `train` (the whole map), its thinned
/// points handed to `keep` when given ([`crate::GlobalFit::learn_detaching_thinned`]). The
/// blend is calibrated on all of `train` up to [`CALIBRATION_POINTS`], else on windows around
/// seeded points; in the first case the fine GP fitted on all of `train` is handed back
/// for reuse.
pub(crate) fn learn<'t>(
    train: &'t TrainingSet,
    stationary: &StationaryFit,
    cfg: &'t ModelConfig,
    progress: &dyn Progress,
    par: Par,
    keep: Option<&mut dyn crate::KeepThinned>,
) -> Result<(TwoScaleFit, Option<FittedGp<'t>>), ModelError> {
    learn_from_points(
        train,
        stationary,
        cfg,
        progress,
        par,
        keep,
        CALIBRATION_POINTS,
    )
}

/// What the default model takes from one sweep over the map's points: the knots' sample
/// the coarse hyperparameters are learned on, the footprint, the sum of the heights and
/// the thinned points (held, or handed to a keeper). The knots themselves are made again
/// when the trend is conditioned: they grow with the map's area, and are not held while
/// the hyperparameters' fits are.
pub(crate) struct MapSurvey {
    pub(crate) height_sum: f64,
    coarse: CoarseSample,
    footprint: kerrain_geom::ConvexHull,
    gap_points: Vec<[f64; 3]>,
    detached: Option<Detached>,
}

/// Sweeps `points` (canonical, local about `origin`) once for [`MapSurvey`]. The thinned
/// points go to `keep` when given, a run at a time, else are held.
pub(crate) fn survey(
    points: &dyn Canonical,
    origin: Xy,
    spacing: f64,
    cfg: &ModelConfig,
    keep: Option<&mut dyn crate::KeepThinned>,
) -> Result<MapSurvey, ModelError> {
    let block = cfg.two_scale.block * spacing;
    let thin_block = GAP_POINT_BLOCK * spacing;
    let (mut gap_points, mut count) = (Vec::new(), 0u64);
    let (survey, detached) = match keep {
        Some(keep) => {
            let survey = Survey::of(points, origin, block, thin_block, &mut |run| {
                count += run.len() as u64;
                keep.push(run)
            })?;
            let hash = keep.finish()?;
            (survey, Some(Detached { count, hash }))
        }
        None => {
            let survey = Survey::of(points, origin, block, thin_block, &mut |run| {
                gap_points.extend_from_slice(run);
                Ok(())
            })?;
            (survey, None)
        }
    };
    let Survey {
        height_sum,
        knots,
        knot_z,
        footprint,
    } = survey;
    Ok(MapSurvey {
        height_sum,
        coarse: CoarseSample::of(&knots, &knot_z),
        footprint,
        gap_points,
        detached,
    })
}

/// [`learn`], the gap blend calibrated on all points up to `calibrate_up_to` of them
/// ([`CALIBRATION_POINTS`]).
pub(crate) fn learn_from_points<'t>(
    train: &'t TrainingSet,
    stationary: &StationaryFit,
    cfg: &'t ModelConfig,
    progress: &dyn Progress,
    par: Par,
    keep: Option<&mut dyn crate::KeepThinned>,
    calibrate_up_to: usize,
) -> Result<(TwoScaleFit, Option<FittedGp<'t>>), ModelError> {
    let surveyed = survey(train, train.origin, train.spacing, cfg, keep)?;
    let mut whole = None;
    let fit = learn_surveyed(
        train,
        train.origin,
        &train.frame(),
        surveyed,
        stationary,
        cfg,
        progress,
        par,
        None,
        &mut |sets, block, hyper, seed| {
            if train.len() > calibrate_up_to {
                return Ok(false);
            }
            let fine = FittedGp::fit_fine(train, stationary, cfg, progress)?;
            sets.collect(train, &fine.denoised(), block, hyper, seed)?;
            whole = Some(fine);
            Ok(true)
        },
    )?;
    Ok((fit, whole))
}

/// [`learn_from_points`] from a map's canonical `points` (local about `origin`, in
/// `frame`) swept for `surveyed`, too many to hold: the gap blend is calibrated on
/// windows of them. With `table` (an absolute box), the trend is tabulated over it as
/// [`TwoScaleFit::tabulate_trend`] does, its windows conditioned a few rows at a time
/// ([`CoarseField::condition_tabulated`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_from_map(
    points: &dyn Canonical,
    origin: Xy,
    frame: &crate::training::Frame,
    surveyed: MapSurvey,
    stationary: &StationaryFit,
    cfg: &ModelConfig,
    progress: &dyn Progress,
    par: Par,
    table: Option<TrendTable<'_>>,
) -> Result<TwoScaleFit, ModelError> {
    learn_surveyed(
        points,
        origin,
        frame,
        surveyed,
        stationary,
        cfg,
        progress,
        par,
        table,
        &mut |_, _, _, _| Ok(false),
    )
}

/// The absolute box a map's trend is tabulated over and, if it is detached, the keeper its
/// rows go to as they are filled.
pub(crate) type TrendTable<'a> = ((Xy, Xy), Option<&'a mut dyn KeepTable>);

/// Calibrates the gap blend on all of the map's points, if it does so (`Ok(true)`), into
/// the gap sets given, with the block, coarse hyperparameters and seed given.
type CalibrateWhole<'a> =
    dyn FnMut(&mut GapSets, f64, &kerrain_gp::SeHyper, u64) -> Result<bool, ModelError> + 'a;

/// What [`learn_from_points`] and [`learn_from_map`] share: from canonical `points` (local
/// about `origin`, in `frame`) and their [`MapSurvey`], the coarse hyperparameters and
/// the coarse trend from the knots (tabulated over `table`, if given), then the gap blend
/// on all points where `calibrate_whole` does it, else on windows of the points nearest
/// to seeded centres. The trend is conditioned first, so that the knots are dropped
/// before the calibration's fits are made.
#[allow(clippy::too_many_arguments)]
fn learn_surveyed(
    points: &dyn Canonical,
    origin: Xy,
    frame: &crate::training::Frame,
    surveyed: MapSurvey,
    stationary: &StationaryFit,
    cfg: &ModelConfig,
    progress: &dyn Progress,
    par: Par,
    table: Option<TrendTable<'_>>,
    calibrate_whole: &mut CalibrateWhole<'_>,
) -> Result<TwoScaleFit, ModelError> {
    let MapSurvey {
        coarse: sample,
        footprint,
        gap_points,
        detached,
        ..
    } = surveyed;
    let spacing = frame.spacing;
    let block = cfg.two_scale.block * spacing;
    let seed = GAP_SEED.wrapping_add(cfg.two_scale.gap_seed);
    progress.message(&format!(
        "adaptive: coarse trend over {} knots",
        sample.count()
    ));
    let (hyper, evaluations) = CoarseTrend::learn(&sample, block, par)?;
    drop(sample);
    progress.message(&format!(
        "adaptive: coarse hyperparameters learned ({evaluations} likelihood evaluations)"
    ));
    progress.message("adaptive: conditioning the coarse trend");
    let (knots, knot_z) = crate::survey::knots(points, block)?;
    let coarse = match table {
        Some(((lo, hi), keep)) => CoarseField::condition_tabulated(
            origin, knots, &knot_z, hyper, block, lo, hi, par, keep,
        )?,
        None => CoarseField::condition(origin, knots, &knot_z, hyper, block, par)?,
    };
    drop(knot_z);
    let mut sets = GapSets::new(&cfg.two_scale);
    if !calibrate_whole(&mut sets, block, &hyper, seed)? {
        let windows = crate::patches(points, CALIBRATION_WINDOWS, CALIBRATION_WINDOW_POINTS, seed)?;
        progress.message(&format!(
            "adaptive: calibrating the gap blend on {} windows of {CALIBRATION_WINDOW_POINTS} points",
            windows.len(),
        ));
        // Each window's gap errors on their own, pooled in window order.
        let collected = kerrain_gp::par_map(par, &windows, |members| {
            let window: Vec<[f64; 3]> = members
                .iter()
                .map(|&(_, p, z)| [p[0] + origin[0], p[1] + origin[1], z])
                .collect();
            let part = TrainingSet::part_of(&window, frame)?;
            let fine = FittedGp::fit_fine(&part, stationary, cfg, &Silent)?;
            let mut window_sets = GapSets::new(&cfg.two_scale);
            window_sets.collect(&part, &fine.denoised(), block, &hyper, seed)?;
            Ok::<_, ModelError>(window_sets)
        });
        for window_sets in collected {
            sets.append(window_sets?);
        }
    }
    let blend = GapBlend::fit(&sets, &cfg.two_scale);
    progress.message(&format!(
        "adaptive: fine GP sd {:.3} m, noise sd {:.3} m; coarse GP sd {:.3} m, length-scales {:.2} / {:.2} m, noise sd {:.3} m, {} window(s); {}",
        stationary.hyper.signal_var.sqrt(),
        stationary.hyper.noise_var.sqrt(),
        hyper.signal_var.sqrt(),
        hyper.length_scales[0],
        hyper.length_scales[1],
        hyper.noise_var.sqrt(),
        coarse.windows.len(),
        blend.describe(spacing)
    ));
    Ok(TwoScaleFit {
        coarse,
        blend,
        gap_points,
        gap_index: OnceLock::new(),
        detached,
        attached: None,
        thin: footprint.area() < spacing * frame.extent,
    })
}
