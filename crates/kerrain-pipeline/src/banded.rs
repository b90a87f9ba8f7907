//! The plan's passes over a map larger than memory: points on disk in bands of reduction-cell
//! rows, south to north, each pass holding one band and the bands within its reach.
//!
//! - [`RawSpill`]: the input's points as read, sorted into bands (the one pass over the
//!   input);
//! - [`Banded`]: points band after band in one file, with each band's range and y-bounds;
//!   the reduction writes its points so, in the whole map's reduction order (a cell lies in
//!   one band, and the reduction orders its cells row by row);
//! - [`median_spacing`]: the whole set's median distance to the nearest distinct neighbour,
//!   exactly [`kerrain_geom::median_spacing`]'s: a band's neighbours widen until every one of
//!   its distances is certain, and the median is selected from the distances on disk;
//! - [`drop_over_other_surfaces`]: [`kerrain_geom::over_other_surfaces`] band by band, with
//!   the bands within its radius as neighbours.
//!
//! Memory: a pass holds the bands within its reach (a band is `BAND_ROWS` cell rows across
//! the map's width), the spill's buffers ([`SPILL_POINTS`]) and at most [`SELECT_VALUES`]
//! distances; never the whole map.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use kerrain_geom::Xy;
use kerrain_model::Fingerprint;

/// Rows of reduction cells per band.
pub const BAND_ROWS: i64 = 16;
/// Columns of reduction cells a band is reduced in at a time: what the reduction holds is
/// one block of a band, not the map's width.
pub const BLOCK_COLUMNS: i64 = 256;
/// Points the spill's buffers have room for, all bands together, before they are written out.
const SPILL_POINTS: usize = 1 << 18;
/// Distances a median selection sorts in memory; more are narrowed down pass by pass.
const SELECT_VALUES: usize = 1 << 20;
/// Bytes of one point on disk (`x, y, z` as little-endian f64), as in the plan's files.
pub const POINT_BYTES: usize = 24;
/// Points read or written per block when a file is streamed.
const STREAM_POINTS: usize = 1 << 16;

/// A directory in `TMPDIR` for a stage's passes' files (the plan's, the learn's), removed
/// with what it holds when dropped: a stage that fails leaves nothing behind, one that is
/// killed its `kerrain-STAGE-PID-*` directory (the output directory is untouched either way).
pub struct Scratch {
    dir: PathBuf,
}

impl Scratch {
    /// `stage` names the directory.
    pub fn new(stage: &str) -> Result<Self> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let dir =
            std::env::temp_dir().join(format!("kerrain-{stage}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).with_context(|| {
            format!(
                "{}: cannot create the {stage}'s scratch directory (TMPDIR)",
                dir.display()
            )
        })?;
        Ok(Self { dir })
    }

    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn encode(points: &[[f64; 3]], out: &mut Vec<u8>) {
    for p in points {
        for v in p {
            out.extend(v.to_le_bytes());
        }
    }
}

pub fn decode(body: &[u8]) -> Vec<[f64; 3]> {
    body.chunks_exact(POINT_BYTES)
        .map(|c| {
            let v = |k: usize| f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().expect("8 bytes"));
            [v(0), v(1), v(2)]
        })
        .collect()
}

fn io_context(path: &Path) -> impl Fn() -> String + '_ {
    move || format!("{}: scratch file of the plan", path.display())
}

/// The input's points sorted into bands as they are read: each band's points gather in a
/// buffer; when the buffers hold [`SPILL_POINTS`] together, all are appended to one file
/// as blocks.
pub struct RawSpill {
    path: PathBuf,
    w: BufWriter<File>,
    blocks: BTreeMap<i64, Vec<(u64, u64)>>,
    buffers: BTreeMap<i64, Vec<[f64; 3]>>,
    /// Points the buffers have room for, all together (what they hold in memory).
    buffered: usize,
    written: u64,
}

impl RawSpill {
    pub fn create(path: PathBuf) -> Result<Self> {
        let w = BufWriter::new(File::create(&path).with_context(io_context(&path))?);
        Ok(Self {
            path,
            w,
            blocks: BTreeMap::new(),
            buffers: BTreeMap::new(),
            buffered: 0,
            written: 0,
        })
    }

