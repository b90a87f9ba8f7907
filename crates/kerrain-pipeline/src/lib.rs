//! kerrain's map jobs as a library: the job file ([`job`]), its limits ([`checks`]), the
//! ingest stage ([`ingest`]), the tiled run with checkpoints ([`run`], [`checkpoint`]) and
//! what it writes ([`outputs`]). Front ends (the `kerrain` binary) parse arguments and
//! draw progress through an [`Observer`].

pub mod checkpoint;
pub mod checks;
pub mod config;
pub mod ingest;
pub mod job;
pub mod outputs;
pub mod run;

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
