//! The sparse-solver benchmark: stage timings, sparse and dense side by side, on
//! lidar-like points (`kerrain_synth::surface`). Returns figures; printing is the
//! caller's business. Hyperparameters are fixed (no learning) so both solvers face the
//! same tapered problem: `l = 3 s`, `sigma_max = 5 s`, `R = taper_factor * sigma_max`.

use std::time::{Duration, Instant};

use faer::{Mat, Par};
use kerrain_geom::{median_spacing, GridIndex, Xy};
use kerrain_gp::adapt::{adapt_kernels, AdaptationParams, AdaptationRule, LearningRate};
use kerrain_gp::posterior::{CompactPredictor, TrainCovariance};
use kerrain_gp::{
    Covariance, DenseFactor, Factorization, GpError, KernelField, NonStationaryCov, Posterior,
    SeHyper, SolverKind, SparseFactor, Tapered,
};

/// Options of [`run`].
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub sizes: Vec<usize>,
    /// Points per m².
    pub density: f64,
    /// Largest size the dense solver runs at.
    pub dense_max: usize,
    /// Raster cells the dense variance is timed on (it is then reported per cell).
    pub dense_cells: usize,
    pub taper_factor: f64,
    /// Raster cell (m).
    pub cell: f64,
    /// Local-variance block side in units of R.
    pub block: f64,
    /// Local-variance reach beyond the block, in units of R.
    pub margin: f64,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            sizes: vec![2000, 4000, 16000],
            density: 2.0,
            dense_max: 4000,
            dense_cells: 2000,
            taper_factor: 3.0,
            cell: 0.1,
            block: 0.25,
            margin: 0.5,
        }
    }
}

/// One solver at one size.
#[derive(Clone, Debug)]
pub struct BenchResult {
    pub n: usize,
    pub solver: &'static str,
    pub nnz_per_row: f64,
    pub assembly: Duration,
    /// Zero for dense.
    pub symbolic: Duration,
    pub numeric: Duration,
    /// diag(K⁻¹): selected inversion (sparse), full inverse (dense).
    pub inverse_diag: Duration,
    /// One iteration of Algorithm 1 (Bounded Linear), including both factorisations.
    pub adaptation_iteration: Duration,
    pub raster_cells: usize,
    /// Mean and variance per raster cell.
    pub per_cell: Duration,
    /// `adaptation_iteration + raster_cells * per_cell`.
    pub end_to_end: Duration,
    /// Largest relative excess of the local variance over the exact one on the sampled
    /// cells (sparse rows only; from the dense run when it exists).
    pub max_variance_excess: Option<f64>,
}

fn raster(points: &[Xy], cell: f64) -> Vec<Xy> {
    let (lo, hi) = kerrain_geom::bounds(points);
    let nx = ((hi[0] - lo[0]) / cell).ceil() as usize;
    let ny = ((hi[1] - lo[1]) / cell).ceil() as usize;
    (0..nx * ny)
        .map(|i| {
            [
                lo[0] + ((i % nx) as f64 + 0.5) * cell,
                lo[1] + ((i / nx) as f64 + 0.5) * cell,
            ]
        })
        .collect()
}

