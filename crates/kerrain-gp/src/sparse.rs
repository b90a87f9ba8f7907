//! Sparse Cholesky of a compactly supported covariance (faer, supernodal, AMD ordering)
//! with selected inversion.
//!
//! Assembly finds the pairs within the support radius through a [`GridIndex`]. The
//! factor is of `P (K + sigma_n² I) Pᵀ` for faer's fill-reducing permutation `P`.
//!
//! Selected inversion (Takahashi's recurrence, supernode by supernode from the last):
//! with the block column `[L_ss; L_Ps]` of supernode `s` and `W = L_Ps L_ss⁻¹`,
//! `Z_Ps = -Z_PP W` and `Z_ss = L_ss⁻ᵀ L_ss⁻¹ - Z_Psᵀ W`, where `Z = K⁻¹`. `Z_PP` lies on the
//! factor's pattern, already computed, so the whole of `Z` on that pattern costs about
//! as much as the factorisation — `diag(K⁻¹)` and the LML gradient's trace term come
//! without any dense inverse.

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::prelude::IntoConst;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Accum, Conj, MatMut, MatRef, Par, Side};
use kerrain_geom::{GridIndex, Xy};

use crate::solver::{zeroed, Covariance, Factorization, LowerEntries};
use crate::GpError;

/// Wall time of the stages of [`SparseFactor::new`], for benchmarks.
#[derive(Clone, Copy, Debug, Default)]
pub struct FactorTimings {
    pub assembly: Duration,
    pub symbolic: Duration,
    pub numeric: Duration,
}

/// Which pairs of points a compactly supported covariance couples (the lower triangle,
/// column by column, rows sorted) and the symbolic Cholesky of that pattern: AMD
/// ordering and supernodes. It depends only on the points and the support radius, so
/// the adaptation iterations — same points, same taper, new kernels — share one rather
/// than recomputing the AMD ordering, a sizeable part of each factorisation.
pub struct SparsePattern {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    radius: f64,
    symbolic: SymbolicCholesky<usize>,
    /// `fwd[p]` = original index of permuted position `p`.
    fwd: Vec<usize>,
    timings: FactorTimings,
}

impl SparsePattern {
    /// The pairs of `xy` within `radius` of each other, and their symbolic factorisation.
    pub fn new(xy: &[Xy], radius: f64) -> Result<Self, GpError> {
        let n = xy.len();
        let t0 = Instant::now();
        let index = GridIndex::new(xy, radius);
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (j, &xj) in xy.iter().enumerate() {
            let first = row_idx.len();
            index.for_each_within(xj, radius, |i, _| {
                if i >= j {
                    row_idx.push(i);
                }
            });
            row_idx[first..].sort_unstable();
            col_ptr.push(row_idx.len());
        }
        let assembly = t0.elapsed();
        let t1 = Instant::now();
        let structure = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(structure, Side::Lower, SymmetricOrdering::Amd, params)
                .map_err(|e| GpError::Learning(format!("symbolic factorisation failed: {e:?}")))?;
        // faer keeps some patterns simplicial whatever the threshold (a few isolated
        // points, for one); the selected inversion needs supernodes.
        if matches!(symbolic.raw(), SymbolicCholeskyRaw::Simplicial(_)) {
            return Err(GpError::NotSupernodal);
        }
        let fwd = match symbolic.perm() {
            Some(p) => p.arrays().0.to_vec(),
            None => (0..n).collect(),
        };
        Ok(Self {
            col_ptr,
            row_idx,
            radius,
            symbolic,
            fwd,
            timings: FactorTimings {
                assembly,
                symbolic: t1.elapsed(),
                numeric: Duration::ZERO,
            },
        })
    }

    /// Points covered.
    pub fn len(&self) -> usize {
        self.fwd.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fwd.is_empty()
    }

    /// Stored entries of the lower triangle, diagonal included.
    pub fn nnz_lower(&self) -> usize {
        self.row_idx.len()
    }
}

/// Supernodal Cholesky factor of a sparse covariance.
pub struct SparseFactor {
    timings: FactorTimings,
    pattern: Arc<SparsePattern>,
    /// `K + sigma_n² I` on the pattern ([`Factorization::assembled`]).
    matrix: Vec<f64>,
    values: Vec<f64>,
    log_det: f64,
    par: Par,
    inverse: OnceLock<Vec<f64>>,
}

