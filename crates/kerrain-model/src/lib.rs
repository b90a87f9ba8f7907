//! One interface over every method kerrain offers: the paper's GP variants, the default
//! two-scale model (module `two_scale`) and the interpolation baselines. A caller (a tile, the `predict` command, an experiment)
//! hands over training points and query locations and gets means and, for the GP
//! methods, latent variances back.
//!
//! Scale-free defaults: lengths the user does not set derive from the training set's
//! median nearest-neighbour spacing `s` (see [`ModelConfig`]). Coordinates are shifted
//! to a local origin (the centre of the training bounding box) before any kernel is
//! evaluated, so UTM-sized offsets cost no precision.

mod config;
mod learning;
mod method;
mod saved;
mod survey;
mod training;
mod two_scale;

pub use config::{
    AdaptationConfig, ConfigError, LearningSample, ModelConfig, PredictionConfig, SolverChoice,
    SolverConfig, StationaryConfig, TwoScaleConfig, VarianceMode,
};
/// How much of the rayon pool learning may use (faer's type, re-exported).
pub use faer::Par;
pub use kerrain_gp::{AdaptationTrace, KernelField, SeHyper, StationaryFit};
pub use learning::learn_stationary;
pub(crate) use learning::patches;
pub use method::Method;
pub use saved::{fingerprint, Fingerprint, FitHead, SavedFit, SavedHead, MODEL_REVISION};
pub use survey::{EachRun, MapPoints};
pub use training::{canonical_order, TrainingSet};
pub use two_scale::{Detached, DetachedTable, KeepTable, ThinnedPoints, TrendNodes};

use std::sync::Arc;

use kerrain_geom::{GridIndex, Sym2, Xy};
use kerrain_gp::adapt::{adapt_kernels, AdaptationParams, FieldSolver};
use kerrain_gp::nonstationary::KernelAveraging;
use kerrain_gp::posterior::{CompactPredictor, TrainCovariance};
use kerrain_gp::{Covariance, GpError, NonStationaryCov, Prediction, SolverKind, Tapered};
use kerrain_interp::{Idw, Interpolator, Nearest, Tin};
use survey::Canonical;
use thiserror::Error;
use training::Frame;

/// Errors of the model layer.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error("need at least 3 training points, got {0}")]
    TooFewPoints(usize),
    #[error("all training points lie at one x, y location; no surface can be fitted")]
    Degenerate,
    #[error("training point {index} has a non-finite coordinate")]
    NonFinite { index: usize },
    #[error(transparent)]
    Gp(#[from] GpError),
    /// A [`GlobalFit`] used with another method or config than it was learned for.
    #[error("the model was learned for {0}")]
    ForeignFit(String),
    /// A saved [`GlobalFit`] that cannot be read.
    #[error("saved model: {0}")]
    Saved(String),
    /// Detached thinned points that cannot be read or do not belong to the fit.
    #[error("thinned points: {0}")]
    Thinned(String),
    /// A map's points ([`MapPoints`]) that cannot be read.
    #[error("map points: {0}")]
    Points(String),
    /// A detached trend table that cannot be read or does not belong to the fit.
    #[error("trend table: {0}")]
    Table(String),
}

/// Takes the default model's thinned points (absolute `x, y, z`, in the model's order) a
/// run at a time, stores them and, at the end, gives their hash
/// ([`GlobalFit::learn_detaching_thinned`]).
pub trait KeepThinned {
    /// The next run of points.
    fn push(&mut self, points: &[[f64; 3]]) -> Result<(), ModelError>;
    /// After the last run: the hash of all of them.
    fn finish(&mut self) -> Result<u64, ModelError>;
}

