//! Training points: a map's or a part's points in one canonical order and a local frame,
//! indexed, with the spacing, mean and extent every method derives its lengths from.

use kerrain_geom::{median_spacing, GridIndex, Xy};

use crate::ModelError;

/// The canonical order of training points: by x, then y, then z.
pub fn canonical_order(p: &[f64; 3], q: &[f64; 3]) -> std::cmp::Ordering {
    p[0].total_cmp(&q[0])
        .then(p[1].total_cmp(&q[1]))
        .then(p[2].total_cmp(&q[2]))
}

/// Training points in their canonical order (by x, then y, then z) in a local frame: what
/// a [`TrainingSet`] is made of.
struct Sorted {
    origin: Xy,
    xy: Vec<Xy>,
    z: Vec<f64>,
    lo: Xy,
    hi: Xy,
}

impl Sorted {
    fn of(points: &[[f64; 3]]) -> Result<Self, ModelError> {
        if points.len() < 3 {
            return Err(ModelError::TooFewPoints(points.len()));
        }
        if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(ModelError::NonFinite { index });
        }
        // Points are kept in one canonical order (by x, then y, then z), so that everything
        // drawn from them by index (seeded samples, sums) depends on the set, not on the
        // order a reader or a tiling delivered it in.
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_unstable_by(|&a, &b| canonical_order(&points[a], &points[b]));
        let (lo, hi) = kerrain_geom::bounds(points);
        let origin = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let xy: Vec<Xy> = order
            .iter()
            .map(|&i| points[i])
            .map(|p| [p[0] - origin[0], p[1] - origin[1]])
            .collect();
        let z: Vec<f64> = order.iter().map(|&i| points[i][2]).collect();
        Ok(Self {
            origin,
            xy,
            z,
            lo,
            hi,
        })
    }

    /// `spacing`: the length unit when known (a part of a larger set), else measured.
    fn into_set(self, spacing: Option<f64>) -> Result<TrainingSet, ModelError> {
        let Self {
            origin,
            xy,
            z,
            lo,
            hi,
        } = self;
        let spacing = match spacing {
            Some(s) if lo != hi => s,
            Some(_) => return Err(ModelError::Degenerate),
            None => median_spacing(&xy).ok_or(ModelError::Degenerate)?,
        };
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        Ok(TrainingSet {
            origin,
            index: GridIndex::from_vec(xy, spacing),
            z,
            mean,
            spacing,
            extent: (hi[0] - lo[0]).hypot(hi[1] - lo[1]),
            part: false,
        })
    }
}

/// Training points in a local frame, with the derived quantities every method needs.
pub struct TrainingSet {
    pub(crate) origin: Xy,
    pub(crate) index: GridIndex,
    pub(crate) z: Vec<f64>,
    pub(crate) mean: f64,
    pub(crate) spacing: f64,
    pub(crate) extent: f64,
    /// Whether this is a part of a larger set (a tile), whose gaps may be wider than the
    /// part can see.
    pub(crate) part: bool,
}

impl TrainingSet {
    /// `points` are absolute `x, y, z`.
    pub fn new(points: &[[f64; 3]]) -> Result<Self, ModelError> {
        Self::with_spacing(points, None)
    }

    /// [`TrainingSet::new`] from points it may drop as soon as it has sorted them: a whole
    /// map's points are then never held twice.
    pub fn from_points(points: Vec<[f64; 3]>) -> Result<Self, ModelError> {
        let sorted = Sorted::of(&points)?;
        drop(points);
        sorted.into_set(None)
    }

    /// `spacing`: the length unit when known (a part of a larger set), else measured.
    pub(crate) fn with_spacing(
        points: &[[f64; 3]],
        spacing: Option<f64>,
    ) -> Result<Self, ModelError> {
        Sorted::of(points)?.into_set(spacing)
    }

    /// A part of a larger set (a tile, a calibration window) that keeps the larger set's
    /// length unit, mean height and extent, so that a model fitted on the part is the one
    /// fitted on the whole, restricted to the part.
    pub(crate) fn part_of(points: &[[f64; 3]], whole: &Frame) -> Result<Self, ModelError> {
        let mut set = Self::with_spacing(points, Some(whole.spacing))?;
        set.mean = whole.mean;
        set.extent = whole.extent;
        set.part = true;
        Ok(set)
    }

    pub(crate) fn frame(&self) -> Frame {
        Frame {
            spacing: self.spacing,
            mean: self.mean,
            extent: self.extent,
        }
    }

    pub fn len(&self) -> usize {
        self.z.len()
    }

    pub fn is_empty(&self) -> bool {
        self.z.is_empty()
    }

    /// Median nearest-neighbour distance (m).
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    pub fn local(&self, q: Xy) -> Xy {
        [q[0] - self.origin[0], q[1] - self.origin[1]]
    }

    /// The absolute `x, y, z` of training point `i`, in the set's own order (by x, then y,
    /// then z), which per-training-point outputs ([`crate::GpDiagnostics::field`], the
    /// adaptation trace) follow.
    pub fn point(&self, i: usize) -> [f64; 3] {
        let p = self.index.points()[i];
        [p[0] + self.origin[0], p[1] + self.origin[1], self.z[i]]
    }

    pub(crate) fn centred(&self) -> Vec<f64> {
        self.z.iter().map(|v| v - self.mean).collect()
    }
}

/// The scale-setting quantities of a training set that every part of it must share.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct Frame {
    pub(crate) spacing: f64,
    pub(crate) mean: f64,
    pub(crate) extent: f64,
}
