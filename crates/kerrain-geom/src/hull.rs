//! The convex hull of a point set: the footprint a map fills.

use crate::Xy;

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
        let mut hull: Vec<Xy> = Vec::with_capacity(2 * p.len());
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

    pub fn vertices(&self) -> &[Xy] {
        &self.vertices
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
        assert!(
            hull.contains([1.0, 1.0]) && hull.contains([2.0, 1.0]) && hull.contains([0.0, 0.0])
        );
        assert!(!hull.contains([2.1, 1.0]) && !hull.contains([-0.1, -0.1]));
        // Collinear points enclose nothing.
        let line = ConvexHull::of([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert!(!line.contains([1.0, 1.0]));
    }
}
