//! Covariance tapering: multiply a kernel by a compactly supported one so the matrix
//! becomes sparse while staying positive definite (Schur product theorem; Furrer,
//! Genton & Nychka 2006).

use kerrain_geom::Xy;

use crate::solver::Covariance;

/// Wendland's `phi_{3,1}(r) = (1 - r)⁴₊ (4r + 1)`: C², positive definite in up to three
/// dimensions, zero for `r >= 1`.
#[inline]
pub fn wendland(r: f64) -> f64 {
    if r >= 1.0 {
        0.0
    } else {
        let t = 1.0 - r;
        t * t * t * t * (4.0 * r + 1.0)
    }
}

/// `inner(i, j) * wendland(|x_i - x_j| / radius)`.
pub struct Tapered<'a, C: Covariance> {
    inner: &'a C,
    xy: &'a [Xy],
    radius: f64,
}

impl<'a, C: Covariance> Tapered<'a, C> {
    pub fn new(inner: &'a C, xy: &'a [Xy], radius: f64) -> Self {
        assert_eq!(inner.len(), xy.len());
        assert!(
            radius > 0.0 && radius.is_finite(),
            "taper radius must be positive"
        );
        Self { inner, xy, radius }
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The taper between an arbitrary location and training point `j`.
    pub fn taper_at(&self, x: Xy, j: usize) -> f64 {
        let p = self.xy[j];
        // sqrt, not hypot: no overflow risk at terrain scales, and this is the hot path.
        let d = ((x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2)).sqrt();
        wendland(d / self.radius)
    }
}

impl<C: Covariance> Covariance for Tapered<'_, C> {
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn k(&self, i: usize, j: usize) -> f64 {
        let t = self.taper_at(self.xy[i], j);
        if t == 0.0 {
            0.0
        } else {
            t * self.inner.k(i, j)
        }
    }
    fn noise_var(&self) -> f64 {
        self.inner.noise_var()
    }
    fn support(&self) -> Option<(&[Xy], f64)> {
        Some((self.xy, self.radius))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wendland_is_one_at_zero_and_vanishes_at_the_radius() {
        assert_eq!(wendland(0.0), 1.0);
        assert_eq!(wendland(1.0), 0.0);
        assert_eq!(wendland(1.5), 0.0);
        assert!(wendland(0.5) > 0.0 && wendland(0.5) < 1.0);
        // Smooth at the boundary: value and slope -> 0.
        assert!(wendland(1.0 - 1e-4) < 1e-14);
    }
}
