//! Tiles of a raster grid and the stitcher that blends them back.
//!
//! * [`Tiling`]: tiles aligned to the grid; each has a *core* (cells it owns), a *window*
//!   (core plus `overlap` cells on each side, clipped to the grid: the cells it predicts)
//!   and a *buffered extent* (window plus `buffer` metres: the points it learns from).
//!   Tiles are addressed by id (row-major), independent of each other.
//! * [`Stitcher`]: blends tile windows with weights that ramp linearly from the window edge
//!   over `2 * overlap` cells (the width of the band two neighbouring windows share, so each
//!   weight is about 1/2 on the core edge), normalised per cell — a partition of unity
//!   across every overlap.
//!   Mean: the weighted mean. Variance: the variance of the weighted mixture,
//!   `Σ w (var + (mean - blended)²)`, so disagreement between tiles raises the variance;
//!   NaN where a tile had no variance (the interpolation baselines).
//!
//! Pure: no I/O, no threads.

use kerrain_geom::RasterGrid;
use serde::{Deserialize, Serialize};

/// One tile: core and window as `[row0, row1) x [col0, col1)` of the full grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tile {
    pub id: usize,
    pub core: [usize; 4],
    pub window: [usize; 4],
    /// `[xmin, ymin, xmax, ymax]` of the points this tile uses.
    pub buffered: [f64; 4],
}

impl Tile {
    pub fn window_grid(&self, grid: &RasterGrid) -> RasterGrid {
        let [r0, r1, c0, c1] = self.window;
        grid.window(r0, r1, c0, c1)
    }

    pub fn holds(&self, p: [f64; 2]) -> bool {
        let b = &self.buffered;
        p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3]
    }
}

#[derive(Clone, Debug)]
pub struct Tiling {
    pub grid: RasterGrid,
    /// Core side in cells.
    pub core: usize,
    pub overlap: usize,
    /// Metres of points beyond each window.
    pub buffer: f64,
    pub tiles: Vec<Tile>,
}

impl Tiling {
    /// Cores of `core` x `core` cells (the last row and column take the remainder).
    pub fn new(grid: RasterGrid, core: usize, overlap: usize, buffer: f64) -> Self {
        let core = core.max(1);
        let mut tiles = Vec::new();
        let (nr, nc) = (grid.rows.div_ceil(core), grid.cols.div_ceil(core));
        for tr in 0..nr {
            for tc in 0..nc {
                let (r0, c0) = (tr * core, tc * core);
                let (r1, c1) = ((r0 + core).min(grid.rows), (c0 + core).min(grid.cols));
                let window = [
                    r0.saturating_sub(overlap),
                    (r1 + overlap).min(grid.rows),
                    c0.saturating_sub(overlap),
                    (c1 + overlap).min(grid.cols),
                ];
                let e = grid
                    .window(window[0], window[1], window[2], window[3])
                    .extent();
                tiles.push(Tile {
                    id: tiles.len(),
                    core: [r0, r1, c0, c1],
                    window,
                    buffered: [e[0] - buffer, e[1] - buffer, e[2] + buffer, e[3] + buffer],
                });
            }
        }
        Self {
            grid,
            core,
            overlap,
            buffer,
            tiles,
        }
    }