    pub fn push(&mut self, band: i64, p: [f64; 3]) -> Result<()> {
        let buffer = self.buffers.entry(band).or_default();
        let before = buffer.capacity();
        buffer.push(p);
        self.buffered += buffer.capacity() - before;
        if self.buffered >= SPILL_POINTS {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        let mut bytes = Vec::new();
        for (band, points) in std::mem::take(&mut self.buffers) {
            bytes.clear();
            encode(&points, &mut bytes);
            self.w
                .write_all(&bytes)
                .with_context(io_context(&self.path))?;
            let n = points.len() as u64;
            self.blocks.entry(band).or_default().push((self.written, n));
            self.written += n;
        }
        self.buffered = 0;
        Ok(())
    }

    /// Calls `each` with every band that has points and its points, in increasing order of
    /// band, each band's in the order pushed (`each` may reorder them).
    pub fn for_each_band(
        mut self,
        mut each: impl FnMut(i64, &mut [[f64; 3]]) -> Result<()>,
    ) -> Result<()> {
        self.flush()?;
        self.w.flush().with_context(io_context(&self.path))?;
        drop(self.w);
        let mut f = File::open(&self.path).with_context(io_context(&self.path))?;
        let mut bytes = Vec::new();
        for (&band, blocks) in &self.blocks {
            let total: u64 = blocks.iter().map(|b| b.1).sum();
            let mut points = Vec::with_capacity(total as usize);
            for &(first, n) in blocks {
                f.seek(SeekFrom::Start(first * POINT_BYTES as u64))
                    .with_context(io_context(&self.path))?;
                bytes.resize(n as usize * POINT_BYTES, 0);
                f.read_exact(&mut bytes)
                    .with_context(io_context(&self.path))?;
                points.extend(decode(&bytes));
            }
            each(band, &mut points)?;
        }
        drop(f);
        let _ = std::fs::remove_file(&self.path);
        Ok(())
    }
}

/// One band of a [`Banded`] file: its points' range and the bounds of their y.
#[derive(Clone, Copy, Debug)]
pub struct Band {
    pub first: u64,
    pub count: u64,
    pub ylo: f64,
    pub yhi: f64,
}

/// Points on disk band after band, south to north.
pub struct Banded {
    path: PathBuf,
    pub bands: Vec<Band>,
    pub count: u64,
    /// FNV-1a of the points' bytes ([`kerrain_model::fingerprint`] of them as one part).
    pub hash: u64,
}

impl Banded {
    /// The points of bands `range`, in order.
    pub fn read(&self, range: Range<usize>) -> Result<Vec<[f64; 3]>> {
        if range.is_empty() {
            return Ok(Vec::new());
        }
        let first = self.bands[range.start].first;
        let last = self.bands[range.end - 1];
        let n = last.first + last.count - first;
        let mut f = File::open(&self.path).with_context(io_context(&self.path))?;
        f.seek(SeekFrom::Start(first * POINT_BYTES as u64))
            .with_context(io_context(&self.path))?;
        let mut bytes = vec![0u8; n as usize * POINT_BYTES];
        f.read_exact(&mut bytes)
            .with_context(io_context(&self.path))?;
        Ok(decode(&bytes))
    }

    /// The bands with points whose y lies in `lo..=hi`, as one range (bands are ordered
    /// by y).
    pub fn overlapping(&self, lo: f64, hi: f64) -> Range<usize> {
        let hit = |b: &Band| b.yhi >= lo && b.ylo <= hi;
        match self.bands.iter().position(hit) {
            Some(start) => start..self.bands.iter().rposition(hit).expect("one hit") + 1,
            None => 0..0,
        }
    }

    /// Band `i` and the bands within `reach` of it, the position of band `i`'s points
    /// among theirs, and whether they are all the bands.
    fn around(&self, i: usize, reach: f64) -> (Range<usize>, Range<usize>, bool) {
        let b = self.bands[i];
        let range = self.overlapping(b.ylo - reach, b.yhi + reach);
        let off = (b.first - self.bands[range.start].first) as usize;
        let whole = range.start == 0 && range.end == self.bands.len();
        (range, off..off + b.count as usize, whole)
    }

    /// Writes the points' bytes to `w`.
    pub fn copy_to(&self, w: &mut impl Write) -> Result<()> {
        let mut r = BufReader::new(File::open(&self.path).with_context(io_context(&self.path))?);
        std::io::copy(&mut r, w).with_context(io_context(&self.path))?;
        Ok(())
    }

    /// Calls `each` with every band's points in turn.
    pub fn for_each_band(&self, mut each: impl FnMut(&[[f64; 3]]) -> Result<()>) -> Result<()> {
        for i in 0..self.bands.len() {
            each(&self.read(i..i + 1)?)?;
        }
        Ok(())
    }
}

/// Writes a [`Banded`] file one band at a time.
pub struct BandedWriter {
    path: PathBuf,
    w: BufWriter<File>,
    bands: Vec<Band>,
    count: u64,
    hash: Fingerprint,
    bytes: Vec<u8>,
}

impl BandedWriter {
    pub fn create(path: PathBuf) -> Result<Self> {
        let w = BufWriter::new(File::create(&path).with_context(io_context(&path))?);
        Ok(Self {
            path,
            w,
            bands: Vec::new(),
            count: 0,
            hash: Fingerprint::new(),
            bytes: Vec::new(),
        })
    }

