//! The paper's Fig. 3 experiment: the artificial terrain with white noise of std
//! `sigma` and a fraction of cells removed; every method predicts all 441 cells; MSE
//! against the noise-free truth at all cells and at the removed cells, and 1- and
//! 2-sigma coverage of the truth by the latent predictive distribution.
//!
//! Each GP method goes through [`kerrain_model::predict`], the function behind
//! `kerrain predict`; the stationary fit is learned once per data set and shared by the
//! GP methods (learning is deterministic, so this is what each would learn alone).

use kerrain_model::{predict, GlobalFit, Method, ModelConfig, ModelError, Silent, TrainingSet};
use kerrain_synth::paper;
use rayon::prelude::*;

use crate::metrics::{coverage, mse};

/// The experiment's grid of settings.
#[derive(Clone, Debug)]
pub struct Fig3Options {
    pub noises: Vec<f64>,
    pub removed: Vec<f64>,
    pub seeds: u64,
    pub methods: Vec<Method>,
    pub config: ModelConfig,
}

impl Default for Fig3Options {
    fn default() -> Self {
        Self {
            noises: vec![0.05, 0.1, 0.2, 0.3, 0.4, 0.5],
            removed: vec![0.0, 0.15, 0.30],
            seeds: 10,
            methods: Method::ALL.to_vec(),
            config: ModelConfig::default(),
        }
    }
}

/// The data set seed of a setting: distinct for every (noise, removal, seed) triple.
pub fn dataset_seed(noise_index: usize, removed_index: usize, seed: u64) -> u64 {
    1_000_000 * noise_index as u64 + 1_000 * removed_index as u64 + seed
}

/// One method on one data set.
#[derive(Clone, Debug, PartialEq)]
pub struct Fig3Row {
    pub noise: f64,
    pub removed: f64,
    pub seed: u64,
    pub method: Method,
    pub mse_all: f64,
    pub mse_removed: Option<f64>,
    pub cover1: Option<f64>,
    pub cover2: Option<f64>,
}

/// Runs one data set through every method.
pub fn run_dataset(
    noise: f64,
    removed: f64,
    seed: u64,
    methods: &[Method],
    config: &ModelConfig,
) -> Result<Vec<Fig3Row>, ModelError> {
    let sample = paper::sample(noise, removed, seed);
    let grid = paper::grid();
    let truth: Vec<f64> = grid.iter().map(|p| p[2]).collect();
    let queries: Vec<[f64; 2]> = grid.iter().map(|p| [p[0], p[1]]).collect();
    let train = TrainingSet::new(&sample.train)?;
    let fit = if methods.iter().any(|m| m.is_gp()) {
        Some(GlobalFit::stationary_only(&train, config, &Silent)?)
    } else {
        None
    };
    methods
        .iter()
        .map(|&method| {
            let out = predict(&train, fit.as_ref(), &queries, method, config)?;
            let var = out.var.as_deref();
            Ok(Fig3Row {
                noise,
                removed,
                seed,
                method,
                mse_all: mse(&out.mean, &truth, None).expect("441 cells"),
                mse_removed: mse(&out.mean, &truth, Some(&sample.removed)),
                cover1: var.and_then(|v| coverage(&out.mean, v, &truth, 1.0, None)),
                cover2: var.and_then(|v| coverage(&out.mean, v, &truth, 2.0, None)),
            })
        })
        .collect()
}

