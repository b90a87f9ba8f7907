//! `report.html` of a map job: one self-contained page that opens offline — the pictures
//! embedded as `data:` URIs (PNG), the plots as inline SVG, no scripts, no remote
//! resources. It shows the key figures of report.json, the hillshade and standard
//! deviation previews, the tile grid coloured by points and by seconds, and with a check:
//! the calibration plot (nominal vs observed coverage), the error histogram and error vs
//! distance to the data; then the job file.
//!
//! Strings in, a string out; writing it is the caller's business.

use std::fmt::Write;

use serde_json::Value;

/// A tile as the page draws it.
#[derive(Clone, Debug)]
pub struct TileSummary {
    /// `[r0, r1, c0, c1]`: the raster rows and columns the tile's core covers.
    pub core: [usize; 4],
    pub points: usize,
    /// Seconds to compute it; `None` when its checkpoint was reused.
    pub seconds: Option<f64>,
}

/// The scored checkpoints, one entry each.
#[derive(Clone, Copy, Debug)]
pub struct CheckPoints<'a> {
    /// Map minus checkpoint (m).
    pub errors: &'a [f64],
    /// Distance to the nearest training point, in point spacings.
    pub distances: &'a [f64],
}

/// What the page is made of.
pub struct ReportInputs<'a> {
    /// report.json as written.
    pub report: &'a Value,
    /// The job file's text.
    pub job: &'a str,
    /// `elevation.png` (hillshade) and `variance.png` (standard deviation from 0 to
    /// `sd_max` m).
    pub hillshade_png: &'a [u8],
    pub sd_png: &'a [u8],
    pub sd_max: f64,
    /// Raster size (columns, rows), for the tile grid.
    pub cols: usize,
    pub rows: usize,
    pub tiles: &'a [TileSummary],
    pub check: Option<CheckPoints<'a>>,
}