    /// The tiles row by row (north first), each row west to east.
    pub fn rows(&self) -> std::slice::Chunks<'_, Tile> {
        self.tiles.chunks(self.grid.cols.div_ceil(self.core).max(1))
    }

    /// The tiles whose windows meet the block `[r0, r1, c0, c1]` of the grid, by id.
    pub fn tiles_meeting(&self, block: [usize; 4]) -> impl Iterator<Item = &Tile> + '_ {
        let [b0, b1, d0, d1] = block;
        let (nr, nc) = (
            self.grid.rows.div_ceil(self.core),
            self.grid.cols.div_ceil(self.core),
        );
        // Windows reach `overlap` cells past their cores.
        let range = |lo: usize, hi: usize, n: usize| {
            let first = lo.saturating_sub(self.overlap) / self.core;
            let last = ((hi + self.overlap) / self.core).min(n.saturating_sub(1));
            first..last + 1
        };
        let (rows, cols) = (range(b0, b1, nr), range(d0, d1, nc));
        rows.flat_map(move |tr| cols.clone().map(move |tc| &self.tiles[tr * nc + tc]))
            .filter(move |t| {
                let [r0, r1, c0, c1] = t.window;
                r0 < b1 && b0 < r1 && c0 < d1 && d0 < c1
            })
    }

    /// Indices of `points` inside each tile's buffered extent (a point can be in several).
    pub fn assign(&self, points: &[[f64; 3]]) -> Vec<Vec<usize>> {
        let mut out = vec![Vec::new(); self.tiles.len()];
        let mut ids = Vec::new();
        for (i, p) in points.iter().enumerate() {
            self.tiles_holding(*p, &mut ids);
            for &t in &ids {
                out[t].push(i);
            }
        }
        out
    }

    /// The ids of the tiles whose buffered extent holds `p`, increasing, into `ids`.
    pub fn tiles_holding(&self, p: [f64; 3], ids: &mut Vec<usize>) {
        ids.clear();
        let res = self.grid.resolution;
        let span = self.core as f64 * res;
        let (nr, nc) = (
            self.grid.rows.div_ceil(self.core),
            self.grid.cols.div_ceil(self.core),
        );
        // A point can reach the cores within `overlap` cells plus `buffer` metres.
        let pad = self.overlap as f64 * res + self.buffer;
        let range = |lo: f64, hi: f64, n: usize| {
            let a = (lo / span).floor().max(0.0) as usize;
            let b = (hi / span).floor();
            (b >= 0.0).then(|| (a, (b as usize).min(n - 1)))
        };
        let x = p[0] - self.grid.left;
        let y = self.grid.top - p[1];
        let (Some((c0, c1)), Some((r0, r1))) =
            (range(x - pad, x + pad, nc), range(y - pad, y + pad, nr))
        else {
            return;
        };
        for tr in r0..=r1 {
            for tc in c0..=c1 {
                let t = &self.tiles[tr * nc + tc];
                if t.holds([p[0], p[1]]) {
                    ids.push(t.id);
                }
            }
        }
    }
}

/// Blends tile windows one block of the raster at a time: [`Stitcher::start_block`]
/// names the block, [`Stitcher::add`] adds the part of each tile's window inside it (every
/// tile that reaches the block, in increasing id), and [`Stitcher::cells`] hands back the
/// block's cells. What is held is one block, not the raster's width; each cell gets the
/// same tiles in the same order whatever the blocks.
pub struct Stitcher {
    grid: RasterGrid,
    overlap: usize,
    /// The block: rows `r0..r1`, columns `c0..c1`; the accumulators cover it row-major.
    block: [usize; 4],
    weight: Vec<f64>,
    mean: Vec<f64>,
    second: Vec<f64>,
    /// The first tile's mean at each held cell (NaN: none yet), for the disagreements
    /// (tiles give f32 means).
    first: Vec<f32>,
    /// Whether the first tile had data within the support radius of the held cell.
    first_near: Vec<bool>,
    /// |mean difference| between two tiles at one cell, before blending: at every overlap
    /// cell, and where both tiles had data within the support radius.
    all: Disagreements,
    near_data: Disagreements,
}

/// Differences of two tiles' means at overlap cells (m): the largest, and all of them
/// counted in bins of `DISAGREEMENT_BINS_PER_OCTAVE` per octave from
/// `DISAGREEMENT_SMALLEST` m (bin 0: anything smaller).
#[derive(Clone, Debug, Default)]
pub struct Disagreements {
    max: f64,
    bins: Vec<u64>,
}

impl Disagreements {
    fn record(&mut self, d: f64) {
        self.max = self.max.max(d);
        let bin = disagreement_bin(d);
        if self.bins.len() <= bin {
            self.bins.resize(bin + 1, 0);
        }
        self.bins[bin] += 1;
    }

    /// The largest difference (m); 0 without overlaps.
    pub fn max(&self) -> f64 {
        self.max
    }

    /// The `q` quantile of the differences (m): the upper edge of the histogram bin it
    /// falls in (at most 4.4 % above it), never above the largest difference; 0 without
    /// overlaps.
    pub fn quantile(&self, q: f64) -> f64 {
        let total: u64 = self.bins.iter().sum();
        let target = (q * total as f64).ceil() as u64;
        let mut seen = 0;
        for (bin, &count) in self.bins.iter().enumerate() {
            seen += count;
            if seen >= target.max(1) {
                let edge =
                    DISAGREEMENT_SMALLEST * (bin as f64 / DISAGREEMENT_BINS_PER_OCTAVE).exp2();
                return edge.min(self.max);
            }
        }
        0.0
    }
}

