use std::io::Write;

use anyhow::{bail, Context, Result};
use kerrain_eval::figures;
use kerrain_io::write_atomic;

use crate::cli::FigureArgs;

pub fn run(a: &FigureArgs) -> Result<()> {
    let cfg = kerrain_pipeline::config::load(a.config.as_deref())?;
    let png = match (a.name.as_str(), &a.train) {
        ("paper-kernels", _) => figures::paper_kernels(a.noise, a.seed, &cfg)?,
        ("adaptive-parts", Some(train)) => {
            let points = kerrain_io::xyz::read_points(train)?;
            figures::adaptive_parts(&points, &cfg, a.cells)
                .with_context(|| train.display().to_string())?
        }
        ("adaptive-parts", None) => bail!("adaptive-parts needs --train FILE"),
        (name, _) => bail!("unknown figure '{name}' (expected: paper-kernels, adaptive-parts)"),
    };
    write_atomic(&a.out, |w| w.write_all(&png))?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}
