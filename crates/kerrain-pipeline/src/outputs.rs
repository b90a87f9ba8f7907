//! What `kerrain run` writes into its output directory, and how the set is replaced.
//!
//! The rasters (`elevation.tif`, `variance.tif`), their previews and `report.json` form
//! one set. A run writes its set into a new directory `.sets/<name>/` beside the current
//! one and switches to it with one rename of the symbolic link `.current`; the names in
//! the output directory are links into `.current`. So a reader sees the old set or the new
//! one, never a mix, and a run that fails or is killed leaves the previous set intact.
//! An advisory lock (`.kerrain.lock`, `flock`) keeps a second run of the same directory
//! out with a clear error; the run holding it removes what dead runs left (staged sets,
//! temporary checkpoint and raster files).
//!
//! Fault injection for the tests: `KERRAIN_FAULT_KILL_AT=<point>` makes the process
//! SIGKILL itself at that point (`elevation-written`: the staged elevation.tif is
//! complete, variance.tif not; `before-switch`: the staged set is complete, not switched);
//! `KERRAIN_FAULT_KILL_AFTER_TILES=k` after the k-th tile checkpoint this run writes.

use std::fs::File;
use std::io::Write;
use std::os::fd::AsRawFd;
use std::os::unix::fs::symlink;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use kerrain_geom::RasterGrid;
use kerrain_io::geotiff::{self, Epsg, TILE};

use crate::job::OutputSection;
use crate::stitch::TestScore;

/// The files of one output set, in the order a reader would look for them.
pub const SET_FILES: [&str; 6] = [
    "elevation.tif",
    "variance.tif",
    "elevation.png",
    "variance.png",
    "report.json",
    "report.html",
];
/// Files of a set that only some jobs write (`output.std`).
pub const OPTIONAL_FILES: [&str; 1] = ["std.tif"];
const SETS: &str = ".sets";
const CURRENT: &str = ".current";
const LOCK: &str = ".kerrain.lock";

/// SIGKILLs this process when `KERRAIN_FAULT_KILL_AT` names `point` (tests only).
pub fn kill_at(point: &str) {
    if std::env::var("KERRAIN_FAULT_KILL_AT").is_ok_and(|v| v == point) {
        kill_self();
    }
}

/// SIGKILLs this process when `KERRAIN_FAULT_KILL_AFTER_TILES` is `written` (tests only).
pub fn kill_after_tiles(written: usize) {
    if std::env::var("KERRAIN_FAULT_KILL_AFTER_TILES").is_ok_and(|v| v.parse() == Ok(written)) {
        kill_self();
    }
}

fn kill_self() {
    // SAFETY: getpid and kill have no preconditions; SIGKILL ends the process here.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
}

