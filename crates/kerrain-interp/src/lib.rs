//! Baseline interpolators: the comparisons a user would reach for (gdal_grid, PDAL).
//!
//! * [`Tin`]: Delaunay triangulation with linear interpolation inside each triangle
//!   (the paper's "linear interpolation" baseline, `gdal_grid -a linear`). Points at the
//!   same x, y are merged by averaging z. Outside the convex hull the nearest point's z
//!   is used (gdal_grid would write NoData there; a value keeps scores comparable).
//! * [`Idw`]: inverse-distance weighting over the `k` nearest points, power `p`
//!   (`gdal_grid -a invdistnn`).
//! * [`Nearest`]: the nearest point's z.
//!
//! None of them has a predictive variance. Pure math: no I/O.

use std::sync::OnceLock;

use kerrain_geom::{GridIndex, KdTree, Xy};
use spade::handles::FixedVertexHandle;
use spade::{DelaunayTriangulation, FloatTriangulation, HasPosition, Point2, Triangulation};

/// Something that predicts a height at a location from fixed training points.
pub trait Interpolator {
    fn predict(&self, queries: &[Xy]) -> Vec<f64>;
}

/// A query with no training point within this many index cells is looked up in a tree:
/// the grid would scan every empty cell out to its nearest point.
const NEAR_CELLS: f64 = 4.0;

/// The nearest training point's height.
pub struct Nearest<'a> {
    index: &'a GridIndex,
    z: &'a [f64],
    /// The points in a tree, built at the first query far from all of them.
    far: OnceLock<KdTree>,
}

impl<'a> Nearest<'a> {
    pub fn new(index: &'a GridIndex, z: &'a [f64]) -> Self {
        Self {
            index,
            z,
            far: OnceLock::new(),
        }
    }

    /// The training point nearest to `q` and its distance (the lowest index on a tie).
    fn find(&self, q: Xy) -> Option<(usize, f64)> {
        self.index
            .nearest_within(q, NEAR_CELLS * self.index.cell())
            .or_else(|| {
                self.far
                    .get_or_init(|| KdTree::new(self.index.points()))
                    .nearest(q)
            })
    }
}

impl Interpolator for Nearest<'_> {
    fn predict(&self, queries: &[Xy]) -> Vec<f64> {
        queries
            .iter()
            .map(|&q| self.find(q).map_or(f64::NAN, |(j, _)| self.z[j]))
            .collect()
    }
}

/// Inverse-distance weighting over the `k` nearest points.
pub struct Idw<'a> {
    index: &'a GridIndex,
    z: &'a [f64],
    k: usize,
    power: f64,
}

impl<'a> Idw<'a> {
    /// Defaults of `gdal_grid -a invdistnn`'s common use: power 2; `k` = 12.
    pub fn new(index: &'a GridIndex, z: &'a [f64]) -> Self {
        Self::with(index, z, 12, 2.0)
    }

    pub fn with(index: &'a GridIndex, z: &'a [f64], k: usize, power: f64) -> Self {
        Self { index, z, k, power }
    }
}

impl Interpolator for Idw<'_> {
    fn predict(&self, queries: &[Xy]) -> Vec<f64> {
        let mut buf = Vec::with_capacity(self.k);
        queries
            .iter()
            .map(|&q| {
                self.index.k_nearest(q, self.k, &mut buf);
                // On a training point: its height (the average at duplicated locations).
                let exact: Vec<f64> = buf
                    .iter()
                    .filter(|(_, d2)| *d2 == 0.0)
                    .map(|&(j, _)| self.z[j])
                    .collect();
                if !exact.is_empty() {
                    return exact.iter().sum::<f64>() / exact.len() as f64;
                }
                let (mut num, mut den) = (0.0, 0.0);
                for &(j, d2) in &buf {
                    let w = d2.powf(-0.5 * self.power);
                    num += w * self.z[j];
                    den += w;
                }
                if den > 0.0 {
                    num / den
                } else {
                    f64::NAN
                }
            })
            .collect()
    }
}