    /// Appends the next band (north of the ones before); an empty band is not kept.
    pub fn band(&mut self, points: &[[f64; 3]]) -> Result<()> {
        if points.is_empty() {
            return Ok(());
        }
        let (ylo, yhi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[1]), hi.max(p[1]))
            });
        self.bands.push(Band {
            first: self.count,
            count: points.len() as u64,
            ylo,
            yhi,
        });
        self.count += points.len() as u64;
        for chunk in points.chunks(STREAM_POINTS) {
            self.bytes.clear();
            encode(chunk, &mut self.bytes);
            self.hash.update(&self.bytes);
            self.w
                .write_all(&self.bytes)
                .with_context(io_context(&self.path))?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<Banded> {
        self.w.flush().with_context(io_context(&self.path))?;
        self.hash.end_part();
        Ok(Banded {
            path: self.path,
            bands: self.bands,
            count: self.count,
            hash: self.hash.value(),
        })
    }
}

/// [`kerrain_geom::median_spacing`] of all of `set`'s points in coordinates relative to
/// `origin`, with the same value: each band's distances are computed among the bands within
/// a reach (first `reach` metres), doubled until every distance is within it (no point
/// beyond can be nearer); the distances go to `scratch` and the median is selected there.
pub fn median_spacing(set: &Banded, origin: Xy, reach: f64, scratch: &Path) -> Result<Option<f64>> {
    let mut values = BufWriter::new(File::create(scratch).with_context(io_context(scratch))?);
    let mut n = 0u64;
    for i in 0..set.bands.len() {
        let mut reach = reach.max(f64::MIN_POSITIVE);
        loop {
            let (range, targets, whole) = set.around(i, reach);
            let local: Vec<Xy> = set
                .read(range)?
                .iter()
                .map(|p| [p[0] - origin[0], p[1] - origin[1]])
                .collect();
            let nn = kerrain_geom::nearest_distinct(&local, targets);
            // A point outside the bands read is more than `reach` away in y; a margin of a
            // millionth keeps the rounding of the local coordinates out of the comparison.
            let certain = nn
                .iter()
                .all(|d| d.is_some_and(|d| d <= reach * (1.0 - 1e-6)));
            if whole || certain {
                for d in nn.into_iter().flatten() {
                    values
                        .write_all(&d.to_le_bytes())
                        .with_context(io_context(scratch))?;
                    n += 1;
                }
                break;
            }
            reach *= 2.0;
        }
    }
    values.flush().with_context(io_context(scratch))?;
    drop(values);
    if n == 0 {
        return Ok(None);
    }
    let median = select(scratch, n / 2)?;
    let _ = std::fs::remove_file(scratch);
    Ok(Some(median))
}

/// The `k`-th smallest (0-based) of the non-negative f64 values in `path`, selected on
/// disk ([`select_within`] with [`SELECT_VALUES`] in memory).
pub fn select(path: &Path, k: u64) -> Result<f64> {
    select_within(path, k, SELECT_VALUES)
}

/// The `k`-th smallest (0-based) of the positive f64 values in `path`: the values are
/// narrowed 16 bits of their (order-preserving) bit pattern per pass until at most
/// `in_memory` are left, which are sorted.
fn select_within(path: &Path, mut k: u64, in_memory: usize) -> Result<f64> {
    let each = |f: &mut dyn FnMut(u64)| -> Result<()> {
        let mut r = BufReader::new(File::open(path).with_context(io_context(path))?);
        let mut buf = vec![0u8; 8 * STREAM_POINTS];
        loop {
            let mut got = 0;
            while got < buf.len() {
                let n = r.read(&mut buf[got..]).with_context(io_context(path))?;
                if n == 0 {
                    break;
                }
                got += n;
            }
            for c in buf[..got].chunks_exact(8) {
                f(u64::from_le_bytes(c.try_into().expect("8 bytes")));
            }
            if got < buf.len() {
                return Ok(());
            }
        }
    };
    // Values whose bits above `shift` equal `prefix` are still in the running.
    let (mut prefix, mut shift) = (0u64, 64u32);
    loop {
        let inside = |bits: u64, prefix: u64, shift: u32| shift == 64 || bits >> shift == prefix;
        let mut count = 0u64;
        each(&mut |bits| count += inside(bits, prefix, shift) as u64)?;
        if count as usize <= in_memory || shift == 0 {
            let mut left = Vec::with_capacity(count as usize);
            each(&mut |bits| {
                if inside(bits, prefix, shift) {
                    left.push(f64::from_bits(bits));
                }
            })?;
            left.sort_by(f64::total_cmp);
            return Ok(left[k as usize]);
        }
        let next = shift - 16;
        let mut hist = vec![0u64; 1 << 16];
        each(&mut |bits| {
            if inside(bits, prefix, shift) {
                hist[((bits >> next) & 0xffff) as usize] += 1;
            }
        })?;
        let mut bucket = 0;
        while k >= hist[bucket] {
            k -= hist[bucket];
            bucket += 1;
        }
        prefix = if shift == 64 {
            bucket as u64
        } else {
            (prefix << 16) | bucket as u64
        };
        shift = next;
    }
}

