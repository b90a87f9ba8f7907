//! Symmetric 2x2 matrices with a NaN-free closed-form eigen decomposition.

/// The symmetric matrix `[[a, b], [b, c]]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Sym2 {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

/// Eigen decomposition of a [`Sym2`]: `lambda1 >= lambda2`, `theta` is the angle of the
/// eigenvector of `lambda1` (radians, in `(-pi/2, pi/2]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Eigen2 {
    pub lambda1: f64,
    pub lambda2: f64,
    pub theta: f64,
}

impl Sym2 {
    pub const fn new(a: f64, b: f64, c: f64) -> Self {
        Self { a, b, c }
    }

    /// `diag(d1, d2)`.
    pub const fn diag(d1: f64, d2: f64) -> Self {
        Self::new(d1, 0.0, d2)
    }

    /// `R(theta) diag(a1, a2) R(theta)^T`: axis `a1` (a variance) along direction `theta`.
    /// This is the paper's eq. 7, `R^-T diag(a1, a2) R^-1`, for a rotation `R`.
    pub fn from_axes(theta: f64, a1: f64, a2: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Self::new(
            a1 * c * c + a2 * s * s,
            (a1 - a2) * s * c,
            a1 * s * s + a2 * c * c,
        )
    }

    pub fn det(&self) -> f64 {
        self.a * self.c - self.b * self.b
    }

    pub fn trace(&self) -> f64 {
        self.a + self.c
    }

    /// The inverse, or `None` when the determinant is not positive and finite
    /// (the matrices here are meant to be SPD).
    pub fn inverse(&self) -> Option<Self> {
        let d = self.det();
        if d > 0.0 && d.is_finite() {
            Some(Self::new(self.c / d, -self.b / d, self.a / d))
        } else {
            None
        }
    }

    pub fn add(&self, o: &Self) -> Self {
        Self::new(self.a + o.a, self.b + o.b, self.c + o.c)
    }

    pub fn scale(&self, s: f64) -> Self {
        Self::new(self.a * s, self.b * s, self.c * s)
    }

    /// `v^T M v`.
    pub fn quad(&self, v: [f64; 2]) -> f64 {
        self.a * v[0] * v[0] + 2.0 * self.b * v[0] * v[1] + self.c * v[1] * v[1]
    }

    /// `g g^T`.
    pub fn outer(g: [f64; 2]) -> Self {
        Self::new(g[0] * g[0], g[0] * g[1], g[1] * g[1])
    }

    /// Frobenius norm.
    pub fn norm(&self) -> f64 {
        (self.a * self.a + 2.0 * self.b * self.b + self.c * self.c).sqrt()
    }

    /// Closed-form eigen decomposition. Equal eigenvalues (including the zero matrix)
    /// give `theta = 0`; the square root argument is a sum of squares, so no NaN arises
    /// from finite input.
    pub fn eigen(&self) -> Eigen2 {
        let mean = 0.5 * (self.a + self.c);
        let half_diff = 0.5 * (self.a - self.c);
        let r = half_diff.hypot(self.b);
        let theta = if r == 0.0 {
            0.0
        } else {
            0.5 * (2.0 * self.b).atan2(self.a - self.c)
        };
        Eigen2 {
            lambda1: mean + r,
            lambda2: mean - r,
            theta,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.a.is_finite() && self.b.is_finite() && self.c.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn eigen_reconstructs_random_matrices() {
        for (a, b, c) in [
            (3.0, 1.0, 2.0),
            (1.0, -2.0, 1.0),
            (5.0, 0.0, 1.0),
            (1.0, 0.0, 5.0),
        ] {
            let m = Sym2::new(a, b, c);
            let e = m.eigen();
            assert!(e.lambda1 >= e.lambda2);
            let r = Sym2::from_axes(e.theta, e.lambda1, e.lambda2);
            assert!(
                close(r.a, a) && close(r.b, b) && close(r.c, c),
                "{m:?} -> {r:?}"
            );
        }
    }

    #[test]
    fn eigen_of_degenerate_matrices_has_no_nan() {
        // lambda1 + lambda2 = 0 (the zero matrix), equal eigenvalues, rank one.
        for m in [
            Sym2::new(0.0, 0.0, 0.0),
            Sym2::new(2.0, 0.0, 2.0),
            Sym2::outer([1e-300, 1e-300]),
            Sym2::outer([3.0, 4.0]),
        ] {
            let e = m.eigen();
            assert!(e.lambda1.is_finite() && e.lambda2.is_finite() && e.theta.is_finite());
        }
        let e = Sym2::outer([3.0, 4.0]).eigen();
        assert!(close(e.lambda1, 25.0) && e.lambda2.abs() < 1e-12);
        assert!(close(e.theta, 4.0f64.atan2(3.0)));
    }

    #[test]
    fn inverse_refuses_singular_and_handles_near_singular() {
        assert!(Sym2::outer([1.0, 2.0]).inverse().is_none());
        assert!(Sym2::new(0.0, 0.0, 0.0).inverse().is_none());
        let m = Sym2::from_axes(0.7, 1.0, 1e-10);
        let inv = m.inverse().expect("near-singular but SPD");
        assert!(inv.is_finite());
        // det = ac - b² cancels: ~1e-16 * ac / det relative error, about 1e-6 here.
        assert!((inv.det() * m.det() - 1.0).abs() < 1e-5);
    }
}