/// What a method learns once from the whole map, before the map is cut into tiles, so
/// that every tile predicts with the same model and tiles agree where they overlap: the
/// length unit (point spacing), the mean height, the stationary hyperparameters and, for
/// the default model, its coarse trend and gap blend. Tiles then only condition on their
/// own points ([`GlobalFit::part`], [`predict`]). Saved and loaded with its method and
/// config (`saved.rs`).
#[derive(serde::Serialize, serde::Deserialize)]
pub struct GlobalFit {
    frame: Frame,
    stationary: Option<StationaryFit>,
    two_scale: Option<two_scale::TwoScaleFit>,
    /// What it was learned for: [`predict`] refuses it for another method (but for a
    /// stationary-only fit, which other GP methods complete) or another config.
    #[serde(with = "config::method_name")]
    method: Method,
    config: ModelConfig,
}

/// [`learn_stationary`] on canonical `points`, telling `progress` on how many.
fn learn_stationary_reporting(
    points: &dyn Canonical,
    frame: &Frame,
    cfg: &ModelConfig,
    progress: &dyn Progress,
    par: Par,
) -> Result<StationaryFit, ModelError> {
    progress.message(&format!(
        "learning hyperparameters on {} of {} points",
        points.len().min(cfg.stationary.max_points),
        points.len()
    ));
    learning::learn_stationary_on(points, frame.spacing, frame.mean, cfg, par)
}

impl GlobalFit {
    /// Learns what `method` needs from `whole` (nothing but the frame for the baselines).
    /// With `par` = `Par::Rayon`, independent parts (stationary starts, coarse-trend
    /// windows, calibration windows) run on the rayon pool; the result is the same.
    pub fn learn(
        whole: &TrainingSet,
        method: Method,
        cfg: &ModelConfig,
        progress: &dyn Progress,
        par: Par,
    ) -> Result<Self, ModelError> {
        Ok(Self::learn_reusing(whole, method, cfg, progress, par)?.0)
    }

    /// [`GlobalFit::learn`], handing the default model's thinned points (what tiles reach
    /// for across gaps wider than their buffer) to `keep` as soon as they are made: `keep`
    /// stores them and returns their hash, and the fit records only their count and that
    /// hash, so that learning never holds them beside its own peak and the saved fit does
    /// not carry them. A fit read back predicts parts of the map only once
    /// [`GlobalFit::attach_thinned`] gives it a source of them. A map job keeps them in a
    /// file of their own that a tile reads by box.
    pub fn learn_detaching_thinned(
        whole: TrainingSet,
        method: Method,
        cfg: &ModelConfig,
        progress: &dyn Progress,
        par: Par,
        keep: &mut dyn KeepThinned,
    ) -> Result<Self, ModelError> {
        Self::learn_detaching_thinned_calibrating(
            whole,
            method,
            cfg,
            progress,
            par,
            keep,
            two_scale::CALIBRATION_POINTS,
        )
    }

    /// [`GlobalFit::learn_detaching_thinned`], the gap blend calibrated on all points up to
    /// `calibrate_up_to` of them.
    fn learn_detaching_thinned_calibrating(
        whole: TrainingSet,
        method: Method,
        cfg: &ModelConfig,
        progress: &dyn Progress,
        par: Par,
        keep: &mut dyn KeepThinned,
        calibrate_up_to: usize,
    ) -> Result<Self, ModelError> {
        let mut fit = Self::unlearned(&whole, method, cfg);
        if method != Method::TwoScale {
            fit.complete(&whole, method, cfg, progress, par, Some(keep))?;
            return Ok(fit);
        }
        let stationary = learn_stationary_reporting(&whole, &fit.frame, cfg, progress, par)?;
        let (two_scale, _) = two_scale::learn_from_points(
            &whole,
            &stationary,
            cfg,
            progress,
            par,
            Some(keep),
            calibrate_up_to,
        )?;
        fit.two_scale = Some(two_scale);
        fit.stationary = Some(stationary);
        Ok(fit)
    }

    /// Nothing learned yet but `whole`'s frame.
    fn unlearned(whole: &TrainingSet, method: Method, cfg: &ModelConfig) -> Self {
        Self {
            frame: whole.frame(),
            stationary: None,
            two_scale: None,
            method,
            config: cfg.clone(),
        }
    }

