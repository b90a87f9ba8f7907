//! The tiles stage: each tile of a shard predicted from its own bucket of points with the
//! saved model, and checkpointed (`tiles/tile-NNNNN.bin`, temp + rename) as soon as it is
//! done. A tile's checkpoint key is made of what decides its result: its points (with the
//! buffer), its window, the saved model's hash, [`MODEL_REVISION`], the support radius,
//! `output.max_gap` and which of its cells lie in the footprint; output-only settings (crs, nodata, `[check]`,
//! threads, previews) are not in it, so changing them reuses every tile.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context, Result};
use kerrain_geom::{ConvexHull, GridIndex, RasterGrid};
use kerrain_model::{fingerprint, predict, Method, MODEL_REVISION};
use kerrain_tiles::Tile;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, TileResult};
use crate::job::{key_error, Loaded};
use crate::learn::Model;
use crate::plan::Planned;
use crate::shard::{self, Shard};
use crate::{outputs, Observer};

/// Tile core side and overlap (cells) and buffer (m) of `loaded`'s job for the model's
/// `support` radius: the buffer defaults to the support radius and may not be below it
/// (a tile then sees every point that its cells' predictions reach); neighbouring windows
/// overlap by a quarter of it.
pub fn tiling_of(loaded: &Loaded, support: f64) -> Result<(usize, usize, f64)> {
    let j = &loaded.job;
    let res = j.output.resolution;
    let buffer = match j.tiling.buffer {
        Some(b) if b < support => {
            let msg = format!(
                "{b} m is below the support radius {support:.3} m (the model's taper radius)"
            );
            return Err(key_error(
                &loaded.path,
                &loaded.text,
                "tiling",
                "buffer",
                &msg,
            ));
        }
        Some(b) => b,
        None => support,
    };
    let core = ((j.tiling.core / res).round() as usize).max(1);
    let overlap = ((0.25 * support / res).ceil() as usize).max(1);
    Ok((core, overlap, buffer))
}

/// Everything a tile's result depends on besides its points and the model.
struct TileContext<'a> {
    loaded: &'a Loaded,
    plan: &'a Planned,
    model: &'a Model,
}

/// The checkpoint key of `tile` with `points`.
fn tile_key(c: &TileContext, tile: &Tile, points: &[[f64; 3]]) -> u64 {
    tile_key_at(c, tile, points, MODEL_REVISION)
}

/// [`tile_key`] as a model of `revision` would make it.
fn tile_key_at(c: &TileContext, tile: &Tile, points: &[[f64; 3]], revision: u32) -> u64 {
    let mut pts = Vec::with_capacity(points.len() * 24);
    for v in points.iter().flatten() {
        pts.extend(v.to_le_bytes());
    }
    let m = &c.plan.manifest;
    let setting = format!(
        "{revision}|{:016x}|{:?}|{:?}|{:?}|{:?}|{:?}",
        c.model.hash, tile.window, m.extent, m.resolution, m.support, c.loaded.job.output.max_gap
    );
    // The footprint only as far as it decides the window's cells, so that the footprint
    // growing elsewhere keeps the tile.
    let window = tile.window_grid(&c.plan.grid);
    let inside: Vec<u8> = in_footprint(&c.plan.footprint, &window)
        .into_iter()
        .map(u8::from)
        .collect();
    fingerprint(&[&pts, setting.as_bytes(), &inside])
}

/// Whether each cell centre of `window` (row-major) lies in `footprint`: all of them at
/// once when the hull holds the centres' box, else cell by cell.
fn in_footprint(footprint: &ConvexHull, window: &RasterGrid) -> Vec<bool> {
    let cells = window.rows * window.cols;
    if cells == 0 {
        return Vec::new();
    }
    let (first, last) = (
        window.centre(0, 0),
        window.centre(window.rows - 1, window.cols - 1),
    );
    if footprint.holds_box([first[0], last[1]], [last[0], first[1]]) {
        return vec![true; cells];
    }
    (0..window.rows)
        .flat_map(|r| (0..window.cols).map(move |col| (r, col)))
        .map(|(r, col)| footprint.contains(window.centre(r, col)))
        .collect()
}

