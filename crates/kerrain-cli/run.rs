//! `kerrain run JOB` and `kerrain status JOB`: a job file names the input, the raster and
//! the model; the run ingests, partitions, predicts tile by tile (rayon across tiles, each
//! tile checkpointed), stitches and writes `elevation.tif`, `variance.tif` and `report.json`.
//!
//! Resumable: a tile whose checkpoint carries this job's fingerprint (input bytes, job and
//! model settings, kerrain version) is loaded, not recomputed; a truncated, foreign or stale
//! checkpoint is recomputed. Deterministic: tiles are independent and stitched in id order,
//! so the thread count does not change a byte.

use std::io::IsTerminal;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use kerrain_geom::{ConvexHull, GridIndex, RasterGrid};
use kerrain_io::geotiff::Epsg;
use kerrain_io::mcap::{McapOptions, Rigid};
use kerrain_model::{predict, GlobalFit, Method, ModelConfig, TrainingSet};
use kerrain_tiles::{Stitcher, Tile, Tiling};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, TileResult};
use crate::cli::{RunArgs, StatusArgs};
use crate::ingest::{ingest, IngestCounts, IngestOptions};
use crate::outputs::{self, peak_rss_mb, OutputDir, RasterOutput};
use crate::predict::StderrProgress;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub input: InputSection,
    #[serde(default)]
    pub mls: MlsSection,
    pub output: OutputSection,
    #[serde(default)]
    pub model: ModelSection,
    #[serde(default)]
    pub tiling: TilingSection,
    #[serde(default)]
    pub check: CheckSection,
}

/// Held-out points to score the written raster against (report.json `test`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckSection {
    /// `x y z` points, relative to the job file; each is scored at the cell holding it.
    pub test: Option<PathBuf>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSection {
    /// `.xyz`/`.txt`/`.csv`, `.las`/`.laz`, `.mcap`; relative to the job file.
    pub path: PathBuf,
    #[serde(default)]
    pub classes: Vec<u8>,
    #[serde(default = "default_drop_classes")]
    pub drop_classes: Vec<u8>,
    /// MCAP topics (default: every PointCloud2 topic).
    #[serde(default)]
    pub topics: Vec<String>,
    /// MCAP: bring clouds into this frame with /tf and /tf_static.
    pub frame: Option<String>,
    /// MCAP: a fixed transform `[tx, ty, tz, qx, qy, qz, qw]` applied after TF.
    pub transform: Option<[f64; 7]>,
}

