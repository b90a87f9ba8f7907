//! The map's thinned points (one per block of `GAP_POINT_BLOCK` spacings), which a part of
//! the map reaches for across gaps wider than its buffer, looked up by box. Held in the
//! fit as the map's list, or read from wherever a map job keeps them
//! ([`ThinnedPoints`], attached with [`crate::GlobalFit::attach_thinned`]).

use std::sync::OnceLock;

use kerrain_geom::{GridIndex, Xy};

use super::params::GAP_INDEX_CELL;
use crate::ModelError;

/// The map's thinned points (absolute `x, y` and height), each with its id: its position
/// in the map's list. A box is closed: a point on its edge is inside.
pub trait ThinnedPoints: Send + Sync {
    /// How many there are in all.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Those inside the box `lo..hi`, in id order.
    fn in_box(&self, lo: Xy, hi: Xy) -> Result<Vec<[f64; 3]>, ModelError>;
    /// How many lie inside the box `lo..hi`.
    fn count_in_box(&self, lo: Xy, hi: Xy) -> Result<usize, ModelError>;
}

/// The thinned points held in memory, indexed by position on first use.
pub(super) struct HeldThinned<'a> {
    pub(super) points: &'a [[f64; 3]],
    pub(super) index: &'a OnceLock<GridIndex>,
}

impl HeldThinned<'_> {
    /// The points indexed by position, in cells of [`GAP_INDEX_CELL`] thinning blocks.
    fn index(&self) -> &GridIndex {
        self.index.get_or_init(|| {
            let xy: Vec<Xy> = self.points.iter().map(|k| [k[0], k[1]]).collect();
            let (lo, hi) = kerrain_geom::bounds(&xy);
            let spacing = ((hi[0] - lo[0]) * (hi[1] - lo[1]) / xy.len().max(1) as f64).sqrt();
            GridIndex::new(&xy, GAP_INDEX_CELL * spacing)
        })
    }
}

impl ThinnedPoints for HeldThinned<'_> {
    fn len(&self) -> usize {
        self.points.len()
    }

    fn in_box(&self, lo: Xy, hi: Xy) -> Result<Vec<[f64; 3]>, ModelError> {
        let mut ids = Vec::new();
        self.index().for_each_in_box(lo, hi, |i| ids.push(i));
        ids.sort_unstable();
        Ok(ids.into_iter().map(|i| self.points[i]).collect())
    }

    fn count_in_box(&self, lo: Xy, hi: Xy) -> Result<usize, ModelError> {
        let mut inside = 0;
        self.index().for_each_in_box(lo, hi, |_| inside += 1);
        Ok(inside)
    }
}
