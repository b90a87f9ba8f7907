//! The plan's reduced points in a training set's canonical order (by x, then y, then z),
//! on disk, for the learn stage to read as often as it needs without holding them
//! ([`kerrain_model::MapPoints`]).
//!
//! Built in two passes over the plan's points: they are spilled into strips of x (one
//! file, [`RawSpill`]), then each strip is sorted on its own and appended to the canonical
//! file. The strips cover disjoint, increasing ranges of x, so strip after strip is the
//! order one sort of all gives. The strips are about `STRIP_POINTS` points each on a
//! map of even density; what is held is one strip.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use kerrain_geom::Xy;
use kerrain_model::{canonical_order, EachRun, MapPoints, ModelError};

use crate::banded::{self, RawSpill, POINT_BYTES};

/// Points per strip of x on a map of even density.
const STRIP_POINTS: f64 = 65_536.0;
/// Points read from the file per run of a sweep.
const RUN_POINTS: usize = 1 << 16;

/// One strip of the canonical file: its first point's rank and the x of its first and
/// last points.
struct Strip {
    first: usize,
    x: [f64; 2],
}

/// The canonical file and where its strips lie.
pub struct CanonicalFile {
    path: PathBuf,
    count: usize,
    lo: Xy,
    hi: Xy,
    strips: Vec<Strip>,
}

fn io(path: &Path) -> impl Fn() -> String + '_ {
    move || format!("{}: the learn stage's sorted points", path.display())
}

impl CanonicalFile {
    /// Sorts the `count` points that `points` hands over (in runs, twice: once for their
    /// bounds, once to spill them) into the file `path`, its spill in `spill`.
    pub fn build(
        path: &Path,
        spill: &Path,
        count: usize,
        points: impl Fn(&mut dyn FnMut(&[[f64; 3]]) -> Result<()>) -> Result<()>,
    ) -> Result<Self> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        points(&mut |run| {
            let (a, b) = kerrain_geom::bounds(run);
            for k in 0..2 {
                lo[k] = lo[k].min(a[k]);
                hi[k] = hi[k].max(b[k]);
            }
            Ok(())
        })?;
        let strips = (count as f64 / STRIP_POINTS).ceil().max(1.0);
        let width = (hi[0] - lo[0]) / strips;
        let strip_of = |x: f64| {
            if width > 0.0 {
                (((x - lo[0]) / width).floor() as i64).clamp(0, strips as i64 - 1)
            } else {
                0
            }
        };
        let mut spilled = RawSpill::create(spill.to_path_buf())?;
        points(&mut |run| {
            run.iter()
                .try_for_each(|&p| spilled.push(strip_of(p[0]), p))
        })?;
        let mut w = BufWriter::new(File::create(path).with_context(io(path))?);
        let (mut index, mut written, mut bytes) = (Vec::new(), 0usize, Vec::new());
        spilled.for_each_band(|_, strip| {
            strip.sort_unstable_by(canonical_order);
            index.push(Strip {
                first: written,
                x: [strip[0][0], strip[strip.len() - 1][0]],
            });
            written += strip.len();
            bytes.clear();
            banded::encode(strip, &mut bytes);
            w.write_all(&bytes).with_context(io(path))
        })?;
        w.flush().with_context(io(path))?;
        anyhow::ensure!(
            written == count,
            "{}: {written} points sorted of {count}",
            path.display()
        );
        Ok(Self {
            path: path.to_path_buf(),
            count,
            lo,
            hi,
            strips: index,
        })
    }

    /// The points of ranks `range`, in runs of at most [`RUN_POINTS`].
    fn read(
        &self,
        range: std::ops::Range<usize>,
        each: &mut EachRun<'_>,
    ) -> Result<(), ModelError> {
        let fail = |e: std::io::Error| ModelError::Points(format!("{}: {e}", (io(&self.path))()));
        let mut f = BufReader::new(File::open(&self.path).map_err(fail)?);
        f.seek(SeekFrom::Start((range.start * POINT_BYTES) as u64))
            .map_err(fail)?;
        let mut bytes = vec![0u8; RUN_POINTS * POINT_BYTES];
        let mut at = range.start;
        while at < range.end {
            let n = (range.end - at).min(RUN_POINTS);
            f.read_exact(&mut bytes[..n * POINT_BYTES]).map_err(fail)?;
            each(&banded::decode(&bytes[..n * POINT_BYTES]))?;
            at += n;
        }
        Ok(())
    }
}

impl MapPoints for CanonicalFile {
    fn len(&self) -> usize {
        self.count
    }

    fn bounds(&self) -> (Xy, Xy) {
        (self.lo, self.hi)
    }

    fn sweep(&self, each: &mut EachRun<'_>) -> Result<(), ModelError> {
        self.read(0..self.count, each)
    }

    fn x_between(&self, lo: f64, hi: f64) -> Result<(usize, Vec<[f64; 3]>), ModelError> {
        // The strips that may hold such points, read whole; the points kept are
        // consecutive, as the file is sorted by x.
        let a = self.strips.partition_point(|s| s.x[1] < lo);
        let b = self.strips.partition_point(|s| s.x[0] <= hi);
        let end = |i: usize| self.strips.get(i).map_or(self.count, |s| s.first);
        let (mut first, mut found) = (None, Vec::new());
        if a < b {
            let mut rank = self.strips[a].first;
            self.read(self.strips[a].first..end(b), &mut |run| {
                for p in run {
                    if p[0] >= lo && p[0] <= hi {
                        first.get_or_insert(rank);
                        found.push(*p);
                    }
                    rank += 1;
                }
                Ok(())
            })?;
        }
        Ok((first.unwrap_or(0), found))
    }
}

impl Drop for CanonicalFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points sorted strip by strip are the points sorted at once, and a range of x reads
    /// the points a scan of all finds there, with the rank of the first.
    #[test]
    fn strips_sorted_apart_are_one_sort_and_ranges_of_x_find_what_a_scan_finds() {
        let dir = std::env::temp_dir().join(format!("kerrain-canonical-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut state = 3u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        // 200,000 points (4 strips), x on a lattice of 0.5 m (ties) over 1 km.
        let points: Vec<[f64; 3]> = (0..200_000)
            .map(|_| [(next() * 2000.0).floor() * 0.5, next() * 100.0, next()])
            .collect();
        let file = CanonicalFile::build(
            &dir.join("sorted"),
            &dir.join("spill"),
            points.len(),
            |each| points.chunks(7777).try_for_each(&mut *each),
        )
        .unwrap();
        assert_eq!(file.strips.len(), 4);
        let mut sorted = points.clone();
        sorted.sort_by(canonical_order);
        let mut swept = Vec::new();
        file.sweep(&mut |run| {
            swept.extend_from_slice(run);
            Ok(())
        })
        .unwrap();
        assert!(swept == sorted);
        for (lo, hi) in [
            (-5.0, 3.0),
            (240.0, 260.25),
            (499.5, 500.0),
            (998.0, 2000.0),
            (3000.0, 4000.0),
        ] {
            let (first, found) = file.x_between(lo, hi).unwrap();
            let start = sorted.partition_point(|p| p[0] < lo);
            let end = sorted.partition_point(|p| p[0] <= hi);
            assert!(found == sorted[start..end.max(start)], "{lo} {hi}");
            if !found.is_empty() {
                assert_eq!(first, start);
            }
        }
        drop(file);
        assert!(!dir.join("sorted").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
