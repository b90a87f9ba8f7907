//! The learn stage: the global model (spacing, mean, stationary hyperparameters, the
//! default model's coarse trend and gap blend) learned once from the plan's points and
//! saved as `model/model.bin` (kerrain-model's versioned file: method, config, the hash of
//! the points it was learned from, the fit) and, for the default model, its thinned points
//! beside it in `model/thinned-<hash>.bin` ([`crate::thinned`]). Skipped when the saved
//! model was learned from these points for this method and config.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use kerrain_model::{FitHead, GlobalFit, KeepThinned, ModelError, Par};

use crate::banded::Scratch;
use crate::canonical::CanonicalFile;
use crate::job::Loaded;
use crate::plan::Planned;
use crate::thinned::{self, ThinnedFile, ThinnedWriter};
use crate::trend::{self, KeepInTrendFile, TrendFile, TrendWriter};
use crate::Observer;

/// A saved model read back, whole or its head alone ([`Reading`]).
pub struct Model {
    pub path: PathBuf,
    /// What the model serves and reports.
    pub head: FitHead,
    fit: Option<GlobalFit>,
    /// The hash of the saved payload: part of every tile's checkpoint key.
    pub hash: u64,
    /// The hash of the points it was learned from.
    pub data: u64,
    /// Seconds the learning took (0 when the saved model was reused).
    pub seconds: f64,
}

/// How much of a saved model to read: the tile stage needs the fit, the others only what
/// it serves and reports (the fit grows with the map).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reading {
    Whole,
    Head,
}

pub fn model_path(out: &Path) -> PathBuf {
    out.join("model").join("model.bin")
}

impl Model {
    /// The saved model in `out`: `Ok(None)` when there is none.
    pub fn read(out: &Path, reading: Reading) -> Result<Option<Self>> {
        let path = model_path(out);
        let file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("{}: cannot read", path.display())),
        };
        let ctx = || path.display().to_string();
        let (head, fit, hash, data) = match reading {
            Reading::Whole => {
                let mut saved = GlobalFit::from_reader(file).with_context(ctx)?;
                let dir = path.parent().expect("a parent");
                if let Some(d) = saved.fit.detached_thinned() {
                    let file = ThinnedFile::open(dir, d.count, d.hash)?;
                    saved.fit.attach_thinned(Arc::new(file)).with_context(ctx)?;
                }
                if let Some(d) = saved.fit.detached_table() {
                    let file = TrendFile::open(dir, d.count, d.cols, d.hash)?;
                    saved.fit.attach_table(Arc::new(file)).with_context(ctx)?;
                }
                (saved.fit.head(), Some(saved.fit), saved.hash, saved.data)
            }
            Reading::Head => {
                let saved = GlobalFit::head_from_reader(file).with_context(ctx)?;
                (saved.head, None, saved.hash, saved.data)
            }
        };
        Ok(Some(Self {
            path,
            head,
            fit,
            hash,
            data,
            seconds: 0.0,
        }))
    }

    /// The fit, of a model read [`Reading::Whole`].
    pub fn fit(&self) -> &GlobalFit {
        self.fit
            .as_ref()
            .expect("the model was read whole (Reading::Whole)")
    }

    /// Whether this model serves `plan` for `loaded`'s method and config: learned from its
    /// points, or the model the plan was made to keep (`model.keep`).
    pub fn is_for(&self, loaded: &Loaded, plan: &Planned) -> bool {
        self.serves(plan) && self.check_for(loaded).is_ok()
    }

    fn serves(&self, plan: &Planned) -> bool {
        self.data == plan.manifest.points_hash || plan.manifest.kept_model == Some(self.hash)
    }

    /// The saved model of `loaded`'s job, refused when it was learned from other points or
    /// for another method or config.
    pub fn for_job(loaded: &Loaded, plan: &Planned, reading: Reading) -> Result<Self> {
        let Some(m) = Self::read(&loaded.out_dir, reading)? else {
            bail!(
                "{}: no model; run `kerrain learn {}` first",
                model_path(&loaded.out_dir).display(),
                loaded.path.display()
            );
        };
        if !m.serves(plan) {
            bail!(
                "{}: learned from other points than the plan's; run `kerrain learn {}` again",
                m.path.display(),
                loaded.path.display()
            );
        }
        m.check_for(loaded)?;
        Ok(m)
    }
}

