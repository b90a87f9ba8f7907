//! The stages as commands over one job file and output directory: `plan`, `learn`,
//! `tiles` (one shard), `stitch`, `run` (all four in one process) and `status`. Each
//! takes the directory's lock (exclusive; shared for `tiles`, whose workers run side by
//! side), is idempotent (what is up to date is kept) and refuses what another job made.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::job::{load, Loaded};
use crate::learn::{self, Model, Reading};
use crate::outputs::DirLock;
use crate::plan::{self, Planned};
use crate::shard::Shard;
use crate::tiles::{self, TileState};
use crate::Observer;

/// The thread pool of a job: `threads` (the command line) or the job's `tiling.threads`;
/// 0 = all cores.
fn pool(loaded: &Loaded, threads: Option<usize>) -> Result<rayon::ThreadPool> {
    if let Some(t) = threads {
        crate::checks::threads("", "", t)
            .map_err(|e| anyhow::anyhow!("--threads: {}", e.message))?;
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(loaded.job.tiling.threads))
        .build()
        .context("thread pool")
}

/// The plan stage, up to date or written; the lock is taken only once the input has been
/// read (a job whose input fails leaves no directory behind).
fn planned(loaded: &Loaded, obs: &dyn Observer) -> Result<(Planned, DirLock)> {
    if let Some(p) = plan::current(loaded)? {
        let lock = DirLock::take(&loaded.out_dir, true)?;
        obs.line(&format!(
            "plan: up to date ({} points, {} tiles)",
            p.manifest.points,
            p.tiling.tiles.len()
        ));
        return Ok((p, lock));
    }
    let prepared = plan::prepare(loaded)?;
    let lock = DirLock::take(&loaded.out_dir, true)?;
    Ok((prepared.write(&loaded.out_dir, obs)?, lock))
}

/// `kerrain plan`.
pub fn plan_stage(job: &Path, out: Option<&Path>, obs: &dyn Observer) -> Result<()> {
    let loaded = load(job, out)?;
    planned(&loaded, obs)?;
    Ok(())
}

/// `kerrain learn`.
pub fn learn_stage(
    job: &Path,
    out: Option<&Path>,
    threads: Option<usize>,
    obs: &dyn Observer,
) -> Result<()> {
    let loaded = load(job, out)?;
    let pool = pool(&loaded, threads)?;
    let _lock = DirLock::take(&loaded.out_dir, true)?;
    let plan = Planned::for_job(&loaded)?;
    learn::learn(&loaded, &plan, &pool, obs)?;
    Ok(())
}

/// `kerrain tiles`: the tiles of `shard`.
pub fn tiles_stage(
    job: &Path,
    out: Option<&Path>,
    threads: Option<usize>,
    shard: Shard,
    obs: &dyn Observer,
) -> Result<()> {
    let loaded = load(job, out)?;
    let pool = pool(&loaded, threads)?;
    let _lock = DirLock::take(&loaded.out_dir, false)?;
    let plan = Planned::for_job(&loaded)?;
    let model = Model::for_job(&loaded, &plan, Reading::Whole)?;
    let done = tiles::tiles(&loaded, &plan, &model, shard, &pool, obs)?;
    obs.line(&format!(
        "tiles: shard {shard}: {} tiles, {} computed, {} reused ({:.1} s)",
        done.tiles, done.computed, done.reused, done.seconds
    ));
    Ok(())
}

/// `kerrain stitch`.
pub fn stitch_stage(
    job: &Path,
    out: Option<&Path>,
    threads: Option<usize>,
    obs: &dyn Observer,
) -> Result<()> {
    let started = Instant::now();
    let loaded = load(job, out)?;
    let pool = pool(&loaded, threads)?;
    let lock = DirLock::take(&loaded.out_dir, true)?;
    let plan = Planned::for_job(&loaded)?;
    let model = Model::for_job(&loaded, &plan, Reading::Head)?;
    crate::stitch::stitch(&loaded, &plan, &model, lock, &pool, None, started, obs)
}

