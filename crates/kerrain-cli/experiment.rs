use std::io::Write;

use anyhow::{bail, Result};
use kerrain_eval::paper_fig3::{self, Fig3Options};
use kerrain_io::write_atomic;

use crate::cli::ExperimentArgs;

pub fn run(a: &ExperimentArgs) -> Result<()> {
    if a.name != "paper-fig3" {
        bail!("unknown experiment '{}' (expected: paper-fig3)", a.name);
    }
    let mut opts = Fig3Options {
        seeds: a.seeds,
        config: kerrain_pipeline::config::load(a.config.as_deref())?,
        ..Default::default()
    };
    if !a.methods.is_empty() {
        opts.methods = a.methods.clone();
    }
    if !a.noises.is_empty() {
        opts.noises = a.noises.clone();
    }
    if !a.removed.is_empty() {
        opts.removed = a.removed.clone();
    }
    let command = crate::command_line();
    let rows = paper_fig3::run(&opts, &|done, total| {
        if done % 10 == 0 || done == total {
            eprintln!("paper-fig3: {done}/{total} data sets");
        }
    })?;
    let summary = paper_fig3::summarize(&rows);
    std::fs::create_dir_all(&a.out_dir)?;
    let md = paper_fig3::markdown(&summary, &command);
    write_atomic(&a.out_dir.join("paper-fig3.md"), |w| {
        w.write_all(md.as_bytes())
    })?;
    let csv = paper_fig3::csv(&rows);
    write_atomic(&a.out_dir.join("paper-fig3.csv"), |w| {
        w.write_all(csv.as_bytes())
    })?;
    eprintln!(
        "wrote {}/paper-fig3.md and paper-fig3.csv",
        a.out_dir.display()
    );
    Ok(())
}