/// The learn stage on `pool` (its independent parts in parallel, the same result for any
/// thread count).
pub fn learn(
    loaded: &Loaded,
    plan: &Planned,
    pool: &rayon::ThreadPool,
    obs: &dyn Observer,
) -> Result<Model> {
    if let Ok(Some(m)) = Model::read(&loaded.out_dir, Reading::Whole) {
        if m.is_for(loaded, plan) {
            let how = if m.data == plan.manifest.points_hash {
                "up to date"
            } else {
                "kept (model.keep), learned from other points"
            };
            obs.line(&format!("learn: {how} ({})", m.path.display()));
            return Ok(m);
        }
    }
    let start = Instant::now();
    let scratch = Scratch::new("learn")?;
    // The plan's points sorted once into a file in canonical order, which learning reads
    // as often as it needs: it holds the knots and its samples, not the points.
    let points = CanonicalFile::build(
        &scratch.file("canonical.bin"),
        &scratch.file("strips.bin"),
        plan.manifest.points as usize,
        |each| plan.for_each_points(each),
    )?;
    crate::outputs::kill_at("learn-sorted");
    let par = Par::rayon(pool.current_num_threads());
    let path = model_path(&loaded.out_dir);
    let dir = path.parent().expect("a parent");
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    // The thinned points go to a file named by their hash as they are made: a learn
    // killed before the model is renamed into place leaves the previous model and its
    // file intact.
    let mut keep = KeepInFile(Some(ThinnedWriter::create(
        dir,
        &scratch.file("thinned.bin"),
    )?));
    // So does the coarse trend's table, row by row as it is filled.
    let mut keep_table =
        KeepInTrendFile(Some(TrendWriter::create(dir, &scratch.file("trend.bin"))?));
    // The coarse trend is tabulated over the box every query of a tile lies in: within
    // its buffer of the raster or of the data.
    let m = &plan.manifest;
    let (lo, hi) = kerrain_geom::bounds(&m.footprint);
    let grow = m.buffer + m.resolution;
    let lo = [lo[0].min(m.extent[0]) - grow, lo[1].min(m.extent[1]) - grow];
    let hi = [hi[0].max(m.extent[2]) + grow, hi[1].max(m.extent[3]) + grow];
    let fit = pool
        .install(|| {
            GlobalFit::learn_from_map(
                &points,
                plan.manifest.spacing,
                loaded.method,
                &loaded.model,
                obs,
                par,
                &mut keep,
                Some((lo, hi)),
                Some(&mut keep_table),
            )
        })
        .with_context(|| format!("{}: learning the model", loaded.input.display()))?;
    drop(points);
    crate::outputs::kill_at("learn-thinned-written");
    kerrain_io::write_atomic(&path, |w| fit.write_to(plan.manifest.points_hash, w))?;
    thinned::remove_others(dir, fit.detached_thinned().map(|d| d.hash));
    trend::remove_others(dir, fit.detached_table().map(|d| d.hash));
    drop(fit);
    let size = std::fs::metadata(&path)
        .with_context(|| format!("{}: cannot read", path.display()))?
        .len();
    let seconds = start.elapsed().as_secs_f64();
    obs.line(&format!(
        "learn: {} ({size} bytes, {seconds:.1} s)",
        path.display()
    ));
    // Read back, so that every stage computes with the bytes on disk.
    let mut m = Model::read(&loaded.out_dir, Reading::Whole)?.context("the model just written")?;
    m.seconds = seconds;
    Ok(m)
}

/// The learn stage's keeper of the thinned points: a [`ThinnedWriter`] into the model's
/// directory.
struct KeepInFile(Option<ThinnedWriter>);

impl KeepThinned for KeepInFile {
    fn push(&mut self, points: &[[f64; 3]]) -> Result<(), ModelError> {
        let w = self
            .0
            .as_mut()
            .ok_or_else(|| ModelError::Thinned("already finished".into()))?;
        w.push(points)
            .map_err(|e| ModelError::Thinned(format!("{e:#}")))
    }

    fn finish(&mut self) -> Result<u64, ModelError> {
        let w = self
            .0
            .take()
            .ok_or_else(|| ModelError::Thinned("already finished".into()))?;
        w.finish()
            .map_err(|e| ModelError::Thinned(format!("{e:#}")))
    }
}