/// A file-size limit (`ulimit -f`) or a full disk then fails the write with EFBIG / ENOSPC,
/// which is reported, instead of SIGXFSZ killing the process without a word.
pub fn ignore_sigxfsz() {
    // SAFETY: setting a signal's disposition to SIG_IGN has no preconditions.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// An output directory held by this run: locked, cleaned of dead runs' files, with a
/// staging directory for the new set.
pub struct OutputDir {
    dir: PathBuf,
    staging: PathBuf,
    committed: bool,
    _lock: DirLock,
}

/// A lock on an output directory (`.kerrain.lock`, `flock`): exclusive for the stages
/// that write shared files (plan, learn, stitch, run), shared for tile workers, which
/// write only their own tiles' checkpoints and may run side by side.
pub struct DirLock {
    _file: File,
}

impl DirLock {
    /// Creates `dir` and takes its lock; an exclusive holder also removes what dead runs
    /// left (every staged set but the current one, temporary files).
    pub fn take(dir: &Path, exclusive: bool) -> Result<Self> {
        let ctx = || format!("{}: cannot create the output directory", dir.display());
        std::fs::create_dir_all(dir.join("tiles")).with_context(ctx)?;
        std::fs::create_dir_all(dir.join(SETS)).with_context(ctx)?;
        let lock_path = dir.join(LOCK);
        let mut lock = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .with_context(|| format!("{}: cannot open the lock file", lock_path.display()))?;
        let mode = if exclusive {
            libc::LOCK_EX
        } else {
            libc::LOCK_SH
        };
        // SAFETY: flock on a file descriptor this process owns.
        if unsafe { libc::flock(lock.as_raw_fd(), mode | libc::LOCK_NB) } != 0 {
            let holder = std::fs::read_to_string(&lock_path).unwrap_or_default();
            bail!(
                "{}: another kerrain run (pid {}) is writing this output directory; wait for it to finish",
                dir.display(),
                holder.trim()
            );
        }
        if exclusive {
            lock.set_len(0)?;
            write!(lock, "{}", std::process::id())?;
            let current = std::fs::read_link(dir.join(CURRENT)).ok();
            remove_dead(dir, current.as_deref())?;
        }
        Ok(Self { _file: lock })
    }
}

impl OutputDir {
    /// Makes a fresh staging directory in `dir`, held by `lock` (exclusive).
    pub fn open(dir: &Path, lock: DirLock) -> Result<Self> {
        let ctx = || format!("{}: cannot create the output directory", dir.display());
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let staging = dir
            .join(SETS)
            .join(format!("{}-{nanos}", std::process::id()));
        std::fs::create_dir(&staging).with_context(ctx)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            staging,
            committed: false,
            _lock: lock,
        })
    }

    /// Where the new set is written.
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// Switches the output directory to the staged set: one rename of `.current`, then
    /// each name of [`SET_FILES`] (and of [`OPTIONAL_FILES`] the set has) made a link into
    /// `.current` where it is not one yet, the links of optional files the set lacks
    /// removed, then the previous set removed.
    pub fn commit(mut self) -> Result<()> {
        for name in SET_FILES {
            let p = self.staging.join(name);
            anyhow::ensure!(p.is_file(), "{}: missing from the staged set", p.display());
        }
        sync_dir(&self.staging)?;
        kill_at("before-switch");
        let target = Path::new(SETS).join(self.staging.file_name().expect("a name"));
        let err = |p: &Path| format!("{}: cannot switch the output set", p.display());
        let tmp = self
            .dir
            .join(format!("{CURRENT}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        symlink(&target, &tmp).with_context(|| err(&tmp))?;
        std::fs::rename(&tmp, self.dir.join(CURRENT)).with_context(|| err(&tmp))?;
        self.committed = true;
        for name in OPTIONAL_FILES {
            if !self.staging.join(name).is_file() {
                let at = self.dir.join(name);
                if std::fs::read_link(&at).is_ok() {
                    std::fs::remove_file(&at).with_context(|| err(&at))?;
                }
            }
        }
        let present = OPTIONAL_FILES
            .into_iter()
            .filter(|name| self.staging.join(name).is_file());
        for name in SET_FILES.into_iter().chain(present) {
            let link = Path::new(CURRENT).join(name);
            let at = self.dir.join(name);
            if std::fs::read_link(&at).is_ok_and(|l| l == link) {
                continue;
            }
            let tmp = self
                .dir
                .join(format!(".{name}.link-{}", std::process::id()));
            let _ = std::fs::remove_file(&tmp);
            symlink(&link, &tmp).with_context(|| err(&tmp))?;
            std::fs::rename(&tmp, &at).with_context(|| err(&at))?;
        }
        sync_dir(&self.dir)?;
        remove_dead(&self.dir, Some(&target))?;
        Ok(())
    }
}

impl Drop for OutputDir {
    /// A run that ends without switching (an error) removes its staged set.
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("{}: cannot sync", dir.display()))
}

/// Removes, under the lock, every staged set but `keep` (the current one) and the
/// temporary files of writes that never finished (`.NAME.tmp-PID`, `.NAME.tiles-PID`,
/// `.NAME.link-PID`) in the directory and its `tiles/`.
fn remove_dead(dir: &Path, keep: Option<&Path>) -> Result<()> {
    let keep = keep.and_then(|k| k.file_name()).map(|n| n.to_os_string());
    if let Ok(entries) = std::fs::read_dir(dir.join(SETS)) {
        for e in entries.flatten() {
            if Some(e.file_name()) != keep {
                std::fs::remove_dir_all(e.path())
                    .with_context(|| format!("{}: cannot remove", e.path().display()))?;
            }
        }
    }
    for d in ["", "tiles", "plan", "model", "shards"].map(|sub| dir.join(sub)) {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let temporary = name.starts_with('.')
                && [".tmp-", ".tiles-", ".link-"]
                    .iter()
                    .any(|t| name.contains(t));
            if temporary {
                std::fs::remove_file(e.path())
                    .with_context(|| format!("{}: cannot remove", e.path().display()))?;
            }
        }
    }
    Ok(())
}