/// The mean and variance of `tile`'s window from its `points`: cells within the support
/// radius of a point and (for methods that fill gaps) every cell of the footprint get a
/// value; `output.max_gap` masks those farther from the data (NaN = no value).
fn compute_tile(c: &TileContext, tile: &Tile, pts: &[[f64; 3]], key: u64) -> Result<TileResult> {
    let (plan, global) = (c.plan, c.model.fit());
    let method = c.loaded.method;
    let support = plan.manifest.support;
    let window = tile.window_grid(&plan.grid);
    let cells = window.len();
    let mut result = TileResult::empty(tile.id as u32, key, pts.len() as u32, cells);
    let centres: Vec<[f64; 2]> = (0..window.rows)
        .flat_map(|r| (0..window.cols).map(move |c| (r, c)))
        .map(|(r, c)| window.centre(r, c))
        .collect();
    let fills_gaps = method == Method::TwoScale;
    let xy: Vec<[f64; 2]> = pts.iter().map(|q| [q[0], q[1]]).collect();
    let index = GridIndex::new(&xy, support / 4.0);
    let max_gap = c.loaded.job.output.max_gap.unwrap_or(f64::INFINITY);
    let inside = in_footprint(&plan.footprint, &window);
    let near: Vec<bool> = centres
        .iter()
        .map(|&q| index.any_within(q, support))
        .collect();
    let wanted: Vec<bool> = centres
        .iter()
        .zip(&near)
        .zip(&inside)
        .map(|((&q, &near), &inside)| {
            let kept = near && (max_gap >= support || index.any_within(q, max_gap));
            kept || (fills_gaps && max_gap > support && inside)
        })
        .collect();
    let queries: Vec<[f64; 2]> = centres
        .iter()
        .zip(&wanted)
        .filter(|(_, w)| **w)
        .map(|(q, _)| *q)
        .collect();
    if queries.is_empty() {
        return Ok(result);
    }
    let out = match global.part(pts) {
        Ok(train) => Some(
            predict(&train, Some(global), &queries, method, &c.loaded.model)
                .with_context(|| format!("tile {}", tile.id))?,
        ),
        Err(_) => global
            .predict_without_points(pts, &queries, support)
            .with_context(|| format!("tile {}", tile.id))?,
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
        if near[cell] {
            result.set_near(cell);
        }
    }
    Ok(result)
}

/// A tile's state in the output directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TileState {
    Done,
    /// A checkpoint of other points, model, revision or settings (or damaged).
    Stale,
    Missing,
}

/// The state and checkpoint key of every tile of the plan with `model` (reads each
/// tile's bucket, never the input).
pub fn states(loaded: &Loaded, plan: &Planned, model: &Model) -> Result<Vec<(TileState, u64)>> {
    states_at(loaded, plan, model, MODEL_REVISION)
}

/// [`states`] as a kerrain of model `revision` would see them.
pub fn states_at(
    loaded: &Loaded,
    plan: &Planned,
    model: &Model,
    revision: u32,
) -> Result<Vec<(TileState, u64)>> {
    let c = TileContext {
        loaded,
        plan,
        model,
    };
    plan.tiling
        .tiles
        .iter()
        .map(|tile| {
            let key = tile_key_at(&c, tile, &plan.tile_points(tile)?, revision);
            let path = checkpoint::path(&plan.dir, tile.id);
            if !path.exists() {
                return Ok((TileState::Missing, key));
            }
            let cells = tile.window_grid(&plan.grid).len();
            let state = match checkpoint::load(&path, tile.id, key, cells) {
                Some(_) => TileState::Done,
                None => TileState::Stale,
            };
            Ok((state, key))
        })
        .collect()
}

/// Loads `tile`'s checkpoint if it is this plan's and model's.
pub fn load_tile(
    loaded: &Loaded,
    plan: &Planned,
    model: &Model,
    tile: &Tile,
) -> Result<Option<TileResult>> {
    let c = TileContext {
        loaded,
        plan,
        model,
    };
    let key = tile_key(&c, tile, &plan.tile_points(tile)?);
    let cells = tile.window_grid(&plan.grid).len();
    Ok(checkpoint::load(
        &checkpoint::path(&plan.dir, tile.id),
        tile.id,
        key,
        cells,
    ))
}

/// What a worker records about its shard (`shards/I-of-N.json`): its tiles, and whether
/// it finished them; `stitch` names the shards of missing tiles from these.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShardRecord {
    pub index: usize,
    pub count: usize,
    pub tiles: Vec<usize>,
    pub finished: bool,
}

pub fn shard_record_path(out: &Path, s: Shard) -> PathBuf {
    out.join("shards")
        .join(format!("{}-of-{}.json", s.index, s.count))
}

