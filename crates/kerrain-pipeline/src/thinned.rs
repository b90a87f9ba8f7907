//! The default model's thinned points in a file of their own, `model/thinned-<hash>.bin`,
//! bucketed by position so that a tile reads only the buckets its box reaches: the saved
//! model records their count and hash, not the points (which grow with the map).
//!
//! Layout (little-endian): magic, format, count, the bucket grid (`x0, y0, cell` as f64,
//! `nx, ny` as u64), `nx * ny + 1` record offsets (bucket `b` holds records
//! `offsets[b]..offsets[b + 1]`, row by row), then the records, bucket after bucket and in
//! id order within one: id (u64, the point's position in the model's list), `x, y, z`
//! (f64). The hash is the file's fingerprint; it names the file.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use kerrain_geom::Xy;
use kerrain_model::{Fingerprint, ModelError, ThinnedPoints};

const MAGIC: &[u8; 8] = b"KRNTHIN\0";
const FORMAT: u32 = 1;
const HEADER_BYTES: u64 = 8 + 4 + 8 + 3 * 8 + 2 * 8;
const RECORD_BYTES: usize = 32;
/// Points per bucket, on average over the points' bounding box.
const BUCKET_POINTS: f64 = 64.0;

pub fn thinned_path(model_dir: &Path, hash: u64) -> PathBuf {
    model_dir.join(format!("thinned-{hash:016x}.bin"))
}

/// The bucket grid over `count` points of bounds `lo..hi`: origin, cell side, columns and
/// rows (at most one bucket per point).
fn grid_of(lo: Xy, hi: Xy, count: u64) -> (Xy, f64, u64, u64) {
    let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
    let n = count.max(1) as f64;
    let mut cell = (w * h * BUCKET_POINTS / n).sqrt();
    if !(cell.is_finite() && cell > 0.0) {
        cell = w.max(h).max(1.0);
    }
    loop {
        let (nx, ny) = ((w / cell) as u64 + 1, (h / cell) as u64 + 1);
        if nx.saturating_mul(ny) <= count + 1 {
            return (lo, cell, nx, ny);
        }
        cell *= 2.0;
    }
}

fn bucket_of(p: Xy, origin: Xy, cell: f64, nx: u64, ny: u64) -> u64 {
    let ix = (((p[0] - origin[0]) / cell).floor().max(0.0) as u64).min(nx - 1);
    let iy = (((p[1] - origin[1]) / cell).floor().max(0.0) as u64).min(ny - 1);
    iy * nx + ix
}

/// Writes `points` (the model's thinned points, in its order) bucketed into `model_dir`
/// and returns their hash ([`ThinnedWriter`] with every point in one run).
pub fn write(model_dir: &Path, scratch: &Path, points: &[[f64; 3]]) -> Result<u64> {
    let mut w = ThinnedWriter::create(model_dir, scratch)?;
    w.push(points)?;
    w.finish()
}

/// Records [`ThinnedWriter::finish`] gathers in memory at a time (32 bytes each).
const GATHER_RECORDS: u64 = 1 << 19;

/// The model's thinned points written as they are made, a run at a time in the model's
/// order: the runs go to a scratch file, and [`ThinnedWriter::finish`] writes the
/// bucketed file from it, gathering the records of consecutive buckets up to
/// `GATHER_RECORDS` at a time, so that what is held is one such group, never the points.
/// The file is written under a temporary name and renamed to its hash: a killed learn
/// leaves no half-written file under the name a model points to.
pub struct ThinnedWriter {
    model_dir: PathBuf,
    raw_path: PathBuf,
    raw: std::io::BufWriter<File>,
    count: u64,
    lo: Xy,
    hi: Xy,
}

impl ThinnedWriter {
    /// A writer into `model_dir`, its runs kept in the file `scratch` until the end.
    pub fn create(model_dir: &Path, scratch: &Path) -> Result<Self> {
        let raw = File::create(scratch)
            .with_context(|| format!("{}: cannot create", scratch.display()))?;
        Ok(Self {
            model_dir: model_dir.to_path_buf(),
            raw_path: scratch.to_path_buf(),
            raw: std::io::BufWriter::new(raw),
            count: 0,
            lo: [f64::INFINITY; 2],
            hi: [f64::NEG_INFINITY; 2],
        })
    }

    pub fn push(&mut self, points: &[[f64; 3]]) -> Result<()> {
        if self.count + points.len() as u64 >= u32::MAX as u64 {
            bail!(
                "{}: more thinned points than one file holds",
                self.model_dir.display()
            );
        }
        let (lo, hi) = kerrain_geom::bounds(points);
        for k in 0..2 {
            self.lo[k] = self.lo[k].min(lo[k]);
            self.hi[k] = self.hi[k].max(hi[k]);
        }
        for p in points {
            for v in p {
                self.raw.write_all(&v.to_le_bytes())?;
            }
        }
        self.count += points.len() as u64;
        Ok(())
    }

