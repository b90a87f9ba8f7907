//! `kerrain run JOB` and `kerrain status JOB`: a job file names the input, the raster and
//! the model; the run ingests, partitions, predicts tile by tile (rayon across tiles, each
//! tile checkpointed), stitches and writes `elevation.tif`, `variance.tif` and `report.json`.
//!
//! Resumable: a tile whose checkpoint carries this job's fingerprint (input bytes, job and
//! model settings, kerrain version) is loaded, not recomputed; a truncated, foreign or stale
//! checkpoint is recomputed. Deterministic: tiles are independent and stitched in id order,
//! so the thread count does not change a byte.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use kerrain_geom::{ConvexHull, GridIndex, RasterGrid};
use kerrain_io::mcap::{McapOptions, Rigid};
use kerrain_model::{predict, GlobalFit, Method, TrainingSet};
use kerrain_tiles::{Stitcher, Tile, Tiling};
use rayon::prelude::*;

use crate::checkpoint::{self, TileResult};
use crate::ingest::{ingest, IngestCounts, IngestOptions};
use crate::job::{key_error, load, Loaded};
use crate::outputs::{self, peak_rss_mb, OutputDir, RasterOutput};
use crate::Observer;

struct Plan {
    loaded: Loaded,
    points: Vec<[f64; 3]>,
    counts: IngestCounts,
    grid: RasterGrid,
    tiling: Tiling,
    members: Vec<Vec<usize>>,
    support: f64,
    /// The map's footprint: cells inside it get a value however far the nearest point.
    footprint: ConvexHull,
    fingerprint: u64,
    ingest_s: f64,
}

/// The job's plan, and its points as the training set the global stage learns from (whose
/// spacing also sets the support radius here).
fn plan(path: &Path, out: Option<&Path>) -> Result<(Plan, TrainingSet)> {
    let loaded = load(path, out)?;
    let start = Instant::now();
    let j = &loaded.job;
    let options = IngestOptions {
        classes: j.input.classes.clone(),
        drop_classes: j.input.drop_classes.clone(),
        crop: None,
        mcap: McapOptions {
            topics: j.input.topics.clone(),
            target_frame: j.input.frame.clone(),
            fixed: j.input.transform.map(Rigid::from_pose),
        },
        cell: j.mls.cell,
        level_gap: j.mls.level_gap,
        statistic: j.mls.statistic.into(),
        chunk: 1 << 20,
    };
    let (points, counts) = ingest(&loaded.input, &options)?;
    if points.len() < 3 {
        bail!(
            "{}: {} points after reduction, need 3",
            loaded.input.display(),
            points.len()
        );
    }
    let ingest_s = start.elapsed().as_secs_f64();
    let res = j.output.resolution;
    let extent = j.output.extent.unwrap_or_else(|| {
        let (lo, hi) = kerrain_geom::bounds(&points);
        RasterGrid::snapped([lo[0], lo[1], hi[0], hi[1]], res)
    });
    let key = if j.output.extent.is_some() {
        "extent"
    } else {
        "resolution"
    };
    crate::checks::grid("output", key, extent, res, j.tiling.core)
        .and_then(|()| crate::checks::against_points(j, &points))
        .map_err(|e| key_error(path, &loaded.text, e.section, e.key, &e.message))?;
    let grid = RasterGrid::covering(extent, res);
    let whole = TrainingSet::new(&points).with_context(|| loaded.input.display().to_string())?;
    let support = loaded.model.support_radius(loaded.method, whole.spacing());
    let footprint = ConvexHull::of(points.iter().map(|p| [p[0], p[1]]));
    let buffer = match j.tiling.buffer {
        Some(b) if b < support => {
            let msg = format!(
                "{b} m is below the support radius {support:.3} m (the model's taper radius)"
            );
            return Err(key_error(path, &loaded.text, "tiling", "buffer", &msg));
        }
        Some(b) => b,
        None => support,
    };
    let core = ((j.tiling.core / res).round() as usize).max(1);
    let overlap = ((0.25 * support / res).ceil() as usize).max(1);
    let tiling = Tiling::new(grid, core, overlap, buffer);
    let members = tiling.assign(&points);
    let point_bytes: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let settings = format!(
        "{}|{:?}|{}|{}",
        toml::to_string(&loaded.job).unwrap_or_default(),
        loaded.method,
        loaded.model_text,
        env!("CARGO_PKG_VERSION")
    );
    let fingerprint = crate::checkpoint::fingerprint(&[&point_bytes, settings.as_bytes()]);
    let planned = Plan {
        loaded,
        points,
        counts,
        grid,
        tiling,
        members,
        support,
        footprint,
        fingerprint,
        ingest_s,
    };
    Ok((planned, whole))
}

/// The global stage: what the model learns once from all points, so that every tile
/// predicts with the same model and tiles differ only by conditioning on their own points.
/// Its independent parts run on the job's pool (`pool`), with the same result for any
/// thread count.
fn learn_global(
    p: &Plan,
    whole: TrainingSet,
    pool: &rayon::ThreadPool,
    obs: &dyn Observer,
) -> Result<GlobalFit> {
    let input = p.loaded.input.display();
    let par = kerrain_model::Par::rayon(pool.current_num_threads());
    pool.install(|| GlobalFit::learn(&whole, p.loaded.method, &p.loaded.model, obs, par))
        .with_context(|| format!("{input}: learning the model"))
}

