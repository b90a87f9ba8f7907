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

/// The bucket grid over `points`: origin, cell side, columns and rows (at most one bucket
/// per point).
fn grid_of(points: &[[f64; 3]]) -> (Xy, f64, u64, u64) {
    let (lo, hi) = kerrain_geom::bounds(points);
    let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
    let n = points.len().max(1) as f64;
    let mut cell = (w * h * BUCKET_POINTS / n).sqrt();
    if !(cell.is_finite() && cell > 0.0) {
        cell = w.max(h).max(1.0);
    }
    loop {
        let (nx, ny) = ((w / cell) as u64 + 1, (h / cell) as u64 + 1);
        if nx.saturating_mul(ny) <= points.len() as u64 + 1 {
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
/// and returns their hash. The file is written under a temporary name and renamed: a
/// killed learn leaves no half-written file under the name a model points to.
pub fn write(model_dir: &Path, points: &[[f64; 3]]) -> Result<u64> {
    if points.len() >= u32::MAX as usize {
        bail!(
            "{}: {} thinned points, more than one file holds",
            model_dir.display(),
            points.len()
        );
    }
    let (origin, cell, nx, ny) = grid_of(points);
    // Buckets are recomputed where needed rather than held: one per point would be a
    // third of the points' own size.
    let bucket = |i: u32| {
        let p = points[i as usize];
        bucket_of([p[0], p[1]], origin, cell, nx, ny)
    };
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    order.sort_unstable_by_key(|&i| (bucket(i), i));
    let mut offsets = vec![0u64; (nx * ny + 1) as usize];
    for i in 0..points.len() as u32 {
        offsets[bucket(i) as usize + 1] += 1;
    }
    for b in 1..offsets.len() {
        offsets[b] += offsets[b - 1];
    }
    let emit = |w: &mut dyn Write| -> std::io::Result<()> {
        w.write_all(MAGIC)?;
        w.write_all(&FORMAT.to_le_bytes())?;
        w.write_all(&(points.len() as u64).to_le_bytes())?;
        for v in [origin[0], origin[1], cell] {
            w.write_all(&v.to_le_bytes())?;
        }
        w.write_all(&nx.to_le_bytes())?;
        w.write_all(&ny.to_le_bytes())?;
        for o in &offsets {
            w.write_all(&o.to_le_bytes())?;
        }
        for &i in &order {
            let p = points[i as usize];
            w.write_all(&(i as u64).to_le_bytes())?;
            for v in p {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    };
    let mut hash = Fingerprint::new();
    emit(&mut hash).expect("hashing does not fail");
    hash.end_part();
    let hash = hash.value();
    let path = thinned_path(model_dir, hash);
    kerrain_io::write_atomic(&path, |w| emit(w))?;
    Ok(hash)
}

/// Removes the thinned-point files in `model_dir` other than `keep`'s.
pub fn remove_others(model_dir: &Path, keep: Option<u64>) {
    let Ok(entries) = std::fs::read_dir(model_dir) else {
        return;
    };
    let kept = keep.map(|h| thinned_path(model_dir, h));
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("thinned-") && name.ends_with(".bin") && Some(&path) != kept.as_ref() {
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
        let hash = write(&dir, &pts).unwrap();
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

    #[test]
    fn a_damaged_or_foreign_file_is_refused_by_name() {
        let dir = dir("damaged");
        let pts = points();
        let hash = write(&dir, &pts).unwrap();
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