    /// Only the stationary hyperparameters (what every GP method but the default needs);
    /// [`predict`] learns the rest from its training set when a method needs more.
    pub fn stationary_only(
        whole: &TrainingSet,
        cfg: &ModelConfig,
        progress: &dyn Progress,
    ) -> Result<Self, ModelError> {
        Self::learn(whole, Method::Standard, cfg, progress, Par::Seq)
    }

    /// [`GlobalFit::learn`], also handing back the default model's fine GP when its
    /// calibration fitted one on all of `whole` (so predicting on `whole` can reuse it).
    fn learn_reusing<'t>(
        whole: &'t TrainingSet,
        method: Method,
        cfg: &'t ModelConfig,
        progress: &dyn Progress,
        par: Par,
    ) -> Result<(Self, Option<FittedGp<'t>>), ModelError> {
        let mut fit = Self::unlearned(whole, method, cfg);
        let fine = fit.complete(whole, method, cfg, progress, par, None)?;
        Ok((fit, fine))
    }

    /// Learns from `train` what `method` needs and `self` lacks; `keep`, if any, takes the
    /// default model's thinned points ([`GlobalFit::learn_detaching_thinned`]).
    fn complete<'t>(
        &mut self,
        train: &'t TrainingSet,
        method: Method,
        cfg: &'t ModelConfig,
        progress: &dyn Progress,
        par: Par,
        keep: Option<&mut dyn KeepThinned>,
    ) -> Result<Option<FittedGp<'t>>, ModelError> {
        if method.is_gp() && self.stationary.is_none() {
            self.stationary = Some(learn_stationary_reporting(
                train,
                &train.frame(),
                cfg,
                progress,
                par,
            )?);
        }
        if method != Method::TwoScale || self.two_scale.is_some() {
            return Ok(None);
        }
        let stationary = self.stationary.as_ref().expect("learned above");
        let (two_scale, fine) = two_scale::learn(train, stationary, cfg, progress, par, keep)?;
        self.two_scale = Some(two_scale);
        Ok(fine)
    }

    /// The points of one part of the map (absolute `x, y, z`) as a training set in the
    /// map's frame.
    pub fn part(&self, points: &[[f64; 3]]) -> Result<TrainingSet, ModelError> {
        TrainingSet::part_of(points, &self.frame)
    }

    /// For the default model, its coarse trend evaluated once over the absolute box
    /// `lo..hi` and kept as a table, in place of what it was evaluated from: the same trend
    /// inside the box, the trend's plane beyond it, and a smaller model wherever the
    /// table holds fewer nodes than the trend has knots. A map job tabulates the box of
    /// its data and raster before saving the model.
    pub fn tabulate_trend(&mut self, lo: Xy, hi: Xy, par: Par) {
        if let Some(t) = &mut self.two_scale {
            t.tabulate_trend(lo, hi, par);
        }
    }

    /// The learned measurement-noise variance (m²), for the GP methods.
    /// For the default model, the noise its variances of a new measurement were calibrated
    /// with (at most the learned one): what to add to the raster's latent variance.
    pub fn noise_var(&self) -> Option<f64> {
        let learned = self.stationary.as_ref().map(|s| s.hyper.noise_var)?;
        Some(
            self.two_scale
                .as_ref()
                .map_or(learned, |t| t.effective_noise(learned)),
        )
    }

    /// The default model at absolute `queries` of a part of the map whose `points` are too
    /// few for a training set of their own ([`GlobalFit::part`] fails): the map's coarse
    /// trend, gap blend and knots carry it. `None` for other methods, which need points.
    /// `support`: the map's support radius (a tile's buffer).
    pub fn predict_without_points(
        &self,
        points: &[[f64; 3]],
        queries: &[Xy],
        support: f64,
    ) -> Result<Option<ModelOutput>, ModelError> {
        let Some(fit) = self.two_scale.as_ref() else {
            return Ok(None);
        };
        let noise_var = self.stationary.as_ref().map_or(0.0, |s| s.hyper.noise_var);
        two_scale::predict_without_fine(fit, points, queries, noise_var, self.frame.extent, support)
            .map(Some)
    }

    /// How many thinned points were detached and the hash `keep` gave them, if they were.
    pub fn detached_thinned(&self) -> Option<two_scale::Detached> {
        self.two_scale.as_ref()?.detached_thinned()
    }

    /// The default model's trend table, if it was detached while learning from a map
    /// ([`GlobalFit::learn_from_map`] with a [`KeepTable`]): how many nodes and their hash.
    pub fn detached_table(&self) -> Option<DetachedTable> {
        self.two_scale.as_ref()?.detached_table()
    }

    /// Gives a fit whose trend table was detached a source of its values; predicting
    /// where the table is read fails until then.
    pub fn attach_table(&mut self, source: Arc<dyn TrendNodes>) -> Result<(), ModelError> {
        match self.two_scale.as_mut() {
            Some(t) => t.attach_table(source),
            None => Err(ModelError::Table("the model has no trend".into())),
        }
    }

    /// Gives a fit whose thinned points were detached a source of them (as many as it
    /// detached).
    pub fn attach_thinned(&mut self, source: Arc<dyn ThinnedPoints>) -> Result<(), ModelError> {
        match &mut self.two_scale {
            Some(t) => t.attach_thinned(source),
            None => Err(ModelError::Thinned("not the default model's fit".into())),
        }
    }
}

