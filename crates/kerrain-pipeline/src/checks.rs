//! Limits of a job and of the points it reads, checked before anything is sized by them:
//! every number from a job that sizes an allocation (raster cells, tile cells, threads,
//! reduction cells) is compared with a named limit here, and the error names the key and
//! the limit. The caller adds the job file and line (see `run::load`).

use std::path::Path;

use kerrain_io::geotiff::Epsg;

use crate::job::Job;

/// Largest raster side (cells).
pub const RASTER_SIDE_MAX: f64 = (1u64 << 20) as f64;
/// Most cells in a raster (a band of f32 is 4 bytes per cell before compression).
pub const RASTER_CELLS_MAX: f64 = (1u64 << 32) as f64;
/// Largest tile core side (cells): a tile holds its window's mean and variance.
pub const TILE_SIDE_MAX: f64 = 4096.0;
/// Most worker threads.
pub const THREADS_MAX: usize = 1024;
/// Largest `mls.overhang_radius` (m): the test visits every reduced point within it.
pub const MAX_OVERHANG_RADIUS: f64 = 100.0;
/// Largest cell index of the multi-level reduction: beyond 2^53 neighbouring cells of f64
/// coordinates are no longer distinct.
pub const CELL_INDEX_MAX: f64 = 9_007_199_254_740_992.0;
/// EPSG codes of coordinate reference systems lie in this range (32767 is "user-defined").
pub const EPSG_CODES: std::ops::RangeInclusive<u16> = 1024..=32766;

/// A job key that is wrong: `section.key: message`.
#[derive(Debug)]
pub struct KeyError {
    pub section: &'static str,
    pub key: &'static str,
    pub message: String,
}

fn fail(section: &'static str, key: &'static str, message: String) -> Result<(), KeyError> {
    Err(KeyError {
        section,
        key,
        message,
    })
}

/// The checks that need only the job: numbers finite and in range, sizes within the
/// limits where the extent is given, `check.test` present. `here` is the job's directory.
pub fn job(job: &Job, here: &Path) -> Result<(), KeyError> {
    let o = &job.output;
    if o.max_cells == 0 || o.max_cells as f64 > RASTER_CELLS_MAX {
        return fail(
            "output",
            "max_cells",
            format!("must be 1..={RASTER_CELLS_MAX}, got {}", o.max_cells),
        );
    }
    if !o.nodata.is_finite() {
        return fail(
            "output",
            "nodata",
            "is not a finite 32-bit float (|nodata| must be below 3.4e38)".into(),
        );
    }
    if let Some(g) = o.max_gap {
        if g.is_nan() || g <= 0.0 {
            return fail(
                "output",
                "max_gap",
                format!("must be a positive number of metres, got {g}"),
            );
        }
    }
    if let Some(e) = o.extent {
        if !e.iter().all(|v| v.is_finite()) {
            return fail(
                "output",
                "extent",
                format!("has a non-finite number: {e:?}"),
            );
        }
        grid("output", "extent", e, o.resolution, job)?;
    }
    if let Some(b) = job.tiling.buffer {
        if !(b >= 0.0 && b.is_finite()) {
            return fail(
                "tiling",
                "buffer",
                format!("must be a finite number of metres, got {b}"),
            );
        }
    }
    threads("tiling", "threads", job.tiling.threads)?;
    if let Some(g) = job.mls.level_gap {
        if !(g > 0.0 && g.is_finite()) {
            return fail(
                "mls",
                "level_gap",
                format!("must be positive and finite, got {g}"),
            );
        }
    }
    if let Some(r) = job.mls.overhang_radius {
        if !(0.0..=MAX_OVERHANG_RADIUS).contains(&r) {
            return fail(
                "mls",
                "overhang_radius",
                format!("must be between 0 and {MAX_OVERHANG_RADIUS} m, got {r}"),
            );
        }
    }
    if let Some(t) = job.input.transform {
        if let Err(m) =
            kerrain_io::mcap::Rigid::checked([t[0], t[1], t[2]], [t[3], t[4], t[5], t[6]])
        {
            return fail("input", "transform", m);
        }
    }
    if let Some(Epsg(code)) = Epsg::parse(&o.crs) {
        if !EPSG_CODES.contains(&code) {
            return fail(
                "output",
                "crs",
                format!(
                    "EPSG:{code} is not a coordinate reference system code (they lie in {}..={}; 32767 means user-defined)",
                    EPSG_CODES.start(),
                    EPSG_CODES.end()
                ),
            );
        }
    }
    if let Some(t) = &job.check.test {
        let p = here.join(t);
        if !p.is_file() {
            return fail(
                "check",
                "test",
                format!("{} is not a readable file", p.display()),
            );
        }
    }
    Ok(())
}

/// Tiles of `tiling.core` within [`TILE_SIDE_MAX`] cells per side at the job's resolution
/// (part of [`grid`]; on its own where the raster's extent is not known before reading).
pub fn tile_side(job: &Job) -> Result<(), KeyError> {
    let o = &job.output;
    let core_cells = job.tiling.core / o.resolution;
    if core_cells.round() > TILE_SIDE_MAX {
        return fail(
            "output",
            "resolution",
            format!(
                "{} m makes tiles of tiling.core = {} m {core_cells:.3e} cells wide, above the limit of {TILE_SIDE_MAX} cells per tile side",
                o.resolution, job.tiling.core
            ),
        );
    }
    Ok(())
}

