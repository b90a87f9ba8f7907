//! The stages through the library: checkpoint keys (output-only edits reuse every tile, a
//! model revision reuses none, the revision pinned to a reference tile's output), shards
//! balanced on the campus scene, a model of another config refused.

use std::path::{Path, PathBuf};

use kerrain_model::{fingerprint, MODEL_REVISION};
use kerrain_pipeline::job::load;
use kerrain_pipeline::learn::{Model, Reading};
use kerrain_pipeline::plan::{self, Planned};
use kerrain_pipeline::tiles::{self, TileState};
use kerrain_pipeline::{run, shard, Quiet};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Dir(PathBuf);

impl Dir {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("kerrain-stages-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The CI job (623 real points, 9 tiles) with `extra` lines under `[output]`, and `tail`
/// appended.
fn ci_job(d: &Dir, name: &str, extra: &str, tail: &str) -> PathBuf {
    let data = repo().join("tests/data");
    let text = format!(
        "[input]\npath = \"{}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n{extra}\n[tiling]\ncore = 1.5\n{tail}\n",
        data.join("lone_star_crop.xyz").display()
    );
    let p = d.0.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

#[test]
fn output_only_edits_reuse_every_tile_and_a_model_revision_reuses_none() {
    let d = Dir::new("keys");
    let out = d.0.join("out");
    let first = ci_job(&d, "a.toml", "", "");
    run::run(&first, Some(&out), Some(1), &Quiet).unwrap();
    assert_eq!(report(&out)["tiles"], 9);
    assert_eq!(report(&out)["tiles_reused"], 0);
    let test = repo().join("tests/data/lone_star_crop_test.xyz");
    let edited = ci_job(
        &d,
        "b.toml",
        "nodata = -7777.0\ncrs = \"EPSG:32613\"",
        &format!("threads = 2\n[check]\ntest = \"{}\"", test.display()),
    );
    // crs may not repeat: the edit replaces it.
    let text = std::fs::read_to_string(&edited)
        .unwrap()
        .replacen("crs = \"EPSG:32612\"\n", "", 1);
    std::fs::write(&edited, text).unwrap();
    run::run(&edited, Some(&out), None, &Quiet).unwrap();
    assert_eq!(report(&out)["tiles_reused"], 9, "an output-only edit");
    assert_eq!(report(&out)["grid"]["crs"], "EPSG:32613");
    // Another model revision sees every checkpoint as stale.
    let loaded = load(&edited, Some(&out)).unwrap();
    let plan = Planned::for_job(&loaded).unwrap();
    let model = Model::for_job(&loaded, &plan, Reading::Head).unwrap();
    let now = tiles::states(&loaded, &plan, &model).unwrap();
    assert!(now.iter().all(|s| s.0 == TileState::Done));
    let next = tiles::states_at(&loaded, &plan, &model, MODEL_REVISION + 1).unwrap();
    assert!(next.iter().all(|s| s.0 == TileState::Stale), "{next:?}");
    // A model learned with another config is refused by the tiles stage.
    let other = ci_job(&d, "c.toml", "", "[model]\npreset = \"");
    let preset = repo().join("configs/paper-synthetic.toml");
    let text = std::fs::read_to_string(&other).unwrap() + &format!("{}\"\n", preset.display());
    let text = text.replace("preset = \"\n", "preset = \"");
    std::fs::write(&other, text).unwrap();
    let loaded = load(&other, Some(&out)).unwrap();
    let err = model.check_for(&loaded).unwrap_err();
    assert!(
        format!("{err:#}").contains("learned for another model config"),
        "{err:#}"
    );
}

/// The checkpoint of tile 4 of the CI job, as bytes of its mean and variance: the output
/// of the model's numerics that `MODEL_REVISION` stands for.
const PINNED: (u32, u64) = (11, 0xaf52_f08c_c621_6a4b);

#[test]
fn the_model_revision_is_pinned_to_a_reference_tiles_output() {
    let d = Dir::new("pin");
    let out = d.0.join("out");
    let job = ci_job(&d, "job.toml", "", "");
    run::run(&job, Some(&out), Some(1), &Quiet).unwrap();
    let loaded = load(&job, Some(&out)).unwrap();
    let plan = Planned::for_job(&loaded).unwrap();
    let model = Model::for_job(&loaded, &plan, Reading::Head).unwrap();
    let tile = &plan.tiling.tiles[4];
    let t = tiles::load_tile(&loaded, &plan, &model, tile)
        .unwrap()
        .unwrap();
    let bytes: Vec<u8> = t
        .mean
        .iter()
        .chain(&t.var)
        .flat_map(|v| v.to_le_bytes())
        .collect();
    assert_eq!(
        (MODEL_REVISION, fingerprint(&[&bytes])),
        PINNED,
        "a tile's numbers changed: raise MODEL_REVISION (kerrain-model, saved.rs) and pin the new (revision, hash) here"
    );
}

#[test]
fn shards_of_the_campus_scene_are_balanced_by_points() {
    let d = Dir::new("campus");
    let scene = kerrain_synth::campus::Campus::new(1.0, 0);
    let pts = scene.scan(0.02, 0);
    kerrain_io::xyz::write_points(&d.0.join("points.xyz"), "# campus", &pts, Some(3)).unwrap();
    let text = std::fs::read_to_string(repo().join("pipelines/campus.toml"))
        .unwrap()
        .replace("../out/campus/points.xyz", "points.xyz");
    let job = d.0.join("campus.toml");
    std::fs::write(&job, text).unwrap();
    let loaded = load(&job, Some(&d.0.join("out"))).unwrap();
    let prepared = plan::prepare(&loaded).unwrap();
    let planned = prepared.write(&loaded.out_dir, &Quiet).unwrap();
    let counts = planned.tile_counts();
    let owner = shard::assign(&counts, 4);
    let mut load = [0u64; 4];
    for (t, &s) in owner.iter().enumerate() {
        load[s] += counts[t];
    }
    let mean = load.iter().sum::<u64>() as f64 / 4.0;
    let ratio = *load.iter().max().unwrap() as f64 / mean;
    println!(
        "campus: {} tiles, points per shard {load:?}, max/mean {ratio:.4}",
        counts.len()
    );
    assert!(ratio <= 1.15, "max/mean {ratio}");
}

#[test]
fn a_raster_too_large_fails_before_anything_is_computed_naming_rows_and_cols() {
    let d = Dir::new("cells");
    let out = d.0.join("out");
    // An extent (or a LAS header's bounds) gives the raster's size before anything is read.
    let typo = ci_job(
        &d,
        "typo.toml",
        "extent = [515378.6, 4918348.4, 515381.7, 4918352.4]",
        "",
    )
    .to_string_lossy()
    .into_owned();
    let text = std::fs::read_to_string(&typo)
        .unwrap()
        .replace("resolution = 0.1", "resolution = 1e-6");
    std::fs::write(&typo, text).unwrap();
    let start = std::time::Instant::now();
    let err = run::run(Path::new(&typo), Some(&out), None, &Quiet).unwrap_err();
    let msg = format!("{err:#}");
    println!(
        "resolution = 1e-6: failed after {:.3} s: {msg}",
        start.elapsed().as_secs_f64()
    );
    assert!(msg.contains("4.000e6 rows x 3.100e6 cols"), "{msg}");
    assert!(!out.exists(), "nothing written");
    let small = ci_job(&d, "small.toml", "max_cells = 100", "");
    let err = run::run(&small, Some(&out), None, &Quiet).unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("40 rows x 31 cols") && msg.contains("above output.max_cells = 100"),
        "{msg}"
    );
    assert!(!out.exists(), "nothing written");
}

#[test]
fn new_points_in_one_corner_recompute_only_the_tiles_they_reach_with_a_kept_model() {
    let d = Dir::new("incremental");
    let out = d.0.join("out");
    let text = std::fs::read_to_string(repo().join("tests/data/lone_star_crop.xyz")).unwrap();
    std::fs::write(d.0.join("points.xyz"), &text).unwrap();
    let job = d.0.join("job.toml");
    std::fs::write(
        &job,
        "[input]\npath = \"points.xyz\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\nextent = [515378.6, 4918348.4, 515381.7, 4918352.4]\n[model]\nkeep = true\n[tiling]\ncore = 1.5\n",
    )
    .unwrap();
    run::run(&job, Some(&out), Some(1), &Quiet).unwrap();
    let model = report(&out)["model"].clone();
    // A new scan of the south-west corner: every point there measured again 0.3 m lower
    // (each cell's lowest point changes).
    let pts: Vec<[f64; 3]> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let corner: Vec<String> = pts
        .iter()
        .filter(|p| p[0] < 515379.1 && p[1] < 4918348.9)
        .map(|p| format!("{} {} {}", p[0], p[1], p[2] - 0.3))
        .collect();
    assert!(!corner.is_empty());
    std::fs::write(
        d.0.join("points.xyz"),
        format!("{text}{}\n", corner.join("\n")),
    )
    .unwrap();
    run::run(&job, Some(&out), Some(1), &Quiet).unwrap();
    let r = report(&out);
    let reused = r["tiles_reused"].as_u64().unwrap();
    println!("{} corner points: {reused} of 9 tiles reused", corner.len());
    assert!(reused > 0 && reused < 9, "{reused} of 9 reused");
    assert_eq!(r["model"], model, "the kept model");
    let incremental: Vec<Vec<u8>> = ["elevation.tif", "variance.tif"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    // Every tile computed from scratch with the same model gives the same bytes.
    std::fs::remove_dir_all(out.join("tiles")).unwrap();
    run::run(&job, Some(&out), Some(1), &Quiet).unwrap();
    assert_eq!(report(&out)["tiles_reused"], 0);
    for (k, f) in ["elevation.tif", "variance.tif"].iter().enumerate() {
        assert!(std::fs::read(out.join(f)).unwrap() == incremental[k], "{f}");
    }
}
