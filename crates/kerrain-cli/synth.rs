use std::io::Write;

use anyhow::{bail, Result};
use kerrain_io::write_atomic;
use kerrain_io::xyz::write_points;
use kerrain_synth::paper;

use crate::cli::SynthArgs;

/// Largest `--scale` of the campus (its points and its truth raster grow with the area:
/// 8.5 million points and 72 million truth cells at 16).
const MAX_CAMPUS_SCALE: f64 = 16.0;
/// Most points `--points` may ask of a scene.
const MAX_POINTS: usize = 10_000_000;
const SCENES: [&str; 4] = ["paper", "surface", "campus", "quarry"];

/// Refuses numbers a scene cannot use and options it does not take, naming the option.
fn check(a: &SynthArgs) -> Result<()> {
    let scene = a.scene.as_str();
    if !SCENES.contains(&scene) {
        bail!("unknown scene '{scene}' (expected: {})", SCENES.join(", "));
    }
    let takes = |option: &str| match option {
        "scale" => scene == "campus",
        "points" => matches!(scene, "surface" | "quarry"),
        "density" => scene == "surface",
        "removed" => scene == "paper",
        _ => unreachable!("not an option of synth"),
    };
    let given = [
        ("scale", a.scale != SynthArgs::SCALE),
        ("points", a.points.is_some()),
        ("density", a.density != SynthArgs::DENSITY),
        ("removed", a.removed != SynthArgs::REMOVED),
    ];
    if let Some((option, _)) = given.iter().find(|(o, given)| *given && !takes(o)) {
        bail!("--{option}: the {scene} scene does not take it");
    }
    if let Some(noise) = a.noise {
        if !(noise.is_finite() && noise >= 0.0) {
            bail!("--noise {noise}: must be a finite standard deviation, 0 or more");
        }
    }
    if !(a.scale > 0.0 && a.scale <= MAX_CAMPUS_SCALE) {
        bail!(
            "--scale {}: must be above 0 and at most {MAX_CAMPUS_SCALE}",
            a.scale
        );
    }
    if let Some(points) = a.points {
        if !(3..=MAX_POINTS).contains(&points) {
            bail!("--points {points}: must be 3 to {MAX_POINTS}");
        }
    }
    if !(a.density.is_finite() && a.density > 0.0) {
        bail!(
            "--density {}: must be a finite number of points per m², above 0",
            a.density
        );
    }
    if !(0.0..1.0).contains(&a.removed) {
        bail!(
            "--removed {}: must be a fraction from 0 to below 1",
            a.removed
        );
    }
    Ok(())
}

pub fn run(a: &SynthArgs) -> Result<()> {
    check(a)?;
    match a.scene.as_str() {
        "paper" => paper(a),
        "surface" => surface(a),
        "campus" => campus(a),
        "quarry" => quarry(a),
        _ => unreachable!("check refuses other scenes"),
    }
}

fn paper(a: &SynthArgs) -> Result<()> {
    let noise = a.noise.unwrap_or(0.3);
    let s = paper::sample(noise, a.removed, a.seed);
    std::fs::create_dir_all(&a.out)?;
    let header = format!(
        "# kerrain synth paper --noise {} --removed {} --seed {}\n",
        noise, a.removed, a.seed
    );
    write_points(
        &a.out.join("train.xyz"),
        &format!("{header}# columns: x y z (noisy)"),
        &s.train,
        None,
    )?;
    write_points(
        &a.out.join("grid.xyz"),
        &format!("{header}# columns: x y z (noise-free truth), all 441 cells"),
        &paper::grid(),
        None,
    )?;
    write_atomic(&a.out.join("removed.txt"), |w| {
        writeln!(
            w,
            "{header}# grid indices (row-major, 0-based) of the removed cells"
        )?;
        for r in &s.removed {
            writeln!(w, "{r}")?;
        }
        Ok(())
    })?;
    Ok(())
}