/// Resolution of [`Disagreements::quantile`]: 16 bins per octave, 4.4 % wide.
const DISAGREEMENT_BINS_PER_OCTAVE: f64 = 16.0;
const DISAGREEMENT_SMALLEST: f64 = 1e-6;

fn disagreement_bin(d: f64) -> usize {
    if d <= DISAGREEMENT_SMALLEST {
        0
    } else {
        1 + (DISAGREEMENT_BINS_PER_OCTAVE * (d / DISAGREEMENT_SMALLEST).log2()).min(4096.0) as usize
    }
}

impl Stitcher {
    /// A stitcher of `grid` with no block yet.
    pub fn new(grid: RasterGrid, overlap: usize) -> Self {
        Self {
            grid,
            overlap,
            block: [0; 4],
            weight: Vec::new(),
            mean: Vec::new(),
            second: Vec::new(),
            first: Vec::new(),
            first_near: Vec::new(),
            all: Disagreements::default(),
            near_data: Disagreements::default(),
        }
    }

    /// Starts the block `[r0, r1, c0, c1]` of the grid, nothing added yet (the
    /// disagreements carry on across blocks).
    pub fn start_block(&mut self, block: [usize; 4]) {
        let [r0, r1, c0, c1] = block;
        assert!(
            r0 <= r1 && r1 <= self.grid.rows && c0 <= c1 && c1 <= self.grid.cols,
            "a block of the grid"
        );
        self.block = block;
        let n = (r1 - r0) * (c1 - c0);
        for v in [&mut self.weight, &mut self.mean, &mut self.second] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.first.clear();
        self.first.resize(n, f32::NAN);
        self.first_near.clear();
        self.first_near.resize(n, false);
    }

    /// The blend weight of window cell `(r, c)` (window coordinates) of `tile`'s window:
    /// ramps linearly from the window edge over `2 * overlap` cells (the band it shares with
    /// its neighbour's window), except along the grid's own border, where no neighbour
    /// takes over.
    fn weight(&self, tile: &Tile, r: usize, c: usize) -> f64 {
        let ramp = |i: usize, n: usize, at_low_border: bool, at_high_border: bool| {
            if self.overlap == 0 {
                return 1.0;
            }
            let from_low = if at_low_border { usize::MAX } else { i };
            let from_high = if at_high_border {
                usize::MAX
            } else {
                n - 1 - i
            };
            let d = from_low.min(from_high) as f64 + 0.5;
            (d / (2 * self.overlap) as f64).min(1.0)
        };
        let [r0, r1, c0, c1] = tile.window;
        ramp(r, r1 - r0, r0 == 0, r1 == self.grid.rows)
            * ramp(c, c1 - c0, c0 == 0, c1 == self.grid.cols)
    }

    /// Adds the part inside the block of a tile's window values (row-major over the
    /// window; `NaN` = no value) and whether the tile had data within the support radius of
    /// each cell.
    pub fn add(&mut self, tile: &Tile, mean: &[f32], var: &[f32], near: &[bool]) {
        let [r0, r1, c0, c1] = tile.window;
        let [b0, b1, d0, d1] = self.block;
        let (cols, block_cols) = (c1 - c0, d1 - d0);
        for r in r0.max(b0)..r1.min(b1) {
            for c in c0.max(d0)..c1.min(d1) {
                let k = (r - r0) * cols + c - c0;
                if !mean[k].is_finite() {
                    continue;
                }
                let (m, v) = (mean[k] as f64, var[k] as f64);
                let w = self.weight(tile, r - r0, c - c0);
                let g = (r - b0) * block_cols + c - d0;
                let near = near.get(k).copied().unwrap_or(false);
                if self.first[g].is_finite() {
                    let d = (self.first[g] as f64 - m).abs();
                    self.all.record(d);
                    if near && self.first_near[g] {
                        self.near_data.record(d);
                    }
                } else {
                    self.first[g] = mean[k];
                    self.first_near[g] = near;
                }
                self.weight[g] += w;
                self.mean[g] += w * m;
                self.second[g] += w * (v + m * m);
            }
        }
    }

