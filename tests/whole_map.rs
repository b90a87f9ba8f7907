//! The whole map: every cell of the footprint gets a value, gaps wider than a tile are
//! filled from their far side with a variance that grows into them, `output.max_gap`
//! masks them again, and the variance covers a known truth in every fifth of cells.

use std::path::Path;

use crate::util::{kerrain, s, Dir};

/// The raster's Float32 values, decoded by the `tiff` crate, and its width.
fn decode(path: &Path) -> (Vec<f32>, usize) {
    let file = std::fs::File::open(path).unwrap();
    let mut dec = tiff::decoder::Decoder::new(std::io::BufReader::new(file)).unwrap();
    let width = dec.dimensions().unwrap().0 as usize;
    match dec.read_image().unwrap() {
        tiff::decoder::DecodingResult::F32(v) => (v, width),
        _ => panic!("{}: not Float32", path.display()),
    }
}

fn run_ok(job: &Path) {
    let o = kerrain(&["run", s(job)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn height(x: f64, y: f64) -> f64 {
    2.0 * (x / 13.0).sin() * (y / 17.0).cos() + 0.03 * x
}

/// A 1 m grid over 60 x 60 m, jittered by up to `jitter` m, with a disc of radius 15 m cut
/// out of its middle (far wider than the support radius and the 8 m tiles), as `x y z` text.
fn holed_scan(d: &Dir, jitter: f64) -> std::path::PathBuf {
    let mut text = String::new();
    for i in 0..60 {
        for j in 0..60 {
            let k = (i * 60 + j) as f64;
            let x = i as f64 + 0.5 + jitter * (k * 1.3).sin();
            let y = j as f64 + 0.5 + jitter * (k * 2.1).cos();
            if (x - 30.0).hypot(y - 30.0) > 15.0 {
                text += &format!(
                    "{x:.4} {y:.4} {:.5}\n",
                    height(x, y) + 0.01 * (k * 0.7).sin()
                );
            }
        }
    }
    d.write("points.xyz", &text)
}

fn holed_job(d: &Dir, extra: &str) -> std::path::PathBuf {
    holed_job_jittered(d, extra, 0.2)
}

fn holed_job_jittered(d: &Dir, extra: &str, jitter: f64) -> std::path::PathBuf {
    let points = holed_scan(d, jitter);
    d.write(
        "job.toml",
        &format!(
            "[input]\npath = \"{}\"\n\n[output]\ndir = \"out\"\nresolution = 1.0\ncrs = \"EPSG:32612\"\nextent = [0.0, 0.0, 60.0, 60.0]\n{extra}\n[tiling]\ncore = 8.0\n",
            s(&points)
        ),
    )
}

#[test]
fn a_gap_wider_than_a_tile_is_filled_with_a_variance_that_grows_into_it() {
    let d = Dir::new("whole-map-gap");
    let job = holed_job(&d, "");
    run_ok(&job);
    let (mean, width) = decode(&d.path("out/elevation.tif"));
    let (var, _) = decode(&d.path("out/variance.tif"));
    // North-up: row 0 is the top (y = 60).
    let at = |x: f64, y: f64| (59 - y.floor() as usize) * width + x.floor() as usize;
    let hull = |x: f64, y: f64| (1.0..=59.0).contains(&x) && (1.0..=59.0).contains(&y);
    for r in 0..60 {
        for c in 0..60 {
            let (x, y) = (c as f64 + 0.5, 59.5 - r as f64);
            if hull(x, y) {
                let k = r * width + c;
                assert!(mean[k] > -9000.0, "cell ({x}, {y}) has no value");
                assert!(var[k] > 0.0, "cell ({x}, {y}) has variance {}", var[k]);
            }
        }
    }
    // Into the gap: at the data (15.5 m from the centre), then 4.5, 9.5 and 14.5 m in,
    // beyond the largest artificial gap (5 m). The variance also grows where TIN and the
    // coarse trend disagree, so along one ray it need not rise at every step; the deepest
    // cell must be far less certain than the data, and every one must cover its error.
    let ray = [15.5, 10.5, 5.5, 0.5];
    let sd: Vec<f64> = ray
        .iter()
        .map(|&r| (var[at(30.0 + r, 30.0)] as f64).sqrt())
        .collect();
    assert!(
        sd[0] < sd[1] && sd[3] > 20.0 * sd[0],
        "sd into the gap {sd:?}"
    );
    for (&r, &sd) in ray.iter().zip(&sd) {
        let (x, y) = (30.0 + r, 30.0);
        let e = mean[at(x, y)] as f64 - height(x.floor() + 0.5, y + 0.5);
        assert!(
            e.abs() < 2.0 * sd + 0.01,
            "{r} m from the centre: error {e}, sd {sd}"
        );
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path("out/report.json")).unwrap()).unwrap();
    let (p99, max) = (
        report["p99_overlap_disagreement_m"].as_f64().unwrap(),
        report["max_overlap_disagreement_m"].as_f64().unwrap(),
    );
    assert!(
        p99 <= max && max < 0.5,
        "overlap disagreement p99 {p99}, max {max}"
    );

    // `output.max_gap` masks the gap's inside again, and only that.
    let d2 = Dir::new("whole-map-max-gap");
    let job = holed_job(&d2, "max_gap = 3.0\n");
    run_ok(&job);
    let (masked, _) = decode(&d2.path("out/elevation.tif"));
    assert!(masked[at(30.0, 30.0)] < -9000.0 && masked[at(30.0 + 10.5, 30.0)] < -9000.0);
    assert!((masked[at(5.0, 5.0)] - mean[at(5.0, 5.0)]).abs() < 1e-6);
    assert!(
        masked[at(30.0 + 13.5, 30.0)] > -9000.0,
        "1.5 m from the data is kept"
    );
}

/// On an exact grid every four neighbouring points are co-circular, and the triangulation
/// of such points depends on the order they are inserted in: tiles that reach the same gap
/// must insert its thinned points in the same order to triangulate it alike.
#[test]
fn tiles_agree_across_a_gap_in_gridded_data() {
    let d = Dir::new("whole-map-grid-gap");
    run_ok(&holed_job_jittered(&d, "", 0.0));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path("out/report.json")).unwrap()).unwrap();
    let max = report["max_overlap_disagreement_m"].as_f64().unwrap();
    assert!(max < 0.4, "overlap disagreement up to {max} m");
}