fn compute_tile(p: &Plan, global: &GlobalFit, tile: &Tile) -> Result<TileResult> {
    let window = tile.window_grid(&p.grid);
    let cells = window.len();
    let member = &p.members[tile.id];
    let mut result = TileResult {
        id: tile.id as u32,
        fingerprint: p.fingerprint,
        points: member.len() as u32,
        mean: vec![f32::NAN; cells],
        var: vec![f32::NAN; cells],
    };
    let pts: Vec<[f64; 3]> = member.iter().map(|&i| p.points[i]).collect();
    let centres: Vec<[f64; 2]> = (0..window.rows)
        .flat_map(|r| (0..window.cols).map(move |c| (r, c)))
        .map(|(r, c)| window.centre(r, c))
        .collect();
    // Cells within the support radius of a point, and (for methods that fill gaps) every
    // cell of the footprint; `output.max_gap` masks those farther from the data.
    let fills_gaps = p.loaded.method == Method::TwoScale;
    let xy: Vec<[f64; 2]> = pts.iter().map(|q| [q[0], q[1]]).collect();
    let index = GridIndex::new(&xy, p.support / 4.0);
    let max_gap = p.loaded.job.output.max_gap.unwrap_or(f64::INFINITY);
    let wanted: Vec<bool> = centres
        .iter()
        .map(|&c| {
            let near = index.any_within(c, p.support.min(max_gap));
            near || (fills_gaps && max_gap > p.support && p.footprint.contains(c))
        })
        .collect();
    let queries: Vec<[f64; 2]> = centres
        .iter()
        .zip(&wanted)
        .filter(|(_, w)| **w)
        .map(|(c, _)| *c)
        .collect();
    if queries.is_empty() {
        return Ok(result);
    }
    let out = match global.part(&pts) {
        Ok(train) => Some(
            predict(
                &train,
                Some(global),
                &queries,
                p.loaded.method,
                &p.loaded.model,
            )
            .with_context(|| format!("tile {}", tile.id))?,
        ),
        Err(_) => global.predict_without_points(&pts, &queries, p.support),
    };
    let Some(out) = out else {
        return Ok(result);
    };
    let var = out.var.unwrap_or_else(|| vec![f64::NAN; queries.len()]);
    let distance = out.parts.map(|parts| parts.distance);
    let cells_wanted = wanted
        .iter()
        .enumerate()
        .filter(|(_, w)| **w)
        .map(|(cell, _)| cell);
    for (k, cell) in cells_wanted.enumerate() {
        if distance.as_ref().is_some_and(|d| d[k] > max_gap) {
            continue;
        }
        result.mean[cell] = out.mean[k] as f32;
        result.var[cell] = var[k] as f32;
    }
    Ok(result)
}

