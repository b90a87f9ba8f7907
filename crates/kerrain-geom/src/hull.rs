//! The convex hull of a point set: the footprint a map fills.

use crate::Xy;

/// Relative margin of [`ConvexHull::holds_box`]: a cross product is rounded by a few units
/// of 1e-16 of its terms' size.
const HOLDS_BOX_MARGIN: f64 = 1e-9;

/// A convex polygon, counter-clockwise, without repeated or collinear vertices.
#[derive(Clone, Debug)]
pub struct ConvexHull {
    vertices: Vec<Xy>,
}

impl ConvexHull {
    /// The hull of `points` (Andrew's monotone chain, `O(n log n)`). Fewer than 3
    /// non-collinear points give a degenerate hull that contains nothing.
    pub fn of(points: impl IntoIterator<Item = Xy>) -> Self {
        let mut p: Vec<Xy> = points
            .into_iter()
            .filter(|q| q[0].is_finite() && q[1].is_finite())
            .collect();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        p.dedup();
        if p.len() < 3 {
            return Self { vertices: p };
        }
        let cross =
            |o: Xy, a: Xy, b: Xy| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
        // Grown as it goes: a map's hull has a few dozen vertices, not one per point.
        let mut hull: Vec<Xy> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            let iter: Box<dyn Iterator<Item = &Xy>> = if pass == 0 {
                Box::new(p.iter())
            } else {
                Box::new(p.iter().rev())
            };
            for &q in iter {
                while hull.len() >= start + 2
                    && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
                {
                    hull.pop();
                }
                hull.push(q);
            }
            hull.pop();
        }
        Self { vertices: hull }
    }

    /// [`ConvexHull::of`] `points`, without copying them: the points strictly inside the
    /// polygon of the extreme points in eight directions (Akl and Toussaint) cannot be
    /// vertices and are skipped before the chain, which sees only the others (with a
    /// margin: a point near that polygon's edges goes to the chain). The same vertices as
    /// [`ConvexHull::of`] (a test compares them); a map's millions of points need a few
    /// hundred in memory, not a copy.
    pub fn of_slice(points: &[Xy]) -> Self {
        let finite = || {
            points
                .iter()
                .filter(|q| q[0].is_finite() && q[1].is_finite())
        };
        let directions: [Xy; 8] = [
            [1.0, 0.0],
            [-1.0, 0.0],
            [0.0, 1.0],
            [0.0, -1.0],
            [1.0, 1.0],
            [-1.0, -1.0],
            [1.0, -1.0],
            [-1.0, 1.0],
        ];
        let extremes = directions.map(|u| {
            finite()
                .copied()
                .fold(None, |best: Option<Xy>, q| match best {
                    Some(b) if u[0] * b[0] + u[1] * b[1] >= u[0] * q[0] + u[1] * q[1] => Some(b),
                    _ => Some(q),
                })
        });
        let inner = Self::of(extremes.into_iter().flatten());
        let v = &inner.vertices;
        if v.len() < 3 {
            return Self::of(finite().copied());
        }
        let (lo, hi) = crate::bounds(v);
        let scale = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let margin = HOLDS_BOX_MARGIN * scale * scale;
        let strictly_inside = |q: &Xy| {
            (0..v.len()).all(|i| {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) > margin
            })
        };
        Self::of(finite().filter(|q| !strictly_inside(q)).copied())
    }

    pub fn vertices(&self) -> &[Xy] {
        &self.vertices
    }

    /// The enclosed area (0 for a degenerate hull).
    pub fn area(&self) -> f64 {
        let v = &self.vertices;
        if v.len() < 3 {
            return 0.0;
        }
        0.5 * (0..v.len())
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                a[0] * b[1] - a[1] * b[0]
            })
            .sum::<f64>()
    }

    /// Whether the box `lo..=hi` lies inside, clear of every edge by a margin far above
    /// the rounding of [`Self::contains`]: then `contains` holds at every point of the box.
    /// False when unsure (a box touching or near the boundary).
    pub fn holds_box(&self, lo: Xy, hi: Xy) -> bool {
        let v = &self.vertices;
        if v.len() < 3 || !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return false;
        }
        let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
        (0..v.len()).all(|i| {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            corners.iter().all(|&q| {
                let (dx, dy, qx, qy) = (b[0] - a[0], b[1] - a[1], q[0] - a[0], q[1] - a[1]);
                let scale = (dx.abs() + dy.abs()) * (qx.abs() + qy.abs());
                dx * qy - dy * qx > HOLDS_BOX_MARGIN * scale
            })
        })
    }

    /// Whether `q` lies inside or on the boundary.
    pub fn contains(&self, q: Xy) -> bool {
        let v = &self.vertices;
        if v.len() < 3 {
            return false;
        }
        (0..v.len()).all(|i| {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) >= 0.0
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_a_square_with_inner_points() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
            [1.0, 0.0],
            [0.5, 1.5],
        ];
        let hull = ConvexHull::of(pts);
        assert_eq!(hull.vertices().len(), 4);
        assert!((hull.area() - 4.0).abs() < 1e-12);
        assert!(
            hull.contains([1.0, 1.0]) && hull.contains([2.0, 1.0]) && hull.contains([0.0, 0.0])
        );
        assert!(!hull.contains([2.1, 1.0]) && !hull.contains([-0.1, -0.1]));
        // Collinear points enclose nothing.
        let line = ConvexHull::of([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert!(!line.contains([1.0, 1.0]));
        assert_eq!(line.area(), 0.0);
    }

    #[test]
    fn the_hull_of_a_slice_is_the_hull_of_its_points() {
        let mut next = crate::lcg(99);
        let uniform: Vec<Xy> = (0..5000)
            .map(|_| [1e5 + 300.0 * next(), 4e6 + 150.0 * next()])
            .collect();
        let disc: Vec<Xy> = (0..3000)
            .map(|_| {
                let (r, t) = (next().sqrt(), std::f64::consts::TAU * next());
                [r * t.cos(), r * t.sin()]
            })
            .collect();
        let circle: Vec<Xy> = (0..500)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 500.0;
                [t.cos(), t.sin()]
            })
            .collect();
        let grid: Vec<Xy> = (0..400)
            .map(|k| [(k % 20) as f64, (k / 20) as f64])
            .collect();
        let mut doubled = grid.clone();
        doubled.extend_from_within(..);
        let line: Vec<Xy> = (0..50).map(|k| [k as f64, 2.0 * k as f64]).collect();
        let with_nan = vec![
            [f64::NAN, 0.0],
            [0.0, 0.0],
            [1.0, 0.0],
            [0.0, 1.0],
            [0.2, 0.2],
        ];
        for points in [
            uniform,
            disc,
            circle,
            grid,
            doubled,
            line,
            with_nan,
            vec![[1.0, 1.0]],
            vec![],
        ] {
            assert_eq!(
                ConvexHull::of_slice(&points).vertices(),
                ConvexHull::of(points.iter().copied()).vertices()
            );
        }
    }

    #[test]
    fn a_box_held_inside_has_every_point_inside() {
        // A triangle in map coordinates, and boxes on a fine lattice of positions.
        let hull = ConvexHull::of([[500_000.0, 4e6], [500_300.0, 4e6], [500_000.0, 4e6 + 200.0]]);
        let mut held = 0;
        for i in 0..40 {
            for j in 0..40 {
                let lo = [500_000.0 + 7.3 * i as f64, 4e6 + 4.9 * j as f64];
                let hi = [lo[0] + 6.0, lo[1] + 3.0];
                if hull.holds_box(lo, hi) {
                    held += 1;
                    for k in 0..=20 {
                        for l in 0..=20 {
                            let q = [lo[0] + 0.3 * k as f64, lo[1] + 0.15 * l as f64];
                            assert!(hull.contains(q), "{q:?} in a held box {lo:?}..{hi:?}");
                        }
                    }
                } else {
                    // Not held: some corner is outside or near an edge.
                    let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
                    assert!(corners
                        .iter()
                        .any(|&q| !hull.contains([q[0] - 1e-3, q[1] - 1e-3])
                            || !hull.contains([q[0] + 1e-3, q[1] + 1e-3])));
                }
            }
        }
        assert!(held > 100, "{held} boxes held");
        // A box reaching the hypotenuse is not held, nor one past it.
        assert!(!hull.holds_box([500_100.0, 4e6 + 10.0], [500_280.0, 4e6 + 20.0]));
        assert!(
            !ConvexHull::of([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).holds_box([1.0, 1.0], [1.0, 1.0])
        );
    }
}
