//! `kerrain run`: determinism across thread counts, seams between tiles, resume after
//! damaged checkpoints, and bad job files. Kills at chosen points of a run are in
//! `hostile.rs`.

use std::path::Path;

use crate::util::{kerrain, s, Dir};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lone_star_crop.xyz");

fn job(d: &Dir, extra: &str) -> std::path::PathBuf {
    d.write(
        "job.toml",
        &format!(
            "[input]\npath = \"{DATA}\"\n\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n\n[tiling]\ncore = 1.5\n{extra}"
        ),
    )
}

fn rasters(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    (
        std::fs::read(dir.join("elevation.tif")).unwrap(),
        std::fs::read(dir.join("variance.tif")).unwrap(),
    )
}

fn run_ok(job: &Path, out: &Path, threads: &str) {
    let o = kerrain(&["run", s(job), "--out", s(out), "--threads", threads]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn same_rasters_for_any_thread_count_and_after_damaged_checkpoints() {
    let d = Dir::new("run-determinism");
    let job = job(&d, "");
    let (one, two) = (d.path("one"), d.path("two"));
    run_ok(&job, &one, "1");
    run_ok(&job, &two, "2");
    assert!(rasters(&one) == rasters(&two), "--threads 1 and 2 differ");

    // A truncated, a foreign (another tile's) and a garbage checkpoint are recomputed.
    let tiles = two.join("tiles");
    let t1 = std::fs::read(tiles.join("tile-00001.bin")).unwrap();
    std::fs::write(tiles.join("tile-00001.bin"), &t1[..t1.len() / 2]).unwrap();
    std::fs::copy(tiles.join("tile-00003.bin"), tiles.join("tile-00002.bin")).unwrap();
    std::fs::write(tiles.join("tile-00004.bin"), b"not a checkpoint").unwrap();
    let status = kerrain(&["status", s(&job), "--out", s(&two)]);
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(text.contains("6 of 9 tiles done, 3 pending"), "{text}");
    run_ok(&job, &two, "2");
    assert!(rasters(&one) == rasters(&two), "rerun after damage differs");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(two.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["tiles_reused"], 6);
}

/// The raster's Float32 values, decoded by the `tiff` crate (tiles and all).
fn decode(path: &Path) -> Vec<f32> {
    let file = std::fs::File::open(path).unwrap();
    let mut dec = tiff::decoder::Decoder::new(std::io::BufReader::new(file)).unwrap();
    match dec.read_image().unwrap() {
        tiff::decoder::DecodingResult::F32(v) => v,
        _ => panic!("{}: not Float32", path.display()),
    }
}

#[test]
fn nine_tiles_give_the_single_tile_rasters_within_a_millimetre() {
    let d = Dir::new("run-seams");
    let (tiled, single) = (d.path("tiled"), d.path("single"));
    run_ok(&job(&d, ""), &tiled, "2");
    let one = d.write(
        "one.toml",
        &std::fs::read_to_string(d.path("job.toml"))
            .unwrap()
            .replace("core = 1.5", "core = 100.0"),
    );
    run_ok(&one, &single, "2");
    let tiles = |dir: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap()
    };
    assert_eq!(tiles(&tiled)["tiles"], 9);
    assert_eq!(tiles(&single)["tiles"], 1);
    for (name, tolerance) in [("elevation.tif", 1e-3), ("variance.tif", 1e-4)] {
        let (a, b) = (decode(&tiled.join(name)), decode(&single.join(name)));
        assert_eq!(a.len(), b.len());
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| {
                assert_eq!(*x == -9999.0, *y == -9999.0, "NoData differs");
                (x - y).abs()
            })
            .fold(0.0f32, f32::max);
        assert!(worst <= tolerance, "{name}: max |tiled - single| = {worst}");
    }
}

#[test]
fn bad_job_files_are_one_line_errors_naming_the_key_and_line() {
    let d = Dir::new("run-bad");
    let preset = d.write(
        "bad-model.toml",
        "[adaptation]\nsigma_min = 2.0\nsigma_max = 1.0\n",
    );
    let blocker = d.write("a-file", "");
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.0\ncrs = \"EPSG:32612\"\n"),
            vec!["job.toml:5", "output.resolution", "must be positive"],
        ),
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\nextent = [5.0, 0.0, 1.0, 3.0]\n"),
            vec!["job.toml:7", "output.extent", "xmin < xmax"],
        ),
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\nresolutoin = 2\n"),
            vec!["job.toml", "line 7", "resolutoin"],
        ),
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n[tiling]\nbuffer = 0.01\n"),
            vec!["job.toml:8", "tiling.buffer", "below the support radius"],
        ),
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n[model]\npreset = \"{}\"\n", s(&preset)),
            vec!["job.toml:8", "model.preset", "sigma_min"],
        ),
        (
            "[input]\npath = \"missing.xyz\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n".to_string(),
            vec!["job.toml:2", "input.path", "missing.xyz"],
        ),
        (
            format!("[input]\npath = \"{DATA}\"\n[output]\ndir = \"{}/sub\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n", s(&blocker)),
            vec!["a-file/sub", "cannot create the output directory"],
        ),
        // Keys in an inline table or given as dotted keys: the parser's spans name the line.
        (
            format!("output = {{ dir = \"out\", resolution = -1.0, crs = \"EPSG:32612\" }}\n[input]\npath = \"{DATA}\"\n"),
            vec!["job.toml:1", "output.resolution", "must be positive"],
        ),
        (
            format!("# tiling.buffer = 1.0\n\ntiling.buffer = 0.01\n[input]\npath = \"{DATA}\"\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n"),
            vec!["job.toml:3", "tiling.buffer", "below the support radius"],
        ),
    ];
    for (text, needles) in cases {
        let job = d.write("job.toml", &text);
        let o = kerrain(&["run", s(&job)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{text}\n{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        for n in needles {
            assert!(err.contains(n), "'{err}' should mention '{n}'");
        }
        assert!(!d.path("out").exists(), "nothing may be written: {text}");
    }
}
