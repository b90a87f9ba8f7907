//! The coarse trend: a plane plus a stationary GP on the knots' plane residuals
//! ([`CoarseTrend`]), learned on a sample of the knots ([`CoarseSample`]); conditioned per
//! window on large maps and read off a lattice in [`super::field`].

use faer::Par;
use kerrain_geom::{GridIndex, Xy};
use kerrain_gp::stationary::{fit_stationary, seeded_subset, StationaryFitOptions};
use kerrain_gp::{Posterior, SeCov, SeHyper, SolverKind};

use super::knots::{fit_plane, knot_plane, plane_at};
use super::params::*;
use crate::ModelError;

/// A plane plus a stationary GP conditioned on the knots. Saved as its parts, the index
/// rebuilt from the knots on load.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(into = "TrendParts", from = "TrendParts")]
pub(super) struct CoarseTrend {
    pub(super) index: GridIndex,
    pub(super) plane: [f64; 3],
    pub(super) hyper: SeHyper,
    pub(super) alpha: Vec<f64>,
    pub(super) reach: f64,
}

/// What learning the coarse hyperparameters needs of the knots: how many there are and
/// their plane residuals at the two seeded subsets the search runs on (the scouting one,
/// and the full one of the stationary learner's `max_points`). Taken once from the knots,
/// so that the knots need not be held while the hyperparameters are learned.
pub(super) struct CoarseSample {
    count: usize,
    scout: (Vec<Xy>, Vec<f64>),
    refine: (Vec<Xy>, Vec<f64>),
}

impl CoarseSample {
    pub(super) fn of(knots: &[Xy], z: &[f64]) -> Self {
        let plane = if knots.len() < 3 {
            [0.0; 3]
        } else {
            fit_plane(knots, z)
        };
        let subset = |opts: &StationaryFitOptions| -> (Vec<Xy>, Vec<f64>) {
            seeded_subset(knots.len(), opts.max_points, opts.seed)
                .into_iter()
                .map(|i| {
                    let (p, v) = (knots[i], z[i]);
                    (p, v - plane[0] - plane[1] * p[0] - plane[2] * p[1])
                })
                .unzip()
        };
        Self {
            count: knots.len(),
            scout: subset(&scout_options()),
            refine: subset(&StationaryFitOptions::default()),
        }
    }

    pub(super) fn count(&self) -> usize {
        self.count
    }
}

/// The coarse search's scouting options: every start, on [`COARSE_SCOUT_KNOTS`] knots.
fn scout_options() -> StationaryFitOptions {
    StationaryFitOptions {
        max_points: COARSE_SCOUT_KNOTS,
        ..Default::default()
    }
}

impl CoarseTrend {
    /// Hyperparameters of the GP on the knots' plane residuals (of `sample`), and how many
    /// likelihood evaluations learning them took.
    pub(super) fn learn(
        sample: &CoarseSample,
        block: f64,
        par: Par,
    ) -> Result<(SeHyper, usize), ModelError> {
        if sample.count < 3 {
            let flat = SeHyper {
                signal_var: 1e-12,
                length_scales: [block, block],
                noise_var: 1e-12,
            };
            return Ok((flat, 0));
        }
        // Every start on a scouting subset, then only the best one on the full subset:
        // each likelihood evaluation costs the cube of the points, and most evaluations
        // of a multi-start search are spent in basins that lose.
        let (sxy, sr) = &sample.scout;
        let first = fit_stationary(sxy, sr, block, &scout_options(), par)?;
        if sample.count <= COARSE_SCOUT_KNOTS {
            return Ok((first.hyper, first.evaluations));
        }
        // The scouting subset is the first part of this one (the same seeded shuffle).
        let refine = StationaryFitOptions {
            starts: vec![first.hyper],
            ..Default::default()
        };
        let (sxy, sr) = &sample.refine;
        let fit = fit_stationary(sxy, sr, block, &refine, par)?;
        Ok((fit.hyper, first.evaluations + fit.evaluations))
    }

    /// The plane through the knots plus the GP conditioned on their plane residuals.
    pub(super) fn condition(knots: &[Xy], z: &[f64], hyper: SeHyper) -> Result<Self, ModelError> {
        Self::condition_on_plane(knots, z, hyper, knot_plane(knots, z))
    }

