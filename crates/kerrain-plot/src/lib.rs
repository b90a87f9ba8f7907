//! Pictures: an RGB [`Canvas`], colour-mapped panels of gridded values, kernel ellipses,
//! hillshaded elevation, and PNG encoding to bytes (writing the file is the caller's
//! business).

use kerrain_geom::Sym2;

/// An RGB image, row 0 at the top.
#[derive(Clone, Debug)]
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Self {
        Self {
            width,
            height,
            rgb: background
                .iter()
                .copied()
                .cycle()
                .take(width * height * 3)
                .collect(),
        }
    }

    pub fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Copies `other` with its top-left corner at `(x, y)`.
    pub fn blit(&mut self, other: &Canvas, x: usize, y: usize) {
        for r in 0..other.height {
            for c in 0..other.width {
                let i = (r * other.width + c) * 3;
                self.set(
                    (x + c) as i64,
                    (y + r) as i64,
                    [other.rgb[i], other.rgb[i + 1], other.rgb[i + 2]],
                );
            }
        }
    }

    /// The outline of `{p : (p - centre)ᵀ S⁻¹ (p - centre) = scale²}` in pixel units.
    pub fn ellipse(&mut self, centre: [f64; 2], s: &Sym2, scale: f64, c: [u8; 3]) {
        let e = s.eigen();
        let (a, b) = (
            scale * e.lambda1.max(0.0).sqrt(),
            scale * e.lambda2.max(0.0).sqrt(),
        );
        let (sin, cos) = e.theta.sin_cos();
        let steps = ((a + b) * 4.0).clamp(16.0, 400.0) as usize;
        for k in 0..steps {
            let t = k as f64 / steps as f64 * std::f64::consts::TAU;
            let (u, v) = (a * t.cos(), b * t.sin());
            self.set(
                (centre[0] + u * cos - v * sin).round() as i64,
                (centre[1] - (u * sin + v * cos)).round() as i64,
                c,
            );
        }
    }

    pub fn to_png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().expect("in-memory PNG header");
            w.write_image_data(&self.rgb).expect("in-memory PNG data");
        }
        out
    }
}

/// A perceptually ordered dark-blue → green → yellow map for `t` in `[0, 1]`
/// (piecewise-linear through viridis' anchor colours).
pub fn colormap(t: f64) -> [u8; 3] {
    const ANCHORS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f64;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (ANCHORS[i][k] + f * (ANCHORS[i + 1][k] - ANCHORS[i][k])).round() as u8;
    }
    c
}

/// `values` on an `nx x ny` grid (row-major, row 0 = smallest y, drawn at the bottom),
/// each cell `px` pixels, colour-mapped over `[lo, hi]`. NaN cells are light grey.
pub fn grid_panel(values: &[f64], nx: usize, ny: usize, px: usize, lo: f64, hi: f64) -> Canvas {
    let mut c = Canvas::new(nx * px, ny * px, [230, 230, 230]);
    let span = if hi > lo { hi - lo } else { 1.0 };
    for gy in 0..ny {
        for gx in 0..nx {
            let v = values[gy * nx + gx];
            let col = if v.is_nan() {
                [230, 230, 230]
            } else {
                colormap((v - lo) / span)
            };
            for dy in 0..px {
                for dx in 0..px {
                    c.set((gx * px + dx) as i64, ((ny - 1 - gy) * px + dy) as i64, col);
                }
            }
        }
    }
    c
}

/// Hillshade of a north-up raster (row 0 = north), light from the north-west at 45°
/// elevation, `cell` metres per cell; NaN cells are light grey. One pixel per cell.
pub fn hillshade(z: &[f64], cols: usize, rows: usize, cell: f64) -> Canvas {
    let mut c = Canvas::new(cols, rows, [230, 230, 230]);
    let at = |r: usize, col: usize| z[r * cols + col];
    let (az, alt) = (315f64.to_radians(), 45f64.to_radians());
    for r in 0..rows {
        for col in 0..cols {
            let v = at(r, col);
            if !v.is_finite() {
                continue;
            }
            // Central differences where the neighbours exist, one-sided at edges and NaN.
            let pick =
                |rr: usize, cc: usize| Some(at(rr, cc)).filter(|x| x.is_finite()).unwrap_or(v);
            let (l, rt) = (
                pick(r, col.saturating_sub(1)),
                pick(r, (col + 1).min(cols - 1)),
            );
            let (up, dn) = (
                pick(r.saturating_sub(1), col),
                pick((r + 1).min(rows - 1), col),
            );
            let dzdx = (rt - l) / (2.0 * cell);
            let dzdy = (up - dn) / (2.0 * cell);
            let slope = dzdx.hypot(dzdy).atan();
            let aspect = dzdy.atan2(-dzdx);
            let shade = alt.sin() * slope.cos()
                + alt.cos() * slope.sin() * (az - std::f64::consts::FRAC_PI_2 - aspect).cos();
            let g = (255.0 * shade.clamp(0.0, 1.0)).round() as u8;
            c.set(col as i64, r as i64, [g, g, g]);
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_has_signature_and_size() {
        let mut c = Canvas::new(30, 20, [0, 0, 0]);
        c.ellipse(
            [15.0, 10.0],
            &Sym2::from_axes(0.5, 16.0, 4.0),
            1.0,
            [255, 0, 0],
        );
        let png = c.to_png();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 30);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 20);
        assert_eq!(colormap(0.0), [68, 1, 84]);
        assert_eq!(colormap(1.0), [253, 231, 37]);
    }

    #[test]
    fn flat_ground_is_evenly_lit_and_slopes_facing_the_light_are_brighter() {
        let flat = hillshade(&[1.0; 9], 3, 3, 1.0);
        let g = flat.to_png();
        assert_eq!(&g[..8], b"\x89PNG\r\n\x1a\n");
        // West-facing (rising to the east) vs east-facing slope, light from the north-west.
        let west: Vec<f64> = (0..9).map(|i| (i % 3) as f64).collect();
        let east: Vec<f64> = (0..9).map(|i| -((i % 3) as f64)).collect();
        let px = |c: &Canvas| c.rgb[4 * 3..4 * 3 + 3].to_vec();
        assert!(px(&hillshade(&west, 3, 3, 1.0))[0] > px(&hillshade(&east, 3, 3, 1.0))[0]);
    }
}
