//! How well the methods do: accuracy metrics, scoring on a split, the paper's experiments
//! and figures. (Solver timings are `kerrain-bench`'s.)
//!
//! * [`metrics`]: MSE over a subset, k-sigma coverage.
//! * [`check`]: a map's vertical accuracy and calibration at checkpoints (RMSE, LE90,
//!   coverage of nominal intervals, RMSSE, CRPS; by distance to the data).
//! * [`eval`]: every method on a train/test split (`kerrain eval`): MSE overall and by kind
//!   of held-out point, MAE, max error, coverage, NLPD, time; as rows and markdown.
//! * [`paper_fig3`]: the Fig. 3 experiment on the artificial terrain (noise x removal x
//!   seeds, every method), as rows, summaries, CSV and markdown.
//! * [`figures`]: pictures of a model at work (`kerrain figure`), as PNG bytes.
//!
//! Returns strings and bytes; writing them is the caller's business.

pub mod check;
pub mod eval;
pub mod figures;
pub mod metrics;
pub mod paper_fig3;