/// What a GP method learned, for reports and figures.
#[derive(Clone, Debug)]
pub struct GpDiagnostics {
    pub hyper: SeHyper,
    /// LML of the final model on all training points.
    pub lml: f64,
    pub trace: Option<AdaptationTrace>,
    pub field: Option<KernelField>,
    /// Taper radius (m) when the covariance was tapered.
    pub taper_radius: Option<f64>,
    /// Stored lower-triangle entries of K per training point.
    pub nnz_per_row: f64,
}

/// Predictions at the query points, in query order.
#[derive(Clone, Debug)]
pub struct ModelOutput {
    pub mean: Vec<f64>,
    /// Latent variance (of the terrain height); `None` for the baselines.
    pub var: Option<Vec<f64>>,
    /// Learned measurement noise variance (add it for the variance of a new measurement).
    pub noise_var: Option<f64>,
    pub gp: Option<GpDiagnostics>,
    /// The default model's parts at each query (`None` for other methods).
    pub parts: Option<TwoScaleParts>,
}

/// What the default model blends, per query: `mean = (1 - weight) · tin + weight · trend`,
/// the trend being the coarse trend or TIN bent by it (docs/MODEL.md, the default model).
#[derive(Clone, Debug)]
pub struct TwoScaleParts {
    /// The coarse trend (plane + GP on block-median knots).
    pub coarse: Vec<f64>,
    /// Linear interpolation through the fine GP's denoised training heights.
    pub tin: Vec<f64>,
    /// Blend weight of the trend (fitted on artificial gaps, by distance to data).
    pub weight: Vec<f64>,
    /// Distance to the data (m) the blend used.
    pub distance: Vec<f64>,
}

/// Where long model work says what it is doing; the binary decides how to show it.
pub trait Progress: Sync {
    fn message(&self, msg: &str);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn message(&self, _: &str) {}
}

/// Predicts at absolute `queries` with `method`. What `global` holds (learned on the
/// whole map, of which `train` is a part) is used as it is; what it lacks, or all of it
/// when `None`, is learned from `train`.
pub fn predict(
    train: &TrainingSet,
    global: Option<&GlobalFit>,
    queries: &[Xy],
    method: Method,
    cfg: &ModelConfig,
) -> Result<ModelOutput, ModelError> {
    predict_reporting(train, global, queries, method, cfg, &Silent)
}

