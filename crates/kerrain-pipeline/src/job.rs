//! The job file: its schema (every key documented here), validation with errors that name
//! the key's line from the TOML parser's spans, and the job with its paths, model and CRS
//! resolved.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use kerrain_io::geotiff::Epsg;
use kerrain_model::{Method, ModelConfig};
use serde::{Deserialize, Serialize};

/// What a cell of the multi-level reduction keeps of its lowest level.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Statistic {
    /// The mean position and height of its points.
    Mean,
    /// The median height at the mean position.
    Median,
    /// Its lowest point.
    #[default]
    Lowest,
}

impl From<Statistic> for kerrain_geom::MlsStatistic {
    fn from(s: Statistic) -> Self {
        match s {
            Statistic::Mean => Self::Mean,
            Statistic::Median => Self::Median,
            Statistic::Lowest => Self::Lowest,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub input: InputSection,
    #[serde(default)]
    pub mls: MlsSection,
    pub output: OutputSection,
    #[serde(default)]
    pub model: ModelSection,
    #[serde(default)]
    pub tiling: TilingSection,
    #[serde(default)]
    pub check: CheckSection,
}

/// Held-out points to score the written raster against (report.json `check`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckSection {
    /// `x y z` points, relative to the job file; each is scored at the cell holding it.
    pub test: Option<PathBuf>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSection {
    /// `.xyz`/`.txt`/`.csv`, `.las`/`.laz`, `.mcap`; relative to the job file.
    pub path: PathBuf,
    #[serde(default)]
    pub classes: Vec<u8>,
    #[serde(default = "default_drop_classes")]
    pub drop_classes: Vec<u8>,
    /// MCAP topics (default: every PointCloud2 topic).
    #[serde(default)]
    pub topics: Vec<String>,
    /// MCAP: bring clouds into this frame with /tf and /tf_static.
    pub frame: Option<String>,
    /// MCAP: a fixed transform `[tx, ty, tz, qx, qy, qz, qw]` applied after TF.
    pub transform: Option<[f64; 7]>,
}

fn default_drop_classes() -> Vec<u8> {
    vec![7, 18]
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlsSection {
    pub cell: f64,
    pub level_gap: Option<f64>,
    /// `lowest` (default), `mean` or `median`: what a cell's lowest level reduces to.
    pub statistic: Statistic,
    /// With `level_gap`: the radius (m) within which a reduced point with points more than
    /// `level_gap` below it all around is dropped (a canopy, a ceiling); default 3 median
    /// spacings of the reduced points, 0 keeps them all.
    pub overhang_radius: Option<f64>,
}

impl Default for MlsSection {
    fn default() -> Self {
        Self {
            cell: 0.1,
            level_gap: None,
            statistic: Statistic::Lowest,
            overhang_radius: None,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Relative to the job file; `--out` overrides it.
    pub dir: PathBuf,
    pub resolution: f64,
    /// `EPSG:n`.
    pub crs: String,
    /// `[xmin, ymin, xmax, ymax]`; default: the points' bounds snapped to the grid.
    pub extent: Option<[f64; 4]>,
    #[serde(default = "default_nodata")]
    pub nodata: f32,
    /// Metres: cells farther than this from every point are NoData. Default: none; with the
    /// default model every cell inside the points' convex hull (or within the support
    /// radius of a point) gets a value, with other methods those within the support radius.
    pub max_gap: Option<f64>,
    /// Most cells of the raster (rows x cols), checked before anything is computed (from
    /// the extent, the input's declared bounds, or the reduced points' bounds).
    #[serde(default = "default_max_cells")]
    pub max_cells: u64,
    /// `cog` (default: Cloud-Optimized GeoTIFF with overviews) or `gtiff` (no overviews).
    #[serde(default)]
    pub format: kerrain_io::geotiff::Layout,
    /// Also write `std.tif`, the standard deviation (m).
    #[serde(default)]
    pub std: bool,
}

fn default_nodata() -> f32 {
    -9999.0
}

fn default_max_cells() -> u64 {
    crate::checks::RASTER_CELLS_MAX as u64
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// A model file (e.g. `configs/paper-synthetic.toml`), relative to the job file.
    pub preset: Option<PathBuf>,
    /// Default `adaptive`.
    pub method: Option<String>,
    /// Keep the saved model (`model/model.bin`) while its method and config are the job's,
    /// even when the points changed: new points then recompute only the tiles whose
    /// buffers they reach (`kerrain run --keep-model` sets it too).
    pub keep: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TilingSection {
    /// Core side (m).
    pub core: f64,
    /// Metres of points beyond each tile window; default and minimum: the support radius.
    pub buffer: Option<f64>,
    /// Threads across tiles; 0 = all cores.
    pub threads: usize,
}

impl Default for TilingSection {
    fn default() -> Self {
        Self {
            core: 25.6,
            buffer: None,
            threads: 0,
        }
    }
}

/// The 1-based line of the value of `section.key` in the job text, from the TOML parser's
/// spans (so a key given in an inline table or as a dotted key is found too), for error
/// messages; `None` when the text does not set it.
fn line_of(text: &str, section: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let value = doc.get_ref().get(section)?.get_ref().get(key)?;
    Some(text[..value.span().start].matches('\n').count() + 1)
}

/// `path:line: section.key: message`, or `path: section.key: message` when the job text
/// does not set the key.
pub(crate) fn key_error(
    path: &Path,
    text: &str,
    section: &str,
    key: &str,
    msg: &str,
) -> anyhow::Error {
    match line_of(text, section, key) {
        Some(line) => anyhow::anyhow!("{}:{line}: {section}.{key}: {msg}", path.display()),
        None => anyhow::anyhow!("{}: {section}.{key}: {msg}", path.display()),
    }
}

/// A job with everything resolved: paths, model, grid inputs.
pub struct Loaded {
    pub job: Job,
    pub text: String,
    pub path: PathBuf,
    pub input: PathBuf,
    pub out_dir: PathBuf,
    pub model: ModelConfig,
    pub model_text: String,
    pub method: Method,
    pub crs: Epsg,
}

pub fn load(path: &Path, out: Option<&Path>) -> Result<Loaded> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read job file", path.display()))?;
    let job: Job = toml::from_str(&text).map_err(|e| crate::config::toml_error(path, &e))?;
    let here = path.parent().unwrap_or(Path::new("."));
    let err = |section: &str, key: &str, msg: String| key_error(path, &text, section, key, &msg);
    let o = &job.output;
    if !(o.resolution > 0.0 && o.resolution.is_finite()) {
        return Err(err(
            "output",
            "resolution",
            format!("must be positive, got {}", o.resolution),
        ));
    }
    if let Some(e) = o.extent {
        if !(e[0] < e[2] && e[1] < e[3]) {
            return Err(err(
                "output",
                "extent",
                format!("needs xmin < xmax and ymin < ymax, got {e:?}"),
            ));
        }
    }
    let crs = Epsg::parse(&o.crs).ok_or_else(|| {
        err(
            "output",
            "crs",
            format!(
                "'{}' is neither EPSG:n nor WKT naming its EPSG code (AUTHORITY[\"EPSG\",n] or ID[\"EPSG\",n])",
                o.crs
            ),
        )
    })?;
    if !(job.mls.cell > 0.0 && job.mls.cell.is_finite()) {
        return Err(err(
            "mls",
            "cell",
            format!("must be positive, got {}", job.mls.cell),
        ));
    }
    if !(job.tiling.core > 0.0 && job.tiling.core.is_finite()) {
        return Err(err(
            "tiling",
            "core",
            format!("must be positive, got {}", job.tiling.core),
        ));
    }
    let (model, model_text) = match &job.model.preset {
        Some(p) => {
            let p = here.join(p);
            let m =
                crate::config::load(Some(&p)).map_err(|e| err("model", "preset", e.to_string()))?;
            (m, std::fs::read_to_string(&p).unwrap_or_default())
        }
        None => (ModelConfig::default(), String::new()),
    };
    let method: Method = match &job.model.method {
        Some(m) => m.parse().map_err(|e: String| err("model", "method", e))?,
        None => Method::TwoScale,
    };
    crate::checks::job(&job, here).map_err(|e| err(e.section, e.key, e.message))?;
    let input = here.join(&job.input.path);
    if !input.is_file() {
        return Err(err(
            "input",
            "path",
            format!("{} is not a readable file", input.display()),
        ));
    }
    let out_dir = out.map_or_else(|| here.join(&o.dir), Path::to_path_buf);
    Ok(Loaded {
        job,
        text,
        path: path.to_path_buf(),
        input,
        out_dir,
        model,
        model_text,
        method,
        crs,
    })
}
