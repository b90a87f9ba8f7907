//! Model files with a `--solver` override.

use std::path::Path;

use anyhow::Result;
use kerrain_model::ModelConfig;
use kerrain_pipeline::config::load;

/// [`load`], then `--solver` (if given) overrides `solver.kind`.
pub fn load_with_solver(
    path: Option<&Path>,
    solver: Option<crate::cli::Solver>,
) -> Result<ModelConfig> {
    let mut cfg = load(path)?;
    if let Some(s) = solver {
        cfg.solver.kind = match s {
            crate::cli::Solver::Dense => kerrain_model::SolverChoice::Dense,
            crate::cli::Solver::Sparse => kerrain_model::SolverChoice::Sparse,
        };
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("--solver: {e}"))?;
    }
    Ok(cfg)
}