struct Vertex {
    pos: Point2<f64>,
    z: f64,
    count: f64,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

/// The last vertex inserted in each cell of a coarse grid over the points (about
/// [`HINT_POINTS_PER_CELL`] per cell): where to start the walk to a new point's triangle.
/// A tile's points arrive sorted by x, so the last vertex inserted is most often far away
/// in y.
struct Hints {
    lo: Xy,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    last: Vec<usize>,
}

const HINT_POINTS_PER_CELL: f64 = 4.0;
const HINT_CELLS_PER_SIDE: usize = 1 << 12;

impl Hints {
    fn over(points: &[Xy]) -> Self {
        let (lo, hi) = kerrain_geom::bounds(points);
        let area = ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(0.0);
        // At most `HINT_CELLS_PER_SIDE` cells along either side (a thin strip's cells grow).
        let longer = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell = (HINT_POINTS_PER_CELL * area / points.len().max(1) as f64)
            .sqrt()
            .max(longer / HINT_CELLS_PER_SIDE as f64);
        let (lo, inv_cell) = if cell.is_finite() && cell > 0.0 {
            (lo, 1.0 / cell)
        } else {
            ([0.0, 0.0], 0.0)
        };
        let side =
            |extent: f64| ((extent * inv_cell).max(0.0) as usize).min(HINT_CELLS_PER_SIDE) + 1;
        let (nx, ny) = (side(hi[0] - lo[0]), side(hi[1] - lo[1]));
        Self {
            lo,
            inv_cell,
            nx,
            ny,
            last: vec![usize::MAX; nx * ny],
        }
    }

    fn cell(&self, p: Xy) -> (usize, usize) {
        let at =
            |v: f64, lo: f64, n: usize| (((v - lo) * self.inv_cell).max(0.0) as usize).min(n - 1);
        (at(p[0], self.lo[0], self.nx), at(p[1], self.lo[1], self.ny))
    }

    /// A vertex inserted within two cells of `p`'s, nearest cells first.
    fn near(&self, p: Xy) -> Option<usize> {
        let (cx, cy) = self.cell(p);
        for ring in 0..=2usize {
            let (x0, x1) = (cx.saturating_sub(ring), (cx + ring).min(self.nx - 1));
            let (y0, y1) = (cy.saturating_sub(ring), (cy + ring).min(self.ny - 1));
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let on_ring = x.abs_diff(cx) == ring || y.abs_diff(cy) == ring;
                    let v = self.last[y * self.nx + x];
                    if on_ring && v != usize::MAX {
                        return Some(v);
                    }
                }
            }
        }
        None
    }

    fn set(&mut self, p: Xy, vertex: usize) {
        let (cx, cy) = self.cell(p);
        self.last[cy * self.nx + cx] = vertex;
    }
}

/// Delaunay linear interpolation.
pub struct Tin<'a> {
    triangulation: DelaunayTriangulation<Vertex>,
    /// The vertex each training point was merged into (points at the same x, y share one).
    vertex_of: Vec<usize>,
    nearest: Nearest<'a>,
}

impl<'a> Tin<'a> {
    pub fn new(index: &'a GridIndex, z: &'a [f64]) -> Self {
        let mut triangulation = DelaunayTriangulation::<Vertex>::new();
        let mut vertex_of = Vec::with_capacity(z.len());
        // Per vertex, the sum and count of the heights merged into it: inserting a point at
        // a vertex's position replaces that vertex's data and returns its handle.
        let mut sums: Vec<(f64, f64)> = Vec::new();
        let mut hints = Hints::over(index.points());
        for (p, &zi) in index.points().iter().zip(z) {
            // One point at a time, in the index's order: the order decides how co-circular
            // points are triangulated (a bulk load ties them differently). The hint only
            // shortens the walk to the point's triangle, which is the same from anywhere.
            let vertex = Vertex {
                pos: Point2::new(p[0], p[1]),
                z: zi,
                count: 1.0,
            };
            let inserted = match hints.near(*p) {
                Some(h) => triangulation.insert_with_hint(vertex, FixedVertexHandle::from_index(h)),
                None => triangulation.insert(vertex),
            };
            // Finite coordinates are checked by the readers; spade rejects others.
            let Ok(v) = inserted.map(|h| h.index()) else {
                vertex_of.push(usize::MAX);
                continue;
            };
            if v == sums.len() {
                sums.push((zi, 1.0));
            } else {
                sums[v].0 += zi;
                sums[v].1 += 1.0;
            }
            hints.set(*p, v);
            vertex_of.push(v);
        }
        for (v, &(z, count)) in sums.iter().enumerate() {
            let d = triangulation.vertex_data_mut(FixedVertexHandle::from_index(v));
            (d.z, d.count) = (z, count);
        }
        Self {
            triangulation,
            vertex_of,
            nearest: Nearest::new(index, z),
        }
    }