/// [`predict`], telling `progress` about each stage.
pub fn predict_reporting(
    train: &TrainingSet,
    global: Option<&GlobalFit>,
    queries: &[Xy],
    method: Method,
    cfg: &ModelConfig,
    progress: &dyn Progress,
) -> Result<ModelOutput, ModelError> {
    // The baselines take nothing from a fit.
    if let Some(g) = global.filter(|_| method.is_gp()) {
        g.check_for(method, cfg)?;
    }
    let local: Vec<Xy> = queries.iter().map(|&q| train.local(q)).collect();
    let baseline = |m: Vec<f64>| ModelOutput {
        mean: m,
        var: None,
        noise_var: None,
        gp: None,
        parts: None,
    };
    let (index, z) = (&train.index, &train.z);
    match method {
        Method::Tin => return Ok(baseline(Tin::new(index, z).predict(&local))),
        Method::Idw => return Ok(baseline(Idw::new(index, z).predict(&local))),
        Method::Nearest => return Ok(baseline(Nearest::new(index, z).predict(&local))),
        _ => {}
    }
    let mut learned = GlobalFit {
        frame: train.frame(),
        stationary: global.and_then(|g| g.stationary.clone()),
        two_scale: None,
        method,
        config: cfg.clone(),
    };
    let (global, fine) = match global {
        Some(g)
            if g.stationary.is_some() && (method != Method::TwoScale || g.two_scale.is_some()) =>
        {
            (g, None)
        }
        _ => {
            let fine = learned.complete(train, method, cfg, progress, Par::Seq, None)?;
            (&learned, fine)
        }
    };
    let stationary = global
        .stationary
        .as_ref()
        .expect("GP methods learn it above");
    if method == Method::TwoScale {
        let fit = global.two_scale.as_ref().expect("completed above");
        let fine = match fine {
            Some(f) => f,
            None => FittedGp::fit_fine(train, stationary, cfg, progress)?,
        };
        return two_scale::predict(train, fit, fine, queries, cfg, progress);
    }
    let fitted = FittedGp::fit(train, stationary, method, cfg, progress)?;
    progress.message(&format!("{method}: predicting {} points", queries.len()));
    Ok(fitted.predict(queries, Wanted::MeanAndVariance))
}

/// What [`FittedGp::predict`] is asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Wanted {
    MeanAndVariance,
    /// The default model's fine GP: TIN through its denoised heights carries the detail.
    Variance,
}

/// A GP method fitted to a training set: hyperparameters, kernels and factorisation,
/// ready to predict anywhere.
pub(crate) struct FittedGp<'t> {
    train: &'t TrainingSet,
    cfg: &'t ModelConfig,
    method: Method,
    hyper: SeHyper,
    field: KernelField,
    posterior: kerrain_gp::Posterior,
    trace: Option<AdaptationTrace>,
    taper: Option<f64>,
    /// The radius that `solver.local_margin` and `solver.local_block` are fractions of:
    /// the solver's taper radius, also where the default model's fine GP has a smaller
    /// taper, so its local variances condition on as many metres around each block.
    local_reach: Option<f64>,
}

impl<'t> FittedGp<'t> {
    /// The default model's fine GP: `two_scale.fine`, started as `two_scale.bounded_start`
    /// says.
    pub(crate) fn fit_fine(
        train: &'t TrainingSet,
        fit: &StationaryFit,
        cfg: &'t ModelConfig,
        progress: &dyn Progress,
    ) -> Result<Self, ModelError> {
        let t = &cfg.two_scale;
        Self::fit_started(train, fit, t.fine, Some(t), cfg, progress)
    }

    /// Adapts the kernels from the stationary `fit` when `method` has an adaptation rule
    /// (as the paper does, from the stationary kernel itself) and factorises the covariance.
    pub(crate) fn fit(
        train: &'t TrainingSet,
        fit: &StationaryFit,
        method: Method,
        cfg: &'t ModelConfig,
        progress: &dyn Progress,
    ) -> Result<Self, ModelError> {
        Self::fit_started(train, fit, method, None, cfg, progress)
    }

