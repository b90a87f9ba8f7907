//! The paper's artificial-terrain experiment, through the same code as `kerrain predict`.

use kerrain_eval::paper_fig3::{dataset_seed, run_dataset};
use kerrain_model::{Method, ModelConfig};

use crate::util::{kerrain, read_prediction, s, Dir};

fn paper_config() -> ModelConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/paper-synthetic.toml"
    ))
    .unwrap();
    toml::from_str(&text).unwrap()
}

/// Bounded Linear's and the default model's all-cell MSE are at least 15 % below the
/// stationary GP's for every noise sigma <= 0.4 with nothing removed (mean of 10 seeds),
/// as in the paper's Fig. 3a.
#[test]
fn bounded_linear_and_adaptive_beat_the_stationary_gp_by_15_percent() {
    use rayon::prelude::*;
    let cfg = paper_config();
    let noises = [0.05, 0.1, 0.2, 0.3, 0.4];
    let jobs: Vec<(usize, u64)> = (0..noises.len())
        .flat_map(|n| (0..10).map(move |s| (n, s)))
        .collect();
    let rows: Vec<_> = jobs
        .par_iter()
        .map(|&(ni, seed)| {
            run_dataset(
                noises[ni],
                0.0,
                dataset_seed(ni, 0, seed),
                &[Method::Standard, Method::BoundedLinear, Method::TwoScale],
                &cfg,
            )
            .unwrap()
        })
        .collect();
    for (ni, noise) in noises.iter().enumerate() {
        let mean = |m: usize| {
            rows[ni * 10..ni * 10 + 10]
                .iter()
                .map(|r| r[m].mse_all)
                .sum::<f64>()
                / 10.0
        };
        for (m, name) in [(1, "bounded-linear"), (2, "adaptive")] {
            let (standard, model) = (mean(0), mean(m));
            let gain = 1.0 - model / standard;
            assert!(
                gain >= 0.15,
                "sigma {noise}: standard {standard:.4}, {name} {model:.4}, gain {:.1} %",
                gain * 100.0
            );
        }
    }
}

/// The experiment's numbers are the ones `kerrain predict` gives on the same data.
#[test]
fn experiment_rows_equal_kerrain_predict() {
    let d = Dir::new("paper-cli");
    let (noise, removed, seed) = (0.3, 0.15, dataset_seed(3, 1, 2));
    let synth = kerrain(&[
        "synth",
        "paper",
        "--noise",
        "0.3",
        "--removed",
        "0.15",
        "--seed",
        &seed.to_string(),
        "--out",
        s(&d.0),
    ]);
    assert!(synth.status.success());
    let methods = [Method::Standard, Method::BoundedLinear, Method::Tin];
    let rows = run_dataset(noise, removed, seed, &methods, &paper_config()).unwrap();
    let truth: Vec<f64> = kerrain_synth::paper::grid().iter().map(|p| p[2]).collect();
    for (m, row) in methods.iter().zip(&rows) {
        let out = d.path(&format!("{m}.txt"));
        let run = kerrain(&[
            "predict",
            "--train",
            s(&d.path("train.xyz")),
            "--at",
            s(&d.path("grid.xyz")),
            "--out",
            s(&out),
            "--method",
            m.name(),
            "--config",
            "configs/paper-synthetic.toml",
        ]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let pred = read_prediction(&out);
        let mse = pred
            .iter()
            .zip(&truth)
            .map(|(p, t)| (p[2] - t).powi(2))
            .sum::<f64>()
            / truth.len() as f64;
        assert!(
            (mse - row.mse_all).abs() <= 1e-12 * mse,
            "{m}: predict {mse} vs experiment {}",
            row.mse_all
        );
    }
}