impl SparseFactor {
    /// Assembles and factorises. `cov.support()` must give the compact support.
    pub fn new(cov: &dyn Covariance, par: Par) -> Result<Self, GpError> {
        let (xy, radius) = Self::support(cov)?;
        let pattern = Arc::new(SparsePattern::new(xy, radius)?);
        let mut f = Self::on_pattern(cov, pattern, par)?;
        f.timings.assembly += f.pattern.timings.assembly;
        f.timings.symbolic = f.pattern.timings.symbolic;
        Ok(f)
    }

    /// Assembles and factorises on the pattern of an earlier factor of a covariance with
    /// the same points and support radius (checked), skipping the symbolic stage.
    pub fn on_pattern(
        cov: &dyn Covariance,
        pattern: Arc<SparsePattern>,
        par: Par,
    ) -> Result<Self, GpError> {
        let (_, radius) = Self::support(cov)?;
        if cov.len() != pattern.len() || radius != pattern.radius {
            return Err(GpError::InvalidParameter {
                name: "solver",
                reason: format!(
                    "a sparse pattern of {} points within {} m cannot hold {} points within {} m",
                    pattern.len(),
                    pattern.radius,
                    cov.len(),
                    radius
                ),
            });
        }
        let n = cov.len();
        let t0 = Instant::now();
        let noise = cov.noise_var();
        // Explicit zeros stay: the pattern is the geometry's, whatever the kernels.
        let mut a_values = Vec::with_capacity(pattern.nnz_lower());
        for j in 0..n {
            for &i in &pattern.row_idx[pattern.col_ptr[j]..pattern.col_ptr[j + 1]] {
                a_values.push(if i == j {
                    cov.k(j, j) + noise
                } else {
                    cov.k(i, j)
                });
            }
        }
        let a = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(n, n, &pattern.col_ptr, None, &pattern.row_idx),
            &a_values,
        );
        let assembly = t0.elapsed();
        let t1 = Instant::now();
        let symbolic = &pattern.symbolic;
        let mut values = vec![0.0; symbolic.len_val()];
        let mut mem =
            MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
        symbolic
            .factorize_numeric_llt(
                &mut values,
                a,
                Side::Lower,
                LltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| GpError::from_llt(e, n))?;
        let numeric = t1.elapsed();
        let mut this = Self {
            timings: FactorTimings {
                assembly,
                symbolic: Duration::ZERO,
                numeric,
            },
            pattern,
            matrix: a_values,
            values,
            log_det: 0.0,
            par,
            inverse: OnceLock::new(),
        };
        let mut log_det = 0.0;
        this.for_each_supernode(|_, _, ncols, _, l| {
            for c in 0..ncols {
                log_det += 2.0 * l[(c, c)].ln();
            }
        });
        this.log_det = log_det;
        Ok(this)
    }

    fn support(cov: &dyn Covariance) -> Result<(&[Xy], f64), GpError> {
        cov.support().ok_or(GpError::InvalidParameter {
            name: "solver",
            reason: "the sparse solver needs a compactly supported (tapered) covariance".into(),
        })
    }

    /// The pattern this factor was computed on, for [`SparseFactor::on_pattern`].
    pub fn pattern(&self) -> &Arc<SparsePattern> {
        &self.pattern
    }

    pub fn timings(&self) -> FactorTimings {
        self.timings
    }

    /// Computes the selected inverse now (it is otherwise computed on first use).
    pub fn prepare_inverse(&self) {
        self.selected_inverse();
    }

    fn supernodal(
        &self,
    ) -> &faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky<usize> {
        match self.pattern.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => s,
            SymbolicCholeskyRaw::Simplicial(_) => {
                unreachable!("supernodal factorisation was forced")
            }
        }
    }

    /// Calls `f(s, start, ncols, pattern, block)` for each supernode, where `block` is the
    /// `(ncols + pattern.len()) x ncols` block column of `L`.
    fn for_each_supernode(
        &self,
        mut f: impl FnMut(usize, usize, usize, &[usize], MatRef<'_, f64>),
    ) {
        let sym = self.supernodal();
        let begin = sym.supernode_begin();
        let end = sym.supernode_end();
        let ptr = sym.col_ptr_for_val();
        for s in 0..sym.n_supernodes() {
            let (start, ncols) = (begin[s], end[s] - begin[s]);
            let pattern = sym.supernode(s).pattern();
            let block = MatRef::from_column_major_slice(
                &self.values[ptr[s]..ptr[s + 1]],
                ncols + pattern.len(),
                ncols,
            );
            f(s, start, ncols, pattern, block);
        }
    }

    /// `Z = (P K Pᵀ)⁻¹` on the factor's pattern, laid out like the factor's values.
    fn selected_inverse(&self) -> &[f64] {
        self.inverse.get_or_init(|| {
            let sym = self.supernodal();
            let begin = sym.supernode_begin();
            let end = sym.supernode_end();
            let ptr = sym.col_ptr_for_val();
            let ns = sym.n_supernodes();
            let n = self.pattern.fwd.len();
            let mut owner = vec![0usize; n];
            for s in 0..ns {
                owner[begin[s]..end[s]].fill(s);
            }
            let mut z = vec![0.0; self.values.len()];
            // Buffers reused by every supernode: most are a few columns wide, and allocating
            // per supernode would cost as much as the arithmetic.
            let (mut lss_inv_buf, mut w_buf, mut zpp_buf) = (Vec::new(), Vec::new(), Vec::new());
            let mut rows: Vec<usize> = Vec::new();
            for s in (0..ns).rev() {
                let ncols = end[s] - begin[s];
                let pattern = sym.supernode(s).pattern();
                let np = pattern.len();
                let nrows = ncols + np;
                let l =
                    MatRef::from_column_major_slice(&self.values[ptr[s]..ptr[s + 1]], nrows, ncols);
                // L_ss⁻¹ (dense lower-triangular inverse of the diagonal block).
                let mut lss_inv = zeroed(&mut lss_inv_buf, ncols, ncols);
                for c in 0..ncols {
                    lss_inv[(c, c)] = 1.0;
                }
                faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                    l.subrows(0, ncols),
                    lss_inv.as_mut(),
                    Par::Seq,
                );
                let lss_inv = lss_inv.into_const();
                // W = L_Ps L_ss⁻¹.
                let mut w = zeroed(&mut w_buf, np, ncols);
                triangular::matmul(
                    w.as_mut(),
                    BlockStructure::Rectangular,
                    Accum::Replace,
                    l.subrows(ncols, np),
                    BlockStructure::Rectangular,
                    lss_inv,
                    BlockStructure::TriangularLower,
                    1.0,
                    Par::Seq,
                );
                let w = w.into_const();
                // Supernodes after `s` are done; `s` is written.
                let (head, done) = z.split_at_mut(ptr[s + 1]);
                // Gather Z_PP from them, one run of pattern columns owned by the same
                // supernode `t` at a time: the run's rows map to rows of `t`'s block once
                // (both patterns are sorted), then its columns are copies. Every entry is
                // written, so the buffer is not cleared.
                zpp_buf.resize(np * np, 0.0);
                let mut b0 = 0;
                while b0 < np {
                    let t = owner[pattern[b0]];
                    let (tstart, tncols) = (begin[t], end[t] - begin[t]);
                    let tpat = sym.supernode(t).pattern();
                    let tnrows = tncols + tpat.len();
                    let b1 = b0 + pattern[b0..].partition_point(|&j| j < tstart + tncols);
                    rows.clear();
                    rows.extend(pattern[b0..b1].iter().map(|&i| i - tstart));
                    let mut next = 0;
                    for &i in &pattern[b1..] {
                        while tpat[next] < i {
                            next += 1;
                        }
                        debug_assert_eq!(tpat[next], i, "Z_PP lies on the factor's pattern");
                        rows.push(tncols + next);
                    }
                    let zt = &done[ptr[t] - ptr[s + 1]..ptr[t + 1] - ptr[s + 1]];
                    for b in b0..b1 {
                        let zcol = &zt[(pattern[b] - tstart) * tnrows..][..tnrows];
                        // Column b's rows b.. and, mirrored, row b's columns b..: one plain
                        // product on the whole Z_PP is faster than two triangular ones
                        // (docs/results/performance.md).
                        for (a, &r) in (b..np).zip(&rows[b - b0..]) {
                            let v = zcol[r];
                            zpp_buf[b * np + a] = v;
                            zpp_buf[a * np + b] = v;
                        }
                    }
                    b0 = b1;
                }
                let zpp = MatRef::from_column_major_slice(&zpp_buf, np, np);
                let out = MatMut::from_column_major_slice_mut(&mut head[ptr[s]..], nrows, ncols);
                let (mut zss, mut zps) = out.split_at_row_mut(ncols);
                // Z_Ps = -Z_PP W, one product on the whole symmetric Z_PP.
                faer::linalg::matmul::matmul(zps.as_mut(), Accum::Replace, zpp, w, -1.0, Par::Seq);
                // Z_ss = L_ss⁻ᵀ L_ss⁻¹ - Z_Psᵀ W.
                triangular::matmul(
                    zss.as_mut(),
                    BlockStructure::Rectangular,
                    Accum::Replace,
                    lss_inv.transpose(),
                    BlockStructure::TriangularUpper,
                    lss_inv,
                    BlockStructure::TriangularLower,
                    1.0,
                    Par::Seq,
                );
                triangular::matmul(
                    zss.as_mut(),
                    BlockStructure::Rectangular,
                    Accum::Add,
                    zps.as_ref().transpose(),
                    BlockStructure::Rectangular,
                    w,
                    BlockStructure::Rectangular,
                    -1.0,
                    Par::Seq,
                );
            }
            z
        })
    }

    fn solve_mat(&self, rhs: MatMut<'_, f64>) {
        let ncols = rhs.ncols();
        let mut mem = MemBuffer::new(
            self.pattern
                .symbolic
                .solve_in_place_scratch::<f64>(ncols, self.par),
        );
        LltRef::new(&self.pattern.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            rhs,
            self.par,
            MemStack::new(&mut mem),
        );
    }
}

