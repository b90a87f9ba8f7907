//! Knots of the coarse trend: one per occupied block, at the block's mean position and
//! median height, and the plane through them.

use kerrain_geom::{PlaneFit, Xy};

/// One knot per occupied block of side `block`: the block's mean x, y and median z, the
/// blocks in order of their (column, row) index. The points are sorted by block once (16
/// bytes each: the block packed into one word where the map spans fewer than 2^32 blocks
/// a side) rather than gathered into a list per block: at one block per spacing nearly
/// every point opens a block of its own.
pub(super) fn block_knots(xy: &[Xy], z: &[f64], block: f64) -> (Vec<Xy>, Vec<f64>) {
    block_knots_as(xy, z, block, |p, h| (p, h))
        .into_iter()
        .unzip()
}

/// [`block_knots`], each knot made by `knot(position, height)`: one vector of the knots'
/// own size, however the caller keeps them. Points sorted by x are sorted by block one
/// strip of block columns at a time ([`strip_knots`]).
fn block_knots_as<T>(xy: &[Xy], z: &[f64], block: f64, knot: impl Fn(Xy, f64) -> T) -> Vec<T> {
    assert!(xy.len() < u32::MAX as usize, "too many points to thin");
    let cell = |p: &Xy| ((p[0] / block).floor() as i64, (p[1] / block).floor() as i64);
    if xy.windows(2).all(|w| w[0][0] <= w[1][0]) {
        return strip_knots(xy, z, block, knot);
    }
    let (mut lo, mut hi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
    for c in xy.iter().map(cell) {
        lo = (lo.0.min(c.0), lo.1.min(c.1));
        hi = (hi.0.max(c.0), hi.1.max(c.1));
    }
    let narrow = |a: i64, b: i64| b.checked_sub(a).is_some_and(|s| s < 1 << 32);
    if xy.is_empty() || (narrow(lo.0, hi.0) && narrow(lo.1, hi.1)) {
        let keyed = xy.iter().enumerate().map(|(i, p)| {
            let c = cell(p);
            (
                (((c.0 - lo.0) as u64) << 32) | (c.1 - lo.1) as u64,
                i as u32,
            )
        });
        knots_of_sorted(keyed.collect(), xy, z, knot)
    } else {
        let keyed = xy.iter().enumerate().map(|(i, p)| (cell(p), i as u32));
        knots_of_sorted(keyed.collect(), xy, z, knot)
    }
}

/// [`block_knots_as`] of points sorted by x (a training set's canonical order): they lie in
/// strips of one block column each, and each strip sorted by block on its own gives the
/// order one sort of all gives, holding one strip's keys instead of every point's.
fn strip_knots<T>(xy: &[Xy], z: &[f64], block: f64, knot: impl Fn(Xy, f64) -> T) -> Vec<T> {
    let mut knots = Vec::new();
    let mut columns = KnotColumns::new(block);
    let mut emit = |p: Xy, h: f64| knots.push(knot(p, h));
    columns.push(xy, z, &mut emit);
    columns.finish(&mut emit);
    knots
}

/// [`strip_knots`] fed a run of points at a time: points sorted by x arrive in runs of any
/// length, and each block column's knots go to `emit` (in block order) as soon as a point
/// beyond the column arrives, or at [`KnotColumns::finish`]. What it holds is one block
/// column of points, so a map's knots can be made from its points read off a file.
pub(crate) struct KnotColumns {
    block: f64,
    column: Option<i64>,
    xy: Vec<Xy>,
    z: Vec<f64>,
    keyed: Vec<(i64, u32)>,
    zs: Vec<f64>,
}

impl KnotColumns {
    pub(crate) fn new(block: f64) -> Self {
        Self {
            block,
            column: None,
            xy: Vec::new(),
            z: Vec::new(),
            keyed: Vec::new(),
            zs: Vec::new(),
        }
    }

    /// The next run of points (after every point pushed before, in x).
    pub(crate) fn push(&mut self, xy: &[Xy], z: &[f64], emit: &mut impl FnMut(Xy, f64)) {
        for (p, &h) in xy.iter().zip(z) {
            let column = (p[0] / self.block).floor() as i64;
            if self.column != Some(column) {
                self.flush(emit);
                self.column = Some(column);
            }
            assert!(self.xy.len() < u32::MAX as usize, "too many points to thin");
            self.xy.push(*p);
            self.z.push(h);
        }
    }

    /// The last column's knots.
    pub(crate) fn finish(&mut self, emit: &mut impl FnMut(Xy, f64)) {
        self.flush(emit);
        self.column = None;
    }

    fn flush(&mut self, emit: &mut impl FnMut(Xy, f64)) {
        let block = self.block;
        self.keyed.clear();
        self.keyed.extend(
            self.xy
                .iter()
                .enumerate()
                .map(|(i, p)| ((p[1] / block).floor() as i64, i as u32)),
        );
        self.keyed.sort_unstable();
        for members in self.keyed.chunk_by(|a, b| a.0 == b.0) {
            let (p, h) = knot_of(members, &self.xy, &self.z, &mut self.zs, |p, h| (p, h));
            emit(p, h);
        }
        self.xy.clear();
        self.z.clear();
    }
}

/// [`block_knots_as`] from each point's block key and index, sorted here: the knots in key
/// order, each block's members in index order (the index makes every key unique).
fn knots_of_sorted<K: Ord + Copy, T>(
    mut keyed: Vec<(K, u32)>,
    xy: &[Xy],
    z: &[f64],
    knot: impl Fn(Xy, f64) -> T,
) -> Vec<T> {
    keyed.sort_unstable();
    let blocks = keyed.chunk_by(|a, b| a.0 == b.0).count();
    let mut knots = Vec::with_capacity(blocks);
    let mut zs = Vec::new();
    for members in keyed.chunk_by(|a, b| a.0 == b.0) {
        knots.push(knot_of(members, xy, z, &mut zs, &knot));
    }
    knots
}

/// The knot of one block's `members` (key and point index, in index order): their mean
/// position and median height; `zs` is scratch.
fn knot_of<K, T>(
    members: &[(K, u32)],
    xy: &[Xy],
    z: &[f64],
    zs: &mut Vec<f64>,
    knot: impl Fn(Xy, f64) -> T,
) -> T {
    let n = members.len() as f64;
    let cx = members.iter().map(|&(_, i)| xy[i as usize][0]).sum::<f64>() / n;
    let cy = members.iter().map(|&(_, i)| xy[i as usize][1]).sum::<f64>() / n;
    zs.clear();
    zs.extend(members.iter().map(|&(_, i)| z[i as usize]));
    zs.sort_by(f64::total_cmp);
    let m = zs.len();
    let median = if m % 2 == 1 {
        zs[m / 2]
    } else {
        0.5 * (zs[m / 2 - 1] + zs[m / 2])
    };
    knot([cx, cy], median)
}

/// Least-squares plane `z = c0 + c1 x + c2 y`; a constant when the points are collinear.
pub(super) fn fit_plane(xy: &[Xy], z: &[f64]) -> [f64; 3] {
    let fit = PlaneFit::new(|add| {
        for (p, &v) in xy.iter().zip(z) {
            add(p[0], p[1], v);
        }
    });
    if fit.det() <= 1e-12 * (fit.sxx * fit.syy).max(f64::MIN_POSITIVE) {
        return [fit.mean[2], 0.0, 0.0];
    }
    fit.plane()
}

/// The least-squares plane through the knots; their mean height when fewer than 3.
pub(super) fn knot_plane(knots: &[Xy], z: &[f64]) -> [f64; 3] {
    if knots.len() >= 3 {
        fit_plane(knots, z)
    } else {
        [z.iter().sum::<f64>() / z.len().max(1) as f64, 0.0, 0.0]
    }
}

pub(super) fn plane_at(plane: &[f64; 3], q: Xy) -> f64 {
    plane[0] + plane[1] * q[0] + plane[2] * q[1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knots_are_block_medians() {
        let xy = [[0.1, 0.1], [0.2, 0.3], [0.3, 0.2], [1.5, 0.5]];
        let z = [1.0, 5.0, 2.0, 7.0];
        let (k, kz) = block_knots(&xy, &z, 1.0);
        assert_eq!(kz, vec![2.0, 7.0]);
        assert!((k[0][0] - 0.2).abs() < 1e-12 && (k[1][0] - 1.5).abs() < 1e-12);
        let plane = fit_plane(
            &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            &[1.0, 3.0, 0.0, 2.0],
        );
        assert!(
            (plane[0] - 1.0).abs() < 1e-12
                && (plane[1] - 2.0).abs() < 1e-12
                && (plane[2] + 1.0).abs() < 1e-12
        );
    }

    #[test]
    fn strips_and_runs_of_points_sorted_by_x_give_what_one_sort_gives() {
        // Seeded points on a coarse lattice (ties in x and y, blocks of one and of many)
        // and fine offsets, sorted by x alone (ties in x keep their order).
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut points: Vec<(Xy, f64)> = (0..5000)
            .map(|i| {
                let coarse = [
                    (next() * 40.0).floor() * 0.25,
                    (next() * 40.0).floor() * 0.25,
                ];
                let fine = if i % 3 == 0 { 0.0 } else { next() * 0.1 };
                ([coarse[0] + fine, coarse[1] - fine], next() * 10.0 - 5.0)
            })
            .collect();
        points.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
        let xy: Vec<Xy> = points.iter().map(|p| p.0).collect();
        let z: Vec<f64> = points.iter().map(|p| p.1).collect();
        for block in [0.1, 0.7, 3.0] {
            let strips = strip_knots(&xy, &z, block, |p, h| (p, h));
            let keyed = xy.iter().enumerate().map(|(i, p)| {
                let cell = ((p[0] / block).floor() as i64, (p[1] / block).floor() as i64);
                (cell, i as u32)
            });
            let sorted = knots_of_sorted(keyed.collect(), &xy, &z, |p, h| (p, h));
            // Fed in runs of 333 points, the columns give the same knots.
            let mut runs = Vec::new();
            let mut columns = KnotColumns::new(block);
            for (cxy, cz) in xy.chunks(333).zip(z.chunks(333)) {
                columns.push(cxy, cz, &mut |p, h| runs.push((p, h)));
            }
            columns.finish(&mut |p, h| runs.push((p, h)));
            assert_eq!(runs.len(), sorted.len());
            for (a, b) in runs.iter().zip(&sorted) {
                assert_eq!(a.0.map(f64::to_bits), b.0.map(f64::to_bits));
                assert_eq!(a.1.to_bits(), b.1.to_bits());
            }
            assert!(strips.len() > 10 && strips.len() < xy.len());
            assert_eq!(strips.len(), sorted.len());
            for (a, b) in strips.iter().zip(&sorted) {
                assert_eq!(a.0.map(f64::to_bits), b.0.map(f64::to_bits));
                assert_eq!(a.1.to_bits(), b.1.to_bits());
            }
        }
    }
}
