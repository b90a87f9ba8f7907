//! Predictive mean and variance (the paper's eqs. 3-4) through a [`Factorization`].

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, Par};

use crate::solver::{zeroed, Factorization, LowerEntries};

/// A factorised training covariance with `alpha = (K + sigma_n² I)^-1 y`.
pub struct Posterior {
    factor: Box<dyn Factorization>,
    alpha: Vec<f64>,
}

/// Predictions at query points. `var` is the latent variance (of the terrain height,
/// without measurement noise).
#[derive(Clone, Debug, Default)]
pub struct Prediction {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

/// Queries per block: the cross-covariance block is `n x BLOCK`, so memory stays
/// bounded while the triangular solve works on many right-hand sides at once.
const BLOCK: usize = 256;

/// Relative size of a negative variance still treated as round-off and clamped to 0.
/// Larger negatives are left visible (they would signal a real defect).
const ROUNDOFF: f64 = 1e-9;

impl Posterior {
    /// `y` centred by the caller.
    pub fn new(factor: Box<dyn Factorization>, y: &[f64]) -> Self {
        let mut alpha = y.to_vec();
        factor.solve_in_place(&mut alpha);
        Self { factor, alpha }
    }

    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }

    /// The log marginal likelihood of `y`, the targets it was made with:
    /// [`crate::stationary::lml_from_factor`] without solving again.
    pub fn lml(&self, y: &[f64]) -> f64 {
        crate::stationary::lml_of(y, &self.alpha, self.factor.log_det())
    }

    pub fn factor(&self) -> &dyn Factorization {
        self.factor.as_ref()
    }

    /// Leave-one-out predictive means (relative to the centring) and variances of the
    /// training targets, from `diag(K^-1)` (RW06 eq. 5.12), with no refits.
    pub fn leave_one_out(&self, y: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let d = self.factor.inverse_diag();
        let mean = y
            .iter()
            .zip(&self.alpha)
            .zip(&d)
            .map(|((yi, a), di)| yi - a / di)
            .collect();
        let var = d.iter().map(|di| 1.0 / di).collect();
        (mean, var)
    }

    /// Predicts at `m` queries. `cross(q, out)` fills `out[j] = k(x_q, x_j)`;
    /// `prior_var(q)` is `k(x_q, x_q)`. Means are relative to the centring.
    pub fn predict(
        &self,
        m: usize,
        cross: impl Fn(usize, &mut [f64]),
        prior_var: impl Fn(usize) -> f64,
    ) -> Prediction {
        let n = self.alpha.len();
        let mut out = Prediction {
            mean: Vec::with_capacity(m),
            var: Vec::with_capacity(m),
        };
        let mut block = Mat::<f64>::zeros(n, BLOCK.min(m.max(1)));
        let mut start = 0;
        while start < m {
            let b = BLOCK.min(m - start);
            for c in 0..b {
                let col = block
                    .col_mut(c)
                    .try_as_col_major_mut()
                    .expect("contiguous column");
                cross(start + c, col.as_slice_mut());
            }
            let cols = block.as_ref().subcols(0, b);
            for c in 0..b {
                let mean: f64 = cols
                    .col(c)
                    .iter()
                    .zip(&self.alpha)
                    .map(|(k, a)| k * a)
                    .sum();
                out.mean.push(mean);
            }
            let reduction = self.factor.inv_quad_forms(cols);
            for (c, r) in reduction.into_iter().enumerate() {
                let prior = prior_var(start + c);
                let mut v = prior - r;
                if v < 0.0 && v > -ROUNDOFF * prior {
                    v = 0.0;
                }
                out.var.push(v);
            }
            start += b;
        }
        out
    }
}

/// The scratch space of the neighbourhoods' Cholesky factorisations, kept across blocks.
#[derive(Default)]
struct LocalCholesky {
    mem: Option<(usize, MemBuffer)>,
}

impl LocalCholesky {
    /// Factorises the lower triangle of `knn` in place and overwrites `rhs` with
    /// `L⁻¹ rhs`; false (and `rhs` untouched) when `knn` is not numerically SPD.
    fn solve(&mut self, mut knn: MatMut<'_, f64>, rhs: MatMut<'_, f64>) -> bool {
        let n = knn.nrows();
        if self.mem.as_ref().is_none_or(|(size, _)| *size < n) {
            let req =
                llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
            self.mem = Some((n, MemBuffer::new(req)));
        }
        let (_, mem) = self.mem.as_mut().expect("allocated above");
        let factored = llt::factor::cholesky_in_place(
            knn.as_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(mem),
            Default::default(),
        );
        if factored.is_err() {
            return false;
        }
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            knn.as_ref(),
            rhs,
            Par::Seq,
        );
        true
    }
}

