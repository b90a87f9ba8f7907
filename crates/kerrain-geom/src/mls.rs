//! Multi-level surface reduction: the paper's campus map kept, per 10 cm cell, only the
//! lowest level of a multi-level surface map, which drops tree tops and ceilings.
//!
//! Streaming: points arrive in chunks ([`MlsReducer::push`]); memory is one small list of
//! levels per occupied cell, whatever the input size. Within a cell the points split into
//! levels wherever the vertical gap between consecutive heights exceeds `level_gap`; the
//! output is the lowest point of the lowest level (a real measurement, not a cell centre).
//! Without `level_gap` the lowest point of the cell is kept.

use std::collections::HashMap;

/// A vertical run of points in one cell: `[bottom, top]` and its lowest point.
#[derive(Clone, Copy, Debug)]
struct Level {
    bottom: f64,
    top: f64,
    lowest: [f64; 3],
}

pub struct MlsReducer {
    cell: f64,
    origin: [f64; 2],
    level_gap: Option<f64>,
    cells: HashMap<(i64, i64), Vec<Level>>,
}

impl MlsReducer {
    /// Cells of side `cell` aligned to `origin`.
    pub fn new(cell: f64, origin: [f64; 2], level_gap: Option<f64>) -> Self {
        Self {
            cell,
            origin,
            level_gap,
            cells: HashMap::new(),
        }
    }

    pub fn push(&mut self, points: &[[f64; 3]]) {
        for &p in points {
            let key = (
                ((p[0] - self.origin[0]) / self.cell).floor() as i64,
                ((p[1] - self.origin[1]) / self.cell).floor() as i64,
            );
            let levels = self.cells.entry(key).or_default();
            let Some(gap) = self.level_gap else {
                match levels.first_mut() {
                    Some(l) if l.lowest[2] <= p[2] => {}
                    Some(l) => l.lowest = p,
                    None => levels.push(Level {
                        bottom: p[2],
                        top: p[2],
                        lowest: p,
                    }),
                }
                continue;
            };
            // Merge the point into every level it touches within `gap`; levels it
            // bridges become one.
            let mut merged = Level {
                bottom: p[2],
                top: p[2],
                lowest: p,
            };
            levels.retain(|l| {
                let touches = p[2] >= l.bottom - gap && p[2] <= l.top + gap;
                if touches {
                    merged.bottom = merged.bottom.min(l.bottom);
                    merged.top = merged.top.max(l.top);
                    if l.lowest[2] < merged.lowest[2] {
                        merged.lowest = l.lowest;
                    }
                }
                !touches
            });
            levels.push(merged);
        }
    }

    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// The lowest point of each cell's lowest level, ordered by cell (row-major from the
    /// origin) so that the output does not depend on the input order of the chunks.
    pub fn finish(self) -> Vec<[f64; 3]> {
        let mut out: Vec<((i64, i64), [f64; 3])> = self
            .cells
            .into_iter()
            .map(|(k, levels)| {
                let lowest = levels
                    .iter()
                    .min_by(|a, b| a.bottom.total_cmp(&b.bottom))
                    .expect("a cell has a level");
                ((k.1, k.0), lowest.lowest)
            })
            .collect();
        out.sort_by_key(|e| e.0);
        out.into_iter().map(|e| e.1).collect()
    }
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
        let mut r = MlsReducer::new(0.1, [0.0, 0.0], Some(0.5));
        r.push(&pts[..3]);
        r.push(&pts[3..]);
        assert_eq!(r.cells(), 2);
        assert_eq!(r.finish(), vec![[0.04, 0.04, 0.0], [0.15, 0.05, 1.0]]);
    }

    #[test]
    fn a_bridging_point_merges_levels_and_no_gap_keeps_the_lowest_point() {
        let mut r = MlsReducer::new(1.0, [0.0, 0.0], Some(0.5));
        // 2.0 and 1.0 start as two levels; 1.5 bridges them; -1.0 is a level below.
        r.push(&[[0.5, 0.5, 2.0], [0.5, 0.5, 1.0], [0.5, 0.5, 1.5]]);
        r.push(&[[0.5, 0.5, -1.0]]);
        assert_eq!(r.finish(), vec![[0.5, 0.5, -1.0]]);
        let mut r = MlsReducer::new(1.0, [0.0, 0.0], None);
        r.push(&[[0.5, 0.5, 2.0], [0.6, 0.5, 1.0], [0.7, 0.5, 1.5]]);
        assert_eq!(r.finish(), vec![[0.6, 0.5, 1.0]]);
    }
}