/// `kerrain run`: the job at `job` into `out` (default: its `output.dir`) with `threads`
/// (default: its `tiling.threads`).
pub fn run(
    job: &Path,
    out: Option<&Path>,
    threads: Option<usize>,
    obs: &dyn Observer,
) -> Result<()> {
    let total = Instant::now();
    let (p, whole) = plan(job, out)?;
    let out_dir = &p.loaded.out_dir;
    if let Some(t) = threads {
        crate::checks::threads("", "", t)
            .map_err(|e| anyhow::anyhow!("--threads: {}", e.message))?;
    }
    let out = OutputDir::open(out_dir)?;
    let threads = threads.unwrap_or(p.loaded.job.tiling.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("thread pool")?;
    let n = p.tiling.tiles.len();
    obs.line(&format!(
        "run: {} points ({} read), grid {} x {} at {} m, {} tiles, buffer {:.2} m",
        p.points.len(),
        p.counts.read,
        p.grid.cols,
        p.grid.rows,
        p.grid.resolution,
        n,
        p.tiling.buffer
    ));
    // Which tiles are done decides whether the global stage runs; their results are
    // loaded again when their row comes, so only one group of rows is held at a time.
    let done: Vec<bool> = p
        .tiling
        .tiles
        .iter()
        .map(|tile| load_tile(&p, tile).is_some())
        .collect();
    let reused = done.iter().filter(|d| **d).count();
    let learn_start = Instant::now();
    let global = if reused < n {
        Some(learn_global(&p, whole, &pool, obs)?)
    } else {
        None
    };
    let learn_s = learn_start.elapsed().as_secs_f64();
    let test = match &p.loaded.job.check.test {
        None => None,
        Some(t) => {
            let path = p.loaded.path.parent().unwrap_or(Path::new(".")).join(t);
            let pts = kerrain_io::xyz::read_points(&path)?;
            let noise_var = global
                .as_ref()
                .and_then(|g| g.noise_var())
                .unwrap_or(f64::NAN);
            Some(TestScore::new(path, &pts, &p.grid, &p.footprint, noise_var))
        }
    };
    let (grid, nodata) = (&p.grid, p.loaded.job.output.nodata);
    let mut output = RasterOutput::create(out.staging(), grid, p.loaded.crs, nodata, test)?;
    let written_tiles = AtomicUsize::new(0);
    let (mut predict_s, mut stitch_s) = (0.0, 0.0);
    obs.tiles_begin(n, reused);
    let mut stitcher = Stitcher::new(p.grid, p.tiling.overlap);
    let rows: Vec<&[Tile]> = p.tiling.rows().collect();
    // Groups of whole tile rows with enough tiles to keep every thread busy.
    let mut first = 0;
    while first < rows.len() {
        let mut last = first + 1;
        while last < rows.len()
            && rows[first..last].iter().map(|r| r.len()).sum::<usize>() < 8 * threads
        {
            last += 1;
        }
        let group: Vec<&Tile> = rows[first..last].iter().flat_map(|r| r.iter()).collect();
        let predict_start = Instant::now();
        let results: Vec<TileResult> = pool.install(|| {
            group
                .par_iter()
                .map(|&tile| -> Result<TileResult> {
                    let result = match load_tile(&p, tile) {
                        Some(t) => t,
                        None => {
                            let Some(global) = global.as_ref() else {
                                bail!(
                                    "tile {}: its checkpoint was valid when the run started and is not now",
                                    tile.id
                                );
                            };
                            let t = compute_tile(&p, global, tile)?;
                            let path = checkpoint::path(out_dir, tile.id);
                            kerrain_io::write_atomic(&path, |w| {
                                w.write_all(&checkpoint::encode(&t))
                            })?;
                            outputs::kill_after_tiles(
                                written_tiles.fetch_add(1, Ordering::SeqCst) + 1,
                            );
                            t
                        }
                    };
                    obs.tile_done(tile.id, result.points as usize);
                    Ok(result)
                })
                .collect::<Result<Vec<_>>>()
        })?;
        predict_s += predict_start.elapsed().as_secs_f64();
        let stitch_start = Instant::now();
        for (tile, r) in group.iter().zip(&results) {
            stitcher.add(tile, &r.mean, &r.var);
        }
        // Rows above the next group's windows are final.
        let end = rows.get(last).map_or(p.grid.rows, |r| r[0].window[0]);
        output.push(&stitcher.take_rows(end))?;
        stitch_s += stitch_start.elapsed().as_secs_f64();
        first = last;
    }
    obs.tiles_end();
    let disagreement = stitcher.disagreement();
    let write_start = Instant::now();
    let written = output.finish(out.staging(), &p.grid)?;
    let write_s = write_start.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "job": p.loaded.path.display().to_string(),
        "input": p.loaded.input.display().to_string(),
        "points_read": p.counts.read,
        "points_kept": p.counts.kept,
        "points_reduced": p.points.len(),
        "grid": {"cols": p.grid.cols, "rows": p.grid.rows, "resolution": p.grid.resolution,
                 "extent": p.grid.extent(), "crs": p.loaded.job.output.crs},
        "cells_with_value": written.valid,
        "cells_nodata": p.grid.len() - written.valid,
        "tiles": n,
        "tiles_reused": reused,
        "support_radius_m": p.support,
        "buffer_m": p.tiling.buffer,
        "overlap_cells": p.tiling.overlap,
        "max_overlap_disagreement_m": disagreement,
        "p99_overlap_disagreement_m": stitcher.disagreement_quantile(0.99),
        "method": p.loaded.method.name(),
        "test": written.test,
        "peak_rss_mb": peak_rss_mb(),
        "seconds": {"ingest": p.ingest_s, "learn": learn_s, "predict": predict_s, "stitch": stitch_s,
                    "write": write_s, "total": total.elapsed().as_secs_f64()},
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    kerrain_io::write_atomic(&out.staging().join("report.json"), |w| {
        w.write_all(text.as_bytes())
    })?;
    out.commit()?;
    obs.line(&format!(
        "run: wrote {} ({} of {} cells with a value; {} tiles reused; max overlap disagreement {:.4} m)",
        out_dir.display(),
        written.valid,
        p.grid.len(),
        reused,
        disagreement
    ));
    Ok(())
}

/// The tile's checkpoint, if it is complete and belongs to this job.
fn load_tile(p: &Plan, tile: &Tile) -> Option<TileResult> {
    let cells = tile.window_grid(&p.grid).len();
    let path = checkpoint::path(&p.loaded.out_dir, tile.id);
    checkpoint::load(&path, tile.id, p.fingerprint, cells)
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

/// `kerrain status`: how many tiles of the job are done, as one line.
pub fn status(job: &Path, out: Option<&Path>) -> Result<String> {
    let (p, _) = plan(job, out)?;
    let done = p
        .tiling
        .tiles
        .iter()
        .filter(|t| load_tile(&p, t).is_some())
        .count();
    Ok(format!(
        "{}: {done} of {} tiles done, {} pending",
        job.display(),
        p.tiling.tiles.len(),
        p.tiling.tiles.len() - done
    ))
}