/// Predictions from a compactly supported covariance by local conditioning.
///
/// Means are exact: `k_*` is zero beyond the support radius `R`, so
/// `k_*ᵀ alpha` only visits neighbours. Variances are conditioned on the training points
/// near each block of queries: queries are grouped into square blocks of side `R`, and
/// each block conditions on the points within `margin · R` of the block (a dense
/// Cholesky of that neighbourhood, shared by the block's queries). Conditioning on a
/// subset of the data never lowers a Gaussian variance, so the error is one-sided
/// (`local >= exact`); `tests` and `docs/results/sparse.md` measure its size.
pub struct CompactPredictor<'a> {
    pub index: &'a kerrain_geom::GridIndex,
    pub radius: f64,
    pub margin: f64,
    pub block: f64,
}

/// `K + sigma_n² I` among the training points, as [`CompactPredictor`] reads it for
/// each neighbourhood.
#[derive(Clone, Copy)]
pub enum TrainCovariance<'a> {
    /// `k(i, j)` (without noise) evaluated pair by pair, and the noise variance.
    Kernel(&'a dyn Fn(usize, usize) -> f64, f64),
    /// The entries of the matrix a sparse factor was computed from: the same values,
    /// without evaluating the kernel again for every neighbourhood.
    Assembled(LowerEntries<'a>),
}

impl CompactPredictor<'_> {
    /// Means and variances at `queries`: `k(q, j)` for training point `j` and query `q`
    /// by `cross(q, j)`, `prior(q) = k(q, q)`.
    pub fn predict(
        &self,
        alpha: &[f64],
        queries: &[kerrain_geom::Xy],
        cross: impl Fn(usize, usize) -> f64,
        train: TrainCovariance<'_>,
        prior: impl Fn(usize) -> f64,
    ) -> Prediction {
        self.run(Some(alpha), queries, cross, train, prior)
    }

    /// Only the variances of [`CompactPredictor::predict`] (the same values): the
    /// cross-covariances are evaluated for the neighbourhood alone.
    pub fn variance(
        &self,
        queries: &[kerrain_geom::Xy],
        cross: impl Fn(usize, usize) -> f64,
        train: TrainCovariance<'_>,
        prior: impl Fn(usize) -> f64,
    ) -> Vec<f64> {
        self.run(None, queries, cross, train, prior).var
    }

    /// `mean` is left empty without `alpha`.
    fn run(
        &self,
        alpha: Option<&[f64]>,
        queries: &[kerrain_geom::Xy],
        cross: impl Fn(usize, usize) -> f64,
        train: TrainCovariance<'_>,
        prior: impl Fn(usize) -> f64,
    ) -> Prediction {
        use std::collections::BTreeMap;
        let m = queries.len();
        let mut mean = vec![0.0; if alpha.is_some() { m } else { 0 }];
        let mut var = vec![0.0; m];
        let r = self.radius * self.block;
        // Block of each query: integer cell of side `block · R` (BTreeMap: deterministic order).
        let mut blocks: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
        for (q, x) in queries.iter().enumerate() {
            blocks
                .entry(((x[0] / r).floor() as i64, (x[1] / r).floor() as i64))
                .or_default()
                .push(q);
        }
        let mut neighbours = Vec::new();
        // slot[j] = 1 + position of training point j in the current neighbourhood, or 0.
        let mut slot = vec![0u32; self.index.len()];
        // Buffers reused by every block: the neighbourhood's matrix and the block's
        // cross-covariances, allocated once rather than per block.
        let mut knn_buf = Vec::new();
        let mut kc_buf = Vec::new();
        let mut scratch = LocalCholesky::default();
        for (&(bx, by), qs) in &blocks {
            // Points within margin·R of the block square (a disc around its centre that
            // covers the square grown by margin·R).
            let centre = [(bx as f64 + 0.5) * r, (by as f64 + 0.5) * r];
            let reach = r * std::f64::consts::FRAC_1_SQRT_2 + self.radius * self.margin;
            neighbours.clear();
            self.index
                .for_each_within(centre, reach, |j, _| neighbours.push(j));
            neighbours.sort_unstable();
            let nb = neighbours.len();
            let mut kc = zeroed(&mut kc_buf, nb, qs.len());
            for (a, &j) in neighbours.iter().enumerate() {
                slot[j] = a as u32 + 1;
            }
            for (c, &q) in qs.iter().enumerate() {
                match alpha {
                    // The mean over every point within R (exact, whatever the margin);
                    // each covariance is evaluated once and reused for the variance.
                    Some(alpha) => {
                        let mut mu = 0.0;
                        self.index.for_each_within(queries[q], self.radius, |j, _| {
                            let k = cross(q, j);
                            mu += k * alpha[j];
                            if slot[j] > 0 {
                                kc[(slot[j] as usize - 1, c)] = k;
                            }
                        });
                        mean[q] = mu;
                    }
                    // Beyond R the cross-covariance is 0, as above.
                    None => {
                        for (a, &j) in neighbours.iter().enumerate() {
                            kc[(a, c)] = cross(q, j);
                        }
                    }
                }
            }
            if nb == 0 {
                for &q in qs {
                    var[q] = prior(q);
                }
                continue;
            }
            // Only the lower triangle is written and read.
            let mut knn = zeroed(&mut knn_buf, nb, nb);
            match train {
                TrainCovariance::Kernel(k, noise_var) => {
                    for b in 0..nb {
                        for a in b..nb {
                            knn[(a, b)] = k(neighbours[a], neighbours[b]);
                        }
                        knn[(b, b)] += noise_var;
                    }
                }
                // Neighbours are sorted, so the lower triangle's column j holds the rows of
                // the neighbourhood's lower triangle.
                TrainCovariance::Assembled(lower) => {
                    for (b, &j) in neighbours.iter().enumerate() {
                        let entries = lower.col_ptr[j]..lower.col_ptr[j + 1];
                        for (&i, &v) in lower.row_idx[entries.clone()]
                            .iter()
                            .zip(&lower.values[entries])
                        {
                            if slot[i] > 0 {
                                knn[(slot[i] as usize - 1, b)] = v;
                            }
                        }
                    }
                }
            }
            for &j in neighbours.iter() {
                slot[j] = 0;
            }
            // A neighbourhood that is not numerically SPD: no reduction (the prior
            // variance), which is conservative.
            let reduced = scratch.solve(knn, kc.as_mut());
            for (c, &q) in qs.iter().enumerate() {
                let p = prior(q);
                let reduction: f64 = if reduced {
                    kc.as_ref().col(c).iter().map(|v| v * v).sum()
                } else {
                    0.0
                };
                let mut v = p - reduction;
                if v < 0.0 && v > -ROUNDOFF * p {
                    v = 0.0;
                }
                var[q] = v;
            }
        }
        Prediction { mean, var }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Covariance, SeCov, SeHyper, SparseFactor, Tapered};
    use kerrain_geom::{GridIndex, Xy};

    /// The variance-only path reading the sparse factor's matrix gives the variances of
    /// the full path evaluating the kernel, bit for bit.
    #[test]
    fn variances_from_the_assembled_matrix_are_the_kernel_ones() {
        let xy: Vec<Xy> = (0..400)
            .map(|i| {
                let (a, b) = ((i % 20) as f64, (i / 20) as f64);
                [
                    a * 0.3 + 0.05 * (b * 1.7).sin(),
                    b * 0.3 + 0.05 * (a * 2.3).cos(),
                ]
            })
            .collect();
        let y: Vec<f64> = xy.iter().map(|p| (p[0] * 0.7).sin() + 0.2 * p[1]).collect();
        let hyper = SeHyper {
            signal_var: 1.3,
            length_scales: [0.5, 0.3],
            noise_var: 0.01,
        };
        let cov = SeCov { xy: &xy, hyper };
        let tapered = Tapered::new(&cov, &xy, 1.2);
        let posterior = Posterior::new(
            Box::new(SparseFactor::new(&tapered, faer::Par::Seq).unwrap()),
            &y,
        );
        let queries: Vec<Xy> = (0..150)
            .map(|k| [0.13 * (k % 15) as f64 * 3.0, 0.41 * (k / 15) as f64])
            .collect();
        let index = GridIndex::new(&xy, 0.3);
        let predictor = CompactPredictor {
            index: &index,
            radius: 1.2,
            margin: 0.5,
            block: 0.25,
        };
        let cross = |q: usize, j: usize| {
            let (a, p) = (queries[q], xy[j]);
            let d = ((a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2)).sqrt();
            crate::wendland(d / 1.2) * hyper.k([a[0] - p[0], a[1] - p[1]])
        };
        let prior = |_| hyper.signal_var;
        let full = predictor.predict(
            posterior.alpha(),
            &queries,
            cross,
            TrainCovariance::Kernel(&|i, j| tapered.k(i, j), hyper.noise_var),
            prior,
        );
        let lower = posterior
            .factor()
            .assembled()
            .expect("a sparse factor keeps its matrix");
        let var = predictor.variance(&queries, cross, TrainCovariance::Assembled(lower), prior);
        assert_eq!(var, full.var);
        assert!(var.iter().all(|v| *v > 0.0 && *v < hyper.signal_var));
        // The mean is exact: every training point within the radius.
        for (q, m) in full.mean.iter().enumerate() {
            let exact: f64 = (0..xy.len())
                .map(|j| cross(q, j) * posterior.alpha()[j])
                .sum();
            assert!((m - exact).abs() < 1e-12, "{m} vs {exact}");
        }
    }
}
