//! A low-rank part on top of a sparse one: `K = U C Uᵀ + S`, `S` the sparse (tapered)
//! covariance plus noise, `U` n x r, `C` r x r SPD — the full-scale approximation of
//! Sang & Huang (2012) when `U = K(X, knots)` and `C = K(knots, knots)⁻¹`.
//!
//! Everything goes through `S`'s sparse factor and one r x r dense Cholesky:
//! Woodbury `K⁻¹ = S⁻¹ - V M⁻¹ Vᵀ` with `V = S⁻¹ U`, `M = C⁻¹ + Uᵀ S⁻¹ U`, and the matrix
//! determinant lemma `log|K| = log|S| + log|M| - log|C⁻¹|`. The constructor takes the
//! precision `C⁻¹` (for a predictive process that is `K(knots, knots)`, no inversion).

use faer::{Mat, MatRef, Par};

use crate::solver::{Covariance, DenseFactor, Factorization};
use crate::sparse::SparseFactor;
use crate::GpError;

/// `U C Uᵀ + S`, factorised.
pub struct LowRankSparseFactor {
    s: SparseFactor,
    /// `W = V L_M⁻ᵀ` (n x r) with `M = L_M L_Mᵀ`, so `V M⁻¹ Vᵀ = W Wᵀ`.
    w: Mat<f64>,
    log_det: f64,
}

impl LowRankSparseFactor {
    /// `sparse` must be compactly supported (it becomes `S`, noise included); `u` is n x r,
    /// `c_inv` r x r SPD.
    pub fn new(
        sparse: &dyn Covariance,
        u: MatRef<'_, f64>,
        c_inv: MatRef<'_, f64>,
        par: Par,
    ) -> Result<Self, GpError> {
        let n = sparse.len();
        let r = u.ncols();
        assert_eq!(u.nrows(), n, "U has one row per training point");
        assert!(c_inv.nrows() == r && c_inv.ncols() == r, "C⁻¹ is r x r");
        let s = SparseFactor::new(sparse, par)?;
        let mut v = u.to_owned();
        for c in 0..r {
            let col = v.col_mut(c).try_as_col_major_mut().expect("contiguous");
            s.solve_in_place(col.as_slice_mut());
        }
        let m = c_inv + u.transpose() * &v;
        let mut lower = Mat::<f64>::zeros(r, r);
        for j in 0..r {
            for i in j..r {
                lower[(i, j)] = 0.5 * (m[(i, j)] + m[(j, i)]);
            }
        }
        let m_factor = DenseFactor::from_lower(lower, par)?;
        let c_factor = {
            let mut lc = Mat::<f64>::zeros(r, r);
            for j in 0..r {
                for i in j..r {
                    lc[(i, j)] = c_inv[(i, j)];
                }
            }
            DenseFactor::from_lower(lc, par)?
        };
        // W = V L_M⁻ᵀ  <=>  L_M Wᵀ = Vᵀ.
        let mut wt = v.transpose().to_owned();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            m_factor.l(),
            wt.as_mut(),
            par,
        );
        Ok(Self {
            log_det: s.log_det() + m_factor.log_det() - c_factor.log_det(),
            s,
            w: wt.transpose().to_owned(),
        })
    }
}

impl Factorization for LowRankSparseFactor {
    fn len(&self) -> usize {
        self.s.len()
    }

    fn log_det(&self) -> f64 {
        self.log_det
    }

    fn nnz_lower(&self) -> usize {
        self.s.nnz_lower()
    }

    fn solve_in_place(&self, rhs: &mut [f64]) {
        // K⁻¹ b = S⁻¹ b - V M⁻¹ Vᵀ b = S⁻¹ b - W (Wᵀ b), Wᵀ b from the original b.
        let wtb: Vec<f64> = (0..self.w.ncols())
            .map(|c| {
                self.w
                    .col(c)
                    .iter()
                    .zip(rhs.iter())
                    .map(|(a, b)| a * b)
                    .sum()
            })
            .collect();
        self.s.solve_in_place(rhs);
        for (c, coef) in wtb.iter().enumerate() {
            for (x, wv) in rhs.iter_mut().zip(self.w.col(c).iter()) {
                *x -= coef * wv;
            }
        }
    }

