//! Artificial gaps cut into a training set, and the errors of TIN, the coarse trend and
//! the bent TIN at the removed points, by distance bin.

use kerrain_geom::{GridIndex, Xy};
use kerrain_gp::stationary::seeded_subset;
use kerrain_gp::SeHyper;
use kerrain_interp::Tin;

use super::coarse::CoarseTrend;
use super::knots::block_knots;
use super::params::*;
use crate::config::TwoScaleConfig;
use crate::{ModelError, TrainingSet};

/// How an artificial gap removed a point (or kept it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GapShape {
    Kept,
    /// One of the points removed at random.
    Random,
    Disc,
    /// A strip like a scan shadow.
    Strip,
}

impl GapShape {
    /// The removed point's group within its round (the weights count each group the same).
    fn group(self) -> usize {
        match self {
            GapShape::Kept => unreachable!("kept points are not scored"),
            GapShape::Random => 0,
            GapShape::Disc => 1,
            GapShape::Strip => 2,
        }
    }
}

/// One removed point of an artificial gap: its distance to the kept points, the errors of
/// TIN, of the coarse trend and of the bent TIN there, and its group — which round of which
/// window, and which shape (random, disc or strip) removed it.
#[derive(Clone, Copy)]
pub(super) struct GapError {
    pub(super) distance: f64,
    pub(super) tin: f64,
    pub(super) coarse: f64,
    pub(super) bent: f64,
    pub(super) group: usize,
}

/// The artificial gaps' errors the gap blend is fitted on: its weights on gaps up to
/// `two_scale.largest_gap`, its variances on gaps up to `two_scale.largest_variance_gap`
/// (the same errors where the two are equal). Both sets are cut from the same seeds.
pub(super) struct GapSets {
    pub(super) weights: GapBins,
    /// The variances' own errors, where their gaps differ from the weights'.
    pub(super) own_variance: Option<GapBins>,
}

impl GapSets {
    pub(super) fn new(t: &TwoScaleConfig) -> Self {
        Self {
            weights: GapBins::new(t.largest_gap),
            own_variance: (t.largest_variance_gap != t.largest_gap)
                .then(|| GapBins::new(t.largest_variance_gap)),
        }
    }

    /// The errors the variances are calibrated on.
    pub(super) fn for_variances(&self) -> &GapBins {
        self.own_variance.as_ref().unwrap_or(&self.weights)
    }

    /// [`GapBins::collect`] into each set.
    pub(super) fn collect(
        &mut self,
        train: &TrainingSet,
        denoised: &[f64],
        block: f64,
        hyper: &SeHyper,
        seed: u64,
    ) -> Result<(), ModelError> {
        self.weights.collect(train, denoised, block, hyper, seed)?;
        if let Some(v) = &mut self.own_variance {
            v.collect(train, denoised, block, hyper, seed)?;
        }
        Ok(())
    }

    /// Adds `other`'s errors after this one's ([`GapBins::append`]); both come from the
    /// same config, so both hold a variance set or neither does.
    pub(super) fn append(&mut self, other: GapSets) {
        self.weights.append(other.weights);
        match (&mut self.own_variance, other.own_variance) {
            (Some(mine), Some(theirs)) => mine.append(theirs),
            (None, None) => {}
            _ => unreachable!("gap sets of two configs"),
        }
    }
}

/// Artificial-gap errors by distance bin.
pub(super) struct GapBins {
    pub(super) bins: Vec<Vec<GapError>>,
    /// Rounds collected so far (each with its own group ids).
    pub(super) rounds: usize,
    /// The largest gap's radius as a fraction of a set's bounding-box diagonal.
    largest: f64,
}

impl GapBins {
    /// Adds `other`'s errors after this one's, its groups renumbered after this one's.
    pub(super) fn append(&mut self, other: GapBins) {
        let offset = 3 * self.rounds;
        for (mine, theirs) in self.bins.iter_mut().zip(other.bins) {
            mine.extend(theirs.into_iter().map(|g| GapError {
                group: g.group + offset,
                ..g
            }));
        }
        self.rounds += other.rounds;
    }

    pub(super) fn new(largest: f64) -> Self {
        Self {
            bins: vec![Vec::new(); BIN_EDGES.len() - 1],
            rounds: 0,
            largest,
        }
    }

