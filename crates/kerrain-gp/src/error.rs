use thiserror::Error;

/// Errors of the GP layer. The caller adds which file or tile it was working on.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum GpError {
    #[error("covariance matrix is not positive definite (pivot {pivot} of {n}); the data may be degenerate")]
    NotPositiveDefinite { pivot: usize, n: usize },
    #[error("need at least {needed} training points, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    #[error("hyperparameter learning failed: {0}")]
    Learning(String),
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// faer kept the pattern simplicial (a few isolated points); factorise densely.
    #[error("the sparse pattern has no supernodal factorisation; use the dense solver")]
    NotSupernodal,
}

impl GpError {
    /// A failed Cholesky of an `n x n` covariance.
    pub(crate) fn from_llt(e: faer::linalg::cholesky::llt::factor::LltError, n: usize) -> Self {
        match e {
            faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } => {
                GpError::NotPositiveDefinite { pivot: index, n }
            }
        }
    }
}