    /// Writes the bucketed file and returns the points' hash.
    pub fn finish(self) -> Result<u64> {
        self.finish_gathering(GATHER_RECORDS)
    }

    fn finish_gathering(mut self, gather: u64) -> Result<u64> {
        let ctx = |path: &Path| format!("{}: scratch file of the thinned points", path.display());
        self.raw.flush().with_context(|| ctx(&self.raw_path))?;
        drop(self.raw);
        let (count, raw_path) = (self.count, self.raw_path);
        let (origin, cell, nx, ny) = grid_of(self.lo, self.hi, count);
        let bucket = |p: &[f64; 3]| bucket_of([p[0], p[1]], origin, cell, nx, ny);
        // Every record (id, point) of the scratch file, in id order.
        let each = |f: &mut dyn FnMut(u64, [f64; 3])| -> Result<()> {
            let mut r = BufReader::new(File::open(&raw_path).with_context(|| ctx(&raw_path))?);
            let mut bytes = [0u8; 24];
            for id in 0..count {
                r.read_exact(&mut bytes).with_context(|| ctx(&raw_path))?;
                let v = |k: usize| {
                    f64::from_le_bytes(bytes[8 * k..8 * k + 8].try_into().expect("8 bytes"))
                };
                f(id, [v(0), v(1), v(2)]);
            }
            Ok(())
        };
        let mut offsets = vec![0u64; (nx * ny + 1) as usize];
        each(&mut |_, p| offsets[bucket(&p) as usize + 1] += 1)?;
        for b in 1..offsets.len() {
            offsets[b] += offsets[b - 1];
        }
        let emit = |w: &mut dyn Write| -> Result<()> {
            w.write_all(MAGIC)?;
            w.write_all(&FORMAT.to_le_bytes())?;
            w.write_all(&count.to_le_bytes())?;
            for v in [origin[0], origin[1], cell] {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&nx.to_le_bytes())?;
            w.write_all(&ny.to_le_bytes())?;
            for o in &offsets {
                w.write_all(&o.to_le_bytes())?;
            }
            // Consecutive buckets `first..end` holding at most `gather` records (or one
            // bucket), gathered in one pass over the scratch file.
            let buckets = offsets.len() - 1;
            let mut first = 0;
            let mut group = Vec::new();
            while first < buckets {
                let mut end = first + 1;
                while end < buckets && offsets[end + 1] - offsets[first] <= gather {
                    end += 1;
                }
                let base = offsets[first];
                let mut next: Vec<u64> = offsets[first..end].iter().map(|o| o - base).collect();
                group.clear();
                group.resize((offsets[end] - base) as usize * RECORD_BYTES, 0u8);
                each(&mut |id, p| {
                    let b = bucket(&p) as usize;
                    if (first..end).contains(&b) {
                        let at = next[b - first] as usize * RECORD_BYTES;
                        next[b - first] += 1;
                        group[at..at + 8].copy_from_slice(&id.to_le_bytes());
                        for (k, v) in p.iter().enumerate() {
                            group[at + 8 + 8 * k..at + 16 + 8 * k]
                                .copy_from_slice(&v.to_le_bytes());
                        }
                    }
                })?;
                w.write_all(&group)?;
                first = end;
            }
            Ok(())
        };
        // Written once under a fixed name while hashed, then renamed to the hash.
        let unnamed = self.model_dir.join("thinned-unnamed.bin");
        let mut hash = Fingerprint::new();
        let mut failed = None;
        kerrain_io::write_atomic(&unnamed, |w| {
            let mut both = Tee(w, &mut hash);
            emit(&mut both).map_err(|e| {
                let message = format!("{e:#}");
                failed = Some(e);
                std::io::Error::other(message)
            })
        })
        .map_err(|e| failed.take().unwrap_or_else(|| e.into()))?;
        let _ = std::fs::remove_file(&raw_path);
        hash.end_part();
        let hash = hash.value();
        let path = thinned_path(&self.model_dir, hash);
        std::fs::rename(&unnamed, &path)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        Ok(hash)
    }
}

/// Writes to a file and a fingerprint at once.
struct Tee<'a, W: Write>(&'a mut W, &'a mut Fingerprint);

impl<W: Write> Write for Tee<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.0.write(buf)?;
        self.1.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

/// Removes the thinned-point files in `model_dir` other than `keep`'s.
pub fn remove_others(model_dir: &Path, keep: Option<u64>) {
    remove_others_named(
        model_dir,
        "thinned-",
        keep.map(|h| thinned_path(model_dir, h)),
    );
}

