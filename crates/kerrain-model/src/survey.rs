//! A whole map's points as learning reads them: in canonical order (by x, then y, then z),
//! run after run, and by neighbourhood, so that the global stage learns from a map that
//! memory does not hold. Two sources: a [`TrainingSet`] (held and indexed) and a
//! [`MapPoints`] (a caller's store, read as often as learning needs), both seen through
//! [`Canonical`] in the training frame's local coordinates, where every sum, seeded draw
//! and neighbour search gives the same bits from either. [`GlobalFit::learn_from_map`]
//! learns from the latter.

use kerrain_geom::{ConvexHull, Xy};

use crate::training::Frame;
use crate::{
    learn_stationary_reporting, two_scale, GlobalFit, KeepTable, KeepThinned, Method, ModelConfig,
    ModelError, Par, Progress, TrainingSet,
};

/// Takes a run of a map's points (absolute `x, y, z`).
pub type EachRun<'a> = dyn FnMut(&[[f64; 3]]) -> Result<(), ModelError> + 'a;

/// Takes a run of canonical points: local `x, y` and heights.
pub(crate) type EachLocalRun<'a> = dyn FnMut(&[Xy], &[f64]) -> Result<(), ModelError> + 'a;

/// Points near a place: rank, local `x, y` and height of each, in rank order.
pub(crate) type Neighbourhood = Vec<(usize, Xy, f64)>;

/// A map's points (absolute `x, y, z`) in canonical order (by x, then y, then z, as a
/// [`TrainingSet`] keeps them), read from wherever the caller keeps them.
pub trait MapPoints {
    /// How many points there are.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The bounding box `(lo, hi)` of the points' `x, y`.
    fn bounds(&self) -> (Xy, Xy);
    /// Hands every point to `each` in canonical order, a run at a time.
    fn sweep(&self, each: &mut EachRun<'_>) -> Result<(), ModelError>;
    /// The points whose `x` lies in `lo..=hi` (consecutive in canonical order) and the
    /// rank of the first of them.
    fn x_between(&self, lo: f64, hi: f64) -> Result<(usize, Vec<[f64; 3]>), ModelError>;
}

/// Canonical points in a training frame's local coordinates: what learning reads.
pub(crate) trait Canonical {
    fn len(&self) -> usize;
    /// Every point in canonical order, a run at a time: local `x, y` and heights.
    fn sweep(&self, each: &mut EachLocalRun<'_>) -> Result<(), ModelError>;
    /// The local `x, y` and heights of the points of (increasing) `ranks`.
    fn at(&self, ranks: &[usize]) -> Result<Vec<(Xy, f64)>, ModelError>;
    /// The `k` points nearest to local `q` (distance, then rank), in rank order: rank,
    /// local `x, y` and height each.
    fn nearest(&self, q: Xy, k: usize) -> Result<Neighbourhood, ModelError>;
}

impl Canonical for TrainingSet {
    fn len(&self) -> usize {
        self.z.len()
    }

    fn sweep(&self, each: &mut EachLocalRun<'_>) -> Result<(), ModelError> {
        each(self.index.points(), &self.z)
    }

    fn at(&self, ranks: &[usize]) -> Result<Vec<(Xy, f64)>, ModelError> {
        let xy = self.index.points();
        Ok(ranks.iter().map(|&i| (xy[i], self.z[i])).collect())
    }

    fn nearest(&self, q: Xy, k: usize) -> Result<Neighbourhood, ModelError> {
        let mut nearest = Vec::new();
        self.index.k_nearest(q, k, &mut nearest);
        let mut ranks: Vec<usize> = nearest.iter().map(|&(i, _)| i).collect();
        ranks.sort_unstable();
        let xy = self.index.points();
        Ok(ranks.into_iter().map(|i| (i, xy[i], self.z[i])).collect())
    }
}

/// A [`MapPoints`] in the local frame about `origin`, coordinates converted as
/// [`TrainingSet`] converts them (`x - origin`).
pub(crate) struct Framed<'a> {
    pub(crate) map: &'a dyn MapPoints,
    pub(crate) origin: Xy,
    /// The points' spacing, the smallest radius a neighbour search starts from.
    pub(crate) spacing: f64,
}

impl Framed<'_> {
    fn local(&self, p: &[f64; 3]) -> Xy {
        [p[0] - self.origin[0], p[1] - self.origin[1]]
    }
}