/// Largest side of the preview PNGs (pixels): larger rasters are previewed every k-th cell.
const PREVIEW_MAX: usize = 2048;

/// Where stitched blocks go: both GeoTIFFs (tile by tile), the previews (every `step`-th
/// cell), the count of valued cells and the held-out score.
pub struct RasterOutput {
    elevation: geotiff::GeoTiffWriter,
    variance: geotiff::GeoTiffWriter,
    std: Option<geotiff::GeoTiffWriter>,
    nodata: f32,
    valid: usize,
    step: usize,
    /// Columns of the previews.
    preview_cols: usize,
    preview_z: Vec<f64>,
    preview_sd: Vec<f64>,
    test: Option<TestScore>,
}

pub struct Written {
    pub valid: usize,
    pub test: serde_json::Value,
    /// The scored checkpoints' errors and distances to the data (spacings).
    pub check_points: Option<(Vec<f64>, Vec<f64>)>,
    pub previews: Previews,
}

/// The preview PNGs' bytes, and the standard deviation at the top of variance.png's scale.
pub struct Previews {
    pub hillshade: Vec<u8>,
    pub sd: Vec<u8>,
    pub sd_max: f64,
}

impl RasterOutput {
    /// Writers of the rasters in `dir` (the output set being staged), as `output` asks.
    pub fn create(
        dir: &Path,
        grid: &RasterGrid,
        crs: Epsg,
        output: &OutputSection,
        test: Option<TestScore>,
    ) -> Result<Self> {
        let nodata = output.nodata;
        let writer = |name: &str, description: &str, unit: &str| {
            geotiff::GeoTiffWriter::create(&dir.join(name), grid, crs, nodata)
                .map(|w| w.layout(output.format).describe(description, unit))
        };
        let step = grid.cols.max(grid.rows).div_ceil(PREVIEW_MAX);
        // Every `step`-th cell of every `step`-th row.
        let preview_cols = grid.cols.div_ceil(step);
        let preview_cells = preview_cols * grid.rows.div_ceil(step);
        Ok(Self {
            elevation: writer("elevation.tif", "elevation", "m")?,
            variance: writer("variance.tif", "variance", "m2")?,
            std: output
                .std
                .then(|| writer("std.tif", "standard deviation", "m"))
                .transpose()?,
            nodata,
            valid: 0,
            step,
            preview_cols,
            preview_z: vec![f64::NAN; preview_cells],
            preview_sd: vec![f64::NAN; preview_cells],
            test,
        })
    }

    /// The stitched block `[r0, r1, c0, c1]` of the raster (row-major cells): its rows and
    /// columns start and end on GeoTIFF tiles (or at the raster's edge), each tile once.
    pub fn push_block(&mut self, block: [usize; 4], cells: &[Option<(f64, f64)>]) -> Result<()> {
        let [r0, r1, c0, c1] = block;
        let width = c1 - c0;
        assert_eq!(
            cells.len(),
            (r1 - r0) * width,
            "one value per cell of the block"
        );
        assert!(r0 % TILE == 0 && c0 % TILE == 0, "blocks start on tiles");
        let nodata = self.nodata;
        push_tiles(&mut self.elevation, block, cells, |c| {
            c.map_or(nodata, |(m, _)| m as f32)
        })?;
        push_tiles(&mut self.variance, block, cells, |c| match c {
            Some((_, v)) if !v.is_nan() => *v as f32,
            _ => nodata,
        })?;
        if let Some(w) = &mut self.std {
            push_tiles(w, block, cells, |c| match c {
                Some((_, v)) if !v.is_nan() => v.sqrt() as f32,
                _ => nodata,
            })?;
        }
        self.valid += cells.iter().filter(|c| c.is_some()).count();
        if let Some(t) = &mut self.test {
            t.score_block(block, cells);
        }
        let step = self.step;
        for r in (r0.next_multiple_of(step)..r1).step_by(step) {
            for c in (c0.next_multiple_of(step)..c1).step_by(step) {
                let cell = cells[(r - r0) * width + c - c0];
                let at = (r / step) * self.preview_cols + c / step;
                self.preview_z[at] = cell.map_or(f64::NAN, |v| v.0);
                self.preview_sd[at] = cell.map_or(f64::NAN, |v| v.1.sqrt());
            }
        }
        Ok(())
    }