/// Runs every size; dense only up to `dense_max`.
pub fn run(opts: &BenchOptions, progress: &dyn Fn(&str)) -> Result<Vec<BenchResult>, GpError> {
    let mut out = Vec::new();
    for &n in &opts.sizes {
        let pts = kerrain_synth::surface::jittered(n, opts.density, 0.03, n as u64);
        let xy: Vec<Xy> = pts.iter().map(|p| [p[0], p[1]]).collect();
        let mean = pts.iter().map(|p| p[2]).sum::<f64>() / n as f64;
        let y: Vec<f64> = pts.iter().map(|p| p[2] - mean).collect();
        let s = median_spacing(&xy).expect("distinct points");
        let hyper = SeHyper {
            signal_var: 0.1,
            length_scales: [3.0 * s, 3.0 * s],
            noise_var: 0.03f64.powi(2),
        };
        let sigma_max = 5.0 * s;
        let radius = opts.taper_factor * sigma_max;
        let index = GridIndex::new(&xy, s);
        let params = AdaptationParams {
            rule: AdaptationRule::BoundedLinear,
            sigma_min: 0.001 * s,
            sigma_max,
            max_iterations: 1,
            tolerance: 0.0,
            gradient_radius: 2.5 * s,
            learning_rate: LearningRate::default(),
            min_std: 0.001 * s,
            max_std: 1e3 * s,
            bounded_start: false,
            loo_first_step: true,
        };
        let cells = raster(&xy, opts.cell);
        let field = KernelField::uniform(n, hyper.sigma());
        let ns = NonStationaryCov::new(&xy, &field, hyper.signal_var, hyper.noise_var);
        let cov = Tapered::new(&ns, &xy, radius);
        let sq = hyper.sigma();
        let qq = sq.det().sqrt().sqrt();
        let cross = |q: &Xy, j: usize| {
            let t = cov.taper_at(*q, j);
            if t == 0.0 {
                0.0
            } else {
                t * ns.cross(*q, &sq, qq, j)
            }
        };

        // One Bounded Linear iteration, both factorisations included.
        let time_adaptation = |solver: SolverKind| -> Result<Duration, GpError> {
            let t = Instant::now();
            adapt_kernels(
                &index,
                &y,
                &hyper,
                &params,
                solver,
                Some(radius),
                Par::Seq,
                &|_| {},
            )?;
            Ok(t.elapsed())
        };
        progress(&format!("n = {n}: sparse"));
        let sparse = SparseFactor::new(&cov, Par::Seq)?;
        let t = Instant::now();
        sparse.prepare_inverse();
        let inverse_diag = t.elapsed();
        let adaptation_iteration = time_adaptation(SolverKind::Sparse)?;
        let ft = sparse.timings();
        let nnz_per_row = sparse.nnz_lower() as f64 / n as f64;
        let posterior = Posterior::new(Box::new(sparse), &y);
        let t = Instant::now();
        let local = CompactPredictor {
            index: &index,
            radius,
            margin: opts.margin,
            block: opts.block,
        }
        .predict(
            posterior.alpha(),
            &cells,
            |q, j| cross(&cells[q], j),
            TrainCovariance::Kernel(&|i, j| cov.k(i, j), hyper.noise_var),
            |_| hyper.signal_var,
        );
        let per_cell = t.elapsed() / cells.len().max(1) as u32;
        let mut row = BenchResult {
            n,
            solver: "sparse",
            nnz_per_row,
            assembly: ft.assembly,
            symbolic: ft.symbolic,
            numeric: ft.numeric,
            inverse_diag,
            adaptation_iteration,
            raster_cells: cells.len(),
            per_cell,
            end_to_end: adaptation_iteration + per_cell * cells.len() as u32,
            max_variance_excess: None,
        };

        if n <= opts.dense_max {
            progress(&format!("n = {n}: dense"));
            let t = Instant::now();
            let mut a = Mat::<f64>::zeros(n, n);
            for j in 0..n {
                for i in j..n {
                    a[(i, j)] = cov.k(i, j);
                }
                a[(j, j)] += hyper.noise_var;
            }
            let assembly = t.elapsed();
            let t = Instant::now();
            let dense = DenseFactor::from_lower(a, Par::Seq)?;
            let numeric = t.elapsed();
            let t = Instant::now();
            let _ = dense.inverse_diag();
            let inverse_diag = t.elapsed();
            let adaptation_iteration = time_adaptation(SolverKind::Dense)?;
            let dposterior = Posterior::new(Box::new(dense), &y);
            let step = (cells.len() / opts.dense_cells.max(1)).max(1);
            let sample: Vec<usize> = (0..cells.len()).step_by(step).collect();
            let t = Instant::now();
            let exact = dposterior.predict(
                sample.len(),
                |q, o| {
                    for (j, v) in o.iter_mut().enumerate() {
                        *v = cross(&cells[sample[q]], j);
                    }
                },
                |_| hyper.signal_var,
            );
            let dense_per_cell = t.elapsed() / sample.len().max(1) as u32;
            row.max_variance_excess = Some(
                sample
                    .iter()
                    .zip(&exact.var)
                    .map(|(&c, &e)| (local.var[c] - e) / e.max(1e-300))
                    .fold(f64::NEG_INFINITY, f64::max),
            );
            out.push(row);
            out.push(BenchResult {
                n,
                solver: "dense",
                nnz_per_row: (n + 1) as f64 / 2.0,
                assembly,
                symbolic: Duration::ZERO,
                numeric,
                inverse_diag,
                adaptation_iteration,
                raster_cells: cells.len(),
                per_cell: dense_per_cell,
                end_to_end: adaptation_iteration + dense_per_cell * cells.len() as u32,
                max_variance_excess: None,
            });
        } else {
            out.push(row);
        }
    }
    Ok(out)
}

/// A markdown table of the results, with the sparse/dense end-to-end ratio.
pub fn markdown(rows: &[BenchResult], opts: &BenchOptions, command: &str) -> String {
    let ms = |d: Duration| format!("{:.1}", d.as_secs_f64() * 1e3);
    let mut s = format!(
        "# Sparse solver benchmark\n\nMade by `{command}` on this machine (2 cores, ~1 core of throughput; \
         timings are single-threaded, `Par::Seq`). Points: `kerrain_synth::surface::jittered`, {} pts/m²; \
         l = 3 s, sigma_max = 5 s, taper R = {} sigma_max; raster cell {} m over the points' extent; local variances in blocks of \
         {} R conditioned on points within {} R of the block. \
         End-to-end = one Bounded Linear adaptation iteration + mean and variance at every raster cell \
         (dense variance timed on a sample of {} cells and scaled). Times in ms.\n\n\
         | n | solver | nnz/row | assembly | symbolic | numeric | diag(K⁻¹) | 1 adaptation iter | raster cells | us/cell | end-to-end | local var excess |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        opts.density, opts.taper_factor, opts.cell, opts.block, opts.margin, opts.dense_cells
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {:.0} | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |\n",
            r.n,
            r.solver,
            r.nnz_per_row,
            ms(r.assembly),
            ms(r.symbolic),
            ms(r.numeric),
            ms(r.inverse_diag),
            ms(r.adaptation_iteration),
            r.raster_cells,
            r.per_cell.as_secs_f64() * 1e6,
            ms(r.end_to_end),
            r.max_variance_excess
                .map_or("—".into(), |e| format!("{:.2e}", e)),
        );
    }
    s += "\n| n | dense / sparse end-to-end |\n|---|---|\n";
    for r in rows.iter().filter(|r| r.solver == "dense") {
        if let Some(sp) = rows.iter().find(|x| x.n == r.n && x.solver == "sparse") {
            s += &format!(
                "| {} | {:.1}x |\n",
                r.n,
                r.end_to_end.as_secs_f64() / sp.end_to_end.as_secs_f64()
            );
        }
    }
    s
}
