//! The ingest stage: a reader, the class filter, a crop and the multi-level surface
//! reduction, streaming chunk by chunk (shared by jobs and `kerrain reduce`).

use std::path::Path;

use anyhow::Result;
use kerrain_geom::MlsReducer;

use crate::banded::{self, Banded, BandedWriter, RawSpill, Scratch};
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
/// without the points that lie over another surface when `level_gap` is set. The whole
/// map in memory; [`ingest_banded`] reduces it band by band on disk, with the same points.
pub fn ingest(file: &Path, o: &IngestOptions) -> Result<(Vec<[f64; 3]>, IngestCounts)> {
    let mut mls = None;
    let mut counts = read(file, o, |origin, pts| {
        mls.get_or_insert_with(|| reducer(o, origin)).push(pts);
        Ok(())
    })?;
    let Some(mls) = mls else {
        return Ok((Vec::new(), counts));
    };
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

/// [`ingest`] with the map on disk: the points are sorted into bands of
/// [`banded::BAND_ROWS`] cell rows as they are read, then each band is reduced and tested
/// for points over other surfaces with the bands within the test's radius. The same points
/// in the same order as [`ingest`]; memory is the bands a pass holds, not the map.
pub fn ingest_banded(
    file: &Path,
    o: &IngestOptions,
    scratch: &Scratch,
) -> Result<(Banded, IngestCounts)> {
    let mut spill = RawSpill::create(scratch.file("raw.bin"))?;
    let mut origin = [0.0; 2];
    let mut counts = read(file, o, |at, pts| {
        origin = at;
        let cells = reducer(o, at);
        for &p in pts {
            spill.push(cells.cell_of(p).1.div_euclid(banded::BAND_ROWS), p)?;
        }
        Ok(())
    })?;
    let mut reduced = BandedWriter::create(scratch.file("reduced.bin"))?;
    spill.for_each_band(|_, points| {
        let (band, cells) = reduce_in_blocks(o, origin, points);
        counts.cells += cells;
        reduced.band(&band)
    })?;
    let reduced = reduced.finish()?;
    let Some(gap) = o.level_gap else {
        return Ok((reduced, counts));
    };
    let band_height = banded::BAND_ROWS as f64 * o.cell;
    let column = banded::BLOCK_COLUMNS as f64 * o.cell;
    let radius = match o.overhang_radius {
        Some(r) => r,
        None => banded::median_spacing(
            &reduced,
            [0.0, 0.0],
            band_height,
            column,
            &scratch.file("nn.bin"),
        )?
        .map_or(0.0, |s| OVERHANG_SPACINGS * s),
    };
    if radius.is_nan() || radius <= 0.0 {
        return Ok((reduced, counts));
    }
    let kept = BandedWriter::create(scratch.file("kept.bin"))?;
    let (kept, dropped) = banded::drop_over_other_surfaces(&reduced, gap, radius, column, kept)?;
    counts.overhangs = dropped;
    Ok((kept, counts))
}

/// One band's points reduced [`banded::BLOCK_COLUMNS`] cell columns at a time, and its
/// cells' count: the same points in the same order as one reduction of the whole band (a
/// cell lies in one block, and a stable sort keeps the order of its points).
fn reduce_in_blocks(
    o: &IngestOptions,
    origin: [f64; 2],
    points: &mut [[f64; 3]],
) -> (Vec<[f64; 3]>, usize) {
    let cells = reducer(o, origin);
    let block = |p: &[f64; 3]| cells.cell_of(*p).0.div_euclid(banded::BLOCK_COLUMNS);
    points.sort_by_key(block);
    let mut keyed = Vec::new();
    let mut count = 0;
    for run in points.chunk_by(|a, b| block(a) == block(b)) {
        let mut mls = reducer(o, origin);
        mls.push(run);
        count += mls.cells();
        keyed.extend(mls.finish_keyed());
    }
    keyed.sort_unstable_by_key(|e| e.0);
    (keyed.into_iter().map(|e| e.1).collect(), count)
}

fn reducer(o: &IngestOptions, origin: [f64; 2]) -> MlsReducer {
    MlsReducer::new(o.cell, origin, o.level_gap, o.statistic)
}

/// Reads `file` chunk by chunk through the class filter and the crop, handing each chunk's
/// points to `each` with the origin the reduction's cells align to (as below).
fn read(
    file: &Path,
    o: &IngestOptions,
    mut each: impl FnMut([f64; 2], &[[f64; 3]]) -> Result<()>,
) -> Result<IngestCounts> {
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
    let mut counts = IngestCounts::default();
    while let Some(chunk) = reader.next_chunk(o.chunk.max(1))? {
        crate::checks::points(file, counts.read, &chunk.xyz, o.cell, origin)?;
        counts.read += chunk.len() as u64;
        let mut pts = select(chunk, &o.classes, &o.drop_classes);
        pts.retain(inside);
        counts.kept += pts.len() as u64;
        each(origin, &pts)?;
    }
    anyhow::ensure!(counts.read > 0, "{}: holds no points", file.display());
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_banded_reduction_gives_the_points_of_the_whole_map_reduction() {
        // Ground over 12 x 9 m (57 bands of 16 rows at 1 cm), points in a scrambled order,
        // with a canopy 3 m up over one corner and a few second returns in the same cells.
        let scratch = Scratch::new("test").unwrap();
        let mut points = Vec::new();
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut next = move || rng.random::<f64>();
        for _ in 0..6000 {
            let (x, y) = (12.0 * next(), 9.0 * next());
            let canopy = x < 3.0 && y < 3.0 && next() < 0.5;
            points.push([
                x,
                y,
                0.1 * x + if canopy { 3.0 + next() } else { 0.02 * next() },
            ]);
        }
        let path = scratch.file("points.xyz");
        let text: String = points
            .iter()
            .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
            .collect();
        std::fs::write(&path, text).unwrap();
        let o = IngestOptions {
            cell: 0.01,
            level_gap: Some(0.5),
            chunk: 1000,
            ..IngestOptions::default()
        };
        let (whole, counts) = ingest(&path, &o).unwrap();
        let (banded, banded_counts) = ingest_banded(&path, &o, &scratch).unwrap();
        assert!(banded.bands.len() > 40, "{} bands", banded.bands.len());
        assert!(counts.overhangs > 10, "{counts:?}");
        assert_eq!(banded.read(0..banded.bands.len()).unwrap(), whole);
        assert_eq!(
            (counts.read, counts.kept, counts.cells, counts.overhangs),
            (
                banded_counts.read,
                banded_counts.kept,
                banded_counts.cells,
                banded_counts.overhangs
            )
        );
    }
}