/// Removes the files `<prefix>*.bin` in `model_dir` other than `kept`: a model's files
/// named by their hash, once another model is in place.
pub fn remove_others_named(model_dir: &Path, prefix: &str, kept: Option<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(model_dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(prefix) && name.ends_with(".bin") && Some(&path) != kept.as_ref() {
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// A thinned-point file opened for reading by box: its bucket offsets in memory, the
/// records read from the file per query.
pub struct ThinnedFile {
    path: PathBuf,
    file: Mutex<File>,
    count: u64,
    origin: Xy,
    cell: f64,
    nx: u64,
    ny: u64,
    offsets: Vec<u64>,
}

impl ThinnedFile {
    /// Opens `model_dir`'s file of `count` thinned points with hash `hash`, checked whole
    /// (its layout, its length and its hash; read once, bucket by bucket).
    pub fn open(model_dir: &Path, count: u64, hash: u64) -> Result<Self> {
        let path = thinned_path(model_dir, hash);
        let ctx = || format!("{}: cannot read the model's thinned points", path.display());
        let file = File::open(&path).with_context(ctx)?;
        let length = file.metadata().with_context(ctx)?.len();
        let mut r = BufReader::new(file);
        let mut fingerprint = Fingerprint::new();
        let mut header = [0u8; HEADER_BYTES as usize];
        r.read_exact(&mut header).with_context(ctx)?;
        fingerprint.update(&header);
        let u64_at = |k: usize| u64::from_le_bytes(header[k..k + 8].try_into().expect("8 bytes"));
        let f64_at = |k: usize| f64::from_bits(u64_at(k));
        let (origin, cell) = ([f64_at(20), f64_at(28)], f64_at(36));
        let (nx, ny) = (u64_at(44), u64_at(52));
        let buckets = nx.checked_mul(ny).filter(|&b| b >= 1 && b <= count + 1);
        let expected = buckets.and_then(|b| {
            (b + 1)
                .checked_mul(8)?
                .checked_add(count.checked_mul(RECORD_BYTES as u64)?)?
                .checked_add(HEADER_BYTES)
        });
        if &header[..8] != MAGIC
            || header[8..12] != FORMAT.to_le_bytes()
            || u64_at(12) != count
            || !(cell.is_finite() && cell > 0.0 && origin.iter().all(|v| v.is_finite()))
            || expected != Some(length)
        {
            bail!(
                "{}: not the file of {count} thinned points the model names; run `kerrain learn` again",
                path.display()
            );
        }
        let buckets = buckets.expect("checked above") as usize;
        let mut raw = vec![0u8; (buckets + 1) * 8];
        r.read_exact(&mut raw).with_context(ctx)?;
        fingerprint.update(&raw);
        let offsets: Vec<u64> = raw
            .chunks_exact(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect();
        drop(raw);
        let mut block = vec![0u8; RECORD_BYTES << 12];
        let mut left = count as usize * RECORD_BYTES;
        while left > 0 {
            let n = left.min(block.len());
            r.read_exact(&mut block[..n]).with_context(ctx)?;
            fingerprint.update(&block[..n]);
            left -= n;
        }
        fingerprint.end_part();
        if offsets[0] != 0
            || offsets[buckets] != count
            || offsets.windows(2).any(|w| w[0] > w[1])
            || fingerprint.value() != hash
        {
            bail!(
                "{}: damaged (its hash or bucket offsets do not match); run `kerrain learn` again",
                path.display()
            );
        }
        Ok(Self {
            path,
            file: Mutex::new(r.into_inner()),
            count,
            origin,
            cell,
            nx,
            ny,
            offsets,
        })
    }

    /// The records of buckets `first..=last` (one row of the grid), decoded.
    fn read_buckets(
        &self,
        first: u64,
        last: u64,
        each: &mut dyn FnMut(u64, [f64; 3]),
    ) -> Result<()> {
        let (a, b) = (
            self.offsets[first as usize],
            self.offsets[last as usize + 1],
        );
        if a == b {
            return Ok(());
        }
        let start = HEADER_BYTES + (self.offsets.len() as u64) * 8 + a * RECORD_BYTES as u64;
        let mut bytes = vec![0u8; (b - a) as usize * RECORD_BYTES];
        {
            let mut f = self.file.lock().unwrap_or_else(|e| e.into_inner());
            f.seek(SeekFrom::Start(start))?;
            f.read_exact(&mut bytes)?;
        }
        for r in bytes.chunks_exact(RECORD_BYTES) {
            let v = |k: usize| u64::from_le_bytes(r[k..k + 8].try_into().expect("8 bytes"));
            each(v(0), [8, 16, 24].map(|k| f64::from_bits(v(k))));
        }
        Ok(())
    }

    /// Every record inside the box `lo..hi`, in file order.
    fn for_each_in_box(
        &self,
        lo: Xy,
        hi: Xy,
        mut each: impl FnMut(u64, [f64; 3]),
    ) -> Result<(), ModelError> {
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return Ok(());
        }
        let first = bucket_of(lo, self.origin, self.cell, self.nx, self.ny);
        let last = bucket_of(hi, self.origin, self.cell, self.nx, self.ny);
        let (x0, y0, x1, y1) = (
            first % self.nx,
            first / self.nx,
            last % self.nx,
            last / self.nx,
        );
        for iy in y0..=y1 {
            self.read_buckets(iy * self.nx + x0, iy * self.nx + x1, &mut |id, p| {
                if p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1] {
                    each(id, p);
                }
            })
            .map_err(|e| ModelError::Thinned(format!("{}: {e}", self.path.display())))?;
        }
        Ok(())
    }
}

impl ThinnedPoints for ThinnedFile {
    fn len(&self) -> usize {
        self.count as usize
    }

    fn in_box(&self, lo: Xy, hi: Xy) -> Result<Vec<[f64; 3]>, ModelError> {
        let mut found = Vec::new();
        self.for_each_in_box(lo, hi, |id, p| found.push((id, p)))?;
        found.sort_unstable_by_key(|&(id, _)| id);
        Ok(found.into_iter().map(|(_, p)| p).collect())
    }

    fn count_in_box(&self, lo: Xy, hi: Xy) -> Result<usize, ModelError> {
        let mut n = 0;
        self.for_each_in_box(lo, hi, |_, _| n += 1)?;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An empty directory of the test's own.
    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("kerrain-thinned-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn points() -> Vec<[f64; 3]> {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| [1000.0 + 80.0 * next(), 5000.0 + 30.0 * next(), next()])
            .collect();
        // Points on a grid of whole metres, so that boxes with whole-metre edges hit them.
        pts.extend((0..200).map(|k| [1000.0 + (k % 20) as f64, 5000.0 + (k / 20) as f64, 2.0]));
        pts
    }

    #[test]
    fn a_box_finds_what_a_scan_of_every_point_finds_in_the_same_order() {
        let dir = dir("box");
        let pts = points();
        let hash = write(&dir, &dir.join("raw"), &pts).unwrap();
        let file = ThinnedFile::open(&dir, pts.len() as u64, hash).unwrap();
        assert_eq!(file.len(), pts.len());
        for (lo, hi) in [
            ([1003.0, 5002.0], [1011.0, 5007.0]),
            ([900.0, 4000.0], [2000.0, 6000.0]),
            ([1040.5, 5010.25], [1041.0, 5029.0]),
            ([1079.0, 5029.0], [1200.0, 5100.0]),
            ([0.0, 0.0], [1.0, 1.0]),
            ([1010.0, 5010.0], [1005.0, 5020.0]),
        ] {
            let inside =
                |p: &&[f64; 3]| p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1];
            let scanned: Vec<[f64; 3]> = pts.iter().filter(inside).copied().collect();
            assert_eq!(file.in_box(lo, hi).unwrap(), scanned, "{lo:?} {hi:?}");
            assert_eq!(file.count_in_box(lo, hi).unwrap(), scanned.len());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Pushed in runs and gathered a few buckets at a time, the file is the one written
    /// from all points at once.
    #[test]
    fn runs_gathered_in_groups_write_the_same_file() {
        let dir = dir("runs");
        let pts = points();
        let whole = write(&dir, &dir.join("raw"), &pts).unwrap();
        let bytes = std::fs::read(thinned_path(&dir, whole)).unwrap();
        std::fs::remove_file(thinned_path(&dir, whole)).unwrap();
        for gather in [1, 100, 1 << 20] {
            let mut w = ThinnedWriter::create(&dir, &dir.join("raw")).unwrap();
            for run in pts.chunks(301) {
                w.push(run).unwrap();
            }
            let hash = w.finish_gathering(gather).unwrap();
            assert_eq!(hash, whole, "gathering {gather}");
            assert!(std::fs::read(thinned_path(&dir, hash)).unwrap() == bytes);
            assert!(!dir.join("raw").exists() && !dir.join("thinned-unnamed.bin").exists());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_damaged_or_foreign_file_is_refused_by_name() {
        let dir = dir("damaged");
        let pts = points();
        let hash = write(&dir, &dir.join("raw"), &pts).unwrap();
        let path = thinned_path(&dir, hash);
        let wrong_count = ThinnedFile::open(&dir, pts.len() as u64 + 1, hash);
        assert!(wrong_count.err().unwrap().to_string().contains("thinned-"));
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let damaged = ThinnedFile::open(&dir, pts.len() as u64, hash)
            .err()
            .unwrap();
        assert!(damaged.to_string().contains("damaged"), "{damaged}");
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let cut = ThinnedFile::open(&dir, pts.len() as u64, hash)
            .err()
            .unwrap();
        assert!(cut.to_string().contains("not the file"), "{cut}");
        remove_others(&dir, None);
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
