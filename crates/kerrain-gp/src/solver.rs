//! The solver boundary.
//!
//! A model describes its prior covariance through [`Covariance`] (entries on demand);
//! a solver turns it into a [`Factorization`] of `K + sigma_n² I` that answers the
//! questions GP learning and prediction ask: solves, the log-determinant, entries of the
//! inverse (leave-one-out fit, LML gradient trace) and quadratic forms `k^T K^-1 k`
//! (predictive variance). The dense exact solver here is the reference every faster
//! solver is tested against.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, MatRef, Par};

use crate::GpError;

/// Prior covariance between training points, without the noise term.
pub trait Covariance: Sync {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// `k(x_i, x_j)`, symmetric in `i, j`.
    fn k(&self, i: usize, j: usize) -> f64;
    /// `out[i - j] = k(x_i, x_j)` for `i = j..`: column `j` of the lower triangle.
    fn column(&self, j: usize, out: &mut [f64]) {
        for (o, i) in out.iter_mut().zip(j..) {
            *o = self.k(i, j);
        }
    }
    /// Noise variance added on the diagonal.
    fn noise_var(&self) -> f64;
    /// Training locations and the radius beyond which `k` is exactly zero, for
    /// compactly supported (tapered) covariances; `None` for global ones.
    fn support(&self) -> Option<(&[kerrain_geom::Xy], f64)> {
        None
    }
}

/// A factorised `K + sigma_n² I`.
pub trait Factorization: Send + Sync {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// `log |K + sigma_n² I|`.
    fn log_det(&self) -> f64;
    /// Entries of the lower triangle of `K` the factorisation used (incl. the diagonal).
    fn nnz_lower(&self) -> usize;
    /// `rhs <- (K + sigma_n² I)^-1 rhs`.
    fn solve_in_place(&self, rhs: &mut [f64]);
    /// `diag((K + sigma_n² I)^-1)`.
    fn inverse_diag(&self) -> Vec<f64>;
    /// Calls `f(i, j, (K^-1)_ij)` once for each unordered pair `{i, j}` (and each `i = j`)
    /// where the covariance may be nonzero (all pairs for a dense factor). Used for the
    /// LML gradient's trace term.
    fn for_each_inverse_entry(&self, f: &mut dyn FnMut(usize, usize, f64));
    /// For each column `k` of the `n x m` matrix `cross`: `k^T (K + sigma_n² I)^-1 k`.
    fn inv_quad_forms(&self, cross: MatRef<'_, f64>) -> Vec<f64>;
    /// The matrix `K + sigma_n² I` the factor was computed from, when it keeps it (the
    /// sparse factor does: a local variance reads its entries instead of evaluating
    /// the kernel again).
    fn assembled(&self) -> Option<LowerEntries<'_>> {
        None
    }
}

/// The lower triangle (diagonal included) of a sparse symmetric matrix, column by column
/// with rows sorted: column `j` holds rows `row_idx[col_ptr[j]..col_ptr[j + 1]]` (all
/// `>= j`) with those `values`.
#[derive(Clone, Copy, Debug)]
pub struct LowerEntries<'a> {
    pub col_ptr: &'a [usize],
    pub row_idx: &'a [usize],
    pub values: &'a [f64],
}

/// `buf` as a zeroed `rows x cols` column-major matrix (its allocation kept).
pub(crate) fn zeroed(buf: &mut Vec<f64>, rows: usize, cols: usize) -> MatMut<'_, f64> {
    buf.clear();
    buf.resize(rows * cols, 0.0);
    MatMut::from_column_major_slice_mut(buf, rows, cols)
}

/// Which factorisation to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SolverKind {
    /// Dense Cholesky (faer), exact. O(n²) memory, O(n³) time. The reference.
    #[default]
    Dense,
    /// Supernodal sparse Cholesky (faer, AMD) of a compactly supported covariance.
    Sparse,
}