/// `kerrain run`: plan, learn, every tile and stitch in one process, each stage skipped
/// where it is up to date; the same files, so the same rasters, as the stages run one by
/// one with any number of shards.
pub fn run(
    job: &Path,
    out: Option<&Path>,
    threads: Option<usize>,
    obs: &dyn Observer,
) -> Result<()> {
    let started = Instant::now();
    let loaded = load(job, out)?;
    let pool = pool(&loaded, threads)?;
    let (plan, lock) = planned(&loaded, obs)?;
    let model = learn::learn(&loaded, &plan, &pool, obs)?;
    let done = tiles::tiles(&loaded, &plan, &model, Shard::ALL, &pool, obs)?;
    crate::stitch::stitch(
        &loaded,
        &plan,
        &model,
        lock,
        &pool,
        Some(&done),
        started,
        obs,
    )
}

/// `kerrain status`: per stage, and per tile, done, missing or stale, from the output
/// directory alone (the input is not read; its size and modification time tell whether
/// the plan is stale).
pub fn status(job: &Path, out: Option<&Path>) -> Result<String> {
    let loaded = load(job, out)?;
    let name = job.display();
    let mut lines = Vec::new();
    let Some(plan) = Planned::read(&loaded.out_dir)? else {
        lines.push(format!("{name}: plan: missing"));
        lines.push(format!("{name}: learn: missing"));
        lines.push(format!("{name}: tiles: none planned"));
        lines.push(format!("{name}: stitch: missing"));
        return Ok(lines.join("\n"));
    };
    let n = plan.tiling.tiles.len();
    if plan.manifest.key != plan::plan_key(&loaded)? || !plan.keeps(&loaded) {
        lines.push(format!(
            "{name}: plan: stale (another job, or {} changed since)",
            loaded.input.display()
        ));
    } else {
        lines.push(format!(
            "{name}: plan: done ({} points, {n} tiles)",
            plan.manifest.points
        ));
    }
    let model = Model::read(&loaded.out_dir, Reading::Head).ok().flatten();
    let Some(model) = model.filter(|m| m.is_for(&loaded, &plan)) else {
        lines.push(format!("{name}: learn: missing or stale"));
        lines.push(format!(
            "{name}: 0 of {n} tiles done, {n} pending (no model)"
        ));
        lines.push(format!("{name}: stitch: pending"));
        return Ok(lines.join("\n"));
    };
    lines.push(format!("{name}: learn: done (model {:016x})", model.hash));
    let states = tiles::states(&loaded, &plan, &model)?;
    let of = |s: TileState| -> Vec<String> {
        states
            .iter()
            .enumerate()
            .filter(|(_, t)| t.0 == s)
            .map(|(i, _)| i.to_string())
            .collect()
    };
    let (missing, stale) = (of(TileState::Missing), of(TileState::Stale));
    let done = n - missing.len() - stale.len();
    lines.push(format!(
        "{name}: {done} of {n} tiles done, {} pending ({} missing, {} stale)",
        n - done,
        missing.len(),
        stale.len()
    ));
    if !missing.is_empty() {
        lines.push(format!("{name}: missing tiles: {}", missing.join(" ")));
    }
    if !stale.is_empty() {
        lines.push(format!("{name}: stale tiles: {}", stale.join(" ")));
    }
    let keys: Vec<u64> = states.iter().map(|s| s.1).collect();
    let report = std::fs::read_to_string(loaded.out_dir.join("report.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let current = done == n
        && report.is_some_and(|r| {
            r["set_key"].as_str() == Some(crate::stitch::set_key(&loaded, &keys).as_str())
        });
    lines.push(format!(
        "{name}: stitch: {}",
        if current { "done" } else { "pending" }
    ));
    Ok(lines.join("\n"))
}