/// Runs every setting, in parallel over data sets; rows come back in a fixed order
/// (noise, removal, seed, method) whatever the thread count. `progress` is called
/// after each data set with the number done.
pub fn run(
    opts: &Fig3Options,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<Fig3Row>, ModelError> {
    let mut jobs = Vec::new();
    for (ni, &noise) in opts.noises.iter().enumerate() {
        for (ri, &removed) in opts.removed.iter().enumerate() {
            for s in 0..opts.seeds {
                jobs.push((noise, removed, dataset_seed(ni, ri, s)));
            }
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    let results: Vec<Result<Vec<Fig3Row>, ModelError>> = jobs
        .par_iter()
        .map(|&(noise, removed, seed)| {
            let r = run_dataset(noise, removed, seed, &opts.methods, &opts.config);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                total,
            );
            r
        })
        .collect();
    let mut rows = Vec::new();
    for r in results {
        rows.extend(r?);
    }
    Ok(rows)
}

/// Means over seeds of one (noise, removal, method).
#[derive(Clone, Debug, PartialEq)]
pub struct Fig3Summary {
    pub noise: f64,
    pub removed: f64,
    pub method: Method,
    pub runs: usize,
    pub mse_all: f64,
    pub mse_removed: Option<f64>,
    pub cover1: Option<f64>,
    pub cover2: Option<f64>,
}

fn mean_of(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Option<Vec<f64>> = v.collect();
    v.filter(|v| !v.is_empty())
        .map(|v| v.iter().sum::<f64>() / v.len() as f64)
}

pub fn summarize(rows: &[Fig3Row]) -> Vec<Fig3Summary> {
    let mut keys: Vec<(f64, f64, Method)> = Vec::new();
    for r in rows {
        if !keys.contains(&(r.noise, r.removed, r.method)) {
            keys.push((r.noise, r.removed, r.method));
        }
    }
    keys.into_iter()
        .map(|(noise, removed, method)| {
            let group: Vec<&Fig3Row> = rows
                .iter()
                .filter(|r| r.noise == noise && r.removed == removed && r.method == method)
                .collect();
            Fig3Summary {
                noise,
                removed,
                method,
                runs: group.len(),
                mse_all: mean_of(group.iter().map(|r| Some(r.mse_all))).unwrap_or(f64::NAN),
                mse_removed: mean_of(group.iter().map(|r| r.mse_removed)),
                cover1: mean_of(group.iter().map(|r| r.cover1)),
                cover2: mean_of(group.iter().map(|r| r.cover2)),
            }
        })
        .collect()
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.6}"))
}

/// Every row, one line each.
pub fn csv(rows: &[Fig3Row]) -> String {
    let mut s = String::from("noise,removed,seed,method,mse_all,mse_removed,cover1,cover2\n");
    for r in rows {
        s += &format!(
            "{},{},{},{},{:.6},{},{},{}\n",
            r.noise,
            r.removed,
            r.seed,
            r.method,
            r.mse_all,
            opt(r.mse_removed),
            opt(r.cover1),
            opt(r.cover2)
        );
    }
    s
}

/// Tables of the summaries: MSE at all cells and at removed cells, coverage, and the
/// gain of each adaptive rule over the stationary GP.
pub fn markdown(summary: &[Fig3Summary], command: &str) -> String {
    let mut methods: Vec<Method> = Vec::new();
    let mut removals: Vec<f64> = Vec::new();
    let mut noises: Vec<f64> = Vec::new();
    for s in summary {
        if !methods.contains(&s.method) {
            methods.push(s.method);
        }
        if !removals.contains(&s.removed) {
            removals.push(s.removed);
        }
        if !noises.contains(&s.noise) {
            noises.push(s.noise);
        }
    }
    let get = |n: f64, r: f64, m: Method| {
        summary
            .iter()
            .find(|s| s.noise == n && s.removed == r && s.method == m)
    };
    let runs = summary.first().map_or(0, |s| s.runs);
    let mut out = format!(
        "# The paper's Fig. 3 experiment on the artificial terrain\n\n\
         Made by `{command}`.\n\n\
         441-cell terrain of `kerrain-synth` (`crates/kerrain-synth/src/paper.rs`), white noise of std sigma, \
         cells removed at random, {runs} seeds per setting; every method predicts all 441 cells. \
         MSE is against the noise-free truth; coverage is the fraction of all cells whose truth lies within \
         1 or 2 latent predictive standard deviations (baselines have no variance). \
         Best MSE per row in **bold**. Per-run figures: `paper-fig3.csv`.\n"
    );
    let table = |out: &mut String,
                 title: &str,
                 value: &dyn Fn(&Fig3Summary) -> Option<f64>,
                 ms: &[Method],
                 rs: &[f64],
                 bold: bool| {
        for &r in rs {
            *out += &format!("\n### {title}, {:.0} % removed\n\n| sigma |", r * 100.0);
            for m in ms {
                *out += &format!(" {m} |");
            }
            *out += "\n|---|";
            for _ in ms {
                *out += "---|";
            }
            *out += "\n";
            for &n in &noises {
                let vals: Vec<Option<f64>> =
                    ms.iter().map(|&m| get(n, r, m).and_then(value)).collect();
                let best = vals.iter().flatten().cloned().fold(f64::INFINITY, f64::min);
                if vals.iter().all(|v| v.is_none()) {
                    continue;
                }
                *out += &format!("| {n} |");
                for v in vals {
                    match v {
                        Some(v) if bold && v == best => *out += &format!(" **{v:.4}** |"),
                        Some(v) => *out += &format!(" {v:.4} |"),
                        None => *out += " — |",
                    }
                }
                *out += "\n";
            }
        }
    };
    out += "\n## MSE at all cells\n";
    table(
        &mut out,
        "MSE, all cells",
        &|s| Some(s.mse_all),
        &methods,
        &removals,
        true,
    );
    let with_removed: Vec<f64> = removals.iter().cloned().filter(|&r| r > 0.0).collect();
    if !with_removed.is_empty() {
        out += "\n## MSE at removed cells\n";
        table(
            &mut out,
            "MSE, removed cells",
            &|s| s.mse_removed,
            &methods,
            &with_removed,
            true,
        );
    }
    let gp: Vec<Method> = methods.iter().cloned().filter(|m| m.is_gp()).collect();
    out += "\n## Coverage of the truth (ideal: 0.683 at 1 sigma, 0.954 at 2 sigma)\n";
    table(
        &mut out,
        "1-sigma coverage",
        &|s| s.cover1,
        &gp,
        &removals,
        false,
    );
    table(
        &mut out,
        "2-sigma coverage",
        &|s| s.cover2,
        &gp,
        &removals,
        false,
    );
    let adaptive: Vec<Method> = gp
        .iter()
        .cloned()
        .filter(|m| m.adaptation_rule().is_some())
        .collect();
    if methods.contains(&Method::Standard) && !adaptive.is_empty() {
        out += "\n## Gain over the stationary GP (1 - MSE / MSE_standard, all cells; positive = better)\n";
        for &r in &removals {
            out += &format!("\n### {:.0} % removed\n\n| sigma |", r * 100.0);
            for m in &adaptive {
                out += &format!(" {m} |");
            }
            out += "\n|---|";
            for _ in &adaptive {
                out += "---|";
            }
            out += "\n";
            for &n in &noises {
                let Some(std) = get(n, r, Method::Standard) else {
                    continue;
                };
                out += &format!("| {n} |");
                for &m in &adaptive {
                    match get(n, r, m) {
                        Some(s) => {
                            out += &format!(" {:+.1} % |", 100.0 * (1.0 - s.mse_all / std.mse_all))
                        }
                        None => out += " — |",
                    }
                }
                out += "\n";
            }
        }
    }
    out
}
