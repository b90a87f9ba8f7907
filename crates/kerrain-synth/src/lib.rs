//! Seeded synthetic terrains with known ground truth.
//!
//! * [`paper`]: the artificial terrain of the paper's Fig. 2 (Lang et al., RSS 2007).
//! * [`surface`]: lidar-like jittered points over a slope with a curved step and a kerb,
//!   for benchmarks.
//! * [`campus`]: a robot's scan of a campus (buildings, stairs, kerbs, a ramp, trees,
//!   scanner shadows) with its ground-truth raster.
//! * [`quarry`]: benches between near-vertical faces 10-50 m high, for the map at cliffs.

pub mod campus;
pub mod paper;
pub mod quarry;
pub mod surface;