impl SolverKind {
    /// Sparse falls back to dense where faer finds no supernodal factorisation (a few
    /// isolated points).
    pub fn factorize(
        self,
        cov: &dyn Covariance,
        par: Par,
    ) -> Result<Box<dyn Factorization>, GpError> {
        if self == SolverKind::Sparse {
            match crate::sparse::SparseFactor::new(cov, par) {
                Ok(f) => return Ok(Box::new(f)),
                Err(GpError::NotSupernodal) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(Box::new(DenseFactor::new(cov, par)?))
    }
}

/// Dense lower Cholesky factor `L L^T = K + sigma_n² I`.
pub struct DenseFactor {
    l: Mat<f64>,
    log_det: f64,
    par: Par,
}

impl DenseFactor {
    pub fn new(cov: &dyn Covariance, par: Par) -> Result<Self, GpError> {
        let n = cov.len();
        let noise = cov.noise_var();
        let mut l = Mat::<f64>::zeros(n, n);
        for j in 0..n {
            cov.column(j, &mut l.col_as_slice_mut(j)[j..]);
            l[(j, j)] += noise;
        }
        Self::from_lower(l, par)
    }

    /// Factorises the lower triangle of `a` in place.
    pub fn from_lower(mut l: Mat<f64>, par: Par) -> Result<Self, GpError> {
        let n = l.nrows();
        let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
            n,
            par,
            Default::default(),
        ));
        llt::factor::cholesky_in_place(
            l.as_mut(),
            Default::default(),
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .map_err(|e| GpError::from_llt(e, n))?;
        let mut log_det = 0.0;
        for j in 0..n {
            log_det += 2.0 * l[(j, j)].ln();
            for i in 0..j {
                l[(i, j)] = 0.0;
            }
        }
        Ok(Self { l, log_det, par })
    }

    /// The full symmetric inverse `(K + sigma_n² I)^-1`.
    pub fn inverse(&self) -> Mat<f64> {
        let n = self.l.nrows();
        let mut out = Mat::<f64>::zeros(n, n);
        let mut mem = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, self.par));
        llt::inverse::inverse(
            out.as_mut(),
            self.l.as_ref(),
            self.par,
            MemStack::new(&mut mem),
        );
        for j in 0..n {
            for i in 0..j {
                out[(i, j)] = out[(j, i)];
            }
        }
        out
    }

    pub fn l(&self) -> MatRef<'_, f64> {
        self.l.as_ref()
    }
}

impl Factorization for DenseFactor {
    fn len(&self) -> usize {
        self.l.nrows()
    }

    fn log_det(&self) -> f64 {
        self.log_det
    }

    fn nnz_lower(&self) -> usize {
        let n = self.l.nrows();
        n * (n + 1) / 2
    }

    fn solve_in_place(&self, rhs: &mut [f64]) {
        let n = rhs.len();
        let mut col = faer::MatMut::from_column_major_slice_mut(rhs, n, 1);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            self.l.as_ref(),
            col.as_mut(),
            self.par,
        );
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(
            self.l.as_ref().transpose(),
            col.as_mut(),
            self.par,
        );
    }

    fn inverse_diag(&self) -> Vec<f64> {
        let inv = self.inverse();
        (0..inv.nrows()).map(|i| inv[(i, i)]).collect()
    }

    fn for_each_inverse_entry(&self, f: &mut dyn FnMut(usize, usize, f64)) {
        let inv = self.inverse();
        for j in 0..inv.ncols() {
            for i in j..inv.nrows() {
                f(i, j, inv[(i, j)]);
            }
        }
    }

    fn inv_quad_forms(&self, cross: MatRef<'_, f64>) -> Vec<f64> {
        let mut w = cross.to_owned();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            self.l.as_ref(),
            w.as_mut(),
            self.par,
        );
        (0..w.ncols())
            .map(|c| w.col(c).iter().map(|v| v * v).sum())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Toy(Vec<[f64; 2]>);
    impl Covariance for Toy {
        fn len(&self) -> usize {
            self.0.len()
        }
        fn k(&self, i: usize, j: usize) -> f64 {
            let d2 = (self.0[i][0] - self.0[j][0]).powi(2) + (self.0[i][1] - self.0[j][1]).powi(2);
            (-0.5 * d2).exp()
        }
        fn noise_var(&self) -> f64 {
            0.1
        }
    }

    #[test]
    fn dense_factor_solves_and_inverts() {
        let cov = Toy((0..30)
            .map(|i| [(i % 6) as f64 * 0.7, (i / 6) as f64 * 0.9])
            .collect());
        let f = DenseFactor::new(&cov, Par::Seq).unwrap();
        let n = cov.len();
        let b: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut x = b.clone();
        f.solve_in_place(&mut x);
        for (i, bi) in b.iter().enumerate() {
            let r: f64 = (0..n)
                .map(|j| (cov.k(i, j) + if i == j { 0.1 } else { 0.0 }) * x[j])
                .sum();
            assert!((r - bi).abs() < 1e-10);
        }
        let inv = f.inverse();
        let diag = f.inverse_diag();
        for i in 0..n {
            assert_eq!(diag[i], inv[(i, i)]);
        }
        let q = f.inv_quad_forms(faer::MatRef::from_column_major_slice(&b, n, 1));
        let direct: f64 = b.iter().zip(&x).map(|(a, b)| a * b).sum();
        assert!((q[0] - direct).abs() < 1e-9 * direct.abs());
    }
}
