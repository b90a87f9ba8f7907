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
        // Per-training-point outputs follow the training set's own order.
        let points: Vec<[f64; 3]> = (0..train.len()).map(|i| train.point(i)).collect();
        for (i, p) in points.iter().enumerate() {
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
            // Onto the grid's cells (removed cells stay NaN).
            let mut cells = vec![f64::NAN; side * side];
            for (p, eta) in points.iter().zip(etas) {
                cells[p[1] as usize * side + p[0] as usize] = *eta;
            }
            fig.blit(
                &grid_panel(&cells, side, side, PX, 0.0, 1.0),
                4 * GAP + 3 * panel,
                y0,
            );
        }
    }
    Ok(fig.to_png())
}

/// The default model's parts over the bounding box of `points`, one panel each, left to
/// right: the mean with the training points as dots, the coarse trend, the detail
/// (mean - coarse, ±its 99th percentile), the blend weight of the coarse trend (0-0.5) and
/// the predictive standard deviation (0 to its 99th percentile). `cols` cells across.
pub fn adaptive_parts(
    points: &[[f64; 3]],
    cfg: &ModelConfig,
    cols: usize,
) -> Result<Vec<u8>, ModelError> {
    let train = TrainingSet::new(points)?;
    let (lo, hi) = kerrain_geom::bounds(points);
    let cell = (hi[0] - lo[0]).max(hi[1] - lo[1]) / cols as f64;
    let (nx, ny) = (
        (((hi[0] - lo[0]) / cell).ceil() as usize).max(1),
        (((hi[1] - lo[1]) / cell).ceil() as usize).max(1),
    );
    // Row 0 = smallest y, as grid_panel draws it.
    let queries: Vec<[f64; 2]> = (0..ny)
        .flat_map(|r| (0..nx).map(move |c| (r, c)))
        .map(|(r, c)| {
            [
                lo[0] + (c as f64 + 0.5) * cell,
                lo[1] + (r as f64 + 0.5) * cell,
            ]
        })
        .collect();
    let out = predict(&train, None, &queries, Method::TwoScale, cfg)?;
    let parts = out
        .parts
        .as_ref()
        .expect("the default model reports its parts");
    let quantile = |v: &[f64], q: f64| {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        s.get(((s.len().max(1) - 1) as f64 * q) as usize)
            .copied()
            .unwrap_or(1.0)
    };
    let (zlo, zhi) = (quantile(&out.mean, 0.01), quantile(&out.mean, 0.99));
    let detail: Vec<f64> = out
        .mean
        .iter()
        .zip(&parts.coarse)
        .map(|(m, c)| m - c)
        .collect();
    let abs: Vec<f64> = detail.iter().map(|d| d.abs()).collect();
    let dmax = quantile(&abs, 0.99).max(1e-9);
    let sd: Vec<f64> = out.var.iter().flatten().map(|v| v.sqrt()).collect();
    let smax = quantile(&sd, 0.99).max(1e-9);
    let px = (480 / nx.max(ny)).max(1);
    let mut mean_panel = grid_panel(&out.mean, nx, ny, px, zlo, zhi);
    for p in points {
        let x = ((p[0] - lo[0]) / cell * px as f64) as i64;
        let y = ((ny as f64 - (p[1] - lo[1]) / cell) * px as f64) as i64;
        mean_panel.set(x, y, [255, 255, 255]);
    }
    let panels = [
        mean_panel,
        grid_panel(&parts.coarse, nx, ny, px, zlo, zhi),
        grid_panel(&detail, nx, ny, px, -dmax, dmax),
        grid_panel(&parts.weight, nx, ny, px, 0.0, 0.5),
        grid_panel(&sd, nx, ny, px, 0.0, smax),
    ];
    let (w, h) = (nx * px, ny * px);
    let mut fig = Canvas::new(panels.len() * (w + GAP) + GAP, h + 2 * GAP, [255, 255, 255]);
    for (k, p) in panels.iter().enumerate() {
        fig.blit(p, GAP + k * (w + GAP), GAP);
    }
    Ok(fig.to_png())
}
