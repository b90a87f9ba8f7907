//! Pictures of a model at work, like the paper's Fig. 4: for the stationary GP and
//! Bounded Linear on the artificial terrain, one row each of (1) the noisy data with the
//! kernels of every second point in x and y as ellipses (drawn at 0.3 standard
//! deviations so neighbours stay apart),
//! (2) the predicted mean, (3) the absolute error against the truth, (4) the learning
//! rates of the last adaptation iteration (blank for the stationary GP).
//! Colour scales: heights -0.5..3.5, error 0..1, learning rate 0..1 (dark blue → yellow).

use kerrain_model::{predict, Method, ModelConfig, ModelError, TrainingSet};
use kerrain_plot::{grid_panel, Canvas};
use kerrain_synth::paper;

const PX: usize = 12;
const GAP: usize = 6;

/// The figure as PNG bytes.
pub fn paper_kernels(noise: f64, seed: u64, cfg: &ModelConfig) -> Result<Vec<u8>, ModelError> {
    let side = paper::SIDE;
    let sample = paper::sample(noise, 0.0, seed);
    let grid = paper::grid();
    let queries: Vec<[f64; 2]> = grid.iter().map(|p| [p[0], p[1]]).collect();
    let train = TrainingSet::new(&sample.train)?;
    let data: Vec<f64> = sample.train.iter().map(|p| p[2]).collect();
    let panel = side * PX;
    let mut fig = Canvas::new(4 * panel + 5 * GAP, 2 * panel + 3 * GAP, [255, 255, 255]);
    for (row, method) in [Method::Standard, Method::BoundedLinear]
        .into_iter()
        .enumerate()
    {
        let out = predict(&train, None, &queries, method, cfg)?;
        let gp = out.gp.as_ref().expect("GP methods report diagnostics");
        let y0 = GAP + row * (panel + GAP);
        let mut kernels = grid_panel(&data, side, side, PX, -0.5, 3.5);
        for (i, p) in sample.train.iter().enumerate() {
            if p[0] as usize % 2 == 1 || p[1] as usize % 2 == 1 {
                continue;
            }
            let s = gp.field.as_ref().map_or(gp.hyper.sigma(), |f| f.sigmas[i]);
            let centre = [
                (p[0] + 0.5) * PX as f64,
                (side as f64 - p[1] - 0.5) * PX as f64,
            ];
            kernels.ellipse(centre, &s.scale((PX * PX) as f64), 0.3, [255, 255, 255]);
        }
        fig.blit(&kernels, GAP, y0);
        fig.blit(
            &grid_panel(&out.mean, side, side, PX, -0.5, 3.5),
            2 * GAP + panel,
            y0,
        );
        let err: Vec<f64> = out
            .mean
            .iter()
            .zip(&grid)
            .map(|(m, t)| (m - t[2]).abs())
            .collect();
        fig.blit(
            &grid_panel(&err, side, side, PX, 0.0, 1.0),
            3 * GAP + 2 * panel,
            y0,
        );
        if let Some(etas) = gp.trace.as_ref().and_then(|t| t.etas.last()) {
            fig.blit(
                &grid_panel(etas, side, side, PX, 0.0, 1.0),
                4 * GAP + 3 * panel,
                y0,
            );
        }
    }
    Ok(fig.to_png())
}
