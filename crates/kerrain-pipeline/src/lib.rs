//! kerrain's map jobs as a library: the job file ([`job`]) and its limits ([`checks`]),
//! and the stages over one output directory, each a function front ends call ([`run`]):
//! [`plan`] (ingest, grid, tiling, the reduced points in a store bucketed by tile; its
//! passes over the map band by band on disk, [`banded`]),
//! [`learn`] (the global model, saved; its thinned points bucketed apart, [`thinned`], and
//! its trend table apart, [`trend`]),
//! [`tiles`] (one shard's tiles, [`shard`]; [`checkpoint`]s), [`stitch`] (the rasters and report, [`outputs`]). The `kerrain`
//! binary parses arguments and draws progress through an [`Observer`].

pub mod banded;
pub mod canonical;
pub mod checkpoint;
pub mod checks;
pub mod config;
pub mod ingest;
pub mod job;
pub mod learn;
pub mod outputs;
pub mod plan;
pub mod run;
pub mod shard;
pub mod stitch;
pub mod thinned;
pub mod tiles;
pub mod trend;

/// Where a job reports what it does; the front end decides how to show it.
pub trait Observer: kerrain_model::Progress {
    /// A plain line about the job (what was planned, what was written).
    fn line(&self, msg: &str);
    /// The tile stage starts: `total` tiles, `reused` of them from checkpoints.
    fn tiles_begin(&self, total: usize, reused: usize);
    /// Tile `id` is done (computed or loaded), with `points` points.
    fn tile_done(&self, id: usize, points: usize);
    fn tiles_end(&self);
}

/// Shows nothing (tests, front ends that report otherwise).
pub struct Quiet;

impl kerrain_model::Progress for Quiet {
    fn message(&self, _: &str) {}
}

impl Observer for Quiet {
    fn line(&self, _: &str) {}
    fn tiles_begin(&self, _: usize, _: usize) {}
    fn tile_done(&self, _: usize, _: usize) {}
    fn tiles_end(&self) {}
}