fn surface(a: &SynthArgs) -> Result<()> {
    let points = a.points.unwrap_or(10_000);
    let pts = kerrain_synth::surface::jittered(points, a.density, a.noise.unwrap_or(0.3), a.seed);
    std::fs::create_dir_all(&a.out)?;
    let header = format!(
        "# kerrain synth surface --points {} --density {} --noise {} --seed {}",
        points,
        a.density,
        a.noise.unwrap_or(0.3),
        a.seed
    );
    write_points(&a.out.join("train.xyz"), &header, &pts, None)?;
    Ok(())
}

fn campus(a: &SynthArgs) -> Result<()> {
    let noise = a.noise.unwrap_or(0.02);
    let scene = kerrain_synth::campus::Campus::new(a.scale, a.seed);
    let pts = scene.scan(noise, a.seed);
    std::fs::create_dir_all(&a.out)?;
    let header = format!(
        "# {}: {} points over {:.0} x {:.0} m (local metres; EPSG:32632 by convention)",
        crate::command_line(),
        pts.len(),
        scene.width,
        scene.depth
    );
    write_points(&a.out.join("points.xyz"), &header, &pts, Some(3))?;
    write_truth(a, [scene.width, scene.depth], 0.1, |x, y| {
        scene.ground(x, y)
    })?;
    eprintln!(
        "kerrain: synth campus: {} points, {} buildings, {} trees, {} scan positions -> {}",
        pts.len(),
        scene.buildings.len(),
        scene.trees.len(),
        scene.path.len(),
        a.out.display()
    );
    Ok(())
}

fn quarry(a: &SynthArgs) -> Result<()> {
    use kerrain_synth::quarry::{Quarry, SIDE};
    let scene = Quarry::new(a.seed);
    let pts = scene.scan(a.points.unwrap_or(40_000), a.noise.unwrap_or(0.05), a.seed);
    std::fs::create_dir_all(&a.out)?;
    let header = format!(
        "# {}: {} points over {SIDE:.0} x {SIDE:.0} m (local metres; EPSG:32632 by convention)",
        crate::command_line(),
        pts.len(),
    );
    write_points(&a.out.join("points.xyz"), &header, &pts, Some(3))?;
    write_truth(a, [SIDE, SIDE], 0.5, |x, y| Some(scene.ground(x, y)))?;
    let scene_json = serde_json::json!({
        "centre": scene.centre,
        "faces": scene.faces.iter().map(|&(radius, height)| {
            serde_json::json!({"radius": radius, "height": height})
        }).collect::<Vec<_>>(),
        "face_width": kerrain_synth::quarry::FACE_WIDTH,
    });
    write_atomic(&a.out.join("scene.json"), |w| {
        writeln!(w, "{}", serde_json::to_string_pretty(&scene_json)?)?;
        Ok(())
    })?;
    let faces: Vec<String> = scene.faces.iter().map(|(_, h)| format!("{h:.0}")).collect();
    eprintln!(
        "kerrain: synth quarry: {} points, faces of {} m -> {}",
        pts.len(),
        faces.join(", "),
        a.out.display()
    );
    Ok(())
}

/// The scene's ground truth over `[0, size]` in cells of `cell` m as `truth.tif` in the
/// output directory, NoData where `ground` has no height.
fn write_truth(
    a: &SynthArgs,
    size: [f64; 2],
    cell: f64,
    ground: impl Fn(f64, f64) -> Option<f64>,
) -> Result<()> {
    let grid = kerrain_geom::RasterGrid::covering([0.0, 0.0, size[0], size[1]], cell);
    let nodata = -9999.0f32;
    let truth: Vec<f32> = (0..grid.rows)
        .flat_map(|r| (0..grid.cols).map(move |c| (r, c)))
        .map(|(r, c)| {
            let q = grid.centre(r, c);
            ground(q[0], q[1]).map_or(nodata, |z| z as f32)
        })
        .collect();
    let epsg = kerrain_io::geotiff::Epsg(32632);
    kerrain_io::geotiff::write(&a.out.join("truth.tif"), &grid, &truth, epsg, nodata)?;
    Ok(())
}
