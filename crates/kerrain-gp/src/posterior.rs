//! Predictive mean and variance (the paper's eqs. 3-4) through a [`Factorization`].

use faer::Mat;

use crate::solver::Factorization;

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

impl CompactPredictor<'_> {
    /// `k(q, j)` for training point `j` and query `q` by `cross(q, j)`, `k(i, j)` among
    /// training points by `train(i, j)` (without noise), `prior(q) = k(q, q)`.
    #[allow(clippy::too_many_arguments)]
    pub fn predict(
        &self,
        alpha: &[f64],
        noise_var: f64,
        queries: &[kerrain_geom::Xy],
        cross: impl Fn(usize, usize) -> f64,
        train: impl Fn(usize, usize) -> f64,
        prior: impl Fn(usize) -> f64,
    ) -> Prediction {
        use std::collections::BTreeMap;
        let m = queries.len();
        let mut mean = vec![0.0; m];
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
        let mut slot = vec![0u32; alpha.len()];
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
            let mut kc = Mat::<f64>::zeros(nb, qs.len());
            for (a, &j) in neighbours.iter().enumerate() {
                slot[j] = a as u32 + 1;
            }
            for (c, &q) in qs.iter().enumerate() {
                // The mean over every point within R (exact, whatever the margin); each
                // covariance is evaluated once and reused for the variance.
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
            for &j in neighbours.iter() {
                slot[j] = 0;
            }
            if nb == 0 {
                for &q in qs {
                    var[q] = prior(q);
                }
                continue;
            }
            let mut knn = Mat::<f64>::zeros(nb, nb);
            for b in 0..nb {
                for a in b..nb {
                    knn[(a, b)] = train(neighbours[a], neighbours[b]);
                }
                knn[(b, b)] += noise_var;
            }
            let reduction = match crate::solver::DenseFactor::from_lower(knn, faer::Par::Seq) {
                Ok(f) => f.inv_quad_forms(kc.as_ref()),
                // A neighbourhood that is not numerically SPD: fall back to no reduction
                // (the prior variance), which is conservative.
                Err(_) => vec![0.0; qs.len()],
            };
            for (c, &q) in qs.iter().enumerate() {
                let p = prior(q);
                let mut v = p - reduction[c];
                if v < 0.0 && v > -ROUNDOFF * p {
                    v = 0.0;
                }
                var[q] = v;
            }
        }
        Prediction { mean, var }
    }
}