    pub fn finish(self, dir: &Path, grid: &RasterGrid) -> Result<Written> {
        self.elevation.finish()?;
        kill_at("elevation-written");
        self.variance.finish()?;
        if let Some(w) = self.std {
            w.finish()?;
        }
        let cols = grid.cols.div_ceil(self.step);
        let rows = grid.rows.div_ceil(self.step);
        let previews = write_previews(
            dir,
            cols,
            rows,
            grid.resolution * self.step as f64,
            self.preview_z,
            self.preview_sd,
        )?;
        Ok(Written {
            valid: self.valid,
            check_points: self.test.as_ref().map(TestScore::scored),
            test: self.test.map_or(serde_json::Value::Null, TestScore::report),
            previews,
        })
    }
}

/// The GeoTIFF tiles of the stitched `block` (row-major `cells`), each cell's value by
/// `value`.
fn push_tiles(
    writer: &mut geotiff::GeoTiffWriter,
    block: [usize; 4],
    cells: &[Option<(f64, f64)>],
    value: impl Fn(&Option<(f64, f64)>) -> f32,
) -> Result<()> {
    let [r0, r1, c0, c1] = block;
    let width = c1 - c0;
    let mut values = Vec::with_capacity(TILE * TILE);
    for tr in (r0..r1).step_by(TILE) {
        for tc in (c0..c1).step_by(TILE) {
            values.clear();
            for r in tr..(tr + TILE).min(r1) {
                let row = &cells[(r - r0) * width..(r - r0 + 1) * width];
                values.extend(row[tc - c0..(tc + TILE).min(c1) - c0].iter().map(&value));
            }
            writer.push_tile(tr / TILE, tc / TILE, &values)?;
        }
    }
    Ok(())
}

/// The process's peak resident memory (MB) from `/proc/self/status` (`VmHWM`); `null`
/// where there is no such file.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// `elevation.png` (hillshade) and `variance.png` (standard deviation, colour-mapped from 0
/// to its 99th percentile) of a `cols x rows` preview grid (row 0 north) with cells of
/// `resolution` m; NoData light grey.
fn write_previews(
    dir: &Path,
    cols: usize,
    rows: usize,
    resolution: f64,
    z: Vec<f64>,
    mut sd: Vec<f64>,
) -> Result<Previews> {
    let shade = kerrain_plot::hillshade(&z, cols, rows, resolution).to_png();
    drop(z);
    kerrain_io::write_atomic(&dir.join("elevation.png"), |w| w.write_all(&shade))?;
    let mut finite: Vec<f64> = Vec::with_capacity(sd.iter().filter(|v| v.is_finite()).count());
    finite.extend(sd.iter().copied().filter(|v| v.is_finite()));
    let k = finite.len() * 99 / 100;
    let hi = if k < finite.len() {
        *finite.select_nth_unstable_by(k, f64::total_cmp).1
    } else {
        1.0
    };
    drop(finite);
    // grid_panel draws row 0 at the bottom; the raster's row 0 is north: rows swapped in place.
    for r in 0..rows / 2 {
        let (top, bottom) = sd.split_at_mut((rows - 1 - r) * cols);
        top[r * cols..(r + 1) * cols].swap_with_slice(&mut bottom[..cols]);
    }
    let panel = kerrain_plot::grid_panel(&sd, cols, rows, 1, 0.0, hi).to_png();
    kerrain_io::write_atomic(&dir.join("variance.png"), |w| w.write_all(&panel))?;
    Ok(Previews {
        hillshade: shade,
        sd: panel,
        sd_max: hi,
    })
}
