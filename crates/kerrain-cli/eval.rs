use std::io::Write;

use anyhow::{bail, Context, Result};
use kerrain_eval::eval::{evaluate, markdown, TestLabels};
use kerrain_io::write_atomic;
use kerrain_io::xyz::read_points;
use kerrain_model::Method;

use crate::cli::EvalArgs;

pub fn run(a: &EvalArgs) -> Result<()> {
    let cfg = crate::config::load_with_solver(a.config.as_deref(), a.solver)?;
    let train = read_points(&a.train)?;
    let test = read_points(&a.test)?;
    if test.is_empty() {
        bail!("{}: no test points", a.test.display());
    }
    let dir = a.test.parent().unwrap_or(std::path::Path::new("."));
    let (occ, rnd) = (dir.join("test_occluded.xyz"), dir.join("test_random.xyz"));
    let labels = if occ.is_file() && rnd.is_file() {
        TestLabels::from_subsets(&test, &read_points(&occ)?, &read_points(&rnd)?)
    } else {
        TestLabels::default()
    };
    let methods = if a.methods.is_empty() {
        Method::ALL.to_vec()
    } else {
        a.methods.clone()
    };
    let rows = evaluate(&train, &test, &labels, &methods, &cfg)
        .with_context(|| a.train.display().to_string())?;
    let command = crate::command_line();
    let title = format!(
        "Made by `{command}`: {} training, {} test points ({} occluded, {} random).",
        train.len(),
        test.len(),
        labels.occluded.len(),
        labels.random.len()
    );
    let md = markdown(&rows, &title);
    print!("{md}");
    if let Some(prefix) = &a.out {
        let with = |ext: &str| {
            let mut p = prefix.clone().into_os_string();
            p.push(ext);
            std::path::PathBuf::from(p)
        };
        write_atomic(&with(".md"), |w| w.write_all(md.as_bytes()))?;
        let json = serde_json::json!({ "command": command, "train": a.train, "test": a.test, "methods": rows });
        write_atomic(&with(".json"), |w| {
            serde_json::to_writer_pretty(&mut *w, &json)?;
            writeln!(w)
        })?;
    }
    Ok(())
}
