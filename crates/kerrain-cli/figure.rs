use std::io::Write;

use anyhow::{bail, Result};
use kerrain_eval::figures;
use kerrain_io::write_atomic;

use crate::cli::FigureArgs;

pub fn run(a: &FigureArgs) -> Result<()> {
    if a.name != "paper-kernels" {
        bail!("unknown figure '{}' (expected: paper-kernels)", a.name);
    }
    let cfg = crate::config::load(a.config.as_deref())?;
    let png = figures::paper_kernels(a.noise, a.seed, &cfg)?;
    write_atomic(&a.out, |w: &mut dyn Write| w.write_all(&png))?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}