impl Canonical for Framed<'_> {
    fn len(&self) -> usize {
        self.map.len()
    }

    fn sweep(&self, each: &mut EachLocalRun<'_>) -> Result<(), ModelError> {
        let (mut xy, mut z) = (Vec::new(), Vec::new());
        let mut rank = 0;
        self.map.sweep(&mut |run| {
            if let Some(k) = run.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
                return Err(ModelError::NonFinite { index: rank + k });
            }
            rank += run.len();
            xy.clear();
            z.clear();
            xy.extend(run.iter().map(|p| self.local(p)));
            z.extend(run.iter().map(|p| p[2]));
            each(&xy, &z)
        })
    }

    fn at(&self, ranks: &[usize]) -> Result<Vec<(Xy, f64)>, ModelError> {
        let (mut out, mut first) = (Vec::with_capacity(ranks.len()), 0);
        self.map.sweep(&mut |run| {
            let end = first + run.len();
            while let Some(&r) = ranks.get(out.len()).filter(|&&r| r < end) {
                let p = &run[r - first];
                out.push((self.local(p), p[2]));
            }
            first = end;
            Ok(())
        })?;
        Ok(out)
    }

    /// The points within a radius of `q` in x, read from the map; the radius, from the
    /// map's mean density, doubles until the `k`-th nearest lies within it (every point
    /// not read is farther).
    fn nearest(&self, q: Xy, k: usize) -> Result<Neighbourhood, ModelError> {
        let n = self.map.len();
        let k = k.min(n);
        if k == 0 {
            return Ok(Vec::new());
        }
        let (lo, hi) = self.map.bounds();
        let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        let density = n as f64 / area.max(f64::MIN_POSITIVE);
        let mut r = (2.0 * k as f64 / (std::f64::consts::PI * density))
            .sqrt()
            .max(self.spacing);
        loop {
            // A margin far above the rounding of `x - origin`: a point not read lies
            // more than `r` away in local x.
            let margin = 1e-9 * (1.0 + self.origin[0].abs() + q[0].abs() + r);
            let x = self.origin[0] + q[0];
            let (first, run) = self.map.x_between(x - r - margin, x + r + margin)?;
            let mut found: Vec<(f64, usize)> = run
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    let l = self.local(p);
                    ((l[0] - q[0]).powi(2) + (l[1] - q[1]).powi(2), first + j)
                })
                .collect();
            let whole = run.len() == n;
            if found.len() >= k {
                let by_distance =
                    |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
                let (_, kth, _) = found.select_nth_unstable_by(k - 1, by_distance);
                if kth.0 <= r * r || whole {
                    found.truncate(k);
                    let mut ranks: Vec<usize> = found.iter().map(|f| f.1).collect();
                    ranks.sort_unstable();
                    return Ok(ranks
                        .into_iter()
                        .map(|i| {
                            let p = &run[i - first];
                            (i, self.local(p), p[2])
                        })
                        .collect());
                }
            }
            if !r.is_finite() {
                return Err(ModelError::Degenerate);
            }
            r *= 2.0;
        }
    }
}

/// The sum of the heights of canonical `points`, added in canonical order as
/// `Iterator::sum` adds them.
pub(crate) fn height_sum(points: &dyn Canonical) -> Result<f64, ModelError> {
    let mut sum = std::iter::empty::<f64>().sum::<f64>();
    points.sweep(&mut |_, z| {
        sum = z.iter().fold(sum, |s, &v| s + v);
        Ok(())
    })?;
    Ok(sum)
}