    /// Cuts the artificial gaps (drawn from `seed`) into `train` and records the errors of TIN through the
    /// remaining `denoised` heights and of the coarse trend re-conditioned on the
    /// remaining knots (hyperparameters `hyper`).
    pub(super) fn collect(
        &mut self,
        train: &TrainingSet,
        denoised: &[f64],
        block: f64,
        hyper: &SeHyper,
        seed: u64,
    ) -> Result<(), ModelError> {
        let xy = train.index.points();
        let n = xy.len();
        let s = train.spacing;
        // The largest gap follows this set's own size (a window's, not the map's).
        let (lo, hi) = kerrain_geom::bounds(xy);
        let extent = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
        let smallest = GAP_SMALLEST_SPACINGS * s;
        let (r0, r1) = (smallest, (self.largest * extent).max(smallest));
        for round in 0..GAP_ROUNDS {
            let seed = seed.wrapping_add(2 * round as u64);
            let mut removed = vec![GapShape::Kept; n];
            for i in seeded_subset(n, n / GAP_RANDOM_DIVISOR, seed) {
                removed[i] = GapShape::Random;
            }
            // `seeded_subset` is sorted (the training set's order, by x): the radii are
            // permuted (a stride coprime with the count) so that size and position are
            // unrelated. Every other gap is a strip `GAP_STRIP_LENGTH` r long and r wide at a
            // heading scattered by the golden ratio, the shape of a scan shadow.
            for (k, &c) in seeded_subset(n, GAP_DISCS.min(n), seed.wrapping_add(1))
                .iter()
                .enumerate()
            {
                let step = (GAP_RADIUS_STRIDE * k + round) % GAP_DISCS;
                let radius = r0 * (r1 / r0).powf(step as f64 / (GAP_DISCS - 1) as f64);
                let turn = k as f64 * GAP_HEADING_STEP + round as f64 * GAP_HEADING_ROUND;
                let heading = std::f64::consts::PI * (turn % 1.0);
                let (cos, sin) = (heading.cos(), heading.sin());
                let strip = k % 2 == 1;
                // A strip's corners lie within 2.06 r of its centre.
                let reach = if strip { 2.1 * radius } else { radius };
                let (half_length, half_width) = (0.5 * GAP_STRIP_LENGTH * radius, 0.5 * radius);
                let centre = xy[c];
                train.index.for_each_within(centre, reach, |j, _| {
                    let (dx, dy) = (xy[j][0] - centre[0], xy[j][1] - centre[1]);
                    let inside = !strip
                        || ((dx * cos + dy * sin).abs() <= half_length
                            && (dy * cos - dx * sin).abs() <= half_width);
                    if inside {
                        removed[j] = if strip {
                            GapShape::Strip
                        } else {
                            GapShape::Disc
                        };
                    }
                });
            }
            let kept: Vec<usize> = (0..n).filter(|&i| removed[i] == GapShape::Kept).collect();
            let gone: Vec<usize> = (0..n).filter(|&i| removed[i] != GapShape::Kept).collect();
            if kept.len() < 3 || gone.is_empty() {
                continue;
            }
            let kxy: Vec<Xy> = kept.iter().map(|&i| xy[i]).collect();
            let kz: Vec<f64> = kept.iter().map(|&i| train.z[i]).collect();
            let kdenoised: Vec<f64> = kept.iter().map(|&i| denoised[i]).collect();
            let kindex = GridIndex::new(&kxy, s);
            let qxy: Vec<Xy> = gone.iter().map(|&i| xy[i]).collect();
            let triangulated = Tin::new(&kindex, &kdenoised);
            let (knots, knot_z) = block_knots(&kxy, &kz, block);
            let trend = CoarseTrend::condition(&knots, &knot_z, *hyper)?;
            let coarse = trend.at_all(&qxy);
            let (tin, linear_coarse) = triangulated.predict_pair(&trend.at_all(&kxy), &qxy);
            for (k, &i) in gone.iter().enumerate() {
                let d = kindex.nearest(xy[i]).map_or(0.0, |(_, d)| d);
                let b = (BIN_EDGES.partition_point(|&e| e <= d / s) - 1).min(BIN_EDGES.len() - 2);
                self.bins[b].push(GapError {
                    distance: d,
                    tin: tin[k] - train.z[i],
                    coarse: coarse[k] - train.z[i],
                    bent: tin[k] + coarse[k] - linear_coarse[k] - train.z[i],
                    group: 3 * self.rounds + removed[i].group(),
                });
            }
            self.rounds += 1;
        }
        Ok(())
    }
}
