//! Multi-level surface reduction: the paper's campus map kept, per 10 cm cell, only the
//! lowest level of a multi-level surface map, which drops tree tops and ceilings.
//!
//! Streaming: points arrive in chunks ([`MlsReducer::push`]); memory is one small list of
//! levels per occupied cell, whatever the input size (the median also keeps every height
//! of a level, so its memory grows with the points). Within a cell the points split into
//! levels wherever the vertical gap between consecutive heights exceeds `level_gap`; the
//! output is one point per cell from its lowest level: its lowest point (default), the
//! mean of its points, or their median height ([`MlsStatistic`]). Without `level_gap` the
//! whole cell is one level.

use std::collections::HashMap;

use crate::{GridIndex, Xy};

/// What a cell's lowest level reduces to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MlsStatistic {
    /// The mean position and height of the level's points: the surface patch of a
    /// multi-level surface map (Triebel et al.), unbiased under symmetric noise on a
    /// horizontal patch, but halfway up a wall whose points form one level.
    Mean,
    /// The median height at the level's mean position (robust to a few outliers).
    Median,
    /// The level's lowest point, a real measurement; biased low by about
    /// `sigma_noise * E[min of k standard normals]` where a cell holds `k` noisy points.
    #[default]
    Lowest,
}

/// A vertical run of points in one cell: `[bottom, top]`, its lowest point, and the sums
/// its mean needs (heights too for the median).
#[derive(Clone, Debug)]
struct Level {
    bottom: f64,
    top: f64,
    lowest: [f64; 3],
    count: u64,
    sum: [f64; 3],
    heights: Vec<f64>,
}

impl Level {
    fn of(p: [f64; 3], statistic: MlsStatistic) -> Self {
        Self {
            bottom: p[2],
            top: p[2],
            lowest: p,
            count: 1,
            sum: p,
            heights: if statistic == MlsStatistic::Median {
                vec![p[2]]
            } else {
                Vec::new()
            },
        }
    }

    fn absorb(&mut self, other: Level) {
        self.bottom = self.bottom.min(other.bottom);
        self.top = self.top.max(other.top);
        if other.lowest[2] < self.lowest[2] {
            self.lowest = other.lowest;
        }
        self.count += other.count;
        for k in 0..3 {
            self.sum[k] += other.sum[k];
        }
        self.heights.extend(other.heights);
    }

    fn reduced(mut self, statistic: MlsStatistic) -> [f64; 3] {
        let n = self.count as f64;
        let mean = [self.sum[0] / n, self.sum[1] / n, self.sum[2] / n];
        match statistic {
            MlsStatistic::Lowest => self.lowest,
            MlsStatistic::Mean => mean,
            MlsStatistic::Median => {
                self.heights.sort_by(f64::total_cmp);
                let m = self.heights.len();
                let z = if m % 2 == 1 {
                    self.heights[m / 2]
                } else {
                    0.5 * (self.heights[m / 2 - 1] + self.heights[m / 2])
                };
                [mean[0], mean[1], z]
            }
        }
    }
}

pub struct MlsReducer {
    cell: f64,
    origin: [f64; 2],
    level_gap: Option<f64>,
    statistic: MlsStatistic,
    cells: HashMap<(i64, i64), Vec<Level>>,
}

impl MlsReducer {
    /// Cells of side `cell` aligned to `origin`, each reduced to `statistic` of its lowest
    /// level.
    pub fn new(
        cell: f64,
        origin: [f64; 2],
        level_gap: Option<f64>,
        statistic: MlsStatistic,
    ) -> Self {
        Self {
            cell,
            origin,
            level_gap,
            statistic,
            cells: HashMap::new(),
        }
    }

    /// The cell (column, row) that `p` falls in.
    pub fn cell_of(&self, p: [f64; 3]) -> (i64, i64) {
        (
            ((p[0] - self.origin[0]) / self.cell).floor() as i64,
            ((p[1] - self.origin[1]) / self.cell).floor() as i64,
        )
    }

    pub fn push(&mut self, points: &[[f64; 3]]) {
        for &p in points {
            let key = self.cell_of(p);
            let levels = self.cells.entry(key).or_default();
            let point = Level::of(p, self.statistic);
            let Some(gap) = self.level_gap else {
                match levels.first_mut() {
                    Some(l) => l.absorb(point),
                    None => levels.push(point),
                }
                continue;
            };
            // Merge the point into every level it touches within `gap`; levels it
            // bridges become one.
            let mut merged = point;
            let mut kept = Vec::with_capacity(levels.len());
            for l in levels.drain(..) {
                if p[2] >= l.bottom - gap && p[2] <= l.top + gap {
                    merged.absorb(l);
                } else {
                    kept.push(l);
                }
            }
            kept.push(merged);
            *levels = kept;
        }
    }

    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// The statistic of each cell's lowest level, ordered by cell (row-major from the
    /// origin) so that the output does not depend on the input order of the chunks.
    pub fn finish(self) -> Vec<[f64; 3]> {
        let mut out = self.finish_keyed();
        out.sort_unstable_by_key(|e| e.0);
        out.into_iter().map(|e| e.1).collect()
    }

    /// The statistic of each cell's lowest level with its cell as (row, column), in no
    /// particular order: parts of a map reduced apart and ordered together give what
    /// [`MlsReducer::finish`] gives for the whole.
    pub fn finish_keyed(self) -> Vec<((i64, i64), [f64; 3])> {
        let statistic = self.statistic;
        self.cells
            .into_iter()
            .map(|(k, levels)| {
                let lowest = levels
                    .into_iter()
                    .min_by(|a, b| a.bottom.total_cmp(&b.bottom))
                    .expect("a cell has a level");
                ((k.1, k.0), lowest.reduced(statistic))
            })
            .collect()
    }
}