/// What one sweep over a map's canonical points gives: the sum of the heights (added in
/// canonical order), the knots of blocks of `block`, the points thinned to blocks of
/// `thin_block` (absolute, handed to `thinned` a run at a time) and the footprint (the
/// local points' convex hull).
pub(crate) struct Survey {
    pub(crate) height_sum: f64,
    pub(crate) knots: Vec<Xy>,
    pub(crate) knot_z: Vec<f64>,
    pub(crate) footprint: ConvexHull,
}

impl Survey {
    pub(crate) fn of(
        points: &dyn Canonical,
        origin: Xy,
        block: f64,
        thin_block: f64,
        thinned: &mut EachRun<'_>,
    ) -> Result<Self, ModelError> {
        use crate::two_scale::KnotColumns;
        // The sum `Iterator::sum` makes: the same start, the same order.
        let mut height_sum = std::iter::empty::<f64>().sum::<f64>();
        let (mut knots, mut knot_z) = (Vec::new(), Vec::new());
        let mut hull_vertices: Vec<Xy> = Vec::new();
        let (mut coarse, mut fine) = (KnotColumns::new(block), KnotColumns::new(thin_block));
        let mut thin_run: Vec<[f64; 3]> = Vec::new();
        let absolute = |p: Xy, z: f64| [p[0] + origin[0], p[1] + origin[1], z];
        points.sweep(&mut |xy, z| {
            height_sum = z.iter().fold(height_sum, |s, &v| s + v);
            coarse.push(xy, z, &mut |p, h| {
                knots.push(p);
                knot_z.push(h);
            });
            thin_run.clear();
            fine.push(xy, z, &mut |p, h| thin_run.push(absolute(p, h)));
            hull_vertices.extend_from_slice(ConvexHull::of_slice(xy).vertices());
            // The hull of the runs' hulls' vertices is the hull of the points.
            hull_vertices = ConvexHull::of(hull_vertices.drain(..)).vertices().to_vec();
            if thin_run.is_empty() {
                return Ok(());
            }
            thinned(&thin_run)
        })?;
        coarse.finish(&mut |p, h| {
            knots.push(p);
            knot_z.push(h);
        });
        thin_run.clear();
        fine.finish(&mut |p, h| thin_run.push(absolute(p, h)));
        if !thin_run.is_empty() {
            thinned(&thin_run)?;
        }
        knots.shrink_to_fit();
        knot_z.shrink_to_fit();
        Ok(Self {
            height_sum,
            knots,
            knot_z,
            footprint: ConvexHull::of(hull_vertices),
        })
    }
}

/// The knots of blocks of `block` of one sweep over `points`: the ones [`Survey::of`]
/// gives, made again where they were not held.
pub(crate) fn knots(points: &dyn Canonical, block: f64) -> Result<(Vec<Xy>, Vec<f64>), ModelError> {
    let mut columns = crate::two_scale::KnotColumns::new(block);
    let (mut knots, mut knot_z) = (Vec::new(), Vec::new());
    let mut emit = |p: Xy, h: f64| {
        knots.push(p);
        knot_z.push(h);
    };
    points.sweep(&mut |xy, z| {
        columns.push(xy, z, &mut emit);
        Ok(())
    })?;
    columns.finish(&mut emit);
    knots.shrink_to_fit();
    knot_z.shrink_to_fit();
    Ok((knots, knot_z))
}

