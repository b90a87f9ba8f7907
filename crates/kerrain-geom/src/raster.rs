//! The output raster's grid: pixel-is-area cells of side `resolution`, row 0 at the top
//! (north), as GeoTIFF and GDAL store them. The grid follows the requested extent, never
//! the points' extent.

/// A north-up grid: the cell in row `r`, column `c` covers
/// `[left + c res, left + (c+1) res] x [top - (r+1) res, top - r res]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RasterGrid {
    pub left: f64,
    pub top: f64,
    pub resolution: f64,
    pub cols: usize,
    pub rows: usize,
}

impl RasterGrid {
    /// The grid covering `[xmin, xmax] x [ymin, ymax]` exactly when the sides are multiples
    /// of `resolution`, else extended right and down to the next whole cell.
    pub fn covering(extent: [f64; 4], resolution: f64) -> Self {
        let cols = (((extent[2] - extent[0]) / resolution) - 1e-9)
            .ceil()
            .max(1.0) as usize;
        let rows = (((extent[3] - extent[1]) / resolution) - 1e-9)
            .ceil()
            .max(1.0) as usize;
        Self {
            left: extent[0],
            top: extent[3],
            resolution,
            cols,
            rows,
        }
    }

    /// `[xmin, ymin, xmax, ymax]` snapped outwards to multiples of `resolution`.
    pub fn snapped(bounds: [f64; 4], resolution: f64) -> [f64; 4] {
        [
            (bounds[0] / resolution).floor() * resolution,
            (bounds[1] / resolution).floor() * resolution,
            (bounds[2] / resolution).ceil() * resolution,
            (bounds[3] / resolution).ceil() * resolution,
        ]
    }

    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    pub fn is_empty(&self) -> bool {
        self.rows == 0 || self.cols == 0
    }

    /// Centre of cell `(row, col)`.
    pub fn centre(&self, row: usize, col: usize) -> [f64; 2] {
        [
            self.left + (col as f64 + 0.5) * self.resolution,
            self.top - (row as f64 + 0.5) * self.resolution,
        ]
    }

    /// `(row, col)` of the cell holding `p`, or `None` outside the grid. A point on a
    /// boundary between cells belongs to the cell to its east and south.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<(usize, usize)> {
        let col = ((p[0] - self.left) / self.resolution).floor();
        let row = ((self.top - p[1]) / self.resolution).floor();
        let inside = col >= 0.0 && row >= 0.0 && col < self.cols as f64 && row < self.rows as f64;
        inside.then_some((row as usize, col as usize))
    }

    /// `[xmin, ymin, xmax, ymax]` of the whole grid.
    pub fn extent(&self) -> [f64; 4] {
        [
            self.left,
            self.top - self.rows as f64 * self.resolution,
            self.left + self.cols as f64 * self.resolution,
            self.top,
        ]
    }

    /// The sub-grid of rows `r0..r1`, columns `c0..c1`.
    pub fn window(&self, r0: usize, r1: usize, c0: usize, c1: usize) -> Self {
        Self {
            left: self.left + c0 as f64 * self.resolution,
            top: self.top - r0 as f64 * self.resolution,
            resolution: self.resolution,
            cols: c1 - c0,
            rows: r1 - r0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_follows_the_extent_with_pixel_is_area_centres() {
        let g = RasterGrid::covering([10.0, 20.0, 12.0, 21.0], 0.5);
        assert_eq!((g.cols, g.rows), (4, 2));
        assert_eq!(g.centre(0, 0), [10.25, 20.75]);
        assert_eq!(g.centre(1, 3), [11.75, 20.25]);
        assert_eq!(g.extent(), [10.0, 20.0, 12.0, 21.0]);
        assert_eq!(
            RasterGrid::snapped([10.1, 20.2, 11.9, 20.9], 0.5),
            [10.0, 20.0, 12.0, 21.0]
        );
        let w = g.window(1, 2, 2, 4);
        assert_eq!(w.centre(0, 0), g.centre(1, 2));
        assert_eq!(g.cell_of(g.centre(1, 3)), Some((1, 3)));
        assert_eq!(g.cell_of([10.0, 21.0]), Some((0, 0)));
        assert_eq!(g.cell_of([10.5, 20.5]), Some((1, 1)));
        assert_eq!(g.cell_of([12.0, 20.5]), None);
        assert_eq!(g.cell_of([9.99, 20.5]), None);
        assert_eq!(g.cell_of([10.5, 20.0]), None);
    }
}
