//! The two-scale model (`--method adaptive`, experimental): a large-scale trend that
//! carries the terrain across gaps and slopes, plus the adaptive GP on the residual.
//!
//! Trend: Delaunay linear interpolation over block-median knots — blocks of
//! `two_scale.block` spacings, each knot at its block's mean x, y and median z (robust to
//! a few outliers per block). Residual: `z - trend(x, y)`, modelled by
//! `two_scale.residual` (Bounded Linear by default) with hyperparameters learned on the
//! residual. DESIGN-NOTES §4 measured this family at 1.27-1.32x the best baseline on
//! crops; it is a first step, not yet the issue-4 model.

use std::collections::BTreeMap;

use kerrain_geom::{GridIndex, Xy};
use kerrain_interp::{Interpolator, Tin};

use crate::{
    learn_stationary, predict_reporting, ModelConfig, ModelError, ModelOutput, Progress,
    TrainingSet,
};

pub(crate) fn predict_two_scale(
    train: &TrainingSet,
    queries: &[Xy],
    cfg: &ModelConfig,
    progress: &dyn Progress,
) -> Result<ModelOutput, ModelError> {
    let xy = train.index.points();
    let block = cfg.two_scale.block * train.spacing;
    let mut cells: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, p) in xy.iter().enumerate() {
        cells
            .entry(((p[0] / block).floor() as i64, (p[1] / block).floor() as i64))
            .or_default()
            .push(i);
    }
    let mut knots_xy = Vec::with_capacity(cells.len());
    let mut knots_z = Vec::with_capacity(cells.len());
    for members in cells.values() {
        let n = members.len() as f64;
        let cx = members.iter().map(|&i| xy[i][0]).sum::<f64>() / n;
        let cy = members.iter().map(|&i| xy[i][1]).sum::<f64>() / n;
        let mut zs: Vec<f64> = members.iter().map(|&i| train.z[i]).collect();
        zs.sort_by(f64::total_cmp);
        let m = zs.len();
        let median = if m % 2 == 1 {
            zs[m / 2]
        } else {
            0.5 * (zs[m / 2 - 1] + zs[m / 2])
        };
        knots_xy.push([cx, cy]);
        knots_z.push(median);
    }
    let (trend_train, trend_query): (Vec<f64>, Vec<f64>) = if knots_xy.len() >= 3 {
        let index = GridIndex::new(&knots_xy, block);
        let tin = Tin::new(&index, &knots_z);
        let local: Vec<Xy> = queries.iter().map(|&q| train.local(q)).collect();
        (tin.predict(xy), tin.predict(&local))
    } else {
        (vec![train.mean; xy.len()], vec![train.mean; queries.len()])
    };
    let residual: Vec<[f64; 3]> = xy
        .iter()
        .zip(&train.z)
        .zip(&trend_train)
        .map(|((p, z), t)| [p[0] + train.origin[0], p[1] + train.origin[1], z - t])
        .collect();
    let rtrain = TrainingSet::new(&residual)?;
    progress.message(&format!(
        "adaptive: trend over {} knots; learning the residual",
        knots_xy.len()
    ));
    let rfit = learn_stationary(&rtrain, cfg)?;
    let mut out = predict_reporting(
        &rtrain,
        Some(&rfit),
        queries,
        cfg.two_scale.residual,
        cfg,
        progress,
    )?;
    for (m, t) in out.mean.iter_mut().zip(&trend_query) {
        *m += t;
    }
    Ok(out)
}