/// Which of `points` lie over another surface: those with a point more than `level_gap`
/// below them within `radius` in each of the four quadrants around them (true = over).
/// A cell's levels separate a canopy or a ceiling from the ground only where one cell holds
/// both; at 10 cm and a few points per m² most cells hold one point, and the ground under a
/// canopy lies in the cells around its returns. Lower points all around tell an overhang
/// from a step or a slope: below a step or down a plane, lower points lie on one side of a
/// line that misses the point, and such a half-plane misses at least one quadrant. The
/// upper part of a wall seen beside its foot also goes (lower wall points along it, the
/// ground on its open side), and so does a ridge narrower than `radius` that drops by more
/// than `level_gap` on both sides.
pub fn over_other_surfaces(points: &[[f64; 3]], level_gap: f64, radius: f64) -> Vec<bool> {
    over_other_surfaces_of(points, 0..points.len(), level_gap, radius)
}

/// [`over_other_surfaces`] for `points[targets]` alone, with all of `points` as their
/// neighbours: a band of a map with the points within `radius` of it.
pub fn over_other_surfaces_of(
    points: &[[f64; 3]],
    targets: std::ops::Range<usize>,
    level_gap: f64,
    radius: f64,
) -> Vec<bool> {
    let xy: Vec<Xy> = points.iter().map(|p| [p[0], p[1]]).collect();
    if xy.is_empty() || radius.is_nan() || radius <= 0.0 {
        return vec![false; targets.len()];
    }
    let index = GridIndex::new(&xy, radius);
    points[targets]
        .iter()
        .map(|p| {
            let mut quadrants = 0u8;
            index.for_each_within([p[0], p[1]], radius, |j, _| {
                let q = points[j];
                if q[2] < p[2] - level_gap {
                    let (east, north) = (q[0] >= p[0], q[1] >= p[1]);
                    quadrants |= 1 << (2 * north as u8 + east as u8);
                }
            });
            quadrants == 0b1111
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_lowest_level_and_drops_the_canopy() {
        // One cell: ground at 0-0.05, a canopy at 3-3.2, plus a second cell.
        let pts = [
            [0.01, 0.01, 3.1],
            [0.02, 0.02, 0.05],
            [0.03, 0.03, 3.2],
            [0.04, 0.04, 0.0],
            [0.05, 0.05, 3.0],
            [0.15, 0.05, 1.0],
        ];
        let mut r = MlsReducer::new(0.1, [0.0, 0.0], Some(0.5), MlsStatistic::Lowest);
        r.push(&pts[..3]);
        r.push(&pts[3..]);
        assert_eq!(r.cells(), 2);
        assert_eq!(r.finish(), vec![[0.04, 0.04, 0.0], [0.15, 0.05, 1.0]]);
    }

    #[test]
    fn the_mean_and_the_median_of_the_lowest_level() {
        let pts = [
            [0.0, 0.0, 0.0],
            [0.2, 0.0, 0.1],
            [0.4, 0.0, 0.5],
            [0.1, 0.1, 3.0],
        ];
        let reduce = |statistic| {
            let mut r = MlsReducer::new(1.0, [0.0, 0.0], Some(1.0), statistic);
            r.push(&pts);
            r.finish()
        };
        let mean = reduce(MlsStatistic::Mean)[0];
        assert!(
            (mean[0] - 0.2).abs() < 1e-12 && (mean[2] - 0.2).abs() < 1e-12,
            "{mean:?}"
        );
        assert!((reduce(MlsStatistic::Median)[0][2] - 0.1).abs() < 1e-12);
        assert_eq!(reduce(MlsStatistic::Lowest), vec![[0.0, 0.0, 0.0]]);
    }

    #[test]
    fn points_over_the_ground_all_around_are_over_another_surface_and_steps_are_not() {
        // Ground on a 0.3 m grid over 6 x 6 m: a canopy point at (1.55, 1.55) 3 m up, a
        // step of 1 m along x = 4.5 (the upper side east of it), a plane rising 0.6 m per
        // metre in y.
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (x, y) = (0.3 * i as f64, 0.3 * j as f64);
                let step = if x > 4.5 { 1.0 } else { 0.0 };
                pts.push([x, y, step + 0.6 * y]);
            }
        }
        pts.push([1.55, 1.55, 3.0 + 0.6 * 1.55]);
        let over = over_other_surfaces(&pts, 0.5, 0.9);
        assert!(over[pts.len() - 1], "the canopy point");
        assert_eq!(
            over.iter().filter(|o| **o).count(),
            1,
            "only the canopy point"
        );
        assert_eq!(over_other_surfaces(&pts, 0.5, 0.0), vec![false; pts.len()]);
    }

    #[test]
    fn a_bridging_point_merges_levels_and_no_gap_keeps_the_lowest_point() {
        let mut r = MlsReducer::new(1.0, [0.0, 0.0], Some(0.5), MlsStatistic::Lowest);
        // 2.0 and 1.0 start as two levels; 1.5 bridges them; -1.0 is a level below.
        r.push(&[[0.5, 0.5, 2.0], [0.5, 0.5, 1.0], [0.5, 0.5, 1.5]]);
        r.push(&[[0.5, 0.5, -1.0]]);
        assert_eq!(r.finish(), vec![[0.5, 0.5, -1.0]]);
        let mut r = MlsReducer::new(1.0, [0.0, 0.0], None, MlsStatistic::Lowest);
        r.push(&[[0.5, 0.5, 2.0], [0.6, 0.5, 1.0], [0.7, 0.5, 1.5]]);
        assert_eq!(r.finish(), vec![[0.6, 0.5, 1.0]]);
    }
}