#[test]
fn the_campus_variance_covers_the_truth_in_every_fifth_of_cells() {
    let d = Dir::new("whole-map-campus");
    let scene = d.path("scene");
    let o = kerrain(&["synth", "campus", "--scale", "0.1", "--out", s(&scene)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let job = d.write(
        "job.toml",
        "[input]\npath = \"scene/points.xyz\"\n[mls]\nlevel_gap = 0.5\n[output]\ndir = \"map\"\nresolution = 0.1\ncrs = \"EPSG:32632\"\nextent = [0.0, 0.0, 95.0, 47.0]\n",
    );
    run_ok(&job);
    let (truth, tw) = decode(&scene.join("truth.tif"));
    let (mean, mw) = decode(&d.path("map/elevation.tif"));
    let (var, _) = decode(&d.path("map/variance.tif"));
    // The map's extent is the points' bounds snapped to the grid: compare where both are.
    assert_eq!(tw, mw, "the scene fills its extent");
    // Every cell inside the points' convex hull gets a value (outside it, those within the
    // support radius of a point).
    let text = std::fs::read_to_string(scene.join("points.xyz")).unwrap();
    let hull =
        kerrain_geom::ConvexHull::of(text.lines().filter(|l| !l.starts_with('#')).map(|l| {
            let mut v = l.split_whitespace().map(|t| t.parse::<f64>().unwrap());
            [v.next().unwrap(), v.next().unwrap()]
        }));
    let centre = |k: usize| {
        let (row, col) = ((k / mw) as f64, (k % mw) as f64);
        [0.1 * (col + 0.5), 47.0 - 0.1 * (row + 0.5)]
    };
    let mut cells: Vec<(f64, bool)> = Vec::new();
    let (mut nodata, mut outside, mut zero) = (0, 0, 0);
    for k in 0..truth.len().min(mean.len()) {
        if truth[k].is_nan() || truth[k] < -9000.0 {
            continue;
        }
        if mean[k] < -9000.0 {
            if hull.contains(centre(k)) {
                nodata += 1;
            } else {
                outside += 1;
            }
            continue;
        }
        zero += (var[k] == 0.0) as usize;
        let sd = (var[k] as f64).sqrt();
        cells.push((sd, ((mean[k] - truth[k]) as f64).abs() <= 2.0 * sd));
    }
    assert_eq!(nodata, 0, "cells inside the points' hull with no value");
    assert!(
        outside as f64 <= 0.001 * cells.len() as f64,
        "{outside} cells outside the hull with no value"
    );
    assert!(
        zero as f64 <= 0.001 * cells.len() as f64,
        "{zero} cells with variance 0"
    );
    // The variance covers the truth in every fifth of cells by predicted sd: near the data
    // (the smallest sds) as well as deep in the gaps.
    let overall = cells.iter().filter(|c| c.1).count() as f64 / cells.len() as f64;
    cells.sort_by(|a, b| a.0.total_cmp(&b.0));
    let fifths: Vec<f64> = cells
        .chunks(cells.len().div_ceil(5))
        .map(|fifth| fifth.iter().filter(|c| c.1).count() as f64 / fifth.len() as f64)
        .collect();
    eprintln!(
        "2-sigma coverage of the truth: {overall:.3}, by fifth of predicted sd: {fifths:.3?}"
    );
    assert!(
        (0.93..=0.97).contains(&overall),
        "2-sigma coverage of the truth {overall:.3}, outside 0.93-0.97"
    );
    for (i, c) in fifths.iter().enumerate() {
        assert!(*c >= 0.85, "fifth {i} by predicted sd: coverage {c:.3}");
    }
}
