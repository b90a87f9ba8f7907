use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use kerrain_model::Method;

/// Terrain elevation and variance from laser points by adaptive non-stationary GP
/// regression (Lang, Plagemann & Burgard, RSS 2007).
#[derive(Parser, Debug)]
#[command(name = "kerrain", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Learn from TRAIN (x y z) and predict mean and variance at QUERY (x y).
    Predict(PredictArgs),
    /// Run one of the paper's experiments and write its tables.
    Experiment(ExperimentArgs),
    /// Write a synthetic terrain with ground truth.
    Synth(SynthArgs),
    /// Score methods on a train/test split (MSE, MAE, max error, coverage, NLPD, time).
    Eval(EvalArgs),
    /// Draw a picture (PNG): `paper-kernels` or `adaptive-parts`.
    Figure(FigureArgs),
    /// Print benchmark figures (`sparse`: the solver stages, sparse and dense).
    Bench(BenchArgs),
    /// Run a job file: plan, learn, tiles, stitch in one process; elevation.tif,
    /// variance.tif, report.json.
    Run(RunArgs),
    /// Stage 1 of a job: read and reduce the input, plan grid and tiles, store the points
    /// bucketed by tile.
    Plan(StatusArgs),
    /// Stage 2: learn the global model from the plan's points and save it.
    Learn(RunArgs),
    /// Stage 3: compute one shard's tiles (--shard I/N, or an array job's variables).
    Tiles(TilesArgs),
    /// Stage 4: stitch the tiles' checkpoints into the rasters and report.
    Stitch(RunArgs),
    /// Report, per stage and tile, what of a job is done, missing or stale.
    Status(StatusArgs),
    /// Describe a point file: format, point count, bounds, CRS, classes.
    Info(InfoArgs),
    /// Reduce a point file to the lowest level of a multi-level surface map (x y z text).
    Reduce(ReduceArgs),
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The job file (TOML), e.g. pipelines/ci.toml.
    pub job: PathBuf,
    /// Output directory (overrides `output.dir`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Threads across tiles (overrides `tiling.threads`; 0 = all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Args, Debug)]
pub struct TilesArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Shard I of N (0-based), e.g. 0/4. Default: from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT, AWS_BATCH_JOB_ARRAY_INDEX and AWS_BATCH_JOB_ARRAY_SIZE, or
    /// JOB_COMPLETION_INDEX (Kubernetes) with --shard-count; else every tile.
    #[arg(long)]
    pub shard: Option<String>,
    /// The number of shards where the engine gives only an index (Kubernetes Indexed
    /// Jobs: the Job's completions); also KERRAIN_SHARD_COUNT.
    #[arg(long)]
    pub shard_count: Option<usize>,
}