impl Factorization for SparseFactor {
    fn len(&self) -> usize {
        self.pattern.fwd.len()
    }

    fn log_det(&self) -> f64 {
        self.log_det
    }

    fn nnz_lower(&self) -> usize {
        self.pattern.nnz_lower()
    }

    fn assembled(&self) -> Option<LowerEntries<'_>> {
        Some(LowerEntries {
            col_ptr: &self.pattern.col_ptr,
            row_idx: &self.pattern.row_idx,
            values: &self.matrix,
        })
    }

    fn solve_in_place(&self, rhs: &mut [f64]) {
        let n = rhs.len();
        self.solve_mat(MatMut::from_column_major_slice_mut(rhs, n, 1));
    }

    fn inverse_diag(&self) -> Vec<f64> {
        let z = self.selected_inverse();
        let mut d = vec![0.0; self.len()];
        let sym = self.supernodal();
        let ptr = sym.col_ptr_for_val();
        self.for_each_supernode(|s, start, ncols, pattern, _| {
            let nrows = ncols + pattern.len();
            for c in 0..ncols {
                d[self.pattern.fwd[start + c]] = z[ptr[s] + c * nrows + c];
            }
        });
        d
    }

    fn for_each_inverse_entry(&self, f: &mut dyn FnMut(usize, usize, f64)) {
        let z = self.selected_inverse();
        let ptr = self.supernodal().col_ptr_for_val();
        self.for_each_supernode(|s, start, ncols, pattern, _| {
            let nrows = ncols + pattern.len();
            for c in 0..ncols {
                let j = self.pattern.fwd[start + c];
                for r in c..ncols {
                    f(self.pattern.fwd[start + r], j, z[ptr[s] + c * nrows + r]);
                }
                for (r, &i) in pattern.iter().enumerate() {
                    f(self.pattern.fwd[i], j, z[ptr[s] + c * nrows + ncols + r]);
                }
            }
        });
    }

    fn inv_quad_forms(&self, cross: MatRef<'_, f64>) -> Vec<f64> {
        let mut x = cross.to_owned();
        self.solve_mat(x.as_mut());
        (0..x.ncols())
            .map(|c| {
                x.col(c)
                    .iter()
                    .zip(cross.col(c).iter())
                    .map(|(a, b)| a * b)
                    .sum()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nonstationary::{KernelField, NonStationaryCov};
    use crate::solver::DenseFactor;
    use crate::taper::Tapered;
    use kerrain_geom::{Sym2, Xy};

    fn jittered_grid(n_side: usize, seed: u64) -> Vec<Xy> {
        let mut s = seed;
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n_side * n_side)
            .map(|i| {
                [
                    (i % n_side) as f64 * 0.1 + 0.08 * next(),
                    (i / n_side) as f64 * 0.1 + 0.08 * next(),
                ]
            })
            .collect()
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
    }

    /// Dense and sparse factorisations of the same tapered non-stationary problem agree.
    #[test]
    fn sparse_matches_dense_on_tapered_problems() {
        for (side, radius) in [(12, 0.35), (25, 0.5), (40, 0.3)] {
            let xy = jittered_grid(side, side as u64);
            let n = xy.len();
            let field = KernelField {
                sigmas: (0..n)
                    .map(|i| Sym2::from_axes(i as f64 * 0.3, 0.02 + 0.01 * (i % 5) as f64, 0.01))
                    .collect(),
            };
            let ns = NonStationaryCov::new(&xy, &field, 1.3, 0.01);
            let cov = Tapered::new(&ns, &xy, radius);
            let dense = DenseFactor::new(&cov, Par::Seq).unwrap();
            let sparse = SparseFactor::new(&cov, Par::Seq).unwrap();
            assert!(
                sparse.nnz_lower() < n * (n + 1) / 2,
                "the problem must actually be sparse"
            );
            assert!(
                rel(dense.log_det(), sparse.log_det()) < 1e-8,
                "logdet {} vs {}",
                dense.log_det(),
                sparse.log_det()
            );
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let (mut xd, mut xs) = (b.clone(), b.clone());
            dense.solve_in_place(&mut xd);
            sparse.solve_in_place(&mut xs);
            let scale = xd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (a, c) in xd.iter().zip(&xs) {
                assert!((a - c).abs() < 1e-8 * scale);
            }
            let inv = dense.inverse();
            for (i, d) in sparse.inverse_diag().iter().enumerate() {
                assert!(
                    rel(*d, inv[(i, i)]) < 1e-8,
                    "diag {i}: {d} vs {}",
                    inv[(i, i)]
                );
            }
            let mut seen = 0;
            let inv_scale = (0..n).map(|i| inv[(i, i)]).fold(0.0f64, f64::max);
            sparse.for_each_inverse_entry(&mut |i, j, v| {
                assert!(
                    (v - inv[(i, j)]).abs() < 1e-8 * inv_scale,
                    "({i},{j}) {v} vs {}",
                    inv[(i, j)]
                );
                seen += 1;
            });
            assert!(seen >= sparse.nnz_lower());
            let cross = MatRef::from_column_major_slice(&b, n, 1);
            assert!(
                rel(
                    dense.inv_quad_forms(cross)[0],
                    sparse.inv_quad_forms(cross)[0]
                ) < 1e-8
            );
        }
    }

    /// The adaptation's shortcut: new kernels on the points of an earlier factor give the
    /// factor a fresh symbolic stage would; other points or radii are refused.
    #[test]
    fn a_reused_pattern_gives_the_fresh_factor() {
        let xy = jittered_grid(20, 3);
        let n = xy.len();
        let first = KernelField::uniform(n, Sym2::diag(0.02, 0.02));
        let second = KernelField {
            sigmas: (0..n)
                .map(|i| Sym2::from_axes(i as f64 * 0.1, 0.03, 0.005 + 0.001 * (i % 7) as f64))
                .collect(),
        };
        let radius = 0.4;
        let ns1 = NonStationaryCov::new(&xy, &first, 1.0, 0.01);
        let earlier = SparseFactor::new(&Tapered::new(&ns1, &xy, radius), Par::Seq).unwrap();
        let ns2 = NonStationaryCov::new(&xy, &second, 1.0, 0.01);
        let cov = Tapered::new(&ns2, &xy, radius);
        let fresh = SparseFactor::new(&cov, Par::Seq).unwrap();
        let reused = SparseFactor::on_pattern(&cov, earlier.pattern().clone(), Par::Seq).unwrap();
        assert!(rel(fresh.log_det(), reused.log_det()) < 1e-12);
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).cos()).collect();
        let (mut xf, mut xr) = (b.clone(), b);
        fresh.solve_in_place(&mut xf);
        reused.solve_in_place(&mut xr);
        for (f, r) in xf.iter().zip(&xr) {
            assert!((f - r).abs() < 1e-10 * f.abs().max(1.0));
        }
        let wider = Tapered::new(&ns2, &xy, 0.5);
        assert!(SparseFactor::on_pattern(&wider, earlier.pattern().clone(), Par::Seq).is_err());
    }

    /// A tile of a few points farther apart than the support radius: faer keeps the
    /// pattern simplicial, and the sparse solver answers with the dense factor (it panicked).
    #[test]
    fn isolated_points_factorise() {
        let xy: Vec<Xy> = (0..6).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let field = KernelField::uniform(xy.len(), Sym2::diag(0.01, 0.01));
        let ns = NonStationaryCov::new(&xy, &field, 2.0, 0.5);
        let cov = Tapered::new(&ns, &xy, 1.0);
        assert!(matches!(
            SparsePattern::new(&xy, 1.0),
            Err(GpError::NotSupernodal)
        ));
        let f = crate::SolverKind::Sparse.factorize(&cov, Par::Seq).unwrap();
        assert!(rel(f.log_det(), 6.0 * 2.5f64.ln()) < 1e-12);
    }

    #[test]
    fn sparse_needs_compact_support() {
        let xy = jittered_grid(3, 1);
        let field = KernelField::uniform(xy.len(), Sym2::diag(0.01, 0.01));
        let ns = NonStationaryCov::new(&xy, &field, 1.0, 0.01);
        assert!(SparseFactor::new(&ns, Par::Seq).is_err());
    }
}