fn default_drop_classes() -> Vec<u8> {
    vec![7, 18]
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlsSection {
    pub cell: f64,
    pub level_gap: Option<f64>,
    /// `lowest` (default), `mean` or `median`: what a cell's lowest level reduces to.
    pub statistic: crate::cli::Statistic,
}

impl Default for MlsSection {
    fn default() -> Self {
        Self {
            cell: 0.1,
            level_gap: None,
            statistic: crate::cli::Statistic::Lowest,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Relative to the job file; `--out` overrides it.
    pub dir: PathBuf,
    pub resolution: f64,
    /// `EPSG:n`.
    pub crs: String,
    /// `[xmin, ymin, xmax, ymax]`; default: the points' bounds snapped to the grid.
    pub extent: Option<[f64; 4]>,
    #[serde(default = "default_nodata")]
    pub nodata: f32,
    /// Metres: cells farther than this from every point are NoData. Default: none; with the
    /// default model every cell inside the points' convex hull (or within the support
    /// radius of a point) gets a value, with other methods those within the support radius.
    pub max_gap: Option<f64>,
    /// `cog` (default: Cloud-Optimized GeoTIFF with overviews) or `gtiff` (no overviews).
    #[serde(default)]
    pub format: kerrain_io::geotiff::Layout,
    /// Also write `std.tif`, the standard deviation (m).
    #[serde(default)]
    pub std: bool,
}

fn default_nodata() -> f32 {
    -9999.0
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// A model file (e.g. `configs/paper-synthetic.toml`), relative to the job file.
    pub preset: Option<PathBuf>,
    /// Default `adaptive`.
    pub method: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TilingSection {
    /// Core side (m).
    pub core: f64,
    /// Metres of points beyond each tile window; default and minimum: the support radius.
    pub buffer: Option<f64>,
    /// Threads across tiles; 0 = all cores.
    pub threads: usize,
}

impl Default for TilingSection {
    fn default() -> Self {
        Self {
            core: 25.6,
            buffer: None,
            threads: 0,
        }
    }
}

/// The 1-based line of the value of `section.key` in the job text, from the TOML parser's
/// spans (so a key given in an inline table or as a dotted key is found too), for error
/// messages; `None` when the text does not set it.
fn line_of(text: &str, section: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let value = doc.get_ref().get(section)?.get_ref().get(key)?;
    Some(text[..value.span().start].matches('\n').count() + 1)
}

/// `path:line: section.key: message`, or `path: section.key: message` when the job text
/// does not set the key.
fn key_error(path: &Path, text: &str, section: &str, key: &str, msg: &str) -> anyhow::Error {
    match line_of(text, section, key) {
        Some(line) => anyhow::anyhow!("{}:{line}: {section}.{key}: {msg}", path.display()),
        None => anyhow::anyhow!("{}: {section}.{key}: {msg}", path.display()),
    }
}

/// A job with everything resolved: paths, model, grid inputs.
struct Loaded {
    job: Job,
    text: String,
    path: PathBuf,
    input: PathBuf,
    out_dir: PathBuf,
    model: ModelConfig,
    model_text: String,
    method: Method,
    crs: Epsg,
}

fn load(path: &Path, out: Option<&Path>) -> Result<Loaded> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read job file", path.display()))?;
    let job: Job = toml::from_str(&text).map_err(|e| crate::config::toml_error(path, &e))?;
    let here = path.parent().unwrap_or(Path::new("."));
    let err = |section: &str, key: &str, msg: String| key_error(path, &text, section, key, &msg);
    let o = &job.output;
    if !(o.resolution > 0.0 && o.resolution.is_finite()) {
        return Err(err(
            "output",
            "resolution",
            format!("must be positive, got {}", o.resolution),
        ));
    }
    if let Some(e) = o.extent {
        if !(e[0] < e[2] && e[1] < e[3]) {
            return Err(err(
                "output",
                "extent",
                format!("needs xmin < xmax and ymin < ymax, got {e:?}"),
            ));
        }
    }
    let crs = Epsg::parse(&o.crs).ok_or_else(|| {
        err(
            "output",
            "crs",
            format!(
                "'{}' is neither EPSG:n nor WKT naming its EPSG code (AUTHORITY[\"EPSG\",n] or ID[\"EPSG\",n])",
                o.crs
            ),
        )
    })?;
    if !(job.mls.cell > 0.0 && job.mls.cell.is_finite()) {
        return Err(err(
            "mls",
            "cell",
            format!("must be positive, got {}", job.mls.cell),
        ));
    }
    if !(job.tiling.core > 0.0 && job.tiling.core.is_finite()) {
        return Err(err(
            "tiling",
            "core",
            format!("must be positive, got {}", job.tiling.core),
        ));
    }
    let (model, model_text) = match &job.model.preset {
        Some(p) => {
            let p = here.join(p);
            let m =
                crate::config::load(Some(&p)).map_err(|e| err("model", "preset", e.to_string()))?;
            (m, std::fs::read_to_string(&p).unwrap_or_default())
        }
        None => (ModelConfig::default(), String::new()),
    };
    let method: Method = match &job.model.method {
        Some(m) => m.parse().map_err(|e: String| err("model", "method", e))?,
        None => Method::TwoScale,
    };
    crate::checks::job(&job, here).map_err(|e| err(e.section, e.key, e.message))?;
    let input = here.join(&job.input.path);
    if !input.is_file() {
        return Err(err(
            "input",
            "path",
            format!("{} is not a readable file", input.display()),
        ));
    }
    let out_dir = out.map_or_else(|| here.join(&o.dir), Path::to_path_buf);
    Ok(Loaded {
        job,
        text,
        path: path.to_path_buf(),
        input,
        out_dir,
        model,
        model_text,
        method,
        crs,
    })
}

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

/// Tile progress: an indicatif bar (tiles, points, ETA) when stderr is a terminal, one
/// plain line per finished tile otherwise (logs, CI).
struct TileProgress {
    bar: Option<ProgressBar>,
    total: usize,
    reused: usize,
    done: AtomicUsize,
    points: AtomicUsize,
    start: Instant,
}

impl TileProgress {
    fn new(total: usize, reused: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "kerrain: {bar:40} {pos}/{len} tiles, {msg} points, {elapsed} elapsed, ETA {eta}",
                )
                .expect("valid template"),
            );
            bar
        });
        Self {
            bar,
            total,
            reused,
            done: AtomicUsize::new(0),
            points: AtomicUsize::new(0),
            start: Instant::now(),
        }
    }

    fn tile_done(&self, id: usize, points: usize) {
        let k = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        let pts = self.points.fetch_add(points, Ordering::Relaxed) + points;
        match &self.bar {
            Some(bar) => {
                bar.set_message(pts.to_string());
                bar.inc(1);
            }
            None => {
                // ETA from the tiles computed so far (reused ones cost nothing).
                let computed = k.saturating_sub(self.reused).max(1) as f64;
                let eta = self.start.elapsed().as_secs_f64() / computed * (self.total - k) as f64;
                eprintln!(
                    "kerrain: tile {k}/{} done (id {id}, {points} points; {pts} so far), ETA {eta:.0} s",
                    self.total
                );
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The global stage: what the model learns once from all points, so that every tile
/// predicts with the same model and tiles differ only by conditioning on their own points.
/// Its independent parts run on the job's pool (`pool`), with the same result for any
/// thread count.
fn learn_global(p: &Plan, whole: TrainingSet, pool: &rayon::ThreadPool) -> Result<GlobalFit> {
    let input = p.loaded.input.display();
    let par = kerrain_model::Par::rayon(pool.current_num_threads());
    pool.install(|| {
        GlobalFit::learn(
            &whole,
            p.loaded.method,
            &p.loaded.model,
            &StderrProgress::new(),
            par,
        )
    })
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

pub fn run(a: &RunArgs) -> Result<()> {
    let total = Instant::now();
    let (p, whole) = plan(&a.job, a.out.as_deref())?;
    let out_dir = &p.loaded.out_dir;
    if let Some(t) = a.threads {
        crate::checks::threads("", "", t)
            .map_err(|e| anyhow::anyhow!("--threads: {}", e.message))?;
    }
    let out = OutputDir::open(out_dir)?;
    let threads = a.threads.unwrap_or(p.loaded.job.tiling.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("thread pool")?;
    let n = p.tiling.tiles.len();
    eprintln!(
        "kerrain: run: {} points ({} read), grid {} x {} at {} m, {} tiles, buffer {:.2} m",
        p.points.len(),
        p.counts.read,
        p.grid.cols,
        p.grid.rows,
        p.grid.resolution,
        n,
        p.tiling.buffer
    );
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
    let spacing = whole.spacing();
    // The check needs the model's noise even when every tile is reused.
    let global = if reused < n || p.loaded.job.check.test.is_some() {
        Some(learn_global(&p, whole, &pool)?)
    } else {
        None
    };
    let learn_s = learn_start.elapsed().as_secs_f64();
    // The model's measurement noise (m2), as a new measurement's variance uses it; unknown
    // (null) when every tile was reused and the model not learned.
    let noise_variance = global.as_ref().and_then(|g| g.noise_var());
    let test = match &p.loaded.job.check.test {
        None => None,
        Some(t) => {
            let path = p.loaded.path.parent().unwrap_or(Path::new(".")).join(t);
            let pts = kerrain_io::xyz::read_points(&path)?;
            let noise_var = noise_variance.unwrap_or(f64::NAN);
            let training = (&p.points[..], spacing);
            Some(TestScore::new(
                path,
                &pts,
                &p.grid,
                &p.footprint,
                noise_var,
                training,
            ))
        }
    };
    let grid = &p.grid;
    let mut output = RasterOutput::create(
        out.staging(),
        grid,
        p.loaded.crs,
        &p.loaded.job.output,
        test,
    )?;
    let written_tiles = AtomicUsize::new(0);
    let (mut predict_s, mut stitch_s) = (0.0, 0.0);
    let progress = TileProgress::new(n, reused);
    let mut stitcher = Stitcher::new(p.grid, p.tiling.overlap);
    let mut tile_summaries = Vec::with_capacity(n);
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
        let results: Vec<(TileResult, Option<f64>)> = pool.install(|| {
            group
                .par_iter()
                .map(|&tile| -> Result<(TileResult, Option<f64>)> {
                    let start = Instant::now();
                    let mut seconds = None;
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
                            seconds = Some(start.elapsed().as_secs_f64());
                            t
                        }
                    };
                    progress.tile_done(tile.id, result.points as usize);
                    Ok((result, seconds))
                })
                .collect::<Result<Vec<_>>>()
        })?;
        predict_s += predict_start.elapsed().as_secs_f64();
        let stitch_start = Instant::now();
        for (tile, (r, seconds)) in group.iter().zip(&results) {
            stitcher.add(tile, &r.mean, &r.var);
            tile_summaries.push(kerrain_report::TileSummary {
                core: tile.core,
                points: r.points as usize,
                seconds: *seconds,
            });
        }
        // Rows above the next group's windows are final.
        let end = rows.get(last).map_or(p.grid.rows, |r| r[0].window[0]);
        output.push(&stitcher.take_rows(end))?;
        stitch_s += stitch_start.elapsed().as_secs_f64();
        first = last;
    }
    progress.finish();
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
        "model": {"noise_variance": noise_variance},
        "check": written.test,
        "peak_rss_mb": peak_rss_mb(),
        "seconds": {"ingest": p.ingest_s, "learn": learn_s, "predict": predict_s, "stitch": stitch_s,
                    "write": write_s, "total": total.elapsed().as_secs_f64()},
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    kerrain_io::write_atomic(&out.staging().join("report.json"), |w| {
        w.write_all(text.as_bytes())
    })?;
    let html = kerrain_report::html(&kerrain_report::ReportInputs {
        report: &report,
        job: &p.loaded.text,
        hillshade_png: &written.previews.hillshade,
        sd_png: &written.previews.sd,
        sd_max: written.previews.sd_max,
        cols: p.grid.cols,
        rows: p.grid.rows,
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
    eprintln!(
        "kerrain: run: wrote {} ({} of {} cells with a value; {} tiles reused; max overlap disagreement {:.4} m)",
        out_dir.display(),
        written.valid,
        p.grid.len(),
        reused,
        disagreement
    );
    Ok(())
}

/// The tile's checkpoint, if it is complete and belongs to this job.
fn load_tile(p: &Plan, tile: &Tile) -> Option<TileResult> {
    let cells = tile.window_grid(&p.grid).len();
    let path = checkpoint::path(&p.loaded.out_dir, tile.id);
    checkpoint::load(&path, tile.id, p.fingerprint, cells)
}

/// The held-out points of `check.test`, scored against the raster row by row as written
/// (report.json `check`: `kerrain_eval::check`).
pub struct TestScore {
    path: PathBuf,
    points: usize,
    /// `(row, col, z, inside the footprint, distance to the nearest training point in
    /// spacings)` of the points inside the grid, by row.
    cells: Vec<(usize, usize, f64, bool, f64)>,
    next: usize,
    /// Noise variance of the model (NaN when unknown): a held-out point is a new
    /// measurement, its variance the raster's plus the noise.
    noise_var: f64,
    /// Per scored point: map minus point, variance of a new measurement, distance.
    errors: Vec<f64>,
    variances: Vec<f64>,
    distances: Vec<f64>,
    in_footprint: usize,
    nodata_in_footprint: usize,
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
            cells,
            next: 0,
            noise_var,
            errors: Vec::new(),
            variances: Vec::new(),
            distances: Vec::new(),
            in_footprint: 0,
            nodata_in_footprint: 0,
        }
    }

    pub fn score_row(&mut self, r: usize, row: &[Option<(f64, f64)>]) {
        while let Some(&(_, pc, z, hull, d)) = self.cells.get(self.next).filter(|c| c.0 == r) {
            self.in_footprint += hull as usize;
            match row[pc] {
                Some((m, v)) => {
                    // The raster stores f32: score what a reader of the file gets.
                    self.errors.push(m as f32 as f64 - z);
                    self.variances.push(v as f32 as f64 + self.noise_var);
                    self.distances.push(d);
                }
                None => self.nodata_in_footprint += hull as usize,
            }
            self.next += 1;
        }
    }

    /// Each scored point's error and distance to the data (spacings).
    pub fn scored(&self) -> (Vec<f64>, Vec<f64>) {
        (self.errors.clone(), self.distances.clone())
    }

    pub fn report(self) -> serde_json::Value {
        use kerrain_eval::check;
        let mut out = serde_json::json!({"file": self.path.display().to_string(), "points": self.points,
                                         "in_footprint": self.in_footprint,
                                         "nodata_in_footprint": self.nodata_in_footprint});
        let accuracy = check::accuracy(&self.errors, &self.variances);
        let bands = check::by_distance(&self.errors, &self.variances, &self.distances);
        let fields = serde_json::to_value(accuracy).expect("plain numbers");
        out.as_object_mut()
            .expect("an object")
            .extend(fields.as_object().expect("an object").clone());
        out["by_distance"] = serde_json::to_value(bands).expect("plain numbers");
        out
    }
}

pub fn status(a: &StatusArgs) -> Result<()> {
    let (p, _) = plan(&a.job, a.out.as_deref())?;
    let done = p
        .tiling
        .tiles
        .iter()
        .filter(|t| load_tile(&p, t).is_some())
        .count();
    println!(
        "{}: {done} of {} tiles done, {} pending",
        a.job.display(),
        p.tiling.tiles.len(),
        p.tiling.tiles.len() - done
    );
    Ok(())
}
