//! The job commands (`run`, `plan`, `learn`, `tiles`, `stitch`, `status`; the stages
//! themselves are `kerrain_pipeline::run`): their arguments, and progress drawn as an
//! indicatif bar on a terminal, plain lines otherwise.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use kerrain_model::Progress;
use kerrain_pipeline::shard::Shard;
use kerrain_pipeline::Observer;

use crate::cli::{RunArgs, StatusArgs, TilesArgs};
use crate::predict::StderrProgress;

pub fn run(a: &RunArgs) -> Result<()> {
    kerrain_pipeline::run::run(&a.job, a.out.as_deref(), a.threads, &TileProgress::new())
}

pub fn plan(a: &StatusArgs) -> Result<()> {
    kerrain_pipeline::run::plan_stage(&a.job, a.out.as_deref(), &TileProgress::new())
}

pub fn learn(a: &RunArgs) -> Result<()> {
    kerrain_pipeline::run::learn_stage(&a.job, a.out.as_deref(), a.threads, &TileProgress::new())
}

pub fn tiles(a: &TilesArgs) -> Result<()> {
    let explicit = a.shard.as_deref().map(Shard::parse).transpose()?;
    let shard = Shard::from_env(explicit, a.shard_count)?;
    let r = &a.run;
    kerrain_pipeline::run::tiles_stage(
        &r.job,
        r.out.as_deref(),
        r.threads,
        shard,
        &TileProgress::new(),
    )
}

pub fn stitch(a: &RunArgs) -> Result<()> {
    kerrain_pipeline::run::stitch_stage(&a.job, a.out.as_deref(), a.threads, &TileProgress::new())
}

pub fn status(a: &StatusArgs) -> Result<()> {
    println!(
        "{}",
        kerrain_pipeline::run::status(&a.job, a.out.as_deref())?
    );
    Ok(())
}

/// Tile progress: an indicatif bar (tiles, points, ETA) when stderr is a terminal, one
/// plain line per finished tile otherwise (logs, CI); the model's messages as
/// timestamped lines.
pub struct TileProgress {
    model: StderrProgress,
    bar: Mutex<Option<ProgressBar>>,
    total: AtomicUsize,
    reused: AtomicUsize,
    done: AtomicUsize,
    points: AtomicUsize,
    start: Mutex<Instant>,
}

impl TileProgress {
    pub fn new() -> Self {
        Self {
            model: StderrProgress::new(),
            bar: Mutex::new(None),
            total: AtomicUsize::new(0),
            reused: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            points: AtomicUsize::new(0),
            start: Mutex::new(Instant::now()),
        }
    }
}

impl Progress for TileProgress {
    fn message(&self, msg: &str) {
        self.model.message(msg);
    }
}

impl Observer for TileProgress {
    fn line(&self, msg: &str) {
        eprintln!("kerrain: {msg}");
    }

    fn tiles_begin(&self, total: usize, reused: usize) {
        self.total.store(total, Ordering::Relaxed);
        self.reused.store(reused, Ordering::Relaxed);
        self.done.store(0, Ordering::Relaxed);
        self.points.store(0, Ordering::Relaxed);
        *self.start.lock().expect("not poisoned") = Instant::now();
        *self.bar.lock().expect("not poisoned") = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "kerrain: {bar:40} {pos}/{len} tiles, {msg} points, {elapsed} elapsed, ETA {eta}",
                )
                .expect("valid template"),
            );
            bar
        });
    }

    fn tile_done(&self, id: usize, points: usize) {
        let k = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        let pts = self.points.fetch_add(points, Ordering::Relaxed) + points;
        let total = self.total.load(Ordering::Relaxed);
        match &*self.bar.lock().expect("not poisoned") {
            Some(bar) => {
                bar.set_message(pts.to_string());
                bar.inc(1);
            }
            None => {
                // ETA from the tiles computed so far (reused ones cost nothing).
                let reused = self.reused.load(Ordering::Relaxed);
                let computed = k.saturating_sub(reused).max(1) as f64;
                let elapsed = self.start.lock().expect("not poisoned").elapsed();
                let eta = elapsed.as_secs_f64() / computed * total.saturating_sub(k) as f64;
                eprintln!(
                    "kerrain: tile {k}/{total} done (id {id}, {points} points; {pts} so far), ETA {eta:.0} s"
                );
            }
        }
    }

    fn tiles_end(&self) {
        if let Some(bar) = self.bar.lock().expect("not poisoned").take() {
            bar.finish_and_clear();
        }
    }
}