    /// The training point nearest to `q` and its distance (the lowest index on a tie), as
    /// [`GridIndex::nearest`] on the index the TIN was built from gives it; far queries go
    /// to a tree built once.
    pub fn nearest(&self, q: Xy) -> Option<(usize, f64)> {
        self.nearest.find(q)
    }

    /// The interpolation of another height per training point, `other`, over the same
    /// triangulation (merged points averaged the same way; the nearest point's value
    /// outside the hull): [`Interpolator::predict`] of a TIN built on `other`, without
    /// building it again.
    pub fn predict_other(&self, other: &[f64], queries: &[Xy]) -> Vec<f64> {
        let sums = self.merged(other);
        let mut out = Vec::with_capacity(queries.len());
        self.interpolate(queries, |located| {
            out.push(located.value(other, |v| sums[v].0 / sums[v].1));
        });
        out
    }

    /// [`Interpolator::predict`] and [`Tin::predict_other`] of `other` at the same
    /// `queries`, each query located once: the same values as the two calls.
    pub fn predict_pair(&self, other: &[f64], queries: &[Xy]) -> (Vec<f64>, Vec<f64>) {
        let sums = self.merged(other);
        let mut out = (
            Vec::with_capacity(queries.len()),
            Vec::with_capacity(queries.len()),
        );
        self.interpolate(queries, |located| {
            out.0
                .push(located.value(self.nearest.z, |v| self.height(v)));
            out.1.push(located.value(other, |v| sums[v].0 / sums[v].1));
        });
        out
    }

    /// TIN at `queries`, [`Tin::predict_other`] of `other` if given, and the variance of
    /// TIN's value were the heights at the vertices uncorrelated with variances `var`:
    /// `Σ w_i² var_i` over the query's vertices (the nearest point's `var` outside the hull).
    /// Points merged into one vertex share one height, so its variance is their variances'
    /// mean. Each query is located once for all three.
    pub fn predict_with_variance(
        &self,
        other: Option<&[f64]>,
        var: &[f64],
        queries: &[Xy],
    ) -> (Vec<f64>, Option<Vec<f64>>, Vec<f64>) {
        let other_sums = other.map(|o| self.merged(o));
        let var_sums = self.merged(var);
        let mut tin = Vec::with_capacity(queries.len());
        let mut linear = other.map(|_| Vec::with_capacity(queries.len()));
        let mut variance = Vec::with_capacity(queries.len());
        self.interpolate(queries, |located| {
            tin.push(located.value(self.nearest.z, |v| self.height(v)));
            if let (Some(out), Some(o), Some(sums)) = (&mut linear, other, &other_sums) {
                out.push(located.value(o, |v| sums[v].0 / sums[v].1));
            }
            variance.push(located.squared_weights(var, |v| var_sums[v].0 / var_sums[v].1));
        });
        (tin, linear, variance)
    }

    /// The sums and counts of `other` merged into each vertex.
    fn merged(&self, other: &[f64]) -> Vec<(f64, f64)> {
        let mut sums = vec![(0.0, 0.0); self.triangulation.num_vertices()];
        for (&v, &zi) in self.vertex_of.iter().zip(other) {
            if let Some(s) = sums.get_mut(v) {
                s.0 += zi;
                s.1 += 1.0;
            }
        }
        sums
    }

