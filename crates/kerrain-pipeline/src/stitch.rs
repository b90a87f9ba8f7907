//! The stitch stage: every tile's checkpoint, a group of tile rows at a time, blended by
//! the stitcher and written band by band as `elevation.tif`, `variance.tif`, previews and
//! `report.json`, switched in as one set (`outputs`). Refuses, writing nothing, when a
//! tile is missing or stale, naming the tiles and the shards that own them.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use kerrain_geom::{ConvexHull, GridIndex, RasterGrid};
use kerrain_model::fingerprint;
use kerrain_tiles::{Stitcher, Tile};
use rayon::prelude::*;

use crate::checkpoint::TileResult;
use crate::job::Loaded;
use crate::learn::Model;
use crate::outputs::{peak_rss_mb, DirLock, OutputDir, RasterOutput};
use crate::plan::Planned;
use crate::tiles::{self, TilesDone};
use crate::Observer;

/// Side of the blocks the raster is stitched in (cells): two GeoTIFF tiles.
const STITCH_BLOCK: usize = 2 * kerrain_io::geotiff::TILE;

/// The key of a stitched set: the tiles' checkpoint keys and the job's text (its
/// output-only settings decide the set too). `kerrain status` compares it with the
/// current set's `report.json`.
pub fn set_key(loaded: &Loaded, keys: &[u64]) -> String {
    let keys: Vec<u8> = keys.iter().flat_map(|k| k.to_le_bytes()).collect();
    format!("{:016x}", fingerprint(&[&keys, loaded.text.as_bytes()]))
}

