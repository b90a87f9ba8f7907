//! Accuracy metrics and the paper's experiments.
//!
//! * [`metrics`]: MSE over a subset, k-sigma coverage.
//! * [`paper_fig3`]: the Fig. 3 experiment on the artificial terrain (noise x removal x
//!   seeds, every method), as rows, summaries, CSV and markdown.
//!
//! Returns strings; writing them is the caller's business.

pub mod bench;
pub mod eval;
pub mod figures;
pub mod metrics;
pub mod paper_fig3;