/// The page.
pub fn html(r: &ReportInputs) -> String {
    let rep = r.report;
    let mut h = String::new();
    let title = format!("kerrain map: {}", text(&rep["job"]));
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>body{{font-family:sans-serif;margin:2em;max-width:1100px;color:#222}}\
         table{{border-collapse:collapse;margin:0.5em 0}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}\
         th{{background:#f3f3f3}}td:first-child,th:first-child{{text-align:left}}\
         figure{{display:inline-block;margin:0.5em 1em 0.5em 0;vertical-align:top}}\
         img.map{{width:420px;image-rendering:pixelated;border:1px solid #ccc}}\
         pre{{background:#f6f6f6;padding:0.8em;overflow:auto}}.warn{{color:#a00}}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    key_figures(&mut h, rep);
    h.push_str("<h2>Maps</h2>\n");
    let _ = write!(
        h,
        "<figure><img class=\"map\" alt=\"hillshade of the elevation\" src=\"data:image/png;base64,{}\">\
         <figcaption>Elevation, hillshade</figcaption></figure>\n\
         <figure><img class=\"map\" alt=\"standard deviation\" src=\"data:image/png;base64,{}\">\
         <figcaption>Standard deviation (m)<br>{}</figcaption></figure>\n",
        base64(r.hillshade_png),
        base64(r.sd_png),
        colour_bar(0.0, r.sd_max, "m")
    );
    h.push_str("<h2>Tiles</h2>\n");
    let points: Vec<Option<f64>> = r.tiles.iter().map(|t| Some(t.points as f64)).collect();
    let seconds: Vec<Option<f64>> = r.tiles.iter().map(|t| t.seconds).collect();
    for (values, what, unit) in [(&points, "points", ""), (&seconds, "seconds", "s")] {
        let hi = values.iter().flatten().copied().fold(0.0, f64::max);
        let caption = if what == "seconds" {
            "Seconds per tile (grey: reused checkpoint)"
        } else {
            "Points per tile (buffer included)"
        };
        let _ = writeln!(
            h,
            "<figure>{}<figcaption>{caption}<br>{}</figcaption></figure>",
            tile_grid(r.cols, r.rows, r.tiles, values, hi),
            colour_bar(0.0, hi, unit)
        );
    }
    if let Some(c) = r.check {
        check_section(&mut h, &rep["check"], c);
    }
    let _ = write!(
        h,
        "<h2>Job</h2>\n<pre>{}</pre>\n</body>\n</html>\n",
        esc(r.job)
    );
    h
}

fn key_figures(h: &mut String, rep: &Value) {
    let g = &rep["grid"];
    let s = &rep["seconds"];
    let rows: Vec<(&str, String)> = vec![
        ("input", text(&rep["input"])),
        (
            "points read / kept / reduced",
            format!(
                "{} / {} / {}",
                text(&rep["points_read"]),
                text(&rep["points_kept"]),
                text(&rep["points_reduced"])
            ),
        ),
        (
            "grid",
            format!(
                "{} x {} cells of {} m, {}",
                text(&g["cols"]),
                text(&g["rows"]),
                text(&g["resolution"]),
                text(&g["crs"])
            ),
        ),
        (
            "cells with a value / NoData",
            format!(
                "{} / {}",
                text(&rep["cells_with_value"]),
                text(&rep["cells_nodata"])
            ),
        ),
        ("method", text(&rep["method"])),
        (
            "measurement noise variance (m²)",
            num(&rep["model"]["noise_variance"]),
        ),
        (
            "tiles (reused)",
            format!("{} ({})", text(&rep["tiles"]), text(&rep["tiles_reused"])),
        ),
        ("support radius (m)", num(&rep["support_radius_m"])),
        (
            "max / p99 overlap disagreement (m)",
            format!(
                "{} / {}",
                num(&rep["max_overlap_disagreement_m"]),
                num(&rep["p99_overlap_disagreement_m"])
            ),
        ),
        (
            "seconds: ingest, learn, predict, stitch, write, total",
            ["ingest", "learn", "predict", "stitch", "write", "total"]
                .iter()
                .map(|k| num(&s[*k]))
                .collect::<Vec<_>>()
                .join(", "),
        ),
        ("peak memory (MB)", num(&rep["peak_rss_mb"])),
    ];
    h.push_str("<h2>Key figures</h2>\n<table>\n");
    for (k, v) in rows {
        let _ = writeln!(h, "<tr><td>{}</td><td>{}</td></tr>", esc(k), esc(&v));
    }
    h.push_str("</table>\n");
}

fn check_section(h: &mut String, check: &Value, c: CheckPoints) {
    let _ = write!(
        h,
        "<h2>Check against held-out points</h2>\n<p>{} of {} points scored ({}).</p>\n",
        text(&check["scored"]),
        text(&check["points"]),
        esc(&text(&check["file"]))
    );
    if let Some(w) = check["warning"].as_str() {
        let _ = writeln!(h, "<p class=\"warn\">{}</p>", esc(w));
    }
    let cols = [
        "scored", "rmse", "mae", "bias", "le90", "le95", "max_abs", "rmsse", "crps",
    ];
    h.push_str("<table>\n<tr><th>distance to data (spacings)</th>");
    for k in cols {
        let _ = write!(h, "<th>{k}</th>");
    }
    h.push_str("<th>coverage 0.68</th><th>coverage 0.95</th></tr>\n");
    let mut row = |label: String, v: &Value| {
        let _ = write!(h, "<tr><td>{}</td>", esc(&label));
        for k in cols {
            let _ = write!(h, "<td>{}</td>", num(&v[k]));
        }
        let cov = &v["coverage"];
        let _ = writeln!(
            h,
            "<td>{}</td><td>{}</td></tr>",
            num(&cov["0.68"]),
            num(&cov["0.95"])
        );
    };
    row("all".to_string(), check);
    let bands = check["by_distance"].as_array().cloned().unwrap_or_default();
    for b in &bands {
        row(band_label(b), b);
    }
    h.push_str("</table>\n");
    let _ = write!(
        h,
        "<figure>{}<figcaption>Calibration: observed vs nominal coverage of a new measurement's intervals</figcaption></figure>\n\
         <figure>{}<figcaption>Error (map minus point, m)</figcaption></figure>\n\
         <figure>{}<figcaption>Error vs distance to the nearest training point (at most {SCATTER_MAX} points drawn)</figcaption></figure>\n",
        calibration_plot(check, &bands),
        histogram(c.errors),
        scatter(c.distances, c.errors)
    );
}

fn band_label(b: &Value) -> String {
    let from = num(&b["spacings"][0]);
    match b["spacings"][1].as_f64() {
        Some(to) => format!("{from}-{}", fmt(to)),
        None => format!("> {from}"),
    }
}

/// A plot area: `w x h` pixels, data ranges mapped inside margins.
struct Frame {
    w: f64,
    h: f64,
    x: (f64, f64),
    y: (f64, f64),
}

const MARGIN: [f64; 4] = [50.0, 15.0, 15.0, 40.0]; // left, right, top, bottom

impl Frame {
    fn px(&self, v: f64) -> f64 {
        let (a, b) = self.x;
        MARGIN[0] + (v - a) / (b - a) * (self.w - MARGIN[0] - MARGIN[1])
    }
    fn py(&self, v: f64) -> f64 {
        let (a, b) = self.y;
        self.h - MARGIN[3] - (v - a) / (b - a) * (self.h - MARGIN[2] - MARGIN[3])
    }
    /// The SVG's opening tag, axes with ticks and labels.
    fn open(&self, xlabel: &str, ylabel: &str) -> String {
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-size=\"11\">\
             <rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\"/>",
            w = self.w,
            h = self.h
        );
        let (x0, x1, y0, y1) = (
            self.px(self.x.0),
            self.px(self.x.1),
            self.py(self.y.0),
            self.py(self.y.1),
        );
        let _ = write!(
            s,
            "<path d=\"M{x0:.1} {y1:.1} V{y0:.1} H{x1:.1}\" stroke=\"#444\" fill=\"none\"/>"
        );
        for t in ticks(self.x.0, self.x.1) {
            let x = self.px(t);
            let _ = write!(
                s,
                "<line x1=\"{x:.1}\" y1=\"{y0:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\
                 <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
                y0 + 4.0,
                y0 + 15.0,
                fmt(t)
            );
        }
        for t in ticks(self.y.0, self.y.1) {
            let y = self.py(t);
            let _ = write!(
                s,
                "<line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{x0:.1}\" y2=\"{y:.1}\" stroke=\"#444\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
                x0 - 4.0,
                x0 - 6.0,
                y + 4.0,
                fmt(t)
            );
        }
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\
             <text x=\"12\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 12 {:.1})\">{}</text>",
            (x0 + x1) / 2.0,
            self.h - 6.0,
            esc(xlabel),
            (y0 + y1) / 2.0,
            (y0 + y1) / 2.0,
            esc(ylabel)
        );
        s
    }
}

fn calibration_plot(check: &Value, bands: &[Value]) -> String {
    let f = Frame {
        w: 340.0,
        h: 300.0,
        x: (0.4, 1.0),
        y: (0.0, 1.0),
    };
    let mut s = f.open("nominal", "observed");
    let _ = write!(
        s,
        "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#aaa\" stroke-dasharray=\"4 3\"/>",
        f.px(0.4),
        f.py(0.4),
        f.px(1.0),
        f.py(1.0)
    );
    let mut series = vec![("all".to_string(), check, "#000")];
    let colours = ["#1b9e77", "#d95f02", "#7570b3", "#e7298a"];
    for (b, c) in bands.iter().zip(colours) {
        if b["scored"].as_u64().unwrap_or(0) > 0 {
            series.push((band_label(b), b, c));
        }
    }
    for (k, (label, v, colour)) in series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = v["coverage"]
            .as_object()
            .map(|m| {
                m.iter()
                    .filter_map(|(p, o)| Some((p.parse().ok()?, o.as_f64()?)))
                    .collect()
            })
            .unwrap_or_default();
        let path: Vec<String> = pts
            .iter()
            .map(|&(p, o)| format!("{:.1},{:.1}", f.px(p), f.py(o)))
            .collect();
        let _ = write!(
            s,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{}\"/>",
            path.join(" "),
            if k == 0 { 2.0 } else { 1.0 }
        );
        for &(p, o) in &pts {
            let _ = write!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/>",
                f.px(p),
                f.py(o)
            );
        }
        let ly = f.py(0.35) - 13.0 * k as f64 + 60.0;
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{ly:.1}\" fill=\"{colour}\">{}</text>",
            f.px(0.75),
            esc(&if k == 0 {
                label.clone()
            } else {
                format!("{label} spacings")
            })
        );
    }
    s + "</svg>"
}

/// Bins of the histogram.
const BINS: usize = 30;

fn histogram(errors: &[f64]) -> String {
    let finite: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
    let lim = finite.iter().fold(0.0f64, |m, e| m.max(e.abs())).max(1e-9);
    let mut counts = [0usize; BINS];
    for e in &finite {
        let b = ((e + lim) / (2.0 * lim) * BINS as f64) as usize;
        counts[b.min(BINS - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let f = Frame {
        w: 340.0,
        h: 300.0,
        x: (-lim, lim),
        y: (0.0, top),
    };
    let mut s = f.open("error (m)", "points");
    let width = 2.0 * lim / BINS as f64;
    for (b, &n) in counts.iter().enumerate() {
        let x0 = -lim + b as f64 * width;
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#3b6ea5\"/>",
            f.px(x0),
            f.py(n as f64),
            f.px(x0 + width) - f.px(x0),
            f.py(0.0) - f.py(n as f64)
        );
    }
    s + "</svg>"
}

/// Most points drawn in the error vs distance plot.
const SCATTER_MAX: usize = 5000;

fn scatter(distances: &[f64], errors: &[f64]) -> String {
    let xmax = distances
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .fold(0.0, f64::max)
        .max(1.0);
    let lim = errors.iter().fold(0.0f64, |m, e| m.max(e.abs())).max(1e-9);
    let f = Frame {
        w: 340.0,
        h: 300.0,
        x: (0.0, xmax),
        y: (-lim, lim),
    };
    let mut s = f.open("distance (spacings)", "error (m)");
    // Every k-th point past SCATTER_MAX, so a large check keeps the page small.
    let step = errors.len().div_ceil(SCATTER_MAX).max(1);
    for (&d, &e) in distances.iter().zip(errors).step_by(step) {
        if d.is_finite() && e.is_finite() {
            let _ = write!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"2\" fill=\"#3b6ea5\" fill-opacity=\"0.6\"/>",
                f.px(d),
                f.py(e)
            );
        }
    }
    s + "</svg>"
}

/// The raster's tiles (cores) coloured by `values` over `[0, hi]`, grey where `None`.
fn tile_grid(
    cols: usize,
    rows: usize,
    tiles: &[TileSummary],
    values: &[Option<f64>],
    hi: f64,
) -> String {
    let scale = 400.0 / cols.max(rows).max(1) as f64;
    let (w, h) = (cols as f64 * scale, rows as f64 * scale);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.1} {h:.1}\">"
    );
    for (t, v) in tiles.iter().zip(values) {
        let [r0, r1, c0, c1] = t.core;
        let fill = v.map_or("#ccc".to_string(), |v| rgb(v / hi.max(1e-12)));
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{fill}\" stroke=\"white\" stroke-width=\"0.5\"/>",
            c0 as f64 * scale,
            r0 as f64 * scale,
            (c1 - c0) as f64 * scale,
            (r1 - r0) as f64 * scale
        );
    }
    s + "</svg>"
}

/// A horizontal colour bar from `lo` to `hi` with its end labels.
fn colour_bar(lo: f64, hi: f64, unit: &str) -> String {
    let mut s = String::from(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"260\" height=\"30\" font-size=\"11\">",
    );
    for i in 0..50 {
        let _ = write!(
            s,
            "<rect x=\"{}\" y=\"0\" width=\"4.2\" height=\"12\" fill=\"{}\"/>",
            30 + i * 4,
            rgb(i as f64 / 49.0)
        );
    }
    let _ = write!(
        s,
        "<text x=\"30\" y=\"26\">{}</text><text x=\"230\" y=\"26\" text-anchor=\"end\">{} {}</text></svg>",
        fmt(lo),
        fmt(hi),
        esc(unit)
    );
    s
}

fn rgb(t: f64) -> String {
    let [r, g, b] = kerrain_plot::colormap(t);
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// About five round tick values covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return vec![lo];
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A number in four significant digits (none trailing).
fn fmt(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (3 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn num(v: &Value) -> String {
    v.as_f64().map_or("–".to_string(), fmt)
}

fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => "–".to_string(),
        other => other.to_string(),
    }
}

/// HTML-escaped text.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Standard base64 (RFC 4648, padded).
pub fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ABC[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_of_rfc_4648_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (raw, want) in cases {
            assert_eq!(base64(raw.as_bytes()), want);
        }
    }

    #[test]
    fn ticks_and_numbers() {
        assert_eq!(
            ticks(0.0, 1.0),
            [0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(fmt(0.012345), "0.01235");
        assert_eq!(fmt(1234.6), "1235");
        assert_eq!(fmt(2.0), "2");
    }

    #[test]
    fn a_page_with_a_check_embeds_its_pictures_and_plots() {
        let report = serde_json::json!({"job": "a <job>", "check": {"scored": 3, "points": 4,
            "file": "t.xyz", "rmse": 0.1, "coverage": {"0.5": 0.4, "0.95": 0.9},
            "warning": "3 checkpoints", "by_distance": [{"spacings": [0.0, 1.0], "scored": 3,
            "coverage": {"0.5": 0.4}}]}});
        let tiles = [TileSummary {
            core: [0, 2, 0, 3],
            points: 5,
            seconds: None,
        }];
        let page = html(&ReportInputs {
            report: &report,
            job: "[input]\npath = \"x<y\"",
            hillshade_png: b"png",
            sd_png: b"png",
            sd_max: 1.0,
            cols: 3,
            rows: 2,
            tiles: &tiles,
            check: Some(CheckPoints {
                errors: &[0.1, -0.2, 0.05],
                distances: &[0.5, 0.2, 2.0],
            }),
        });
        assert!(page.contains("a &lt;job&gt;") && page.contains("x&lt;y"));
        assert_eq!(page.matches("data:image/png;base64,cG5n").count(), 2);
        // Tile grids (2), calibration, histogram, scatter and the colour bars (3).
        assert_eq!(page.matches("<svg").count(), 8);
        // The only URL is the SVG namespace.
        let namespaces = page.matches("xmlns=\"http://www.w3.org/2000/svg\"").count();
        assert_eq!(page.matches("://").count(), namespaces);
    }
}
