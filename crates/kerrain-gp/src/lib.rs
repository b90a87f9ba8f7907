//! Gaussian-process regression for terrain, after Lang, Plagemann & Burgard (RSS 2007).
//!
//! Pure math: slices in, numbers out. No files, no threads of its own (faer's
//! parallelism is an explicit [`faer::Par`] argument), no hidden randomness.
//!
//! * [`stationary`]: the squared-exponential kernel with anisotropic length-scales,
//!   its log marginal likelihood (LML) with analytic gradient, and multi-start
//!   L-BFGS learning ([`optimize`]).
//! * [`nonstationary`]: the Paciorek–Schervish kernel with one 2x2 matrix per training
//!   point ([`KernelField`]) and kernels at unseen points by local averaging.
//! * [`adapt`]: the elevation structure tensor, the three adaptation rules and the
//!   learning-rate loop of the paper's Algorithm 1.
//! * [`solver`]: the boundary between "what the covariance is" ([`Covariance`]) and
//!   "how it is factorised" ([`Factorization`]): [`DenseFactor`] (the exact reference) or
//!   [`SparseFactor`] ([`sparse`]: supernodal Cholesky and selected inversion of a
//!   compactly supported covariance, [`taper`]: the Wendland taper that makes one).
//!   [`posterior`] predicts through it.
//! * [`exp`]: `e^x` inlined into the kernels' inner loops.
//!
//! Conventions: coordinates are metres relative to a local origin (the caller subtracts
//! it); targets are centred by the caller; a kernel matrix `Sigma` is a covariance in m²,
//! so `sqrt` of its eigenvalues are length-scales (standard deviations) in metres. With
//! `Sigma_i = Sigma_j = diag(l1², l2²)` the non-stationary kernel equals the stationary one.

pub mod adapt;
mod error;
pub mod exp;
pub mod nonstationary;
pub mod optimize;
pub mod posterior;
pub mod solver;
pub mod sparse;
pub mod stationary;
pub mod taper;

pub use adapt::{AdaptationParams, AdaptationRule, AdaptationTrace, LearningRate};
pub use error::GpError;
pub use nonstationary::{KernelAveraging, KernelField, NonStationaryCov};
pub use posterior::{Posterior, Prediction};
pub use solver::{Covariance, DenseFactor, Factorization, LowerEntries, SolverKind};
pub use sparse::{FactorTimings, SparseFactor, SparsePattern};
pub use stationary::{SeCov, SeHyper, StationaryFit, StationaryFitOptions};
pub use taper::{wendland, Tapered};

/// `f` over `items` in order: on the rayon pool when `par` is `Par::Rayon`, else in this
/// thread. Each item runs sequentially and results keep `items`' order, so the thread count
/// never changes a result — the only way this crate uses threads, and only when asked.
pub fn par_map<T: Sync, R: Send>(
    par: faer::Par,
    items: &[T],
    f: impl Fn(&T) -> R + Sync + Send,
) -> Vec<R> {
    use rayon::prelude::*;
    match par {
        faer::Par::Seq => items.iter().map(f).collect(),
        _ => items.par_iter().map(f).collect(),
    }
}
