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
//! Memory: a pass holds the points of the bands within its reach (a band is `BAND_ROWS`
//! cell rows across the map's width, 24 bytes a point), and indexes them one column of
//! `BLOCK_COLUMNS` cells at a time (`Columns`); the spill's buffers (`SPILL_POINTS`) and
//! at most `SELECT_VALUES` distances; never the whole map.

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
    let mut points = Vec::with_capacity(body.len() / POINT_BYTES);
    decode_into(body, &mut points);
    points
}

/// [`decode`], appending to `points`.
fn decode_into(body: &[u8], points: &mut Vec<[f64; 3]>) {
    points.extend(body.chunks_exact(POINT_BYTES).map(|c| {
        let v = |k: usize| f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().expect("8 bytes"));
        [v(0), v(1), v(2)]
    }));
}

fn io_context(path: &Path) -> impl Fn() -> String + '_ {
    move || format!("{}: scratch file of the plan", path.display())
}

/// The input's points sorted into bands as they are read: each band's points gather in a
/// buffer; when the buffers hold `SPILL_POINTS` together, all are appended to one file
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
        let mut points = Vec::new();
        self.read_into(range, &mut points)?;
        Ok(points)
    }

    /// [`Banded::read`] into `points` (cleared first): a pass reuses one vector for every
    /// band's neighbourhood rather than allocating each anew.
    pub fn read_into(&self, range: Range<usize>, points: &mut Vec<[f64; 3]>) -> Result<()> {
        points.clear();
        if range.is_empty() {
            return Ok(());
        }
        let first = self.bands[range.start].first;
        let last = self.bands[range.end - 1];
        let n = (last.first + last.count - first) as usize;
        let mut f = File::open(&self.path).with_context(io_context(&self.path))?;
        f.seek(SeekFrom::Start(first * POINT_BYTES as u64))
            .with_context(io_context(&self.path))?;
        // Decoded a block at a time: the bands' bytes are never held beside their points.
        points.reserve(n);
        let mut bytes = vec![0u8; STREAM_POINTS.min(n) * POINT_BYTES];
        let mut left = n;
        while left > 0 {
            let block = &mut bytes[..STREAM_POINTS.min(left) * POINT_BYTES];
            f.read_exact(block).with_context(io_context(&self.path))?;
            decode_into(block, points);
            left -= block.len() / POINT_BYTES;
        }
        Ok(())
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
        let mut points = Vec::new();
        for i in 0..self.bands.len() {
            self.read_into(i..i + 1, &mut points)?;
            each(&points)?;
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
/// a reach (first `reach` metres), column by column of `column` metres with the points
/// within the reach of the column (`Columns::each`), the reach doubled until every
/// distance is within it (no point beyond can be nearer) or every band is read (then among
/// all points at once); the distances go to `scratch` and the median is selected there.
pub fn median_spacing(
    set: &Banded,
    origin: Xy,
    reach: f64,
    column: f64,
    scratch: &Path,
) -> Result<Option<f64>> {
    let mut values = BufWriter::new(File::create(scratch).with_context(io_context(scratch))?);
    let mut n = 0u64;
    let (mut band, mut points, mut columns) = (Vec::new(), Vec::new(), Columns::default());
    for i in 0..set.bands.len() {
        let mut reach = reach.max(f64::MIN_POSITIVE);
        loop {
            let (range, targets, whole) = set.around(i, reach);
            set.read_into(range, &mut points)?;
            band.clear();
            band.resize(targets.len(), None);
            let mut certain = true;
            columns.each(&points, targets.clone(), reach, column, |local, ids| {
                let local: Vec<Xy> = local
                    .iter()
                    .map(|p| [p[0] - origin[0], p[1] - origin[1]])
                    .collect();
                let nn = kerrain_geom::nearest_distinct(&local, 0..ids.len());
                // A point outside the points read is more than `reach` away in x or y; a
                // margin of a millionth keeps the rounding of the local coordinates out of
                // the comparison.
                certain &= nn
                    .iter()
                    .all(|d| d.is_some_and(|d| d <= reach * (1.0 - 1e-6)));
                for (&id, d) in ids.iter().zip(nn) {
                    band[id as usize] = d;
                }
            });
            if whole && !certain {
                // Every band is read but some nearest neighbour lies beyond the reach in
                // x: the distances among all the points at once.
                let local: Vec<Xy> = points
                    .iter()
                    .map(|p| [p[0] - origin[0], p[1] - origin[1]])
                    .collect();
                band = kerrain_geom::nearest_distinct(&local, targets);
                certain = true;
            }
            if certain {
                for d in band.iter().flatten() {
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

/// A band's neighbourhood column by column of x ([`Columns::each`]), with the buffers a
/// pass reuses from band to band.
#[derive(Default)]
struct Columns {
    key: Vec<u32>,
    starts: Vec<usize>,
    order: Vec<u32>,
    ids: Vec<u32>,
    local: Vec<[f64; 3]>,
}

impl Columns {
    /// Calls `each` for every column of `column` metres in x (from x = 0) that holds some
    /// of `points[targets]`, with the points within `reach` of the column in x, the
    /// column's targets first (in order), and those targets' positions in `targets`. A
    /// pass then indexes one column of a band's neighbourhood at a time, not the map's
    /// width: a point not handed with a target lies more than `reach` from it in x (one
    /// handed may lie farther). Points spread over more columns than there are points are
    /// one column.
    fn each(
        &mut self,
        points: &[[f64; 3]],
        targets: Range<usize>,
        reach: f64,
        column: f64,
        mut each: impl FnMut(&[[f64; 3]], &[u32]),
    ) {
        let of = |p: &[f64; 3]| (p[0] / column).floor();
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(of(p)), hi.max(of(p)))
            });
        let Self {
            key,
            starts,
            order,
            ids,
            local,
        } = self;
        ids.clear();
        local.clear();
        if (hi - lo).is_nan() || hi - lo >= points.len() as f64 {
            ids.extend(0..targets.len() as u32);
            local.extend_from_slice(&points[targets.clone()]);
            local.extend_from_slice(&points[..targets.start]);
            local.extend_from_slice(&points[targets.end..]);
            return each(local, ids);
        }
        // The points by column (a counting sort: in index order within one).
        let columns = (hi - lo) as usize + 1;
        key.clear();
        key.extend(points.iter().map(|p| (of(p) - lo) as u32));
        starts.clear();
        starts.resize(columns + 1, 0);
        for &k in key.iter() {
            starts[k as usize + 1] += 1;
        }
        for c in 0..columns {
            starts[c + 1] += starts[c];
        }
        order.clear();
        order.resize(points.len(), 0);
        for (i, &k) in key.iter().enumerate() {
            // `starts[k]` runs ahead while column `k` fills, then is put back.
            order[starts[k as usize]] = i as u32;
            starts[k as usize] += 1;
        }
        for c in (1..=columns).rev() {
            starts[c] = starts[c - 1];
        }
        starts[0] = 0;
        // A slack beyond the reach keeps the rounding of `x / column` out of the
        // comparison: points beyond the reach change neither pass.
        let slack = |c: f64| reach * (1.0 + 1e-6) + 4.0 * f64::EPSILON * (c.abs() + 1.0) * column;
        let spread = ((slack(lo.abs().max(hi.abs())) / column).ceil() as usize).min(columns);
        for c in 0..columns {
            let own = &order[starts[c]..starts[c + 1]];
            ids.clear();
            ids.extend(
                own.iter()
                    .filter(|&&i| targets.contains(&(i as usize)))
                    .map(|&i| i - targets.start as u32),
            );
            if ids.is_empty() {
                continue;
            }
            let at = lo + c as f64;
            let reach = slack(at);
            let (x0, x1) = (at * column - reach, (at + 1.0) * column + reach);
            local.clear();
            local.extend(ids.iter().map(|&id| points[targets.start + id as usize]));
            local.extend(
                own.iter()
                    .filter(|&&i| !targets.contains(&(i as usize)))
                    .map(|&i| points[i as usize]),
            );
            // The columns within the reach either side.
            let before = starts[c.saturating_sub(spread)]..starts[c];
            let after = starts[c + 1]..starts[(c + 1 + spread).min(columns)];
            for &i in order[before].iter().chain(&order[after]) {
                let p = points[i as usize];
                if p[0] >= x0 && p[0] <= x1 {
                    local.push(p);
                }
            }
            each(local, ids);
        }
    }
}

/// The `k`-th smallest (0-based) of the non-negative f64 values in `path`, selected on
/// disk (`select_within` with `SELECT_VALUES` in memory).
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
/// of all its points at once, band by band and column by column of `column` metres), into
/// `out`; and how many were dropped.
pub fn drop_over_other_surfaces(
    set: &Banded,
    level_gap: f64,
    radius: f64,
    column: f64,
    mut out: BandedWriter,
) -> Result<(Banded, usize)> {
    let mut dropped = 0;
    let (mut over, mut points, mut columns) = (Vec::new(), Vec::new(), Columns::default());
    for i in 0..set.bands.len() {
        let (range, targets, _) = set.around(i, radius);
        set.read_into(range, &mut points)?;
        over.clear();
        over.resize(targets.len(), false);
        columns.each(&points, targets.clone(), radius, column, |local, ids| {
            let local_over =
                kerrain_geom::over_other_surfaces_of(local, 0..ids.len(), level_gap, radius);
            for (&id, o) in ids.iter().zip(local_over) {
                over[id as usize] = o;
            }
        });
        dropped += over.iter().filter(|o| **o).count();
        let kept: Vec<[f64; 3]> = points[targets]
            .iter()
            .zip(&over)
            .filter(|(_, over)| !**over)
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
        // Stray points far east, farther from everything than the set is high: their
        // nearest neighbours lie beyond the reach at which every band is read.
        for x in [300.0, 700.0] {
            points.push([x, 6.0, 1.0]);
        }
        let set = banded(&points, &scratch, "set");
        assert!(set.bands.len() > 10);
        let all = set.read(0..set.bands.len()).unwrap();
        for origin in [[0.0, 0.0], [10.3, 26.1]] {
            let xy: Vec<Xy> = all
                .iter()
                .map(|p| [p[0] - origin[0], p[1] - origin[1]])
                .collect();
            let whole = kerrain_geom::median_spacing(&xy);
            // Columns wider than the set, and narrower than the reach.
            for column in [100.0, 3.0, 0.3] {
                let by_band =
                    median_spacing(&set, origin, 0.5, column, &scratch.file("nn")).unwrap();
                assert_eq!(whole, by_band);
            }
        }
        let over = kerrain_geom::over_other_surfaces(&all, 1.0, 0.7);
        assert!(over.iter().any(|o| *o) && !over.iter().all(|o| *o));
        let expected: Vec<[f64; 3]> = all
            .iter()
            .zip(&over)
            .filter(|(_, o)| !**o)
            .map(|(p, _)| *p)
            .collect();
        let mut bytes = Vec::new();
        encode(&expected, &mut bytes);
        for column in [100.0, 3.0, 0.3] {
            let out = BandedWriter::create(scratch.file("kept")).unwrap();
            let (kept, dropped) = drop_over_other_surfaces(&set, 1.0, 0.7, column, out).unwrap();
            assert_eq!(kept.read(0..kept.bands.len()).unwrap(), expected);
            assert_eq!(dropped, over.iter().filter(|o| **o).count());
            assert_eq!(kept.hash, kerrain_model::fingerprint(&[&bytes]));
        }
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
