//! The two-scale model's tuning constants, in one place.

/// Distance bins (in spacings) of the gap blend.
pub(super) const BIN_EDGES: [f64; 7] = [0.0, 1.5, 3.0, 6.0, 12.0, 24.0, f64::INFINITY];
/// Fewest artificial-gap points a bin needs to be fitted.
pub(super) const MIN_BIN_POINTS: usize = 20;
/// Gaps (discs and strips, alternately) cut per round, with radii from
/// `GAP_SMALLEST_SPACINGS` spacings to a fraction of the set's bounding-box diagonal
/// (`two_scale.largest_gap` for the weights, `two_scale.largest_variance_gap` for the
/// variances), log-spaced and permuted by `GAP_RADIUS_STRIDE` (coprime with `GAP_DISCS`).
pub(super) const GAP_DISCS: usize = 16;
pub(super) const GAP_SMALLEST_SPACINGS: f64 = 2.0;
pub(super) const GAP_RADIUS_STRIDE: usize = 7;
/// Strip gaps: length in radii (width: one radius); headings step by the golden ratio's
/// fraction of a half turn per gap and `GAP_HEADING_ROUND` per round.
pub(super) const GAP_STRIP_LENGTH: f64 = 4.0;
pub(super) const GAP_HEADING_STEP: f64 = 0.618_034;
pub(super) const GAP_HEADING_ROUND: f64 = 0.37;
/// Each round also removes one point in this many at random.
pub(super) const GAP_RANDOM_DIVISOR: usize = 10;
/// Independent rounds of artificial gaps (different seeds), pooled.
pub(super) const GAP_ROUNDS: usize = 4;
pub(super) const GAP_SEED: u64 = 0x6761_7073;
/// Weights tried in `[0, two_scale.max_weight]` ([`balanced_weight`]).
pub(super) const WEIGHT_STEPS: usize = 50;
/// The variances are calibrated so that this many predicted standard deviations cover
/// `two_scale.covered` of a distance bin's artificial-gap errors.
pub(super) const COVERED_SDS: f64 = 2.0;
/// The gap blend is calibrated on all training points up to this many (where the fine GP
/// fitted on all of them is reused for prediction), else on `CALIBRATION_WINDOWS` windows of
/// the `CALIBRATION_WINDOW_POINTS` points nearest to seeded centres: the fine GP's factor is
/// nearly dense within its taper radius, so its cost grows with the cube of a window's
/// points (docs/results/default-model/design-history.md).
pub(crate) const CALIBRATION_POINTS: usize = 40_000;
pub(super) const CALIBRATION_WINDOWS: usize = 8;
pub(super) const CALIBRATION_WINDOW_POINTS: usize = 2_500;
/// Knots up to which the coarse GP is conditioned on all of them at once; beyond, on
/// windows of `COARSE_WINDOW_BLOCKS` blocks, blended over `COARSE_RAMP_BLOCKS` either side
/// of their edges and conditioned on the knots within a further `COARSE_MARGIN_BLOCKS`.
pub(super) const COARSE_KNOTS: usize = 3_000;
/// Knots the coarse hyperparameters' multi-start search runs on before the best start
/// is refined on the stationary learner's `max_points` ([`CoarseTrend::learn`]).
pub(super) const COARSE_SCOUT_KNOTS: usize = 250;
pub(super) const COARSE_WINDOW_BLOCKS: f64 = 16.0;
pub(super) const COARSE_RAMP_BLOCKS: f64 = 2.0;
pub(super) const COARSE_MARGIN_BLOCKS: f64 = 4.0;
/// A knot weighs on the coarse trend within this many length-scales (the longer one):
/// beyond, its kernel is below exp(-18) = 1.5e-8 of the signal.
pub(super) const COARSE_REACH_LENGTHS: f64 = 6.0;
/// Lattice nodes per coarse length-scale (the shorter one) of [`CoarseField::at_all`].
pub(super) const LATTICE_PER_LENGTH: f64 = 8.0;
/// Side (nodes) of the chunks the lattice is evaluated in.
pub(super) const LATTICE_CHUNK: usize = 32;
/// Nodes a detached trend table may hold per knot its windows hold: a table on disk is
/// read by rectangle and never held, so it is made even where it outgrows the windows
/// (held, a table is made only where it is the smaller). Beyond, the windows are kept.
pub(super) const DETACHED_NODES_PER_KNOT: usize = 16;
/// Queries whose bounding box holds more lattice nodes than this many per query (and more
/// than `LATTICE_MIN_BOX`) are evaluated chunk by chunk: a few far queries must not size
/// a lattice over the space between them.
pub(super) const LATTICE_NODES_PER_QUERY: usize = 64;
pub(super) const LATTICE_MIN_BOX: usize = 1 << 16;
/// Lattice coordinates (in nodes) are clamped to this magnitude (2^40).
pub(super) const LATTICE_MAX_COORDINATE: f64 = 1_099_511_627_776.0;
/// Floor of the latent variance, as a fraction of the noise variance (or of the heights'
/// variance when that is larger): no cell with a value is certain.
pub(super) const MIN_LATENT_VARIANCE: f64 = 1e-6;
/// Block side (spacings) the map's points are thinned to for the tiles' reach across gaps:
/// on autzen's split as one map job (default tiles) the held-out MSE was 0.445 with 1, 0.544
/// with 2 and 0.590 with the coarse trend's 6 (docs/results/whole-map.md).
pub(super) const GAP_POINT_BLOCK: f64 = 1.0;
/// A tile's TIN reaches the map's thinned points within this many support radii of its points'
/// bounding box, farther where a gap needs it (`Vertices::of`).
pub(super) const KNOT_MARGIN_REACHES: f64 = 2.0;
/// Cell side of the index over the thinned points, in mean spacings of those points: a
/// tile's margin box spans tens of them.
pub(super) const GAP_INDEX_CELL: f64 = 8.0;
