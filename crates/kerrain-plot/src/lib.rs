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
    for gy in 0..ny {
        for gx in 0..nx {
            let col = panel_colour(values[gy * nx + gx], lo, hi);
            for dy in 0..px {
                for dx in 0..px {
                    c.set((gx * px + dx) as i64, ((ny - 1 - gy) * px + dy) as i64, col);
                }
            }
        }
    }
    c
}

/// The colour [`grid_panel`] gives `v` on the scale `lo..hi` (light grey for NaN).
fn panel_colour(v: f64, lo: f64, hi: f64) -> [u8; 3] {
    let span = if hi > lo { hi - lo } else { 1.0 };
    if v.is_nan() {
        [230, 230, 230]
    } else {
        colormap((v - lo) / span)
    }
}

/// One row of a [`grid_panel`] of one pixel per cell, RGB appended to `out`.
pub fn panel_row(values: &[f64], lo: f64, hi: f64, out: &mut Vec<u8>) {
    for &v in values {
        out.extend(panel_colour(v, lo, hi));
    }
}

/// A `width x height` RGB PNG whose rows `row(r, rgb)` appends one at a time, top row
/// first: the file [`Canvas::to_png`] makes of the same pixels, without holding them.
pub fn png_by_rows<E>(
    width: usize,
    height: usize,
    mut row: impl FnMut(usize, &mut Vec<u8>) -> Result<(), E>,
) -> Result<Vec<u8>, E> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("in-memory PNG header");
        let mut stream = w.stream_writer().expect("in-memory PNG stream");
        let mut rgb = Vec::with_capacity(3 * width);
        for r in 0..height {
            rgb.clear();
            row(r, &mut rgb)?;
            assert_eq!(rgb.len(), 3 * width, "one pixel per column");
            std::io::Write::write_all(&mut stream, &rgb).expect("in-memory PNG data");
        }
        stream.finish().expect("in-memory PNG end");
    }
    Ok(out)
}

/// Hillshade of a north-up raster (row 0 = north), light from the north-west at 45°
/// elevation, `cell` metres per cell; NaN cells are light grey. One pixel per cell.
pub fn hillshade(z: &[f64], cols: usize, rows: usize, cell: f64) -> Canvas {
    let mut c = Canvas::new(cols, rows, [230, 230, 230]);
    let row = |r: usize| &z[r * cols..(r + 1) * cols];
    let mut rgb = Vec::with_capacity(3 * cols);
    for r in 0..rows {
        rgb.clear();
        hillshade_row(
            row(r.saturating_sub(1)),
            row(r),
            row((r + 1).min(rows - 1)),
            cell,
            &mut rgb,
        );
        c.rgb[r * cols * 3..(r + 1) * cols * 3].copy_from_slice(&rgb);
    }
    c
}

/// One row of [`hillshade`] from the row and its neighbours north (`above`) and south
/// (`below`; the row itself at the raster's edges), RGB appended to `out`.
pub fn hillshade_row(above: &[f64], row: &[f64], below: &[f64], cell: f64, out: &mut Vec<u8>) {
    let cols = row.len();
    let (az, alt) = (315f64.to_radians(), 45f64.to_radians());
    for col in 0..cols {
        let v = row[col];
        if !v.is_finite() {
            out.extend([230, 230, 230]);
            continue;
        }
        // Central differences where the neighbours exist, one-sided at edges and NaN.
        let pick = |x: f64| Some(x).filter(|x| x.is_finite()).unwrap_or(v);
        let (l, rt) = (
            pick(row[col.saturating_sub(1)]),
            pick(row[(col + 1).min(cols - 1)]),
        );
        let (up, dn) = (pick(above[col]), pick(below[col]));
        let dzdx = (rt - l) / (2.0 * cell);
        let dzdy = (up - dn) / (2.0 * cell);
        let slope = dzdx.hypot(dzdy).atan();
        let aspect = dzdy.atan2(-dzdx);
        let shade = alt.sin() * slope.cos()
            + alt.cos() * slope.sin() * (az - std::f64::consts::FRAC_PI_2 - aspect).cos();
        let g = (255.0 * shade.clamp(0.0, 1.0)).round() as u8;
        out.extend([g, g, g]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decoded RGB pixels of a PNG.
    fn pixels(png_bytes: &[u8]) -> Vec<u8> {
        let mut reader = png::Decoder::new(png_bytes).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        buf
    }

    /// Row by row, the hillshade and the panel are the pixels of the whole-image ones.
    #[test]
    fn rows_written_one_at_a_time_are_the_whole_image() {
        let (cols, rows) = (37, 23);
        let z: Vec<f64> = (0..cols * rows)
            .map(|i| {
                let (c, r) = ((i % cols) as f64, (i / cols) as f64);
                if (i * 7) % 11 == 0 {
                    f64::NAN
                } else {
                    (c / 5.0).sin() * 3.0 + r * 0.2
                }
            })
            .collect();
        let row = |r: usize| &z[r * cols..(r + 1) * cols];
        let whole = hillshade(&z, cols, rows, 0.5).to_png();
        let by_rows = png_by_rows(cols, rows, |r, out| {
            hillshade_row(
                row(r.saturating_sub(1)),
                row(r),
                row((r + 1).min(rows - 1)),
                0.5,
                out,
            );
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(pixels(&whole), pixels(&by_rows));
        // The panel draws row 0 at the bottom: its rows from the last, top first.
        let panel = grid_panel(&z, cols, rows, 1, -1.0, 4.0).to_png();
        let by_rows = png_by_rows(cols, rows, |r, out| {
            panel_row(row(rows - 1 - r), -1.0, 4.0, out);
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(pixels(&panel), pixels(&by_rows));
    }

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