    fn height(&self, v: usize) -> f64 {
        let vertex = self.triangulation.vertex(FixedVertexHandle::from_index(v));
        vertex.data().z / vertex.data().count
    }

    /// Locates each of `queries` in turn and hands `f` where it lies.
    fn interpolate(&self, queries: &[Xy], mut f: impl FnMut(Located<'_>)) {
        let bary = self.triangulation.barycentric();
        let mut weights = Vec::with_capacity(3);
        for &q in queries {
            bary.get_weights(Point2::new(q[0], q[1]), &mut weights);
            f(if weights.is_empty() {
                Located::Outside(self.nearest(q).map(|(j, _)| j))
            } else {
                Located::Inside(&weights)
            });
        }
    }
}

/// Where a query lies in a triangulation.
enum Located<'w> {
    /// Inside the hull: the vertices of its triangle (or edge, or vertex) and their
    /// barycentric weights.
    Inside(&'w [(FixedVertexHandle, f64)]),
    /// Outside: the nearest training point, if any.
    Outside(Option<usize>),
}

impl Located<'_> {
    /// Barycentric interpolation of `value` (per vertex index); outside the hull,
    /// `at_points` (per training point) at the nearest training point.
    fn value(&self, at_points: &[f64], value: impl Fn(usize) -> f64) -> f64 {
        self.weighted(at_points, value, |w| w)
    }

    /// `Σ w² value` over the query's vertices; outside the hull, `at_points` at the
    /// nearest training point.
    fn squared_weights(&self, at_points: &[f64], value: impl Fn(usize) -> f64) -> f64 {
        self.weighted(at_points, value, |w| w * w)
    }

    /// `Σ weight(w) value` over the query's vertices; outside the hull, `at_points` at the
    /// nearest training point.
    fn weighted(
        &self,
        at_points: &[f64],
        value: impl Fn(usize) -> f64,
        weight: impl Fn(f64) -> f64,
    ) -> f64 {
        match self {
            Located::Inside(weights) => weights
                .iter()
                .fold(0.0, |sum, &(v, w)| sum + value(v.index()) * weight(w)),
            Located::Outside(nearest) => nearest.map_or(f64::NAN, |j| at_points[j]),
        }
    }
}