    /// `fine`: the default model's settings for its fine GP (start and iterations), or
    /// `None` for a paper method as the paper runs it.
    fn fit_started(
        train: &'t TrainingSet,
        fit: &StationaryFit,
        method: Method,
        fine: Option<&TwoScaleConfig>,
        cfg: &'t ModelConfig,
        progress: &dyn Progress,
    ) -> Result<Self, ModelError> {
        let hyper = fit.hyper;
        let y = train.centred();
        let index = &train.index;
        let xy = index.points();
        let s = train.spacing;
        let a = &cfg.adaptation;
        let sigma_max = a
            .sigma_max
            .unwrap_or(AdaptationConfig::SIGMA_MAX_SPACINGS * s);
        // The default model's fine GP has a taper of its own.
        let taper = cfg.taper_radius(
            if fine.is_some() {
                Method::TwoScale
            } else {
                method
            },
            sigma_max,
        );
        let solver = match cfg.solver.kind {
            SolverChoice::Dense => SolverKind::Dense,
            SolverChoice::Sparse => SolverKind::Sparse,
        };
        // The stationary GP is the non-stationary one with every kernel equal to
        // diag(l1², l2²) (identical to 1e-12, see kerrain-gp), so one path serves all.
        let (field, posterior, trace) = match method.adaptation_rule() {
            None => {
                let field = KernelField::uniform(xy.len(), hyper.sigma());
                let posterior = FieldSolver::new(xy, solver, taper)?.factorize(
                    xy,
                    &field,
                    &hyper,
                    &y,
                    Par::Seq,
                )?;
                (field, posterior, None)
            }
            Some(rule) => {
                let params = AdaptationParams {
                    rule,
                    sigma_min: a
                        .sigma_min
                        .unwrap_or(AdaptationConfig::SIGMA_MIN_SPACINGS * s),
                    sigma_max,
                    max_iterations: fine.map_or(a.max_iterations, |t| t.iterations),
                    tolerance: a.tolerance,
                    gradient_radius: a.gradient_window * s,
                    learning_rate: a.learning_rate,
                    min_std: AdaptationConfig::SIGMA_MIN_SPACINGS * s,
                    max_std: train.extent.max(s),
                    bounded_start: fine.is_some_and(|t| t.bounded_start),
                    loo_first_step: fine.is_none_or(|t| t.loo_first_step),
                };
                let adapted = adapt_kernels(
                    index,
                    &y,
                    &hyper,
                    &params,
                    solver,
                    taper,
                    Par::Seq,
                    &|it| {
                        progress.message(&format!(
                    "{method}: adaptation iteration done, mean learning rate {:.3}, largest kernel change {:.1} %",
                    it.mean_eta,
                    100.0 * it.max_relative_change
                ))
                    },
                )?;
                (adapted.field, adapted.posterior, Some(adapted.trace))
            }
        };
        Ok(Self {
            train,
            cfg,
            method,
            hyper,
            field,
            posterior,
            trace,
            taper,
            local_reach: cfg.solver.taper_radius(sigma_max),
        })
    }

    /// The posterior mean at the training points themselves: `y - noise_var * alpha`
    /// (exact, tapered or not, since `K alpha = y - noise_var * alpha`).
    pub(crate) fn denoised(&self) -> Vec<f64> {
        let nv = self.hyper.noise_var;
        self.train
            .z
            .iter()
            .zip(self.posterior.alpha())
            .map(|(z, a)| z - nv * a)
            .collect()
    }

    pub(crate) fn noise_var(&self) -> f64 {
        self.hyper.noise_var
    }