#[derive(Args, Debug)]
pub struct StatusArgs {
    pub job: PathBuf,
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// A point file: .xyz/.txt/.csv, .las, .laz, .mcap.
    pub file: PathBuf,
    /// Print one JSON object (`points`, `bounds` = [xmin, ymin, zmin, xmax, ymax, zmax], ...).
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ReduceArgs {
    /// A point file: .xyz/.txt/.csv, .las, .laz, .mcap.
    pub file: PathBuf,
    /// Output `x y z` text file.
    #[arg(long)]
    pub out: PathBuf,
    /// Cell side (m).
    #[arg(long, default_value_t = 0.1)]
    pub cell: f64,
    /// Split a cell's points into levels where the vertical gap exceeds this (m); without
    /// it, a cell is one level.
    #[arg(long)]
    pub level_gap: Option<f64>,
    /// What a cell's lowest level reduces to.
    #[arg(long, value_enum, default_value_t = Statistic::Lowest)]
    pub statistic: Statistic,
    /// With --level-gap: drop reduced points with points more than the gap below them in
    /// all four quadrants within this radius (m; default 3 median spacings, 0 keeps all).
    #[arg(long)]
    pub overhang_radius: Option<f64>,
    /// Keep only these ASPRS classes (comma-separated), e.g. `2` for ground.
    #[arg(long, value_delimiter = ',')]
    pub classes: Vec<u8>,
    /// Drop these ASPRS classes (default: 7 and 18, low and high noise).
    #[arg(long, value_delimiter = ',', default_value = "7,18")]
    pub drop_classes: Vec<u8>,
    /// Keep only points inside `xmin,ymin,xmax,ymax` (after any transform).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub crop: Option<Vec<f64>>,
    /// MCAP: a fixed transform `tx,ty,tz,qx,qy,qz,qw` applied to every cloud after TF
    /// (e.g. the map pose of a log recorded without /tf).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub fixed_transform: Option<Vec<f64>>,
    /// MCAP: read these PointCloud2 topics (comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// MCAP: bring every cloud into this frame with the file's /tf and /tf_static.
    #[arg(long)]
    pub frame: Option<String>,
    /// Points per chunk read (memory is bounded by this and the reduced grid).
    #[arg(long, default_value_t = 1 << 20)]
    pub chunk: usize,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Training points (x y z).
    #[arg(long)]
    pub train: PathBuf,
    /// Test points (x y z). `test_occluded.xyz` / `test_random.xyz` beside it, when
    /// present, label each test point for the per-kind MSE.
    #[arg(long)]
    pub test: PathBuf,
    /// Comma-separated methods (default: all).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Model file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Overrides the config's solver.kind.
    #[arg(long)]
    pub solver: Option<Solver>,
    /// Write PREFIX.md and PREFIX.json.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct FigureArgs {
    /// Which figure: `paper-kernels` (the paper's terrain), `adaptive-parts` (the default
    /// model's mean, coarse trend, detail, blend weight and standard deviation on --train).
    pub name: String,
    /// `adaptive-parts`: the points to model.
    #[arg(long)]
    pub train: Option<PathBuf>,
    /// `adaptive-parts`: raster cells across the longer side.
    #[arg(long, default_value_t = 160)]
    pub cells: usize,
    #[arg(long, default_value_t = 0.3)]
    pub noise: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Model file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Which benchmark: `sparse`.
    pub name: String,
    /// Comma-separated point counts.
    #[arg(long, value_delimiter = ',', default_value = "2000,4000,16000")]
    pub sizes: Vec<usize>,
    /// Points per m².
    #[arg(long, default_value_t = 2.0)]
    pub density: f64,
    /// Taper radius in units of sigma_max.
    #[arg(long, default_value_t = 3.0)]
    pub taper_factor: f64,
    /// Largest size the dense solver runs at.
    #[arg(long, default_value_t = 4000)]
    pub dense_max: usize,
    /// Local-variance block side, in units of the taper radius.
    #[arg(long, default_value_t = 0.25)]
    pub block: f64,
    /// Local-variance reach beyond the block, in units of the taper radius.
    #[arg(long, default_value_t = 0.5)]
    pub margin: f64,
    /// Also write the markdown table here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct PredictArgs {
    /// Training points: whitespace-separated `x y z`, `#` comments, extra columns ignored.
    #[arg(long)]
    pub train: PathBuf,
    /// Query locations: `x y`, extra columns ignored.
    #[arg(long)]
    pub at: PathBuf,
    /// Output: `x y mean variance`, one line per query, in query order.
    #[arg(long)]
    pub out: PathBuf,
    /// adaptive (the default two-scale model), the paper's standard, direct-inverse,
    /// bounded-linear, bounded-inverse, or the baselines tin, idw, nearest.
    #[arg(long, default_value = "adaptive")]
    pub method: Method,
    /// Model file (TOML), e.g. configs/paper-synthetic.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Report the variance of a new measurement (adds the learned noise variance).
    #[arg(long)]
    pub with_noise: bool,
    /// dense (exact, untapered unless the config sets solver.taper_factor) or sparse
    /// (tapered, supernodal). Overrides the config's solver.kind; default sparse.
    #[arg(long)]
    pub solver: Option<Solver>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum Solver {
    Dense,
    Sparse,
}

#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Which experiment: `paper-fig3`.
    pub name: String,
    /// Seeds per setting.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Directory for the markdown and CSV results.
    #[arg(long, default_value = "docs/results")]
    pub out_dir: PathBuf,
    /// Model file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Comma-separated methods (default: all).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Comma-separated noise standard deviations (default: the paper's).
    #[arg(long, value_delimiter = ',')]
    pub noises: Vec<f64>,
    /// Comma-separated removed fractions (default: 0, 0.15, 0.30).
    #[arg(long, value_delimiter = ',')]
    pub removed: Vec<f64>,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Which terrain: `paper` (the paper's Fig. 2 artificial terrain), `surface`
    /// (lidar-like jittered points over a slope with a curved step and a kerb), `campus`
    /// (a robot's scan of a campus: buildings, stairs, kerbs, ramp, trees, shadows) or
    /// `quarry` (400 x 400 m of benches between near-vertical faces 10-50 m high).
    pub scene: String,
    /// `campus` only: area (and points) relative to the default 300 x 150 m, 530,000 points.
    #[arg(long, default_value_t = SynthArgs::SCALE)]
    pub scale: f64,
    /// `surface` and `quarry` only: number of points (default 10,000; `quarry`: 40,000).
    #[arg(long)]
    pub points: Option<usize>,
    /// `surface` only: points per m².
    #[arg(long, default_value_t = SynthArgs::DENSITY)]
    pub density: f64,
    /// White-noise standard deviation added to the heights (default 0.3; `campus`: 0.02;
    /// `quarry`: 0.05).
    #[arg(long)]
    pub noise: Option<f64>,
    /// `paper` only: fraction of cells removed at random.
    #[arg(long, default_value_t = SynthArgs::REMOVED)]
    pub removed: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory: train.xyz, grid.xyz (x y true-z), removed.txt; `campus`:
    /// points.xyz and truth.tif (ground at 0.1 m, NoData inside buildings, EPSG:32632);
    /// `quarry`: points.xyz, truth.tif (ground at 0.5 m, EPSG:32632) and scene.json (pit
    /// centre, each face's radius and height).
    #[arg(long)]
    pub out: PathBuf,
}

impl SynthArgs {
    /// The defaults of the options only some scenes take: a value other than these was
    /// given, and a scene that does not take the option refuses it.
    pub const SCALE: f64 = 1.0;
    pub const DENSITY: f64 = 2.0;
    pub const REMOVED: f64 = 0.0;
}

/// What the multi-level surface reduction keeps of a cell's lowest level (`mls.statistic`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Statistic {
    /// The mean position and height of its points.
    Mean,
    /// The median height at the mean position.
    Median,
    /// Its lowest point (the default: on the campus scene walls make one level from their
    /// foot to their top, whose mean lies halfway up; docs/results/whole-map.md).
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
