use std::io::Write;

use anyhow::{bail, Context, Result};
use kerrain_io::write_atomic;
use kerrain_io::xyz::{read_points, read_queries};
use kerrain_model::{predict_reporting, Progress, TrainingSet};

use crate::cli::PredictArgs;

pub fn run(a: &PredictArgs) -> Result<()> {
    let cfg = crate::config::load_with_solver(a.config.as_deref(), a.solver)?;
    let points = read_points(&a.train)?;
    if points.len() < 3 {
        bail!(
            "{}: need at least 3 training points, found {}",
            a.train.display(),
            points.len()
        );
    }
    let queries = read_queries(&a.at)?;
    if queries.is_empty() {
        bail!("{}: no query points", a.at.display());
    }
    let train = TrainingSet::new(&points).with_context(|| a.train.display().to_string())?;
    let out = predict_reporting(
        &train,
        None,
        &queries,
        a.method,
        &cfg,
        &StderrProgress::new(),
    )
    .with_context(|| format!("{}: {}", a.train.display(), a.method))?;
    let noise = if a.with_noise {
        out.noise_var.unwrap_or(0.0)
    } else {
        0.0
    };
    write_atomic(&a.out, |w| {
        writeln!(
            w,
            "# kerrain predict --method {}: {} training points, median spacing {}",
            a.method,
            train.len(),
            train.spacing()
        )?;
        if let Some(gp) = &out.gp {
            let h = gp.hyper;
            writeln!(
                w,
                "# hyperparameters: signal_var {} length_scales {} {} noise_var {}",
                h.signal_var, h.length_scales[0], h.length_scales[1], h.noise_var
            )?;
            writeln!(w, "# lml {}", gp.lml)?;
            match gp.taper_radius {
                Some(r) => writeln!(
                    w,
                    "# solver {:?}, taper radius {r}, nnz/row {:.1}",
                    cfg.solver.kind, gp.nnz_per_row
                )?,
                None => writeln!(w, "# solver {:?}, untapered", cfg.solver.kind)?,
            }
            if let Some(t) = &gp.trace {
                writeln!(
                    w,
                    "# adaptation: {} iterations, converged {}",
                    t.iterations.len(),
                    t.converged
                )?;
            }
        }
        let kind = if out.var.is_none() {
            "none (baseline: nan)"
        } else if a.with_noise {
            "of a new measurement"
        } else {
            "of the terrain height"
        };
        writeln!(w, "# columns: x y mean variance; variance {kind}")?;
        for (i, q) in queries.iter().enumerate() {
            let v = out.var.as_ref().map_or(f64::NAN, |v| v[i] + noise);
            writeln!(w, "{} {} {} {}", q[0], q[1], out.mean[i], v)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Plain progress lines on stderr with the elapsed time (also readable in CI logs).
pub struct StderrProgress(std::time::Instant);

impl StderrProgress {
    pub fn new() -> Self {
        Self(std::time::Instant::now())
    }
}

impl Progress for StderrProgress {
    fn message(&self, msg: &str) {
        eprintln!("kerrain: [{:7.1} s] {msg}", self.0.elapsed().as_secs_f64());
    }
}