/// A thread count within [`THREADS_MAX`] (0 = all cores).
pub fn threads(section: &'static str, key: &'static str, n: usize) -> Result<(), KeyError> {
    if n > THREADS_MAX {
        return fail(
            section,
            key,
            format!("{n} threads is above the limit of {THREADS_MAX}"),
        );
    }
    Ok(())
}

/// The raster over `extent` at `resolution` with the job's tiles within the limits and
/// `output.max_cells`; `section.key` is what the error names (the extent when the job
/// gives one, else the resolution).
pub fn grid(
    section: &'static str,
    key: &'static str,
    extent: [f64; 4],
    resolution: f64,
    job: &Job,
) -> Result<(), KeyError> {
    let cols = ((extent[2] - extent[0]) / resolution).ceil();
    let rows = ((extent[3] - extent[1]) / resolution).ceil();
    if !(cols <= RASTER_SIDE_MAX && rows <= RASTER_SIDE_MAX) {
        return fail(
            section,
            key,
            format!(
                "the raster would be {rows:.3e} rows x {cols:.3e} cols of {resolution} m, above the limit of {RASTER_SIDE_MAX} cells per side"
            ),
        );
    }
    if cols * rows > RASTER_CELLS_MAX {
        return fail(
            section,
            key,
            format!(
                "the raster would be {rows} rows x {cols} cols = {:.3e} cells of {resolution} m, above the limit of {RASTER_CELLS_MAX:.3e} cells",
                cols * rows
            ),
        );
    }
    let max = job.output.max_cells;
    if cols * rows > max as f64 {
        return fail(
            section,
            key,
            format!(
                "the raster would be {rows} rows x {cols} cols = {:.3e} cells of {resolution} m, above output.max_cells = {max}",
                cols * rows
            ),
        );
    }
    tile_side(job)
}

/// What [`against_points`] needs of the reduced points, gathered as they stream by.
#[derive(Clone, Copy, Debug)]
pub struct PointSummary {
    pub count: u64,
    pub lo: [f64; 2],
    pub hi: [f64; 2],
    /// Points inside `output.extent` (all of them without one).
    pub inside_extent: u64,
}

impl PointSummary {
    pub fn new() -> Self {
        Self {
            count: 0,
            lo: [f64::INFINITY; 2],
            hi: [f64::NEG_INFINITY; 2],
            inside_extent: 0,
        }
    }

    pub fn add(&mut self, job: &Job, points: &[[f64; 3]]) {
        for p in points {
            for (k, v) in p[..2].iter().enumerate() {
                self.lo[k] = self.lo[k].min(*v);
                self.hi[k] = self.hi[k].max(*v);
            }
            let inside = job
                .output
                .extent
                .is_none_or(|e| p[0] >= e[0] && p[0] <= e[2] && p[1] >= e[1] && p[1] <= e[3]);
            self.inside_extent += inside as u64;
        }
        self.count += points.len() as u64;
    }
}

impl Default for PointSummary {
    fn default() -> Self {
        Self::new()
    }
}

/// The checks that need the points: the extent holds some of them, and a geographic CRS
/// (EPSG 4000-4999) gets coordinates in degrees.
pub fn against_points(job: &Job, points: &PointSummary) -> Result<(), KeyError> {
    let (lo, hi) = (points.lo, points.hi);
    if let Some(e) = job.output.extent {
        let inside = points.inside_extent;
        if inside == 0 {
            return fail(
                "output",
                "extent",
                format!(
                    "{e:?} holds none of the {} points after reduction (they span x {}..{}, y {}..{})",
                    points.count,
                    lo[0],
                    hi[0],
                    lo[1],
                    hi[1]
                ),
            );
        }
    }
    if let Some(Epsg(code)) = Epsg::parse(&job.output.crs) {
        let degrees = lo[0] >= -360.0 && hi[0] <= 360.0 && lo[1] >= -90.0 && hi[1] <= 90.0;
        if (4000..5000).contains(&code) && !degrees {
            return fail(
                "output",
                "crs",
                format!(
                    "EPSG:{code} is geographic (degrees) but the points span x {}..{}, y {}..{} (metres?)",
                    lo[0], hi[0], lo[1], hi[1]
                ),
            );
        }
    }
    Ok(())
}

/// Points of a chunk after every transform: finite, and with cell indices of the
/// reduction's `cell` that f64 still tells apart.
pub fn points(
    file: &Path,
    first: u64,
    pts: &[[f64; 3]],
    cell: f64,
    origin: [f64; 2],
) -> anyhow::Result<()> {
    for (i, p) in pts.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            anyhow::bail!(
                "{}: point {}: ({:?}, {:?}, {:?}) is not finite",
                file.display(),
                first + i as u64,
                p[0],
                p[1],
                p[2]
            );
        }
        let index = ((p[0] - origin[0]) / cell)
            .abs()
            .max(((p[1] - origin[1]) / cell).abs());
        if index.is_nan() || index >= CELL_INDEX_MAX {
            anyhow::bail!(
                "{}: point {} at ({:?}, {:?}): a reduction cell of {cell} m gives cell index {index:.3e}, beyond {CELL_INDEX_MAX:.3e} where neighbouring cells are no longer distinct; use a larger cell (mls.cell / --cell)",
                file.display(),
                first + i as u64,
                p[0],
                p[1]
            );
        }
    }
    Ok(())
}