/// `set` without the points over another surface ([`kerrain_geom::over_other_surfaces`]
/// of all its points at once, band by band), into `out`; and how many were dropped.
pub fn drop_over_other_surfaces(
    set: &Banded,
    level_gap: f64,
    radius: f64,
    mut out: BandedWriter,
) -> Result<(Banded, usize)> {
    let mut dropped = 0;
    for i in 0..set.bands.len() {
        let (range, targets, _) = set.around(i, radius);
        let points = set.read(range)?;
        let over =
            kerrain_geom::over_other_surfaces_of(&points, targets.clone(), level_gap, radius);
        dropped += over.iter().filter(|o| **o).count();
        let kept: Vec<[f64; 3]> = points[targets]
            .iter()
            .zip(over)
            .filter(|(_, over)| !over)
            .map(|(p, _)| *p)
            .collect();
        out.band(&kept)?;
    }
    Ok((out.finish()?, dropped))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points in bands of 1 m by y, as the reduction writes them.
    fn banded(points: &[[f64; 3]], scratch: &Scratch, name: &str) -> Banded {
        let mut sorted = points.to_vec();
        sorted.sort_by(|a, b| a[1].total_cmp(&b[1]));
        let mut w = BandedWriter::create(scratch.file(name)).unwrap();
        for band in sorted.chunk_by(|a, b| a[1].floor() == b[1].floor()) {
            w.band(band).unwrap();
        }
        w.finish().unwrap()
    }

    fn scattered(n: usize, seed: u64) -> Vec<[f64; 3]> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                [
                    20.0 * rng.random::<f64>(),
                    12.0 * rng.random::<f64>(),
                    3.0 * rng.random::<f64>(),
                ]
            })
            .collect()
    }

    #[test]
    fn banded_passes_give_what_the_whole_set_gives() {
        let scratch = Scratch::new("test").unwrap();
        let mut points = scattered(3000, 7);
        // A far point alone: its neighbour lies bands away.
        points.push([5.0, 40.0, 0.0]);
        points.push([5.0, 40.0, 0.0]);
        let set = banded(&points, &scratch, "set");
        assert!(set.bands.len() > 10);
        let all = set.read(0..set.bands.len()).unwrap();
        for origin in [[0.0, 0.0], [10.3, 26.1]] {
            let xy: Vec<Xy> = all
                .iter()
                .map(|p| [p[0] - origin[0], p[1] - origin[1]])
                .collect();
            let whole = kerrain_geom::median_spacing(&xy);
            let by_band = median_spacing(&set, origin, 0.5, &scratch.file("nn")).unwrap();
            assert_eq!(whole, by_band);
        }
        let over = kerrain_geom::over_other_surfaces(&all, 1.0, 0.7);
        assert!(over.iter().any(|o| *o) && !over.iter().all(|o| *o));
        let out = BandedWriter::create(scratch.file("kept")).unwrap();
        let (kept, dropped) = drop_over_other_surfaces(&set, 1.0, 0.7, out).unwrap();
        let expected: Vec<[f64; 3]> = all
            .iter()
            .zip(&over)
            .filter(|(_, o)| !**o)
            .map(|(p, _)| *p)
            .collect();
        assert_eq!(kept.read(0..kept.bands.len()).unwrap(), expected);
        assert_eq!(dropped, over.iter().filter(|o| **o).count());
        let mut bytes = Vec::new();
        encode(&expected, &mut bytes);
        assert_eq!(kept.hash, kerrain_model::fingerprint(&[&bytes]));
    }

    #[test]
    fn the_median_is_selected_exactly_from_disk() {
        let scratch = Scratch::new("test").unwrap();
        let path = scratch.file("values");
        // Many equal values and a spread: selection must narrow through every level.
        let mut values: Vec<f64> = (0..3000).map(|i| 0.25 + (i % 7) as f64 * 1e-12).collect();
        values.extend((0..500).map(|i| 1.0 + i as f64));
        let mut bytes = Vec::new();
        for v in &values {
            bytes.extend(v.to_le_bytes());
        }
        std::fs::write(&path, &bytes).unwrap();
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        for k in [0, 1, 1749, 2999, 3000, 3499] {
            assert_eq!(select_within(&path, k as u64, 10).unwrap(), sorted[k]);
            assert_eq!(
                select_within(&path, k as u64, SELECT_VALUES).unwrap(),
                sorted[k]
            );
        }
    }
}