impl GlobalFit {
    /// [`GlobalFit::learn_detaching_thinned`] from a map's points read off `map` (in
    /// canonical order, of median spacing `spacing`) rather than held: the same fit, bit
    /// for bit, as from a training set of the same points. A map of up to
    /// `two_scale::CALIBRATION_POINTS` points is read into one (its gap blend is
    /// calibrated on all of them); a larger one is swept once for the mean height, the
    /// knots, the thinned points and the footprint, and read again only where the
    /// learning samples lie (the stationary patches, the calibration windows), so that
    /// learning holds the knots and those samples, never the points. With `table` (an
    /// absolute box), the default model's trend is tabulated over it, as
    /// [`GlobalFit::tabulate_trend`] would, while its windows are conditioned, a few rows
    /// of them at a time.
    #[allow(clippy::too_many_arguments)]
    pub fn learn_from_map(
        map: &dyn MapPoints,
        spacing: f64,
        method: Method,
        cfg: &ModelConfig,
        progress: &dyn Progress,
        par: Par,
        keep: &mut dyn KeepThinned,
        table: Option<(Xy, Xy)>,
        keep_table: Option<&mut dyn KeepTable>,
    ) -> Result<Self, ModelError> {
        Self::learn_from_map_holding(
            map,
            spacing,
            method,
            cfg,
            progress,
            par,
            keep,
            table.map(|b| (b, keep_table)),
            two_scale::CALIBRATION_POINTS,
        )
    }

