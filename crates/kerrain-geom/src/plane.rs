//! The least-squares plane through points `(x, y, z)`.

/// The sums a least-squares plane `z = z̄ + a (x - x̄) + b (y - ȳ)` is solved from,
/// gathered in two passes over the points: their means, then the sums of products of
/// the deviations from those means. Centring before multiplying keeps the sums accurate
/// when the coordinates are large and their spread is small.
///
/// Whether the points are too close to collinear for a plane is the caller's decision,
/// from [`det`](Self::det) and the sums: callers scale that test differently.
///
/// ```
/// use kerrain_geom::PlaneFit;
/// let pts = [[0.0, 0.0, 1.0], [1.0, 0.0, 3.0], [0.0, 1.0, 0.0], [1.0, 1.0, 2.0]];
/// let fit = PlaneFit::new(|add| pts.iter().for_each(|p| add(p[0], p[1], p[2])));
/// assert_eq!(fit.n, 4.0);
/// assert!(fit.det() > 0.0);
/// let [c, a, b] = fit.plane();
/// assert!((c - 1.0).abs() < 1e-12 && (a - 2.0).abs() < 1e-12 && (b + 1.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    /// How many points were visited.
    pub n: f64,
    /// `[x̄, ȳ, z̄]`; NaN when there were no points.
    pub mean: [f64; 3],
    /// `Σ (x - x̄)²`.
    pub sxx: f64,
    /// `Σ (x - x̄)(y - ȳ)`.
    pub sxy: f64,
    /// `Σ (y - ȳ)²`.
    pub syy: f64,
    /// `Σ (x - x̄)(z - z̄)`.
    pub sxz: f64,
    /// `Σ (y - ȳ)(z - z̄)`.
    pub syz: f64,
}

impl PlaneFit {
    /// Gathers the sums. `visit` is called twice, once per pass, and must call `add(x, y,
    /// z)` for the same points in the same order both times.
    pub fn new(mut visit: impl FnMut(&mut dyn FnMut(f64, f64, f64))) -> Self {
        // The means' sums start at -0.0, the identity of IEEE addition (x + -0.0 == x for
        // every x), as `Iterator::sum` does.
        let (mut n, mut sx, mut sy, mut sz) = (0.0, -0.0, -0.0, -0.0);
        visit(&mut |x, y, z| {
            n += 1.0;
            sx += x;
            sy += y;
            sz += z;
        });
        let (mx, my, mz) = (sx / n, sy / n, sz / n);
        let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
        visit(&mut |x, y, z| {
            let (dx, dy, dz) = (x - mx, y - my, z - mz);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
            sxz += dx * dz;
            syz += dy * dz;
        });
        Self {
            n,
            mean: [mx, my, mz],
            sxx,
            sxy,
            syy,
            sxz,
            syz,
        }
    }

    /// The determinant of the normal equations' matrix, `sxx syy - sxy²`: zero when the
    /// points are collinear or coincident.
    pub fn det(&self) -> f64 {
        self.sxx * self.syy - self.sxy * self.sxy
    }

    /// The slopes `[a, b] = [∂z/∂x, ∂z/∂y]`. Infinite or NaN unless `det() > 0`.
    pub fn slopes(&self) -> [f64; 2] {
        let det = self.det();
        [
            (self.sxz * self.syy - self.syz * self.sxy) / det,
            (self.syz * self.sxx - self.sxz * self.sxy) / det,
        ]
    }

    /// The plane as `[c, a, b]` with `z = c + a x + b y`. Infinite or NaN unless
    /// `det() > 0`.
    pub fn plane(&self) -> [f64; 3] {
        let [a, b] = self.slopes();
        let [mx, my, mz] = self.mean;
        [mz - a * mx - b * my, a, b]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_plane_is_recovered_far_from_the_origin() {
        let (x0, y0) = (500_000.0, 4_000_000.0);
        let pts: Vec<[f64; 3]> = (0..20)
            .map(|i| {
                let (dx, dy) = ((i % 5) as f64 * 0.3, (i / 5) as f64 * 0.2);
                [x0 + dx, y0 + dy, 10.0 + 0.5 * dx - 0.25 * dy]
            })
            .collect();
        let fit = PlaneFit::new(|add| pts.iter().for_each(|p| add(p[0], p[1], p[2])));
        let [a, b] = fit.slopes();
        assert!((a - 0.5).abs() < 1e-9 && (b + 0.25).abs() < 1e-9, "{a} {b}");
    }

    #[test]
    fn collinear_points_have_a_zero_determinant() {
        let fit = PlaneFit::new(|add| (0..5).for_each(|i| add(i as f64, 2.0 * i as f64, 1.0)));
        assert_eq!(fit.det(), 0.0);
        assert_eq!(fit.mean, [2.0, 4.0, 1.0]);
    }
}
