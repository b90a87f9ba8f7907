//! The stitch stage: every tile's checkpoint, a group of tile rows at a time, blended by
//! the stitcher and written band by band as `elevation.tif`, `variance.tif`, previews and
//! `report.json`, switched in as one set (`outputs`). Refuses, writing nothing, when a
//! tile is missing or stale, naming the tiles and the shards that own them.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use kerrain_geom::{ConvexHull, RasterGrid};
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
    let threads = pool.current_num_threads();
    let test = match &loaded.job.check.test {
        None => None,
        Some(t) => {
            let path = loaded.path.parent().unwrap_or(Path::new(".")).join(t);
            let pts = kerrain_io::xyz::read_points(&path)?;
            let noise_var = model.fit.noise_var().unwrap_or(f64::NAN);
            Some(TestScore::new(
                path,
                &pts,
                &plan.grid,
                &plan.footprint,
                noise_var,
            ))
        }
    };
    let (grid, nodata) = (&plan.grid, loaded.job.output.nodata);
    let mut output = RasterOutput::create(out.staging(), grid, loaded.crs, nodata, test)?;
    let mut stitch_s = 0.0;
    let mut stitcher = Stitcher::new(plan.grid, plan.tiling.overlap);
    let rows: Vec<&[Tile]> = plan.tiling.rows().collect();
    // Groups of whole tile rows with enough tiles to keep every thread busy loading.
    let mut first = 0;
    while first < rows.len() {
        let mut last = first + 1;
        while last < rows.len()
            && rows[first..last].iter().map(|r| r.len()).sum::<usize>() < 8 * threads
        {
            last += 1;
        }
        let group: Vec<&Tile> = rows[first..last].iter().flat_map(|r| r.iter()).collect();
        let start = Instant::now();
        let results: Vec<TileResult> = pool.install(|| {
            group
                .par_iter()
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
        for (tile, r) in group.iter().zip(&results) {
            stitcher.add(tile, &r.mean, &r.var);
        }
        // Rows above the next group's windows are final.
        let end = rows.get(last).map_or(plan.grid.rows, |r| r[0].window[0]);
        output.push(&stitcher.take_rows(end))?;
        stitch_s += start.elapsed().as_secs_f64();
        first = last;
    }
    let disagreement = stitcher.disagreement();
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
        "max_overlap_disagreement_m": disagreement,
        "p99_overlap_disagreement_m": stitcher.disagreement_quantile(0.99),
        "method": loaded.method.name(),
        "model": format!("{:016x}", model.hash),
        "model_revision": kerrain_model::MODEL_REVISION,
        "set_key": set_key(loaded, &keys),
        "test": written.test,
        "peak_rss_mb": peak_rss_mb(),
        "seconds": {"plan": m.seconds, "learn": model.seconds,
                    "predict": tiles_done.map(|t| t.seconds), "stitch": stitch_s,
                    "write": write_s, "total": started.elapsed().as_secs_f64()},
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    kerrain_io::write_atomic(&out.staging().join("report.json"), |w| {
        w.write_all(text.as_bytes())
    })?;
    out.commit()?;
    obs.line(&format!(
        "stitch: wrote {} ({} of {} cells with a value; {} tiles; max overlap disagreement {:.4} m)",
        loaded.out_dir.display(),
        written.valid,
        plan.grid.len(),
        n,
        disagreement
    ));
    Ok(())
}

/// The held-out points of `check.test`, scored against the raster row by row as written.
pub struct TestScore {
    path: PathBuf,
    points: usize,
    /// `(row, col, z, inside the footprint)` of the points inside the grid, by row.
    cells: Vec<(usize, usize, f64, bool)>,
    next: usize,
    scored: usize,
    sum: f64,
    /// Noise variance of the model (NaN when unknown): a held-out point is a new
    /// measurement, its variance the raster's plus the noise.
    noise_var: f64,
    covered: usize,
    in_footprint: usize,
    nodata_in_footprint: usize,
}

impl TestScore {
    fn new(
        path: PathBuf,
        pts: &[[f64; 3]],
        g: &RasterGrid,
        footprint: &ConvexHull,
        noise_var: f64,
    ) -> Self {
        let mut cells: Vec<(usize, usize, f64, bool)> = pts
            .iter()
            .filter_map(|q| {
                let hull = footprint.contains([q[0], q[1]]);
                g.cell_of([q[0], q[1]])
                    .map(|(row, col)| (row, col, q[2], hull))
            })
            .collect();
        // Stable: points of one row keep their file order, so the sum is reproducible.
        cells.sort_by_key(|c| c.0);
        Self {
            path,
            points: pts.len(),
            cells,
            next: 0,
            scored: 0,
            sum: 0.0,
            noise_var,
            covered: 0,
            in_footprint: 0,
            nodata_in_footprint: 0,
        }
    }

    pub fn score_row(&mut self, r: usize, row: &[Option<(f64, f64)>]) {
        while let Some(&(_, pc, z, hull)) = self.cells.get(self.next).filter(|c| c.0 == r) {
            self.in_footprint += hull as usize;
            match row[pc] {
                Some((m, v)) => {
                    // The raster stores f32: score what a reader of the file gets.
                    let e2 = (m as f32 as f64 - z).powi(2);
                    let var = v as f32 as f64 + self.noise_var;
                    self.sum += e2;
                    self.covered += (e2 <= 4.0 * var) as usize;
                    self.scored += 1;
                }
                None => self.nodata_in_footprint += hull as usize,
            }
            self.next += 1;
        }
    }

    pub fn report(self) -> serde_json::Value {
        let n = self.scored;
        let per = |k: usize| if n > 0 { k as f64 / n as f64 } else { f64::NAN };
        serde_json::json!({"file": self.path.display().to_string(), "points": self.points,
                           "scored": n, "mse": if n > 0 { self.sum / n as f64 } else { f64::NAN },
                           "coverage_2sd_with_noise": if self.noise_var.is_nan() { f64::NAN } else { per(self.covered) },
                           "in_footprint": self.in_footprint,
                           "nodata_in_footprint": self.nodata_in_footprint})
    }
}