    /// Means and latent variances at absolute `queries` (with [`Wanted::Variance`], the
    /// means may be NaN: not computed where skipping them saves time).
    pub(crate) fn predict(self, queries: &[Xy], wanted: Wanted) -> ModelOutput {
        let (train, cfg, hyper, field) = (self.train, self.cfg, self.hyper, &self.field);
        let index = &train.index;
        let xy = index.points();
        let s = train.spacing;
        let local: Vec<Xy> = queries.iter().map(|&q| train.local(q)).collect();
        let averaging = KernelAveraging::new(
            index,
            field,
            cfg.prediction.kernel_averaging_std * s,
            PredictionConfig::COINCIDE_SPACINGS * s,
        );
        let cov = NonStationaryCov::new(xy, field, hyper.signal_var, hyper.noise_var);
        let query_kernels: Vec<(Sym2, f64)> = local
            .iter()
            .map(|&q| {
                let k = averaging.kernel_at(q);
                (k, k.det().sqrt().sqrt())
            })
            .collect();
        let tapered = self.taper.map(|r| Tapered::new(&cov, xy, r));
        let widen = |radius: f64| match self.local_reach {
            Some(reach) if reach != radius => reach / radius,
            _ => 1.0,
        };
        let cross = |q: usize, j: usize| {
            let t = tapered.as_ref().map_or(1.0, |tc| tc.taper_at(local[q], j));
            if t == 0.0 {
                0.0
            } else {
                t * cov.cross(local[q], &query_kernels[q].0, query_kernels[q].1, j)
            }
        };
        let pred = match &tapered {
            Some(tc) if cfg.solver.local_variance() => {
                // Neighbourhoods span about R: cells of R / 4 rather than of a spacing
                // (neighbours are sorted, so variances do not depend on the cells; the
                // means' sums only in their order).
                let neighbourhoods = GridIndex::new(xy, 0.25 * tc.radius());
                let local_predictor = CompactPredictor {
                    index: &neighbourhoods,
                    radius: tc.radius(),
                    margin: cfg.solver.local_margin * widen(tc.radius()),
                    block: cfg.solver.local_block * widen(tc.radius()),
                };
                let k = |i, j| tc.k(i, j);
                let train_cov = self
                    .posterior
                    .factor()
                    .assembled()
                    .map_or(TrainCovariance::Kernel(&k, hyper.noise_var), |lower| {
                        TrainCovariance::Assembled(lower)
                    });
                let prior = |_| hyper.signal_var;
                match wanted {
                    Wanted::MeanAndVariance => local_predictor.predict(
                        self.posterior.alpha(),
                        &local,
                        cross,
                        train_cov,
                        prior,
                    ),
                    Wanted::Variance => Prediction {
                        mean: vec![f64::NAN; local.len()],
                        var: local_predictor.variance(&local, cross, train_cov, prior),
                    },
                }
            }
            _ => self.posterior.predict(
                local.len(),
                |q, out| {
                    for (j, o) in out.iter_mut().enumerate() {
                        *o = cross(q, j);
                    }
                },
                |_| hyper.signal_var,
            ),
        };
        let mean = pred.mean.iter().map(|m| m + train.mean).collect();
        ModelOutput {
            mean,
            var: Some(pred.var),
            ..self.diagnostics()
        }
    }

    /// The latent variance at each training point, exact: `sigma_n² (1 - sigma_n² Z_ii)`
    /// with `Z = (K + sigma_n² I)⁻¹` (from `K Z = I - sigma_n² Z`), `diag(Z)` by selected
    /// inversion on a sparse factor.
    pub(crate) fn variance_at_data(&self) -> Vec<f64> {
        let nv = self.hyper.noise_var;
        self.posterior
            .factor()
            .inverse_diag()
            .iter()
            .map(|z| (nv * (1.0 - nv * z)).max(0.0))
            .collect()
    }

    /// The fit's diagnostics, without predictions (`mean` empty, `var` `None`).
    pub(crate) fn diagnostics(self) -> ModelOutput {
        let y = self.train.centred();
        let lml = self.posterior.lml(&y);
        let nnz_per_row = self.posterior.factor().nnz_lower() as f64 / self.train.len() as f64;
        let field = self.method.adaptation_rule().map(|_| self.field);
        ModelOutput {
            mean: Vec::new(),
            var: None,
            noise_var: Some(self.hyper.noise_var),
            gp: Some(GpDiagnostics {
                hyper: self.hyper,
                lml,
                trace: self.trace,
                field,
                taper_radius: self.taper,
                nnz_per_row,
            }),
            parts: None,
        }
    }
}
