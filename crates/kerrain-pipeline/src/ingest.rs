//! The ingest stage: a reader, the class filter, a crop and the multi-level surface
//! reduction, streaming chunk by chunk (shared by jobs and `kerrain reduce`).

use std::path::Path;

use anyhow::Result;
use kerrain_geom::MlsReducer;
use kerrain_io::mcap::McapOptions;
use kerrain_io::points::{self, PointChunk};

/// Keeps the points whose class passes; text formats have no classes and pass whole.
fn select(chunk: PointChunk, keep: &[u8], drop: &[u8]) -> Vec<[f64; 3]> {
    match chunk.class {
        None => chunk.xyz,
        Some(class) => chunk
            .xyz
            .into_iter()
            .zip(class)
            .filter(|(_, c)| (keep.is_empty() || keep.contains(c)) && !drop.contains(c))
            .map(|(p, _)| p)
            .collect(),
    }
}

/// What the ingest stage (reader, class filter, crop, multi-level surface reduction) is
/// asked to do; shared by `kerrain reduce` and jobs.
#[derive(Clone, Debug, Default)]
pub struct IngestOptions {
    pub classes: Vec<u8>,
    pub drop_classes: Vec<u8>,
    pub crop: Option<[f64; 4]>,
    pub mcap: McapOptions,
    pub cell: f64,
    pub level_gap: Option<f64>,
    pub statistic: kerrain_geom::MlsStatistic,
    /// Radius (m) of the test for points over another surface
    /// ([`kerrain_geom::over_other_surfaces`], with `level_gap`); `None`:
    /// [`OVERHANG_SPACINGS`] median spacings of the reduced points; 0 keeps them all.
    pub overhang_radius: Option<f64>,
    pub chunk: usize,
}

/// The default radius of the overhang test, in median spacings of the reduced points: under
/// a canopy that returns 60 % of its points (the synthetic campus), the ground returns within
/// 3 spacings fill all four quadrants around nearly every canopy point.
pub const OVERHANG_SPACINGS: f64 = 3.0;

/// Counts of the ingest stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct IngestCounts {
    pub read: u64,
    pub kept: u64,
    pub cells: usize,
    /// Reduced points dropped as lying over another surface.
    #[serde(default)]
    pub overhangs: usize,
}

/// Reads `file` chunk by chunk and reduces it: the lowest point of each cell's lowest level,
/// without the points that lie over another surface when `level_gap` is set.
pub fn ingest(file: &Path, o: &IngestOptions) -> Result<(Vec<[f64; 3]>, IngestCounts)> {
    anyhow::ensure!(
        o.cell > 0.0 && o.cell.is_finite(),
        "cell size must be positive, got {}",
        o.cell
    );
    let inside = |p: &[f64; 3]| {
        o.crop
            .is_none_or(|c| p[0] >= c[0] && p[0] <= c[2] && p[1] >= c[1] && p[1] <= c[3])
    };
    let mut reader = points::open_area(file, &o.mcap, o.crop)?;
    // Cells align to multiples of the cell size: at the header's minimum snapped down to
    // the grid where the file declares bounds (a point's cell then comes from a small
    // offset, rounded as by a reduction measured from the data's corner), else at (0, 0).
    // The 1e-6 keeps a minimum on a grid line (515368.6 / 0.1 = 5153685.99999...) on that
    // line.
    let snap = |v: f64| (v / o.cell + 1e-6).floor() * o.cell;
    let origin = reader
        .declared_bounds()
        .map_or([0.0, 0.0], |b| [snap(b[0]), snap(b[1])]);
    let mut mls = MlsReducer::new(o.cell, origin, o.level_gap, o.statistic);
    let mut counts = IngestCounts::default();
    while let Some(chunk) = reader.next_chunk(o.chunk.max(1))? {
        crate::checks::points(file, counts.read, &chunk.xyz, o.cell, origin)?;
        counts.read += chunk.len() as u64;
        let mut pts = select(chunk, &o.classes, &o.drop_classes);
        pts.retain(inside);
        counts.kept += pts.len() as u64;
        mls.push(&pts);
    }
    anyhow::ensure!(counts.read > 0, "{}: holds no points", file.display());
    counts.cells = mls.cells();
    let mut reduced = mls.finish();
    if let Some(gap) = o.level_gap {
        let radius = o.overhang_radius.unwrap_or_else(|| {
            let xy: Vec<kerrain_geom::Xy> = reduced.iter().map(|p| [p[0], p[1]]).collect();
            kerrain_geom::median_spacing(&xy).map_or(0.0, |s| OVERHANG_SPACINGS * s)
        });
        let over = kerrain_geom::over_other_surfaces(&reduced, gap, radius);
        counts.overhangs = over.iter().filter(|o| **o).count();
        reduced = reduced
            .into_iter()
            .zip(over)
            .filter(|(_, over)| !over)
            .map(|(p, _)| p)
            .collect();
    }
    Ok((reduced, counts))
}