    pub(super) fn condition_on_plane(
        knots: &[Xy],
        z: &[f64],
        hyper: SeHyper,
        plane: [f64; 3],
    ) -> Result<Self, ModelError> {
        let r: Vec<f64> = knots
            .iter()
            .zip(z)
            .map(|(p, v)| v - plane_at(&plane, *p))
            .collect();
        let factor = SolverKind::Dense.factorize(&SeCov { xy: knots, hyper }, Par::Seq)?;
        let alpha = Posterior::new(factor, &r).alpha().to_vec();
        // Beyond `COARSE_REACH_LENGTHS` length-scales a knot is ignored.
        let reach = COARSE_REACH_LENGTHS * hyper.length_scales[0].max(hyper.length_scales[1]);
        Ok(TrendParts {
            knots: knots.to_vec(),
            plane,
            hyper,
            alpha,
            reach,
        }
        .into())
    }

    pub(super) fn at(&self, q: Xy) -> f64 {
        let pts = self.index.points();
        let kernel = self.hyper.kernel();
        let mut gp = 0.0;
        self.index.for_each_within(q, self.reach, |j, _| {
            gp += kernel.at([q[0] - pts[j][0], q[1] - pts[j][1]]) * self.alpha[j];
        });
        plane_at(&self.plane, q) + gp
    }

    pub(super) fn at_all(&self, qs: &[Xy]) -> Vec<f64> {
        qs.iter().map(|&q| self.at(q)).collect()
    }

    /// The trend at every node `(us[a], vs[b])` of a lattice (local frame), row-major by
    /// `b`. The squared-exponential kernel factorises over the axes, so the knots' sum is
    /// `Ex diag(alpha) Eyᵀ`: one exponential per knot and lattice line instead of one per
    /// knot and node. Every knot counts (no reach: beyond it each adds less than 1.5e-8
    /// of the signal variance per unit of its weight).
    pub(super) fn on_lattice(&self, us: &[f64], vs: &[f64]) -> Vec<f64> {
        let pts = self.index.points();
        let [l1, l2] = self.hyper.length_scales;
        let factors = |ts: &[f64], axis: usize, l: f64, weights: Option<&[f64]>| {
            let c = -0.5 / (l * l);
            let mut e = Vec::with_capacity(ts.len() * pts.len());
            for &t in ts {
                e.extend(pts.iter().enumerate().map(|(j, p)| {
                    let w = weights.map_or(1.0, |a| a[j]);
                    w * kerrain_gp::exp::exp(c * (t - p[axis]).powi(2))
                }));
            }
            e
        };
        let n = pts.len();
        let ex = factors(us, 0, l1, Some(&self.alpha));
        let ey = factors(vs, 1, l2, None);
        let mut out = Vec::with_capacity(us.len() * vs.len());
        for (b, &v) in vs.iter().enumerate() {
            let row_y = &ey[b * n..(b + 1) * n];
            for (a, &u) in us.iter().enumerate() {
                let row_x = &ex[a * n..(a + 1) * n];
                let sum = dot(row_x, row_y);
                out.push(plane_at(&self.plane, [u, v]) + self.hyper.signal_var * sum);
            }
        }
        out
    }
}

/// What a [`CoarseTrend`] is made of: its knots (not their index), plane, hyperparameters,
/// weights and reach.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TrendParts {
    knots: Vec<Xy>,
    plane: [f64; 3],
    hyper: SeHyper,
    alpha: Vec<f64>,
    reach: f64,
}

impl From<TrendParts> for CoarseTrend {
    fn from(p: TrendParts) -> Self {
        Self {
            index: GridIndex::new(&p.knots, p.reach.max(1e-9)),
            plane: p.plane,
            hyper: p.hyper,
            alpha: p.alpha,
            reach: p.reach,
        }
    }
}

impl From<CoarseTrend> for TrendParts {
    fn from(t: CoarseTrend) -> Self {
        Self {
            knots: t.index.points().to_vec(),
            plane: t.plane,
            hyper: t.hyper,
            alpha: t.alpha,
            reach: t.reach,
        }
    }
}

/// `Σ x[j] y[j]` in four interleaved partial sums (lanes a vector unit adds at once),
/// combined in a fixed order: the same bits for the same slices, whatever called it.
fn dot(x: &[f64], y: &[f64]) -> f64 {
    const LANES: usize = 4;
    let mut acc = [0.0; LANES];
    let (xc, yc) = (x.chunks_exact(LANES), y.chunks_exact(LANES));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for k in 0..LANES {
            acc[k] += a[k] * b[k];
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| a * b).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}
