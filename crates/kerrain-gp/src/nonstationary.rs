//! The Paciorek–Schervish non-stationary Gaussian kernel (the paper's eq. 5).
//!
//! `k(x_i, x_j) = sf² |S_i|^¼ |S_j|^¼ |S|^-½ exp(-½ dᵀ S⁻¹ d)`, `S = (S_i + S_j)/2`,
//! `d = x_i - x_j`. The paper prints no ½ in the exponent; with it, equal kernels
//! `S_i = S_j = diag(l1², l2²)` give the stationary SE exactly, so `S_i` is a covariance
//! in m² and sigma_min / sigma_max are standard deviations in metres.

use kerrain_geom::{GridIndex, Sym2, Xy};

use crate::solver::Covariance;

/// One 2x2 SPD kernel matrix per training point.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelField {
    pub sigmas: Vec<Sym2>,
}

impl KernelField {
    pub fn uniform(n: usize, sigma: Sym2) -> Self {
        Self {
            sigmas: vec![sigma; n],
        }
    }
}

/// `sf² q_i q_j |S|^-½ exp(-½ dᵀ S⁻¹ d)` with `q = |Σ|^¼` precomputed.
#[inline]
pub fn ns_kernel(signal_var: f64, d: [f64; 2], si: &Sym2, qi: f64, sj: &Sym2, qj: f64) -> f64 {
    let s = Sym2::new(
        0.5 * (si.a + sj.a),
        0.5 * (si.b + sj.b),
        0.5 * (si.c + sj.c),
    );
    let det = s.det();
    // dᵀ S⁻¹ d without forming the inverse.
    let q = (s.c * d[0] * d[0] - 2.0 * s.b * d[0] * d[1] + s.a * d[1] * d[1]) / det;
    signal_var * qi * qj / det.sqrt() * crate::exp::exp(-0.5 * q)
}

/// The non-stationary covariance over training points with their kernels.
pub struct NonStationaryCov<'a> {
    xy: &'a [Xy],
    sigmas: &'a [Sym2],
    quarter_dets: Vec<f64>,
    signal_var: f64,
    noise_var: f64,
}

impl<'a> NonStationaryCov<'a> {
    pub fn new(xy: &'a [Xy], field: &'a KernelField, signal_var: f64, noise_var: f64) -> Self {
        assert_eq!(
            xy.len(),
            field.sigmas.len(),
            "one kernel per training point"
        );
        Self {
            xy,
            sigmas: &field.sigmas,
            quarter_dets: field.sigmas.iter().map(|s| s.det().sqrt().sqrt()).collect(),
            signal_var,
            noise_var,
        }
    }

    /// Covariance between an arbitrary location with kernel `s` and training point `j`.
    pub fn cross(&self, x: Xy, s: &Sym2, q: f64, j: usize) -> f64 {
        let p = self.xy[j];
        ns_kernel(
            self.signal_var,
            [x[0] - p[0], x[1] - p[1]],
            s,
            q,
            &self.sigmas[j],
            self.quarter_dets[j],
        )
    }

    pub fn signal_var(&self) -> f64 {
        self.signal_var
    }
}

impl Covariance for NonStationaryCov<'_> {
    fn len(&self) -> usize {
        self.xy.len()
    }
    fn k(&self, i: usize, j: usize) -> f64 {
        let (a, b) = (self.xy[i], self.xy[j]);
        ns_kernel(
            self.signal_var,
            [a[0] - b[0], a[1] - b[1]],
            &self.sigmas[i],
            self.quarter_dets[i],
            &self.sigmas[j],
            self.quarter_dets[j],
        )
    }
    fn noise_var(&self) -> f64 {
        self.noise_var
    }
}

/// Kernels at prediction points: a query on a training location takes that point's own
/// kernel (the average of all points at that location); elsewhere a Gaussian-weighted
/// average (isotropic, std `std`) of the kernels within `3 std`, or the nearest
/// training point's kernel when none is that close. The averaging is narrow so that the
/// thin kernels along edges stay thin: a wide average would mix in the round kernels of
/// the flat ground on either side.
pub struct KernelAveraging<'a> {
    index: &'a GridIndex,
    field: &'a KernelField,
    std: f64,
    coincide: f64,
}

impl<'a> KernelAveraging<'a> {
    /// `coincide` is the distance under which a query counts as on a training point.
    pub fn new(index: &'a GridIndex, field: &'a KernelField, std: f64, coincide: f64) -> Self {
        Self {
            index,
            field,
            std,
            coincide,
        }
    }

    pub fn kernel_at(&self, q: Xy) -> Sym2 {
        let mut sum = Sym2::default();
        let mut wsum = 0.0;
        self.index.for_each_within(q, self.coincide, |j, _| {
            sum = sum.add(&self.field.sigmas[j]);
            wsum += 1.0;
        });
        if wsum > 0.0 {
            return sum.scale(1.0 / wsum);
        }
        let inv2 = 1.0 / (self.std * self.std);
        self.index.for_each_within(q, 3.0 * self.std, |j, d2| {
            let w = crate::exp::exp(-0.5 * d2 * inv2);
            sum = sum.add(&self.field.sigmas[j].scale(w));
            wsum += w;
        });
        if wsum > 0.0 {
            sum.scale(1.0 / wsum)
        } else {
            let (j, _) = self
                .index
                .nearest(q)
                .expect("kernel averaging over an empty training set");
            self.field.sigmas[j]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stationary::{SeCov, SeHyper};

    #[test]
    fn equal_kernels_reproduce_the_stationary_covariance() {
        let xy: Vec<Xy> = (0..50)
            .map(|i| {
                [
                    (i as f64 * 0.37).sin() * 5.0,
                    (i as f64 * 0.91).cos() * 3.0 + i as f64 * 0.1,
                ]
            })
            .collect();
        let hyper = SeHyper {
            signal_var: 2.3,
            length_scales: [1.7, 0.6],
            noise_var: 0.01,
        };
        let field = KernelField::uniform(xy.len(), hyper.sigma());
        let ns = NonStationaryCov::new(&xy, &field, hyper.signal_var, hyper.noise_var);
        let se = SeCov { xy: &xy, hyper };
        let mut worst: f64 = 0.0;
        for i in 0..xy.len() {
            for j in 0..xy.len() {
                worst = worst.max((ns.k(i, j) - se.k(i, j)).abs());
            }
        }
        assert!(worst <= 1e-12, "max abs difference {worst:e}");
    }

    #[test]
    fn non_stationary_kernel_is_symmetric_and_bounded() {
        let a = Sym2::from_axes(0.3, 4.0, 0.01);
        let b = Sym2::from_axes(-1.0, 0.2, 2.0);
        let (qa, qb) = (a.det().powf(0.25), b.det().powf(0.25));
        let d = [0.3, -0.2];
        let kab = ns_kernel(1.0, d, &a, qa, &b, qb);
        let kba = ns_kernel(1.0, [-d[0], -d[1]], &b, qb, &a, qa);
        assert!((kab - kba).abs() < 1e-15);
        // |S_i|^¼|S_j|^¼ / |S|^½ <= 1 (AM-GM on determinants), so k <= sf².
        assert!(ns_kernel(1.0, [0.0, 0.0], &a, qa, &b, qb) <= 1.0);
    }
}
