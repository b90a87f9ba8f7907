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
//! complete, variance.tif not; `before-switch`: the staged set is complete, not switched;
//! `learn-sorted`: the learn stage's points are sorted on disk; `learn-thinned-written`:
//! its thinned points are in their file, the model not yet written);
//! `KERRAIN_FAULT_KILL_AFTER_TILES=k` after the k-th tile checkpoint this run writes.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::symlink;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use kerrain_geom::RasterGrid;
use kerrain_io::geotiff::{self, Epsg, TILE};

use crate::banded::{self, Scratch};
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
    previews: PreviewRows,
    test: Option<TestScore>,
}

/// The previews' cells (every `step`-th cell of every `step`-th row of the raster): the
/// rows of the band of blocks being stitched, held until the band is done, then appended
/// to scratch files (heights; standard deviations; the finite ones among those, for the
/// colour scale's percentile), so that what is held is one band's rows, not the previews.
struct PreviewRows {
    scratch: Scratch,
    cols: usize,
    /// The first preview row of the band held, and its rows' heights and deviations.
    first: usize,
    z: Vec<f64>,
    sd: Vec<f64>,
    z_file: BufWriter<File>,
    sd_file: BufWriter<File>,
    finite_file: BufWriter<File>,
    finite: u64,
    written: usize,
}

impl PreviewRows {
    fn create(cols: usize) -> Result<Self> {
        let scratch = Scratch::new("stitch")?;
        let file = |name: &str| -> Result<BufWriter<File>> {
            let path = scratch.file(name);
            Ok(BufWriter::new(File::create(&path).with_context(|| {
                format!("{}: cannot create", path.display())
            })?))
        };
        Ok(Self {
            cols,
            first: 0,
            z: Vec::new(),
            sd: Vec::new(),
            z_file: file("z.bin")?,
            sd_file: file("sd.bin")?,
            finite_file: file("finite.bin")?,
            finite: 0,
            written: 0,
            scratch,
        })
    }

    /// The cell of preview row `row` (of the band that starts at `first`), column `col`.
    fn set(
        &mut self,
        first: usize,
        row: usize,
        col: usize,
        cell: Option<(f64, f64)>,
    ) -> Result<()> {
        if first != self.first {
            self.flush()?;
            self.first = first;
        }
        let at = (row - first) * self.cols + col;
        if at >= self.z.len() {
            let len = (row - first + 1) * self.cols;
            self.z.resize(len, f64::NAN);
            self.sd.resize(len, f64::NAN);
        }
        self.z[at] = cell.map_or(f64::NAN, |v| v.0);
        self.sd[at] = cell.map_or(f64::NAN, |v| v.1.sqrt());
        Ok(())
    }

    /// The band's rows to the files.
    fn flush(&mut self) -> Result<()> {
        let context = || {
            format!(
                "{}: the previews' scratch files",
                self.scratch.file("").display()
            )
        };
        let bytes = |values: &mut dyn Iterator<Item = &f64>| -> Vec<u8> {
            values.flat_map(|v| v.to_le_bytes()).collect()
        };
        self.z_file
            .write_all(&bytes(&mut self.z.iter()))
            .with_context(context)?;
        self.sd_file
            .write_all(&bytes(&mut self.sd.iter()))
            .with_context(context)?;
        let finite = bytes(&mut self.sd.iter().filter(|v| v.is_finite()));
        self.finite_file.write_all(&finite).with_context(context)?;
        self.finite += finite.len() as u64 / 8;
        self.written += self.z.len() / self.cols.max(1);
        self.z.clear();
        self.sd.clear();
        Ok(())
    }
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
            previews: PreviewRows::create(preview_cols)?,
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
        // Blocks come band after band (the same rows), so a band's preview rows are done
        // when the next band's first block comes.
        let step = self.step;
        let first = r0.div_ceil(step);
        for r in (r0.next_multiple_of(step)..r1).step_by(step) {
            for c in (c0.next_multiple_of(step)..c1).step_by(step) {
                let cell = cells[(r - r0) * width + c - c0];
                self.previews.set(first, r / step, c / step, cell)?;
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
        let rows = grid.rows.div_ceil(self.step);
        let previews =
            write_previews(dir, self.previews, rows, grid.resolution * self.step as f64)?;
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
/// to its 99th percentile) of the preview grid of `rows` rows `previews` wrote (row 0
/// north) with cells of `resolution` m; NoData light grey. Both are made row by row from
/// the scratch files (three rows of heights at a time), the percentile selected from the
/// finite deviations on disk.
fn write_previews(
    dir: &Path,
    mut previews: PreviewRows,
    rows: usize,
    resolution: f64,
) -> Result<Previews> {
    previews.flush()?;
    let PreviewRows {
        scratch,
        cols,
        z_file,
        sd_file,
        finite_file,
        finite,
        written,
        ..
    } = previews;
    let done = |w: BufWriter<File>| w.into_inner().map_err(|e| e.into_error());
    let (z_file, sd_file, finite_file) = (done(z_file)?, done(sd_file)?, done(finite_file)?);
    drop((z_file, sd_file, finite_file));
    anyhow::ensure!(written == rows, "{written} preview rows stitched of {rows}");
    let reader = |name: &str| -> Result<(BufReader<File>, PathBuf)> {
        let path = scratch.file(name);
        let f = File::open(&path).with_context(|| format!("{}: cannot read", path.display()))?;
        Ok((BufReader::new(f), path))
    };
    let read_row = |(r, path): &mut (BufReader<File>, PathBuf), row: &mut Vec<f64>| -> Result<()> {
        let mut bytes = vec![0u8; 8 * cols];
        r.read_exact(&mut bytes)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        row.clear();
        row.extend(
            bytes
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))),
        );
        Ok(())
    };
    let mut z = reader("z.bin")?;
    let (mut above, mut row, mut below) = (Vec::new(), Vec::new(), Vec::new());
    if rows > 0 {
        read_row(&mut z, &mut row)?;
        if rows > 1 {
            read_row(&mut z, &mut below)?;
        } else {
            below.clone_from(&row);
        }
    }
    let shade = kerrain_plot::png_by_rows(cols, rows, |r, out| -> Result<()> {
        if r > 0 {
            std::mem::swap(&mut above, &mut row);
            std::mem::swap(&mut row, &mut below);
            if r + 1 < rows {
                read_row(&mut z, &mut below)?;
            } else {
                below.clone_from(&row);
            }
        }
        let north = if r == 0 { &row } else { &above };
        kerrain_plot::hillshade_row(north, &row, &below, resolution, out);
        Ok(())
    })?;
    kerrain_io::write_atomic(&dir.join("elevation.png"), |w| w.write_all(&shade))?;
    let k = finite * 99 / 100;
    let hi = if k < finite {
        banded::select(&scratch.file("finite.bin"), k)?
    } else {
        1.0
    };
    let mut sd = reader("sd.bin")?;
    let mut values = Vec::new();
    let panel = kerrain_plot::png_by_rows(cols, rows, |_, out| -> Result<()> {
        read_row(&mut sd, &mut values)?;
        kerrain_plot::panel_row(&values, 0.0, hi, out);
        Ok(())
    })?;
    kerrain_io::write_atomic(&dir.join("variance.png"), |w| w.write_all(&panel))?;
    Ok(Previews {
        hillshade: shade,
        sd: panel,
        sd_max: hi,
    })
}