    fn inverse_diag(&self) -> Vec<f64> {
        let mut d = self.s.inverse_diag();
        for (i, di) in d.iter_mut().enumerate() {
            *di -= (0..self.w.ncols())
                .map(|c| self.w[(i, c)].powi(2))
                .sum::<f64>();
        }
        d
    }

    fn for_each_inverse_entry(&self, f: &mut dyn FnMut(usize, usize, f64)) {
        let w = &self.w;
        self.s.for_each_inverse_entry(&mut |i, j, v| {
            let low: f64 = (0..w.ncols()).map(|c| w[(i, c)] * w[(j, c)]).sum();
            f(i, j, v - low);
        });
    }

    fn inv_quad_forms(&self, cross: MatRef<'_, f64>) -> Vec<f64> {
        let base = self.s.inv_quad_forms(cross);
        // kᵀ K⁻¹ k = kᵀ S⁻¹ k - |Wᵀ k|².
        let wtk = self.w.transpose() * cross;
        base.into_iter()
            .enumerate()
            .map(|(c, b)| b - wtk.col(c).iter().map(|v| v * v).sum::<f64>())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nonstationary::{KernelField, NonStationaryCov};
    use crate::taper::Tapered;
    use kerrain_geom::{Sym2, Xy};

    /// Low-rank + sparse through Woodbury equals the dense factorisation of the same sum.
    #[test]
    fn woodbury_matches_dense() {
        let xy: Vec<Xy> = (0..300)
            .map(|i| {
                [
                    (i % 20) as f64 * 0.3 + 0.01 * (i as f64).sin(),
                    (i / 20) as f64 * 0.3,
                ]
            })
            .collect();
        let n = xy.len();
        let field = KernelField::uniform(n, Sym2::diag(0.09, 0.09));
        let ns = NonStationaryCov::new(&xy, &field, 0.5, 0.01);
        let sparse = Tapered::new(&ns, &xy, 0.9);
        // Predictive process on 12 knots with a wide SE kernel.
        let knots: Vec<Xy> = (0..12)
            .map(|k| [(k % 4) as f64 * 2.0, (k / 4) as f64 * 2.0])
            .collect();
        let se = |a: Xy, b: Xy| {
            2.0 * (-0.5 * ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)) / 9.0).exp()
        };
        let u = Mat::<f64>::from_fn(n, knots.len(), |i, k| se(xy[i], knots[k]));
        let kkk = Mat::<f64>::from_fn(knots.len(), knots.len(), |a, b| {
            se(knots[a], knots[b]) + if a == b { 1e-8 } else { 0.0 }
        });
        let f = LowRankSparseFactor::new(&sparse, u.as_ref(), kkk.as_ref(), Par::Seq).unwrap();
        // Dense reference: K = U Kkk⁻¹ Uᵀ + S.
        let kinv = {
            let mut l = Mat::<f64>::zeros(knots.len(), knots.len());
            for j in 0..knots.len() {
                for i in j..knots.len() {
                    l[(i, j)] = kkk[(i, j)];
                }
            }
            DenseFactor::from_lower(l, Par::Seq).unwrap().inverse()
        };
        let low = &u * &kinv * u.transpose();
        let mut full = Mat::<f64>::zeros(n, n);
        for j in 0..n {
            for i in j..n {
                full[(i, j)] =
                    low[(i, j)] + sparse.k(i, j) + if i == j { sparse.noise_var() } else { 0.0 };
            }
        }
        let dense = DenseFactor::from_lower(full, Par::Seq).unwrap();
        let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs());
        assert!(
            rel(f.log_det(), dense.log_det()) < 1e-8,
            "{} vs {}",
            f.log_det(),
            dense.log_det()
        );
        let b: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).cos()).collect();
        let (mut x1, mut x2) = (b.clone(), b.clone());
        f.solve_in_place(&mut x1);
        dense.solve_in_place(&mut x2);
        let scale = x2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(x1
            .iter()
            .zip(&x2)
            .all(|(a, c)| (a - c).abs() < 1e-8 * scale));
        let inv = dense.inverse();
        for (i, d) in f.inverse_diag().iter().enumerate() {
            assert!(rel(*d, inv[(i, i)]) < 1e-8);
        }
        let cross = MatRef::from_column_major_slice(&b, n, 1);
        assert!(rel(f.inv_quad_forms(cross)[0], dense.inv_quad_forms(cross)[0]) < 1e-8);
    }
}
