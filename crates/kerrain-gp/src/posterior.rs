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
