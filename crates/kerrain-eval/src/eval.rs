//! `kerrain eval`: every method on a train/test split, with the error measures users
//! compare (MSE overall and by kind of held-out point, MAE, max error), calibration
//! (1- and 2-sigma coverage of the measured heights, mean negative log predictive
//! density — both with measurement noise), and wall time.

use std::time::Instant;

use kerrain_model::{predict, GlobalFit, Method, ModelConfig, ModelError, Silent, TrainingSet};
use serde::Serialize;

use crate::metrics::{coverage, mse};

/// Which test points are occluded (gap filling) and which random (interpolation).
#[derive(Clone, Debug, Default)]
pub struct TestLabels {
    pub occluded: Vec<usize>,
    pub random: Vec<usize>,
}

impl TestLabels {
    /// Labels test points by exact match of their `x y z` with the points of the two
    /// subset files, as the shared splits ship them.
    pub fn from_subsets(test: &[[f64; 3]], occluded: &[[f64; 3]], random: &[[f64; 3]]) -> Self {
        use std::collections::HashSet;
        let key = |p: &[f64; 3]| (p[0].to_bits(), p[1].to_bits(), p[2].to_bits());
        let occ: HashSet<_> = occluded.iter().map(key).collect();
        let rnd: HashSet<_> = random.iter().map(key).collect();
        let mut labels = Self::default();
        for (i, p) in test.iter().enumerate() {
            if occ.contains(&key(p)) {
                labels.occluded.push(i);
            } else if rnd.contains(&key(p)) {
                labels.random.push(i);
            }
        }
        labels
    }
}

/// One method's scores.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    pub method: String,
    pub n_test: usize,
    pub mse: f64,
    pub mse_occluded: Option<f64>,
    pub mse_random: Option<f64>,
    pub mae: f64,
    pub max_error: f64,
    /// Fraction of test heights within 1 / 2 predictive std (noise included).
    pub cover1: Option<f64>,
    pub cover2: Option<f64>,
    /// Mean negative log predictive density of the test heights (noise included).
    pub nlpd: Option<f64>,
    pub seconds: f64,
}

/// Evaluates `methods` on the split. The stationary fit is learned once and shared.
pub fn evaluate(
    train: &[[f64; 3]],
    test: &[[f64; 3]],
    labels: &TestLabels,
    methods: &[Method],
    cfg: &ModelConfig,
) -> Result<Vec<EvalRow>, ModelError> {
    let set = TrainingSet::new(train)?;
    let queries: Vec<[f64; 2]> = test.iter().map(|p| [p[0], p[1]]).collect();
    let truth: Vec<f64> = test.iter().map(|p| p[2]).collect();
    let t = Instant::now();
    let fit = if methods.iter().any(|m| m.is_gp()) {
        Some(GlobalFit::stationary_only(&set, cfg, &Silent)?)
    } else {
        None
    };
    let learn_seconds = t.elapsed().as_secs_f64();
    let subset = |v: &[usize]| (!v.is_empty()).then(|| v.to_vec());
    let (occ, rnd) = (subset(&labels.occluded), subset(&labels.random));
    methods
        .iter()
        .map(|&m| {
            let t = Instant::now();
            let out = predict(&set, fit.as_ref(), &queries, m, cfg)?;
            let seconds = t.elapsed().as_secs_f64() + if m.is_gp() { learn_seconds } else { 0.0 };
            let err: Vec<f64> = out.mean.iter().zip(&truth).map(|(p, t)| p - t).collect();
            let noisy: Option<Vec<f64>> = out
                .var
                .as_ref()
                .map(|v| v.iter().map(|v| v + out.noise_var.unwrap_or(0.0)).collect());
            let nlpd = noisy.as_ref().map(|v| {
                err.iter()
                    .zip(v)
                    .map(|(e, v)| 0.5 * (2.0 * std::f64::consts::PI * v).ln() + e * e / (2.0 * v))
                    .sum::<f64>()
                    / err.len() as f64
            });
            Ok(EvalRow {
                method: m.name().to_string(),
                n_test: test.len(),
                mse: mse(&out.mean, &truth, None).unwrap_or(f64::NAN),
                mse_occluded: occ.as_deref().and_then(|i| mse(&out.mean, &truth, Some(i))),
                mse_random: rnd.as_deref().and_then(|i| mse(&out.mean, &truth, Some(i))),
                mae: err.iter().map(|e| e.abs()).sum::<f64>() / err.len().max(1) as f64,
                max_error: err.iter().fold(0.0f64, |m, e| m.max(e.abs())),
                cover1: noisy
                    .as_ref()
                    .and_then(|v| coverage(&out.mean, v, &truth, 1.0, None)),
                cover2: noisy
                    .as_ref()
                    .and_then(|v| coverage(&out.mean, v, &truth, 2.0, None)),
                nlpd,
                seconds,
            })
        })
        .collect()
}

/// A markdown table of the rows.
pub fn markdown(rows: &[EvalRow], title: &str) -> String {
    let o = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |v| format!("{v:.p$}"));
    let mut s = format!(
        "{title}\n\n| method | MSE | MSE occluded | MSE random | MAE | max err | cover 1σ | cover 2σ | NLPD | time (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n"
    );
    let best = rows.iter().map(|r| r.mse).fold(f64::INFINITY, f64::min);
    for r in rows {
        let mse = if r.mse == best {
            format!("**{:.5}**", r.mse)
        } else {
            format!("{:.5}", r.mse)
        };
        s += &format!(
            "| {} | {} | {} | {} | {:.4} | {:.3} | {} | {} | {} | {:.2} |\n",
            r.method,
            mse,
            o(r.mse_occluded, 5),
            o(r.mse_random, 5),
            r.mae,
            r.max_error,
            o(r.cover1, 3),
            o(r.cover2, 3),
            o(r.nlpd, 3),
            r.seconds
        );
    }
    s
}