impl Interpolator for Tin<'_> {
    fn predict(&self, queries: &[Xy]) -> Vec<f64> {
        let mut out = Vec::with_capacity(queries.len());
        self.interpolate(queries, |located| {
            out.push(located.value(self.nearest.z, |v| self.height(v)));
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tin_reproduces_a_plane_inside_the_hull() {
        let pts: Vec<Xy> = (0..49)
            .map(|i| [(i % 7) as f64 + 0.1 * ((i * 7) % 3) as f64, (i / 7) as f64])
            .collect();
        let z: Vec<f64> = pts.iter().map(|p| 2.0 * p[0] - p[1] + 1.0).collect();
        let index = GridIndex::new(&pts, 1.0);
        let tin = Tin::new(&index, &z);
        let q = [[2.5, 3.3], [4.1, 1.7], [0.5, 5.5]];
        for (p, v) in q.iter().zip(tin.predict(&q)) {
            assert!((v - (2.0 * p[0] - p[1] + 1.0)).abs() < 1e-9);
        }
    }

    #[test]
    fn another_field_over_the_same_triangulation_equals_its_own_tin() {
        // Jittered points with duplicates (0.0 and -0.0 among them), queries inside,
        // on vertices and outside the hull.
        let mut pts: Vec<Xy> = (0..200)
            .map(|i| {
                let t = i as f64;
                [(t * 0.37).sin() * 10.0, (t * 0.73).cos() * 10.0]
            })
            .collect();
        pts.extend([[0.0, 3.0], [-0.0, 3.0], pts[5], pts[17]]);
        let z: Vec<f64> = (0..pts.len()).map(|i| (i as f64 * 1.3).sin()).collect();
        let other: Vec<f64> = (0..pts.len())
            .map(|i| (i as f64 * 0.7).cos() * 5.0)
            .collect();
        let index = GridIndex::new(&pts, 1.0);
        let queries: Vec<Xy> = (0..300)
            .map(|k| [-12.0 + 0.08 * k as f64, 11.0 - 0.075 * k as f64])
            .chain([pts[5], pts[17], [0.0, 3.0]])
            .collect();
        let tin = Tin::new(&index, &z);
        assert_eq!(
            tin.predict_other(&other, &queries),
            Tin::new(&index, &other).predict(&queries)
        );
        assert_eq!(tin.predict_other(&z, &queries), tin.predict(&queries));
        assert_eq!(
            tin.predict_pair(&other, &queries),
            (tin.predict(&queries), tin.predict_other(&other, &queries))
        );
    }

    #[test]
    fn tin_variance_is_that_of_tin_through_independently_drawn_heights() {
        // Jittered grid with a merged pair; per vertex its own variance (the merged pair's
        // the same for both). TIN through heights drawn with those variances, many times:
        // the sample variance at each query against `Σ w² var`.
        let mut pts: Vec<Xy> = (0..64)
            .map(|i| {
                let t = i as f64;
                [
                    (i % 8) as f64 + 0.3 * (t * 1.7).sin(),
                    (i / 8) as f64 + 0.3 * (t * 2.3).cos(),
                ]
            })
            .collect();
        pts.push(pts[27]);
        let mut var: Vec<f64> = (0..pts.len()).map(|i| 0.5 + (i % 5) as f64).collect();
        var[64] = var[27];
        let z = vec![0.0; pts.len()];
        let index = GridIndex::new(&pts, 1.0);
        let tin = Tin::new(&index, &z);
        let queries: Vec<Xy> = (0..40)
            .map(|k| [0.5 + 0.15 * k as f64, 6.5 - 0.13 * k as f64])
            .chain([pts[27], pts[3], [-5.0, -5.0]])
            .collect();
        let (at, linear, predicted) = tin.predict_with_variance(Some(&var), &var, &queries);
        assert_eq!((at, linear.unwrap()), tin.predict_pair(&var, &queries));
        // A seeded linear congruential generator and Box-Muller: normal draws.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let draws = 20_000;
        let mut sum_sq = vec![0.0; queries.len()];
        for _ in 0..draws {
            let mut heights: Vec<f64> = var
                .iter()
                .map(|v| {
                    let (u1, u2) = (uniform(), uniform());
                    v.sqrt() * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
                })
                .collect();
            heights[64] = heights[27];
            for (s, value) in sum_sq.iter_mut().zip(tin.predict_other(&heights, &queries)) {
                *s += value * value;
            }
        }
        for (k, (s, p)) in sum_sq.iter().zip(&predicted).enumerate() {
            let sample = s / draws as f64;
            assert!(
                (sample - p).abs() < 0.05 * p,
                "query {k}: sample {sample}, predicted {p}"
            );
        }
        // On a point its own variance, on the merged pair its shared one, outside the hull
        // the nearest point's; inside a triangle less than its vertices' largest.
        assert!((predicted[41] - var[3]).abs() < 1e-12);
        assert!((predicted[40] - var[27]).abs() < 1e-12);
        assert_eq!(predicted[42], var[0]);
        assert!(predicted[..40].iter().all(|&p| p < 4.5));
    }

    #[test]
    fn duplicates_are_averaged_and_exact_hits_returned() {
        let pts = vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 1.0]];
        let z = vec![0.0, 1.0, 1.0, 2.0, 4.0];
        let index = GridIndex::new(&pts, 1.0);
        assert_eq!(Tin::new(&index, &z).predict(&[[1.0, 1.0]]), vec![3.0]);
        assert_eq!(Idw::new(&index, &z).predict(&[[1.0, 1.0]]), vec![3.0]);
        let far = Tin::new(&index, &z).predict(&[[5.0, 5.0]]);
        assert!(
            far[0] == 2.0 || far[0] == 4.0,
            "outside the hull: nearest, got {far:?}"
        );
        let v = Idw::new(&index, &z).predict(&[[0.5, 0.5]])[0];
        assert!(v > 0.0 && v < 4.0);
    }
}