    /// The tiles' mean differences at every overlap cell, before blending.
    pub fn disagreements(&self) -> &Disagreements {
        &self.all
    }

    /// The same where both tiles had data within the support radius of the cell.
    pub fn near_data_disagreements(&self) -> &Disagreements {
        &self.near_data
    }

    /// `(mean, variance)` per cell of the block, row-major; `None` where no tile gave a
    /// value. The variance is NaN where a contributing tile had none (interpolation
    /// baselines).
    pub fn cells(&self) -> impl Iterator<Item = Option<(f64, f64)>> + '_ {
        (0..self.weight.len()).map(|g| {
            let w = self.weight[g];
            (w > 0.0).then(|| {
                let m = self.mean[g] / w;
                let v = self.second[g] / w - m * m;
                (m, if v.is_nan() { v } else { v.max(0.0) })
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stitcher of `grid` with the whole grid as its block.
    fn whole(grid: RasterGrid, overlap: usize) -> Stitcher {
        let mut s = Stitcher::new(grid, overlap);
        s.start_block([0, grid.rows, 0, grid.cols]);
        s
    }

    /// Two 5-cell tiles side by side (overlap 2), and a stitcher holding the first at 0 m
    /// with data near every cell; both tiles and the second's cell count are returned.
    fn second_of_two_tiles() -> (Stitcher, Tile, Tile, usize) {
        let grid = RasterGrid::covering([0.0, 0.0, 10.0, 1.0], 1.0);
        let tiling = Tiling::new(grid, 5, 2, 0.0);
        let mut stitcher = whole(grid, 2);
        let (a, b) = (tiling.tiles[0], tiling.tiles[1]);
        let n = a.window_grid(&grid).len();
        stitcher.add(&a, &vec![0.0; n], &vec![0.0; n], &vec![true; n]);
        let cells = b.window_grid(&grid).len();
        (stitcher, a, b, cells)
    }

    #[test]
    fn cells_far_from_one_tiles_data_are_left_out_of_the_near_data_disagreements() {
        let (mut stitcher, _, b, cells) = second_of_two_tiles();
        // Tile b differs by 1 m where it has data near and by 5 m where it has none.
        let near: Vec<bool> = (0..cells).map(|k| k % 2 == 0).collect();
        let mean: Vec<f32> = near.iter().map(|&n| if n { 1.0 } else { 5.0 }).collect();
        stitcher.add(&b, &mean, &vec![0.0; cells], &near);
        assert_eq!(stitcher.disagreements().max(), 5.0);
        assert_eq!(stitcher.near_data_disagreements().max(), 1.0);
    }

    #[test]
    fn the_disagreement_quantile_is_within_a_bin_of_the_true_one() {
        let (mut stitcher, a, b, cells) = second_of_two_tiles();
        let ramp: Vec<f32> = (0..cells).map(|k| 0.01 * (k + 1) as f32).collect();
        stitcher.add(&b, &ramp, &vec![0.0; cells], &vec![true; cells]);
        let overlap: Vec<f64> = (0..cells)
            .filter(|&k| b.window[2] + k < a.window[3])
            .map(|k| ramp[k] as f64)
            .collect();
        assert!(!overlap.is_empty());
        let max = overlap.iter().cloned().fold(0.0, f64::max);
        assert_eq!(stitcher.disagreements().max(), max);
        assert_eq!(stitcher.near_data_disagreements().max(), max);
        let q = stitcher.disagreements().quantile(0.5);
        let mut sorted = overlap.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[(sorted.len() - 1) / 2];
        assert!(q >= median && q <= 1.045 * median, "{q} vs {median}");
        assert_eq!(stitcher.disagreements().quantile(1.0), max);
    }

    #[test]
    fn tiles_cover_the_grid_and_points_reach_every_buffered_tile() {
        let grid = RasterGrid::covering([0.0, 0.0, 10.0, 6.0], 1.0);
        let t = Tiling::new(grid, 4, 1, 0.5);
        assert_eq!(t.tiles.len(), 3 * 2);
        let mut owned = vec![0; grid.len()];
        for tile in &t.tiles {
            let [r0, r1, c0, c1] = tile.core;
            for r in r0..r1 {
                for c in c0..c1 {
                    owned[r * grid.cols + c] += 1;
                }
            }
        }
        assert!(owned.iter().all(|&n| n == 1));
        let pts = [[3.9, 2.5, 0.0], [9.9, 0.1, 0.0], [20.0, 20.0, 0.0]];
        let a = t.assign(&pts);
        for (id, tile) in t.tiles.iter().enumerate() {
            for (i, p) in pts.iter().enumerate() {
                assert_eq!(
                    a[id].contains(&i),
                    tile.holds([p[0], p[1]]),
                    "tile {id} point {i}"
                );
            }
        }
        assert!(a.iter().all(|v| !v.contains(&2)));
    }

    #[test]
    fn stitching_a_constant_field_is_exact_and_weights_are_a_partition_of_unity() {
        let grid = RasterGrid::covering([0.0, 0.0, 9.0, 9.0], 1.0);
        let tiling = Tiling::new(grid, 3, 2, 0.0);
        let mut s = whole(grid, 2);
        for t in &tiling.tiles {
            let n = t.window_grid(&grid).len();
            s.add(t, &vec![2.5; n], &vec![0.25; n], &vec![true; n]);
        }
        assert_eq!(s.disagreements().max(), 0.0);
        for v in s.cells() {
            let (m, var) = v.unwrap();
            assert!((m - 2.5).abs() < 1e-12 && (var - 0.25).abs() < 1e-12);
        }
        // Two tiles disagreeing: the mixture variance grows.
        let tiling = Tiling::new(RasterGrid::covering([0.0, 0.0, 4.0, 2.0], 1.0), 2, 1, 0.0);
        let mut s = whole(tiling.grid, 1);
        for (k, t) in tiling.tiles.iter().enumerate() {
            let n = t.window_grid(&tiling.grid).len();
            s.add(t, &vec![k as f32; n], &vec![0.0; n], &vec![true; n]);
        }
        assert_eq!(s.disagreements().max(), 1.0);
        assert!(s.cells().any(|v| v.unwrap().1 > 0.0));
    }

    /// Blocks stitched one after the other, each from the tiles that meet it, give the
    /// cells and the disagreements of one block over the whole grid, bit for bit.
    #[test]
    fn blocks_stitched_apart_equal_the_whole() {
        let grid = RasterGrid::covering([0.0, 0.0, 11.0, 10.0], 1.0);
        let tiling = Tiling::new(grid, 3, 1, 0.0);
        let value = |t: &Tile| {
            let n = t.window_grid(&grid).len();
            let m: Vec<f32> = (0..n)
                .map(|k| ((t.id * 7 + k) as f32 * 0.37).sin())
                .collect();
            let near: Vec<bool> = (0..n).map(|k| !(k + t.id).is_multiple_of(3)).collect();
            (m, vec![0.5; n], near)
        };
        let mut all = whole(grid, 1);
        for t in &tiling.tiles {
            let (m, v, near) = value(t);
            all.add(t, &m, &v, &near);
        }
        let want: Vec<Option<(f64, f64)>> = all.cells().collect();
        for (height, width) in [(1, 1), (2, 5), (4, 3), (10, 11), (7, 20)] {
            let mut blocks = Stitcher::new(grid, 1);
            let mut got = vec![None; grid.len()];
            for r0 in (0..grid.rows).step_by(height) {
                for c0 in (0..grid.cols).step_by(width) {
                    let block = [
                        r0,
                        (r0 + height).min(grid.rows),
                        c0,
                        (c0 + width).min(grid.cols),
                    ];
                    blocks.start_block(block);
                    for t in tiling.tiles_meeting(block) {
                        let (m, v, near) = value(t);
                        blocks.add(t, &m, &v, &near);
                    }
                    let w = block[3] - c0;
                    for (k, cell) in blocks.cells().enumerate() {
                        got[(r0 + k / w) * grid.cols + c0 + k % w] = cell;
                    }
                }
            }
            assert_eq!(got, want, "blocks of {height} x {width}");
            for (d, w) in [
                (blocks.disagreements(), all.disagreements()),
                (
                    blocks.near_data_disagreements(),
                    all.near_data_disagreements(),
                ),
            ] {
                assert_eq!(d.max(), w.max());
                assert_eq!(d.quantile(0.5), w.quantile(0.5));
                assert_eq!(d.quantile(0.99), w.quantile(0.99));
            }
        }
        assert!(all.disagreements().max() > 0.0 && all.near_data_disagreements().max() > 0.0);
    }
}