    /// [`GlobalFit::learn_from_map`], reading maps of up to `hold` points into a training set.
    #[allow(clippy::too_many_arguments)]
    fn learn_from_map_holding(
        map: &dyn MapPoints,
        spacing: f64,
        method: Method,
        cfg: &ModelConfig,
        progress: &dyn Progress,
        par: Par,
        keep: &mut dyn KeepThinned,
        table: Option<two_scale::TrendTable<'_>>,
        hold: usize,
    ) -> Result<Self, ModelError> {
        let n = map.len();
        if n <= hold || n < 3 {
            let mut points = Vec::with_capacity(n);
            map.sweep(&mut |run| {
                points.extend_from_slice(run);
                Ok(())
            })?;
            let whole = TrainingSet::from_points(points)?;
            let mut fit = Self::learn_detaching_thinned_calibrating(
                whole, method, cfg, progress, par, keep, hold,
            )?;
            if let Some(((lo, hi), _)) = table {
                fit.tabulate_trend(lo, hi, par);
            }
            return Ok(fit);
        }
        let (lo, hi) = map.bounds();
        if lo == hi {
            return Err(ModelError::Degenerate);
        }
        // The frame a training set of these points would have.
        let origin = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let points = Framed {
            map,
            origin,
            spacing,
        };
        let surveyed = match method {
            Method::TwoScale => Some(two_scale::survey(
                &points,
                origin,
                spacing,
                cfg,
                Some(keep),
            )?),
            _ => None,
        };
        let height_sum = match &surveyed {
            Some(s) => s.height_sum,
            None => height_sum(&points)?,
        };
        let frame = Frame {
            spacing,
            mean: height_sum / n as f64,
            extent: (hi[0] - lo[0]).hypot(hi[1] - lo[1]),
        };
        let mut fit = Self {
            frame,
            stationary: None,
            two_scale: None,
            method,
            config: cfg.clone(),
        };
        if !method.is_gp() {
            return Ok(fit);
        }
        let stationary = learn_stationary_reporting(&points, &frame, cfg, progress, par)?;
        if let Some(surveyed) = surveyed {
            fit.two_scale = Some(two_scale::learn_from_map(
                &points,
                origin,
                &frame,
                surveyed,
                &stationary,
                cfg,
                progress,
                par,
                table,
            )?);
        }
        fit.stationary = Some(stationary);
        Ok(fit)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{canonical_order, GlobalFit, KeepThinned, Method, ModelConfig, Par, Silent};

    /// Keeps the thinned points in memory; their "hash" is 7.
    pub(crate) struct Collect(pub(crate) Vec<[f64; 3]>);

    impl KeepThinned for Collect {
        fn push(&mut self, points: &[[f64; 3]]) -> Result<(), ModelError> {
            self.0.extend_from_slice(points);
            Ok(())
        }

        fn finish(&mut self) -> Result<u64, ModelError> {
            Ok(7)
        }
    }

    /// Canonical points held in a vector, swept in runs of 777.
    struct Held(Vec<[f64; 3]>);

    impl MapPoints for Held {
        fn len(&self) -> usize {
            self.0.len()
        }

        fn bounds(&self) -> (Xy, Xy) {
            kerrain_geom::bounds(&self.0)
        }

        fn sweep(&self, each: &mut EachRun<'_>) -> Result<(), ModelError> {
            self.0.chunks(777).try_for_each(each)
        }

        fn x_between(&self, lo: f64, hi: f64) -> Result<(usize, Vec<[f64; 3]>), ModelError> {
            let first = self.0.partition_point(|p| p[0] < lo);
            let end = self.0.partition_point(|p| p[0] <= hi);
            Ok((first, self.0[first..end.max(first)].to_vec()))
        }
    }

    /// A seeded terrain in UTM-sized coordinates: points on a lattice (ties in x and y)
    /// with every third one jittered, a step and a pit.
    fn terrain(n: usize) -> Vec<[f64; 3]> {
        let mut state = 11u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut points: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let (mut x, mut y) = ((next() * 60.0).floor() * 0.5, (next() * 40.0).floor() * 0.5);
                if i % 3 == 0 {
                    x += 0.2 * next();
                    y += 0.2 * next();
                }
                let step = if x > 14.0 { 1.5 } else { 0.0 };
                let z = (x / 5.0).sin() + step + 0.02 * next()
                    - (-((x - 7.0).powi(2) + (y - 9.0).powi(2))).exp();
                [500_000.0 + x, 4_000_000.0 + y, z]
            })
            .collect();
        points.sort_by(canonical_order);
        points
    }

    /// Learned from a map read run by run and by neighbourhood, the fit is the one learned
    /// from a training set of the same points, bit for bit (the saved bytes), with the
    /// same thinned points; for the default model, with the calibration on windows in both,
    /// and for a stationary GP method.
    #[test]
    fn a_map_read_off_a_source_learns_what_its_training_set_learns() {
        let points = terrain(4000);
        let set = TrainingSet::new(&points).unwrap();
        let spacing = set.spacing();
        let cfg = ModelConfig::default();
        for method in [Method::TwoScale, Method::Standard] {
            let mut held = Collect(Vec::new());
            let a = GlobalFit::learn_detaching_thinned_calibrating(
                TrainingSet::new(&points).unwrap(),
                method,
                &cfg,
                &Silent,
                Par::Seq,
                &mut held,
                0,
            )
            .unwrap();
            let mut swept = Collect(Vec::new());
            let b = GlobalFit::learn_from_map_holding(
                &Held(points.clone()),
                spacing,
                method,
                &cfg,
                &Silent,
                Par::Seq,
                &mut swept,
                None,
                0,
            )
            .unwrap();
            assert!(a.to_bytes(1) == b.to_bytes(1), "{}", method.name());
            let bits = |v: &[[f64; 3]]| v.iter().map(|p| p.map(f64::to_bits)).collect::<Vec<_>>();
            assert_eq!(bits(&held.0), bits(&swept.0));
            if method == Method::TwoScale {
                assert!(held.0.len() > 1000);
            }
        }
    }

    /// The neighbour search over a source finds what the training set's index finds.
    #[test]
    fn nearest_points_read_off_a_source_are_the_index_s() {
        let points = terrain(3000);
        let set = TrainingSet::new(&points).unwrap();
        let map = Held(points.clone());
        let framed = Framed {
            map: &map,
            origin: set.origin,
            spacing: set.spacing(),
        };
        for (q, k) in [
            ([0.0, 0.0], 250),
            ([-15.0, -10.0], 40),
            ([40.0, 3.0], 2500),
            ([1.0, 1.0], 5000),
        ] {
            let a = set.nearest(q, k).unwrap();
            let b = framed.nearest(q, k).unwrap();
            assert_eq!(a.len(), k.min(points.len()));
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.0, y.0);
                assert_eq!(x.1.map(f64::to_bits), y.1.map(f64::to_bits));
                assert_eq!(x.2.to_bits(), y.2.to_bits());
            }
        }
    }
}
