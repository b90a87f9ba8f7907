//! Planar geometry for kerrain.
//!
//! * [`Sym2`]: a symmetric 2x2 matrix — the per-point kernel matrices Sigma_i of the
//!   non-stationary GP and the elevation structure tensors — with closed-form eigen
//!   decomposition that never produces NaN on degenerate input.
//! * [`GridIndex`]: a uniform-grid spatial hash for radius and nearest-neighbour queries.
//!   Terrain points are spread fairly evenly and the queries' radii are a few point
//!   spacings, so a query visits a handful of cells and there is no tree to walk.
//! * [`KdTree`]: a 2-d tree for nearest-neighbour queries far from the points (deep in
//!   gaps), where a grid would scan every empty cell between.
//! * [`median_spacing`]: the typical point spacing, from which scale-free defaults derive;
//!   [`bounds`]: the bounding box of a point set.
//! * [`PlaneFit`]: the least-squares plane through points, from centred sums.
//! * [`RasterGrid`]: the output raster's north-up, pixel-is-area grid.
//! * [`MlsReducer`]: the multi-level surface reduction (per cell, the lowest point of the
//!   lowest level), fed in chunks.
//!
//! This crate does no I/O and allocates only in constructors.
//!
//! ```
//! use kerrain_geom::{GridIndex, Sym2};
//! let pts = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
//! let index = GridIndex::new(&pts, 1.0);
//! assert_eq!(index.nearest([0.9, 0.1]).unwrap().0, 1);
//! let s = Sym2::from_axes(0.3, 4.0, 1.0);
//! assert!((s.det() - 4.0).abs() < 1e-12);
//! ```

mod hull;
mod index;
mod kdtree;
mod mls;
mod plane;
mod raster;
mod sym2;

pub use hull::ConvexHull;
pub use index::{bounds, median_spacing, nearest_distinct, GridIndex};
pub use kdtree::KdTree;
pub use mls::{over_other_surfaces, over_other_surfaces_of, MlsReducer, MlsStatistic};
pub use plane::PlaneFit;
pub use raster::RasterGrid;
pub use sym2::{Eigen2, Sym2};

/// A point in the plane, in metres relative to a local origin.
pub type Xy = [f64; 2];

/// Uniform draws in `[0, 1)` from a seeded linear congruential generator, for tests.
#[cfg(test)]
pub(crate) fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}