fn write_record(out: &Path, r: &ShardRecord) -> Result<()> {
    let path = shard_record_path(
        out,
        Shard {
            index: r.index,
            count: r.count,
        },
    );
    std::fs::create_dir_all(path.parent().expect("a parent"))?;
    let text = serde_json::to_string(r)? + "\n";
    kerrain_io::write_atomic(&path, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}

/// What the tiles stage did.
pub struct TilesDone {
    pub tiles: usize,
    pub computed: usize,
    pub reused: usize,
    pub seconds: f64,
}

/// The tiles of `shard`: those without a valid checkpoint are computed on `pool` and
/// checkpointed; the others are left as they are.
pub fn tiles(
    loaded: &Loaded,
    plan: &Planned,
    model: &Model,
    shard: Shard,
    pool: &rayon::ThreadPool,
    obs: &dyn Observer,
) -> Result<TilesDone> {
    let start = std::time::Instant::now();
    model.check_for(loaded)?;
    let owner = shard::assign(&plan.tile_counts(), shard.count);
    let mine: Vec<&Tile> = plan
        .tiling
        .tiles
        .iter()
        .filter(|t| owner[t.id] == shard.index)
        .collect();
    let mut record = ShardRecord {
        index: shard.index,
        count: shard.count,
        tiles: mine.iter().map(|t| t.id).collect(),
        finished: false,
    };
    if shard.count > 1 {
        write_record(&plan.dir, &record)?;
    }
    std::fs::create_dir_all(plan.dir.join("tiles"))?;
    let c = TileContext {
        loaded,
        plan,
        model,
    };
    // The tiles without a valid checkpoint (each bucket is read again when its tile is
    // computed, so only the tiles in flight hold points).
    let todo: Vec<&Tile> = mine
        .iter()
        .map(|&tile| -> Result<Option<&Tile>> {
            let key = tile_key(&c, tile, &plan.tile_points(tile)?);
            let cells = tile.window_grid(&plan.grid).len();
            let path = checkpoint::path(&plan.dir, tile.id);
            Ok(checkpoint::load(&path, tile.id, key, cells)
                .is_none()
                .then_some(tile))
        })
        .filter_map(Result::transpose)
        .collect::<Result<_>>()?;
    let reused = mine.len() - todo.len();
    obs.tiles_begin(mine.len(), reused);
    for &tile in &mine {
        if !todo.iter().any(|t| t.id == tile.id) {
            obs.tile_done(tile.id, plan.manifest.buckets[tile.id].count as usize);
        }
    }
    let written = AtomicUsize::new(0);
    pool.install(|| {
        todo.par_iter()
            .map(|&tile| -> Result<()> {
                let pts = plan.tile_points(tile)?;
                let key = tile_key(&c, tile, &pts);
                let t = compute_tile(&c, tile, &pts, key)?;
                let path = checkpoint::path(&plan.dir, tile.id);
                kerrain_io::write_atomic(&path, |w| w.write_all(&checkpoint::encode(&t)))?;
                outputs::kill_after_tiles(written.fetch_add(1, Ordering::SeqCst) + 1);
                obs.tile_done(tile.id, pts.len());
                Ok(())
            })
            .collect::<Result<Vec<()>>>()
    })?;
    obs.tiles_end();
    if shard.count > 1 {
        record.finished = true;
        write_record(&plan.dir, &record)?;
    }
    Ok(TilesDone {
        tiles: mine.len(),
        computed: todo.len(),
        reused,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Missing or stale tiles as an error naming them and the shards that own them (from the
/// workers' records, else from `count` shards when given).
pub fn missing_error(plan: &Planned, states: &[TileState]) -> Result<()> {
    let bad: Vec<usize> = states
        .iter()
        .enumerate()
        .filter(|(_, s)| **s != TileState::Done)
        .map(|(i, _)| i)
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    let records = shard_records(&plan.dir);
    let mut owners: Vec<String> = Vec::new();
    // The records of the most recent shard count that names these tiles.
    let count = records.iter().map(|(r, _)| r.count).next();
    if let Some(n) = count {
        let owner = shard::assign(&plan.tile_counts(), n);
        let mut shards: Vec<usize> = bad.iter().map(|&t| owner[t]).collect();
        shards.dedup();
        shards.sort_unstable();
        shards.dedup();
        for s in shards {
            let state = records
                .iter()
                .find(|(r, _)| r.count == n && r.index == s)
                .map_or("no record: not started", |(r, _)| {
                    if r.finished {
                        "finished, tiles since stale"
                    } else {
                        "started, not finished"
                    }
                });
            let tiles: Vec<String> = bad
                .iter()
                .filter(|&&t| owner[t] == s)
                .map(|t| t.to_string())
                .collect();
            owners.push(format!(
                "shard {s}/{n} ({state}): tiles {}",
                tiles.join(", ")
            ));
        }
    }
    let list: Vec<String> = bad.iter().map(|t| t.to_string()).collect();
    let owned = if owners.is_empty() {
        String::new()
    } else {
        format!("; {}", owners.join("; "))
    };
    bail!(
        "{}: {} of {} tiles missing or stale: {}{owned}; run `kerrain tiles` for them (nothing written)",
        plan.dir.display(),
        bad.len(),
        states.len(),
        list.join(", ")
    )
}

/// The workers' shard records, the most recently written first.
fn shard_records(out: &Path) -> Vec<(ShardRecord, std::time::SystemTime)> {
    let mut found: Vec<(ShardRecord, std::time::SystemTime)> =
        std::fs::read_dir(out.join("shards"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let time = e.metadata().ok()?.modified().ok()?;
                let text = std::fs::read_to_string(e.path()).ok()?;
                Some((serde_json::from_str(&text).ok()?, time))
            })
            .collect();
    found.sort_by_key(|r| std::cmp::Reverse(r.1));
    found
}

/// A fit for another method or config than the job's, as the tile stage's error.
impl Model {
    pub fn check_for(&self, loaded: &Loaded) -> Result<()> {
        self.head
            .check_for(loaded.method, &loaded.model)
            .with_context(|| {
                format!(
                    "{}: cannot compute tiles of {} with it; run `kerrain learn {}` again",
                    self.path.display(),
                    loaded.path.display(),
                    loaded.path.display()
                )
            })
    }
}
