use std::io::Write;

use anyhow::{bail, Result};
use kerrain_bench::BenchOptions;
use kerrain_io::write_atomic;

use crate::cli::BenchArgs;

pub fn run(a: &BenchArgs) -> Result<()> {
    if a.name != "sparse" {
        bail!("unknown benchmark '{}' (expected: sparse)", a.name);
    }
    let opts = BenchOptions {
        sizes: a.sizes.clone(),
        density: a.density,
        taper_factor: a.taper_factor,
        dense_max: a.dense_max,
        block: a.block,
        margin: a.margin,
        ..Default::default()
    };
    let command = crate::command_line();
    let rows = kerrain_bench::run(&opts, &|msg| eprintln!("bench: {msg}"))?;
    let md = kerrain_bench::markdown(&rows, &opts, &command);
    print!("{md}");
    if let Some(out) = &a.out {
        write_atomic(out, |w| w.write_all(md.as_bytes()))?;
    }
    Ok(())
}
