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

use kerrain_geom::{GridIndex, Xy};
use spade::{DelaunayTriangulation, FloatTriangulation, HasPosition, Point2, Triangulation};

/// Something that predicts a height at a location from fixed training points.
pub trait Interpolator {
    fn predict(&self, queries: &[Xy]) -> Vec<f64>;
}

/// The nearest training point's height.
pub struct Nearest<'a> {
    index: &'a GridIndex,
    z: &'a [f64],
}

impl<'a> Nearest<'a> {
    pub fn new(index: &'a GridIndex, z: &'a [f64]) -> Self {
        Self { index, z }
    }
}

impl Interpolator for Nearest<'_> {
    fn predict(&self, queries: &[Xy]) -> Vec<f64> {
        queries
            .iter()
            .map(|&q| self.index.nearest(q).map_or(f64::NAN, |(j, _)| self.z[j]))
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

/// Delaunay linear interpolation.
pub struct Tin<'a> {
    triangulation: DelaunayTriangulation<Vertex>,
    nearest: Nearest<'a>,
}

impl<'a> Tin<'a> {
    pub fn new(index: &'a GridIndex, z: &'a [f64]) -> Self {
        let mut triangulation = DelaunayTriangulation::<Vertex>::new();
        for (p, &zi) in index.points().iter().zip(z) {
            let pos = Point2::new(p[0], p[1]);
            if let Some(v) = triangulation.locate_vertex(pos).map(|v| v.fix()) {
                let d = triangulation.vertex_data_mut(v);
                d.z += zi;
                d.count += 1.0;
            } else {
                // Finite coordinates are checked by the readers; spade rejects others.
                let _ = triangulation.insert(Vertex {
                    pos,
                    z: zi,
                    count: 1.0,
                });
            }
        }
        Self {
            triangulation,
            nearest: Nearest::new(index, z),
        }
    }
}

impl Interpolator for Tin<'_> {
    fn predict(&self, queries: &[Xy]) -> Vec<f64> {
        let bary = self.triangulation.barycentric();
        queries
            .iter()
            .map(|&q| {
                bary.interpolate(|v| v.data().z / v.data().count, Point2::new(q[0], q[1]))
                    .unwrap_or_else(|| self.nearest.predict(&[q])[0])
            })
            .collect()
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
