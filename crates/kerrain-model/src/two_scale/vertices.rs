//! What a part's TIN interpolates between: its own points and, across gaps wider than its
//! buffer, the map's thinned points around it ([`Vertices::of`]).

use kerrain_geom::{KdTree, Xy};

use super::params::KNOT_MARGIN_REACHES;
use super::thinned::{HeldThinned, ThinnedPoints};
use super::TwoScaleFit;
use crate::ModelError;

/// What TIN interpolates between: the part's points (absolute `x, y` and denoised height)
/// with their latent variance, and, for a part of the map, the map's thinned points around
/// the part's bounding box after them (farther out where a gap needs it).
pub(super) struct Vertices {
    pub(super) xyz: Vec<[f64; 3]>,
    /// Latent variance at each point (the thinned points have none: they are reached only
    /// in gaps).
    pub(super) at_data: Vec<f64>,
    /// Local origin and index cell: the part's own when no knot joined it, so that TIN
    /// sees the same coordinates as the part's fine GP.
    pub(super) frame: Option<(Xy, f64)>,
    /// Deep in gaps, TIN through the thinned points alone (inside the part's box too): the
    /// same vertices for every tile that reaches the gap, so tiles agree there. Empty when
    /// no query is deep.
    pub(super) gap_vertices: Vec<[f64; 3]>,
    /// The part's support radius: deep-gap TIN takes over from 1 to 2 of them.
    pub(super) reach: f64,
}

/// Which of the map's thinned points a set of vertices reaches for.
#[derive(Clone, Copy, Debug)]
pub(super) enum Reach {
    /// None: the whole map, whose own points span every gap.
    Own,
    /// A part (tile) with this support radius: those beyond its box that its gaps need
    /// (the box of its points, or of its queries when it has none).
    Part(f64),
}

impl Vertices {
    /// `points` and, for a part of the map ([`Reach::Part`]), the map's thinned points
    /// outside the points' bounding box within a margin of it: twice the support radius,
    /// widened until every query in `deep` (farther than the support radius from the
    /// points) has its nearest thinned point within half the margin, so that TIN reaches
    /// across the gap.
    pub(super) fn of(
        fit: &TwoScaleFit,
        points: &[[f64; 3]],
        at_data: &[f64],
        deep: &[Xy],
        reach: Reach,
        frame: Option<(Xy, f64)>,
    ) -> Result<Self, ModelError> {
        let mut xyz = points.to_vec();
        let mut gap_vertices = Vec::new();
        let held;
        let knots: &dyn ThinnedPoints = match &fit.attached {
            Some(source) => source.as_ref(),
            None if fit.detached.is_some() => {
                return Err(ModelError::Thinned(
                    "the model's thinned points were detached and not attached back".into(),
                ))
            }
            None => {
                held = HeldThinned {
                    points: &fit.gap_points,
                    index: &fit.gap_index,
                };
                &held
            }
        };
        match reach {
            _ if knots.is_empty() => {}
            Reach::Own => {}
            Reach::Part(reach) => {
                let (lo, hi) = if points.is_empty() {
                    kerrain_geom::bounds(deep)
                } else {
                    kerrain_geom::bounds(points)
                };
                let within = |k: &[f64; 3], m: f64| {
                    k[0] >= lo[0] - m && k[0] <= hi[0] + m && k[1] >= lo[1] - m && k[1] <= hi[1] + m
                };
                // The thinned points within a margin of the box, in their own order.
                let around = |m: f64| knots.in_box([lo[0] - m, lo[1] - m], [hi[0] + m, hi[1] + m]);
                let outside = knots.len() - knots.count_in_box(lo, hi)?;
                // Each pass widens the margin.
                let mut margin = KNOT_MARGIN_REACHES * reach;
                // The thinned points within the final margin (for the gap TIN) and those of
                // them outside the box (joining the part's points).
                let (all, chosen) = loop {
                    let all = around(margin)?;
                    let chosen: Vec<[f64; 3]> =
                        all.iter().filter(|k| !within(k, 0.0)).copied().collect();
                    if deep.is_empty() || chosen.len() == outside {
                        break (all, chosen);
                    }
                    let xy: Vec<Xy> = chosen.iter().map(|k| [k[0], k[1]]).collect();
                    let tree = KdTree::new(&xy);
                    // The largest distance from a deep query to its nearest thinned point.
                    let farthest = deep.iter().fold(0.0, |far: f64, &q| {
                        far.max(tree.nearest(q).map_or(f64::INFINITY, |(_, d)| d))
                    });
                    if 2.0 * farthest <= margin {
                        break (all, chosen);
                    }
                    // No thinned point near at all: widen step by step rather than at once.
                    margin = if farthest.is_finite() {
                        (2.0 * farthest + reach).min(2.0 * margin.max(farthest))
                    } else {
                        2.0 * margin
                    };
                };
                xyz.extend(chosen);
                if !deep.is_empty() {
                    gap_vertices = all;
                }
            }
        }
        let frame = frame.filter(|_| xyz.len() == points.len());
        Ok(Self {
            xyz,
            at_data: at_data.to_vec(),
            frame,
            gap_vertices,
            reach: match reach {
                Reach::Part(r) => r,
                _ => f64::INFINITY,
            },
        })
    }
}