/// The stitch stage under `lock` (exclusive). `tiles_done`: what the tiles stage did in
/// this process (`kerrain run`), for the report.
#[allow(clippy::too_many_arguments)]
pub fn stitch(
    loaded: &Loaded,
    plan: &Planned,
    model: &Model,
    lock: DirLock,
    pool: &rayon::ThreadPool,
    tiles_done: Option<&TilesDone>,
    started: Instant,
    obs: &dyn Observer,
) -> Result<()> {
    let states = tiles::states(loaded, plan, model)?;
    tiles::missing_error(plan, &states.iter().map(|s| s.0).collect::<Vec<_>>())?;
    let keys: Vec<u64> = states.iter().map(|s| s.1).collect();
    let out = OutputDir::open(&loaded.out_dir, lock)?;
    // The model's measurement noise (m2), as a new measurement's variance uses it.
    let noise_variance = model.head.noise_var;
    let test = match &loaded.job.check.test {
        None => None,
        Some(t) => {
            let path = loaded.path.parent().unwrap_or(Path::new(".")).join(t);
            let pts = kerrain_io::xyz::read_points(&path)?;
            let noise_var = noise_variance.unwrap_or(f64::NAN);
            let training = plan.points()?;
            Some(TestScore::new(
                path,
                &pts,
                &plan.grid,
                &plan.footprint,
                noise_var,
                (&training, model.head.spacing),
            ))
        }
    };
    let grid = &plan.grid;
    let mut output =
        RasterOutput::create(out.staging(), grid, loaded.crs, &loaded.job.output, test)?;
    let mut summaries = vec![None; plan.tiling.tiles.len()];
    let mut stitch_s = 0.0;
    let mut stitcher = Stitcher::new(plan.grid, plan.tiling.overlap);
    // Blocks of the raster, band by band (north first), each west to east; the tiles that
    // reach past a block's east edge are kept for the next block of the band.
    let mut kept: Vec<(&Tile, TileResult)> = Vec::new();
    for r0 in (0..grid.rows).step_by(STITCH_BLOCK) {
        kept.clear();
        for c0 in (0..grid.cols).step_by(STITCH_BLOCK) {
            let start = Instant::now();
            let block = [
                r0,
                (r0 + STITCH_BLOCK).min(grid.rows),
                c0,
                (c0 + STITCH_BLOCK).min(grid.cols),
            ];
            kept.retain(|(t, _)| t.window[3] > c0);
            let meeting: Vec<&Tile> = plan.tiling.tiles_meeting(block).collect();
            let new: Vec<&Tile> = meeting
                .iter()
                .filter(|t| !kept.iter().any(|(k, _)| k.id == t.id))
                .copied()
                .collect();
            let loaded_now: Vec<TileResult> = pool.install(|| {
                new.par_iter()
                    .map(|&tile| {
                        tiles::load_tile(loaded, plan, model, tile)?.with_context(|| {
                            format!(
                                "tile {}: its checkpoint was valid when the stitch started and is not now",
                                tile.id
                            )
                        })
                    })
                    .collect::<Result<Vec<_>>>()
            })?;
            for (tile, r) in new.into_iter().zip(loaded_now) {
                // Checkpoints keep no timings: a tile's seconds are unknown to the stitch.
                summaries[tile.id] = Some(kerrain_report::TileSummary {
                    core: tile.core,
                    points: r.points as usize,
                    seconds: None,
                });
                kept.push((tile, r));
            }
            kept.sort_by_key(|(t, _)| t.id);
            stitcher.start_block(block);
            for (tile, r) in &kept {
                stitcher.add(tile, &r.mean, &r.var, &r.near());
            }
            let cells: Vec<Option<(f64, f64)>> = stitcher.cells().collect();
            output.push_block(block, &cells)?;
            stitch_s += start.elapsed().as_secs_f64();
        }
    }
    let tile_summaries: Vec<kerrain_report::TileSummary> = summaries
        .into_iter()
        .map(|s| s.expect("every tile's window meets a block"))
        .collect();
    drop(kept);
    let disagreements = [
        stitcher.disagreements().max(),
        stitcher.disagreements().quantile(0.99),
        stitcher.near_data_disagreements().max(),
        stitcher.near_data_disagreements().quantile(0.99),
    ];
    drop(stitcher);
    let write_start = Instant::now();
    let written = output.finish(out.staging(), &plan.grid)?;
    let write_s = write_start.elapsed().as_secs_f64();
    let m = &plan.manifest;
    let n = plan.tiling.tiles.len();
    let report = serde_json::json!({
        "job": loaded.path.display().to_string(),
        "input": loaded.input.display().to_string(),
        "points_read": m.counts.read,
        "points_kept": m.counts.kept,
        "points_over_other_surfaces": m.counts.overhangs,
        "points_reduced": m.points,
        "grid": {"cols": plan.grid.cols, "rows": plan.grid.rows, "resolution": plan.grid.resolution,
                 "extent": plan.grid.extent(), "crs": loaded.job.output.crs},
        "cells_with_value": written.valid,
        "cells_nodata": plan.grid.len() - written.valid,
        "tiles": n,
        "tiles_reused": tiles_done.map(|t| t.reused),
        "support_radius_m": m.support,
        "buffer_m": plan.tiling.buffer,
        "overlap_cells": plan.tiling.overlap,
        "max_overlap_disagreement_m": disagreements[0],
        "p99_overlap_disagreement_m": disagreements[1],
        "max_overlap_disagreement_near_data_m": disagreements[2],
        "p99_overlap_disagreement_near_data_m": disagreements[3],
        "method": loaded.method.name(),
        "model": {"hash": format!("{:016x}", model.hash), "noise_variance": noise_variance},
        "model_revision": kerrain_model::MODEL_REVISION,
        "set_key": set_key(loaded, &keys),
        "check": written.test,
        "peak_rss_mb": peak_rss_mb(),
        "seconds": {"plan": m.seconds, "learn": model.seconds,
                    "predict": tiles_done.map(|t| t.seconds), "stitch": stitch_s,
                    "write": write_s, "total": started.elapsed().as_secs_f64()},
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    kerrain_io::write_atomic(&out.staging().join("report.json"), |w| {
        w.write_all(text.as_bytes())
    })?;
    let html = kerrain_report::html(&kerrain_report::ReportInputs {
        report: &report,
        job: &loaded.text,
        hillshade_png: &written.previews.hillshade,
        sd_png: &written.previews.sd,
        sd_max: written.previews.sd_max,
        cols: plan.grid.cols,
        rows: plan.grid.rows,
        tiles: &tile_summaries,
        check: written
            .check_points
            .as_ref()
            .map(|(errors, distances)| kerrain_report::CheckPoints { errors, distances }),
    });
    kerrain_io::write_atomic(&out.staging().join("report.html"), |w| {
        w.write_all(html.as_bytes())
    })?;
    out.commit()?;
    obs.line(&format!(
        "stitch: wrote {} ({} of {} cells with a value; {} tiles; max overlap disagreement {:.4} m)",
        loaded.out_dir.display(),
        written.valid,
        plan.grid.len(),
        n,
        disagreements[0]
    ));
    Ok(())
}

/// The held-out points of `check.test`, scored against the raster block by block as
/// written (report.json `check`: `kerrain_eval::check`), in the order of their cells' rows
/// whatever the blocks.
pub struct TestScore {
    path: PathBuf,
    points: usize,
    /// `(row, col, z, inside the footprint, distance to the nearest training point in
    /// spacings)` of the points inside the grid, by row.
    cells: Vec<(usize, usize, f64, bool, f64)>,
    /// Per point of `cells`, once its block is written: `Some(map minus point, variance of a
    /// new measurement)`, or `None` where the raster has no value.
    scores: Vec<Option<Option<(f64, f64)>>>,
    /// Noise variance of the model (NaN when unknown): a held-out point is a new
    /// measurement, its variance the raster's plus the noise.
    noise_var: f64,
}

impl TestScore {
    /// `training` are the map's points, `spacing` their median spacing.
    fn new(
        path: PathBuf,
        pts: &[[f64; 3]],
        g: &RasterGrid,
        footprint: &ConvexHull,
        noise_var: f64,
        (training, spacing): (&[[f64; 3]], f64),
    ) -> Self {
        let xy: Vec<[f64; 2]> = training.iter().map(|q| [q[0], q[1]]).collect();
        let index = GridIndex::new(&xy, spacing);
        let mut cells: Vec<(usize, usize, f64, bool, f64)> = pts
            .iter()
            .filter_map(|q| {
                let hull = footprint.contains([q[0], q[1]]);
                let d = index
                    .nearest([q[0], q[1]])
                    .map_or(f64::NAN, |n| n.1 / spacing);
                g.cell_of([q[0], q[1]])
                    .map(|(row, col)| (row, col, q[2], hull, d))
            })
            .collect();
        // Stable: points of one row keep their file order, so the sums are reproducible.
        cells.sort_by_key(|c| c.0);
        Self {
            path,
            points: pts.len(),
            scores: vec![None; cells.len()],
            cells,
            noise_var,
        }
    }

    /// Scores the points in the stitched block `[r0, r1, c0, c1]` (row-major cells).
    pub fn score_block(&mut self, block: [usize; 4], cells: &[Option<(f64, f64)>]) {
        let [r0, r1, c0, c1] = block;
        let first = self.cells.partition_point(|c| c.0 < r0);
        let end = self.cells.partition_point(|c| c.0 < r1);
        for i in first..end {
            let (r, c, z, _, _) = self.cells[i];
            if (c0..c1).contains(&c) {
                // The raster stores f32: score what a reader of the file gets.
                self.scores[i] = Some(
                    cells[(r - r0) * (c1 - c0) + c - c0]
                        .map(|(m, v)| (m as f32 as f64 - z, v as f32 as f64 + self.noise_var)),
                );
            }
        }
    }

    /// Each scored point's error, variance of a new measurement and distance to the data
    /// (spacings), in the points' order.
    fn scored_points(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.cells
            .iter()
            .zip(&self.scores)
            .filter_map(|(c, s)| s.flatten().map(|(e, v)| (e, v, c.4)))
    }

    /// Each scored point's error and distance to the data (spacings).
    pub fn scored(&self) -> (Vec<f64>, Vec<f64>) {
        self.scored_points().map(|(e, _, d)| (e, d)).unzip()
    }

    pub fn report(self) -> serde_json::Value {
        use kerrain_eval::check;
        let in_footprint = self.cells.iter().filter(|c| c.3).count();
        let nodata_in_footprint = (self.cells.iter().zip(&self.scores))
            .filter(|(c, s)| c.3 && matches!(s, Some(None)))
            .count();
        let mut out = serde_json::json!({"file": self.path.display().to_string(), "points": self.points,
                                         "in_footprint": in_footprint,
                                         "nodata_in_footprint": nodata_in_footprint});
        let mut errors = Vec::new();
        let mut variances = Vec::new();
        let mut distances = Vec::new();
        for (e, v, d) in self.scored_points() {
            errors.push(e);
            variances.push(v);
            distances.push(d);
        }
        let accuracy = check::accuracy(&errors, &variances);
        let bands = check::by_distance(&errors, &variances, &distances);
        let fields = serde_json::to_value(accuracy).expect("plain numbers");
        out.as_object_mut()
            .expect("an object")
            .extend(fields.as_object().expect("an object").clone());
        out["by_distance"] = serde_json::to_value(bands).expect("plain numbers");
        out
    }
}
