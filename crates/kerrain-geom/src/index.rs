//! A uniform-grid spatial hash over a fixed point set.

use crate::Xy;

/// Points bucketed into square cells of side `cell`, stored cell by cell (CSR layout).
/// Built once; queries do not allocate.
#[derive(Clone, Debug)]
pub struct GridIndex {
    origin: Xy,
    cell: f64,
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` indexes `order` for cell `c = iy * nx + ix`.
    start: Vec<u32>,
    order: Vec<u32>,
    points: Vec<Xy>,
}

impl GridIndex {
    /// Index `points` with cells of side `cell`. The number of cells is capped so a tiny
    /// cell over a large extent cannot exhaust memory; queries stay exact either way (the
    /// cell only decides how many points a query visits). A cell that is not positive and
    /// finite, extents whose width overflows, and non-finite points (bucketed into cell 0)
    /// are therefore handled without a panic.
    pub fn new(points: &[Xy], cell: f64) -> Self {
        Self::from_vec(points.to_vec(), cell)
    }

    /// [`GridIndex::new`] over `points` taken as they are (no copy).
    pub fn from_vec(points: Vec<Xy>, cell: f64) -> Self {
        assert!(
            points.len() < u32::MAX as usize,
            "too many points for one index"
        );
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
        {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        let max_cells = (4 * points.len()).max(16) as f64;
        // The width of the extent along each axis, f64::MAX where hi - lo overflows.
        let width = |k: usize| (hi[k] - lo[k]).min(f64::MAX);
        let mut cell = if cell > 0.0 && cell.is_finite() {
            cell
        } else {
            width(0).max(width(1)).max(1.0)
        };
        let span = |c: f64| ((width(0) / c).floor() + 1.0, (width(1) / c).floor() + 1.0);
        while {
            let (a, b) = span(cell);
            (a * b).is_nan() || a * b > max_cells
        } {
            cell *= 2.0;
        }
        let (fx, fy) = span(cell);
        let (nx, ny) = ((fx as usize).max(1), (fy as usize).max(1));
        let mut counts = vec![0u32; nx * ny + 1];
        let cell_of = |p: &Xy| {
            let ix = (((p[0] - lo[0]) / cell) as usize).min(nx - 1);
            let iy = (((p[1] - lo[1]) / cell) as usize).min(ny - 1);
            iy * nx + ix
        };
        for p in &points {
            counts[cell_of(p) + 1] += 1;
        }
        for c in 1..counts.len() {
            counts[c] += counts[c - 1];
        }
        let mut fill = counts.clone();
        let mut order = vec![0u32; points.len()];
        for (i, p) in points.iter().enumerate() {
            let c = cell_of(p);
            order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Self {
            origin: lo,
            cell,
            nx,
            ny,
            start: counts,
            order,
            points,
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The side of the index's cells (which may exceed the one asked for).
    pub fn cell(&self) -> f64 {
        self.cell
    }

    pub fn points(&self) -> &[Xy] {
        &self.points
    }

    fn cell_range(&self, v: f64, k: usize, n: usize) -> isize {
        let c = ((v - self.origin[k]) / self.cell).floor();
        c.clamp(-1.0, n as f64) as isize
    }

    /// The points of cell `c` (row-major cell number).
    fn cell_points(&self, c: usize) -> &[u32] {
        &self.order[self.start[c] as usize..self.start[c + 1] as usize]
    }

    /// The cells `[x0, x1, y0, y1]` (inclusive) that hold every point within `radius` of
    /// `q`; `None` when no point can be.
    fn cells_within(&self, q: Xy, radius: f64) -> Option<[isize; 4]> {
        if self.points.is_empty() || radius.is_nan() || radius < 0.0 {
            return None;
        }
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        Some([
            self.cell_range(q[0] - radius, 0, self.nx).max(0),
            self.cell_range(q[0] + radius, 0, self.nx).min(nx - 1),
            self.cell_range(q[1] - radius, 1, self.ny).max(0),
            self.cell_range(q[1] + radius, 1, self.ny).min(ny - 1),
        ])
    }

    /// Calls `f(index, squared_distance)` for every point within `radius` of `q`,
    /// in a deterministic order (cell by cell, then by insertion).
    pub fn for_each_within(&self, q: Xy, radius: f64, f: impl FnMut(usize, f64)) {
        self.for_each_within_from(q, radius, false, f);
    }

    /// [`GridIndex::for_each_within`] over the cells from `q`'s column rightwards only: of
    /// points sorted by x, those after a point `q` of the set (and some before it), in the
    /// order `for_each_within` gives them.
    pub fn for_each_within_rightwards(&self, q: Xy, radius: f64, f: impl FnMut(usize, f64)) {
        self.for_each_within_from(q, radius, true, f);
    }

    fn for_each_within_from(
        &self,
        q: Xy,
        radius: f64,
        rightwards: bool,
        mut f: impl FnMut(usize, f64),
    ) {
        let Some([x0, x1, y0, y1]) = self.cells_within(q, radius) else {
            return;
        };
        let x0 = if rightwards {
            x0.max(self.cell_range(q[0], 0, self.nx))
        } else {
            x0
        };
        let r2 = radius * radius;
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &j in self.cell_points(iy as usize * self.nx + ix as usize) {
                    let p = self.points[j as usize];
                    let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                    if d2 <= r2 {
                        f(j as usize, d2);
                    }
                }
            }
        }
    }

    /// Calls `f(index)` for every point `p` with `lo <= p <= hi` on both axes, in a
    /// deterministic order (cell by cell, then by insertion).
    pub fn for_each_in_box(&self, lo: Xy, hi: Xy, mut f: impl FnMut(usize)) {
        if self.points.is_empty() || !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return;
        }
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        let (x0, x1) = (
            self.cell_range(lo[0], 0, self.nx).max(0),
            self.cell_range(hi[0], 0, self.nx).min(nx - 1),
        );
        let (y0, y1) = (
            self.cell_range(lo[1], 1, self.ny).max(0),
            self.cell_range(hi[1], 1, self.ny).min(ny - 1),
        );
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &j in self.cell_points(iy as usize * self.nx + ix as usize) {
                    let p = self.points[j as usize];
                    if p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1] {
                        f(j as usize);
                    }
                }
            }
        }
    }

    /// Whether any point lies within `radius` of `q` (stops at the first).
    pub fn any_within(&self, q: Xy, radius: f64) -> bool {
        let Some([x0, x1, y0, y1]) = self.cells_within(q, radius) else {
            return false;
        };
        let r2 = radius * radius;
        (y0..=y1).any(|iy| {
            (x0..=x1).any(|ix| {
                self.cell_points(iy as usize * self.nx + ix as usize)
                    .iter()
                    .any(|&j| {
                        let p = self.points[j as usize];
                        (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= r2
                    })
            })
        })
    }

    /// The `k` nearest points to `q` as `(index, squared_distance)`, nearest first
    /// (ties broken by index). Fewer when the set is smaller.
    pub fn k_nearest(&self, q: Xy, k: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        if k == 0 || self.points.is_empty() {
            return;
        }
        let k = k.min(self.points.len());
        let by_distance =
            |a: &(usize, f64), b: &(usize, f64)| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0));
        // Rings of cells around q's cell, each scanned once, until the k-th nearest
        // candidate lies within the distance the scanned square certainly covers.
        for ring in 0.. {
            self.ring_cells(q, ring, |j, d2| out.push((j, d2)));
            let covered = self.covered(q, ring);
            if out.len() >= k {
                let (_, kth, _) = out.select_nth_unstable_by(k - 1, by_distance);
                if kth.1 <= covered * covered {
                    out.truncate(k);
                    break;
                }
            } else if covered == f64::INFINITY {
                break;
            }
        }
        out.sort_unstable_by(by_distance);
    }

    /// The nearest point to `q` as `(index, distance)` (the lowest index on a tie).
    pub fn nearest(&self, q: Xy) -> Option<(usize, f64)> {
        self.nearest_within(q, f64::INFINITY)
    }

    /// The point nearest to `q` among those within `radius` of it (ties to the lowest
    /// index), with its distance; `None` when there is none. The rings it scans stop at
    /// `radius`, so a short search on the grid can hand far queries to a [`crate::KdTree`].
    pub fn nearest_within(&self, q: Xy, radius: f64) -> Option<(usize, f64)> {
        let r2 = radius * radius;
        let mut best: Option<(usize, f64)> = None;
        for ring in 0.. {
            self.ring_cells(q, ring, |j, d2| {
                if d2 <= r2 && best.is_none_or(|(i, b)| d2 < b || (d2 == b && j < i)) {
                    best = Some((j, d2));
                }
            });
            let covered = self.covered(q, ring);
            if best.is_some_and(|(_, b)| b <= covered * covered)
                || covered >= radius
                || covered == f64::INFINITY
            {
                break;
            }
        }
        best.map(|(i, d2)| (i, d2.sqrt()))
    }

    /// Calls `f(index, squared_distance)` for the points in the cells at Chebyshev
    /// distance exactly `ring` from the cell of `q` (which may lie outside the grid).
    fn ring_cells(&self, q: Xy, ring: usize, mut f: impl FnMut(usize, f64)) {
        let (qx, qy) = (
            self.cell_range(q[0], 0, self.nx),
            self.cell_range(q[1], 1, self.ny),
        );
        let r = ring as isize;
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        let mut cell = |ix: isize, iy: isize| {
            for &j in self.cell_points(iy as usize * self.nx + ix as usize) {
                let p = self.points[j as usize];
                f(j as usize, (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
            }
        };
        let (x0, x1) = ((qx - r).max(0), (qx + r).min(nx - 1));
        for iy in [qy - r, qy + r] {
            if (0..ny).contains(&iy) {
                (x0..=x1).for_each(|ix| cell(ix, iy));
            }
            if r == 0 {
                return;
            }
        }
        let (y0, y1) = ((qy - r + 1).max(0), (qy + r - 1).min(ny - 1));
        for ix in [qx - r, qx + r] {
            if (0..nx).contains(&ix) {
                (y0..=y1).for_each(|iy| cell(ix, iy));
            }
        }
    }

    /// A distance from `q` within which every point lies in the rings up to `ring`: to
    /// the nearest side of their square that has cells beyond it (infinite when all
    /// cells have been scanned).
    fn covered(&self, q: Xy, ring: usize) -> f64 {
        let r = ring as isize;
        let mut d = f64::INFINITY;
        for (k, n) in [(0, self.nx), (1, self.ny)] {
            let c = self.cell_range(q[k], k, n);
            if c - r > 0 {
                d = d.min(q[k] - (self.origin[k] + (c - r) as f64 * self.cell));
            }
            if c + r < n as isize - 1 {
                d = d.min(self.origin[k] + (c + r + 1) as f64 * self.cell - q[k]);
            }
        }
        // Less a hair: a point's cell comes from a division, the sides from products.
        (d - 1e-9 * self.cell).max(0.0)
    }
}

/// The bounding box `(lo, hi)` of the points' `x, y` (further coordinates are ignored);
/// `lo` = +inf and `hi` = -inf when there are none.
pub fn bounds<P: AsRef<[f64]>>(points: &[P]) -> (Xy, Xy) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        let p = p.as_ref();
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Median distance from each point to its nearest distinct neighbour (points at the same
/// location are skipped). `None` when fewer than two distinct locations exist.
pub fn median_spacing(points: &[Xy]) -> Option<f64> {
    let mut nn: Vec<f64> = Vec::new();
    for_each_nearest_distinct(points, 0..points.len(), |d| nn.extend(d));
    if nn.is_empty() {
        return None;
    }
    nn.sort_by(f64::total_cmp);
    Some(nn[nn.len() / 2])
}

/// Distance from each of `points[targets]` to its nearest neighbour among `points` at
/// another location (`None` where every point shares its location). The distances are
/// those of [`median_spacing`], whatever else `points` holds beyond the neighbours.
pub fn nearest_distinct(points: &[Xy], targets: std::ops::Range<usize>) -> Vec<Option<f64>> {
    let mut out = Vec::with_capacity(targets.len());
    for_each_nearest_distinct(points, targets, |d| out.push(d));
    out
}

/// [`nearest_distinct`], each distance handed to `each` in target order.
fn for_each_nearest_distinct(
    points: &[Xy],
    targets: std::ops::Range<usize>,
    mut each: impl FnMut(Option<f64>),
) {
    if points.len() < 2 {
        targets.for_each(|_| each(None));
        return;
    }
    let (lo, hi) = bounds(points);
    let area = ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(0.0);
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if extent <= 0.0 {
        targets.for_each(|_| each(None));
        return;
    }
    // A cell near the mean spacing keeps a few points per cell.
    let guess = if area > 0.0 {
        (area / points.len() as f64).sqrt()
    } else {
        extent / points.len() as f64
    };
    let index = GridIndex::new(points, guess.max(extent * 1e-9));
    let mut buf = Vec::new();
    for p in &points[targets] {
        // Skip coincident points: ask for more neighbours until a distinct one appears.
        let mut k = 2;
        let distance = loop {
            index.k_nearest(*p, k, &mut buf);
            if let Some(&(_, d2)) = buf.iter().find(|(_, d2)| *d2 > 0.0) {
                break Some(d2.sqrt());
            }
            if buf.len() < k {
                break None;
            }
            k *= 2;
        };
        each(distance);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(points: &[Xy], q: Xy, r: f64) -> Vec<usize> {
        (0..points.len())
            .filter(|&i| (points[i][0] - q[0]).powi(2) + (points[i][1] - q[1]).powi(2) <= r * r)
            .collect()
    }

    fn lcg_points(n: usize) -> Vec<Xy> {
        let mut next = crate::lcg(12345);
        (0..n).map(|_| [next() * 50.0, next() * 20.0]).collect()
    }

    #[test]
    fn extreme_coordinates_nan_points_and_bad_cells_do_not_panic() {
        let far = [[0.0, 0.0], [1e160, 0.0], [0.0, 1e160], [1e160, 1e160]];
        let idx = GridIndex::new(&far, 1.0);
        assert!(idx.any_within([1e160, 1e160], 1.0));
        assert!(!idx.any_within([5e159, 5e159], 1.0));
        let wide = [[-1e308, -1e308], [1e308, 1e308], [0.0, 0.0]];
        let idx = GridIndex::new(&wide, 1e-300);
        assert!(idx.any_within([0.0, 0.0], 0.5));
        let with_nan = [[f64::NAN, 0.0], [1.0, 1.0], [2.0, 2.0]];
        let idx = GridIndex::new(&with_nan, 1.0);
        assert!(idx.any_within([2.0, 2.0], 0.1));
        for cell in [0.0, f64::NAN, f64::INFINITY, -1.0] {
            let idx = GridIndex::new(&far, cell);
            assert!(idx.any_within([0.0, 1e160], 1.0), "cell {cell}");
        }
    }

    #[test]
    fn box_queries_match_brute_force() {
        let pts = lcg_points(500);
        for cell in [0.7, 3.0, 100.0] {
            let index = GridIndex::new(&pts, cell);
            for (lo, hi) in [
                ([0.0, 0.0], [50.0, 20.0]),
                ([10.0, 5.0], [12.5, 5.5]),
                ([-9.0, -9.0], [3.0, 40.0]),
                ([pts[7][0], pts[7][1]], [pts[7][0], pts[7][1]]),
                ([60.0, 0.0], [70.0, 20.0]),
                ([5.0, 5.0], [4.0, 6.0]),
            ] {
                let mut got = Vec::new();
                index.for_each_in_box(lo, hi, |j| got.push(j));
                got.sort();
                let want: Vec<usize> = (0..pts.len())
                    .filter(|&i| {
                        let p = pts[i];
                        p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1]
                    })
                    .collect();
                assert_eq!(got, want, "cell {cell}, box {lo:?}..{hi:?}");
            }
        }
    }

    #[test]
    fn radius_and_knn_match_brute_force() {
        let pts = lcg_points(500);
        let index = GridIndex::new(&pts, 1.3);
        for q in [[0.0, 0.0], [25.0, 10.0], [49.0, 19.9], [-5.0, 30.0]] {
            for r in [0.5, 2.0, 7.0] {
                let mut got = Vec::new();
                index.for_each_within(q, r, |j, _| got.push(j));
                got.sort();
                assert_eq!(got, brute(&pts, q, r));
                assert_eq!(index.any_within(q, r), !got.is_empty());
            }
            let mut knn = Vec::new();
            index.k_nearest(q, 7, &mut knn);
            let mut all: Vec<(usize, f64)> = (0..pts.len())
                .map(|i| (i, (pts[i][0] - q[0]).powi(2) + (pts[i][1] - q[1]).powi(2)))
                .collect();
            all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            assert_eq!(knn, all[..7].to_vec());
        }
    }

    /// Ties (a lattice with duplicates), queries inside, on and far outside the grid,
    /// clusters with empty cells between them, and k up to more than there are points.
    #[test]
    fn nearest_and_knn_match_brute_force_with_ties_and_far_queries() {
        let mut pts: Vec<Xy> = (0..60).map(|i| [(i % 6) as f64, (i / 6) as f64]).collect();
        pts.extend(lcg_points(40).iter().map(|p| [p[0] + 30.0, p[1]]));
        pts.push([2.0, 3.0]);
        let index = GridIndex::new(&pts, 0.7);
        let mut queries: Vec<Xy> = lcg_points(200)
            .iter()
            .map(|p| [p[0] * 1.6 - 20.0, p[1] * 3.0 - 20.0])
            .collect();
        queries.extend([
            [2.0, 3.0],
            [2.5, 3.5],
            [-1e3, 5.0],
            [1e3, -1e3],
            [15.0, 4.0],
        ]);
        let mut knn = Vec::new();
        for q in queries {
            let mut all: Vec<(usize, f64)> = (0..pts.len())
                .map(|i| (i, (pts[i][0] - q[0]).powi(2) + (pts[i][1] - q[1]).powi(2)))
                .collect();
            all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            let (i, d) = index.nearest(q).unwrap();
            assert_eq!((i, d), (all[0].0, all[0].1.sqrt()), "nearest to {q:?}");
            for k in [1, 4, 9, 150] {
                index.k_nearest(q, k, &mut knn);
                assert_eq!(
                    knn,
                    all[..k.min(pts.len())].to_vec(),
                    "{k} nearest to {q:?}"
                );
            }
        }
    }

    #[test]
    fn spacing_of_a_unit_grid_with_duplicates() {
        let mut pts: Vec<Xy> = (0..100)
            .map(|i| [(i % 10) as f64, (i / 10) as f64])
            .collect();
        pts.push([3.0, 3.0]);
        assert_eq!(median_spacing(&pts), Some(1.0));
        assert_eq!(median_spacing(&[[1.0, 1.0], [1.0, 1.0]]), None);
    }
}
