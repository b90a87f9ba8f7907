//! Hostile inputs and faults, one test per kind of recipe: every bad file or job is a
//! one-line error naming the file (or the job key) and what is wrong, exit 1, no output
//! written or changed; a run killed after k of n tiles resumes with `tiles_reused` = k
//! and the same bytes; a run killed or failing while it writes its set leaves the
//! previous set intact, a learn killed while it learns the previous model; the output
//! directory's lock keeps a second run out.

use std::os::fd::AsRawFd;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::util::{kerrain, s, Dir};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lone_star_crop.xyz");
const SEED_LAS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/seed-f1.las");
const SEED_MCAP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/seed-zstd.mcap");

/// The error line of a command that must fail: exit 1, one error line (the last; progress
/// lines may precede it), every needle in it.
fn fails(out: &Output, needles: &[&str]) -> String {
    let all = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(1), "exit code; stderr: {all}");
    let errors: Vec<&str> = all
        .lines()
        .filter(|l| {
            !["tile ", "run: ", "plan: ", "learn: ", "tiles: ", "stitch: "]
                .iter()
                .any(|p| l.starts_with(&format!("kerrain: {p}")))
        })
        .collect();
    assert_eq!(errors.len(), 1, "one error line: {all}");
    let err = errors[0].to_string();
    assert!(
        all.trim_end().ends_with(&err),
        "the error comes last: {all}"
    );
    for n in needles {
        assert!(err.contains(n), "'{}' should mention '{n}'", err.trim_end());
    }
    err
}

/// A job over the CI crop (9 tiles of 1.5 m) with `extra` appended to `[output]`, and
/// `tail` after it.
fn job(d: &Dir, name: &str, input: &str, extra: &str, tail: &str) -> PathBuf {
    d.write(
        name,
        &format!(
            "[input]\npath = \"{input}\"\n\n[output]\ndir = \"out\"\nresolution = 0.1\ncrs = \"EPSG:32612\"\n{extra}\n[tiling]\ncore = 1.5\n{tail}"
        ),
    )
}

fn run(job: &Path, out: &Path, env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kerrain"))
        .args(["run", s(job), "--out", s(out), "--threads", "1"])
        .envs(env.iter().copied())
        .output()
        .unwrap()
}

/// The bytes of every file of the output set.
fn set(out: &Path) -> Vec<Vec<u8>> {
    [
        "elevation.tif",
        "variance.tif",
        "elevation.png",
        "variance.png",
        "report.json",
    ]
    .iter()
    .map(|f| std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))
    .collect()
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap()
}

/// Files a dead run may leave: staged sets other than the current one, temporary files.
fn leftovers(out: &Path) -> Vec<String> {
    let mut found = Vec::new();
    let sets: Vec<_> = std::fs::read_dir(out.join(".sets"))
        .unwrap()
        .flatten()
        .collect();
    if sets.len() != 1 {
        found.push(format!("{} staged sets", sets.len()));
    }
    for d in [out.to_path_buf(), out.join("tiles")] {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.contains(".tmp-") || n.contains(".tiles-") || n.contains(".link-") {
                found.push(n);
            }
        }
    }
    found
}

#[test]
fn mcap_files_with_hostile_lengths_are_one_line_errors() {
    let d = Dir::new("hostile-mcap");
    let magic = b"\x89MCAP0\r\n";
    let mut cases: Vec<(&str, Vec<u8>, &str)> = Vec::new();
    for (name, len) in [("len8e9.mcap", 8_000_000_000u64), ("lenmax.mcap", u64::MAX)] {
        let mut b = magic.to_vec();
        b.push(0x01);
        b.extend(len.to_le_bytes());
        cases.push((name, b, "beyond the limit of 1048576 for this file"));
    }
    // Seeded random bytes after the magic.
    let mut x: u64 = 12345;
    let mut b = magic.to_vec();
    b.extend((0..3000).map(|_| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x as u8
    }));
    cases.push(("random.mcap", b, ".mcap: "));
    // A flipped byte inside the zstd chunk of a file mcap-ros2-support wrote: the chunk's
    // CRC (or zstd's own check) catches it before any point is decoded.
    let mut b = std::fs::read(SEED_MCAP).unwrap();
    let at = b.len() / 3;
    b[at] ^= 0x40;
    cases.push(("flipped.mcap", b, "corrupt"));
    for (name, bytes, needle) in cases {
        let p = d.path(name);
        std::fs::write(&p, &bytes).unwrap();
        let out = kerrain(&["info", s(&p)]);
        fails(&out, &[name, needle]);
    }
}

#[test]
fn las_files_with_hostile_headers_are_one_line_errors() {
    let d = Dir::new("hostile-las");
    let seed = std::fs::read(SEED_LAS).unwrap();
    let patch = |name: &str, at: usize, bytes: &[u8]| {
        let mut b = seed.clone();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        let p = d.path(name);
        std::fs::write(&p, &b).unwrap();
        p
    };
    // The x scale factor (byte 131) 0: every x would be the offset.
    let p = patch("scale0.las", 131, &0f64.to_le_bytes());
    fails(
        &kerrain(&["info", s(&p)]),
        &["scale0.las", "x scale factor 0"],
    );
    // The header's max x (byte 179) moved 1 m below the points: the points outside it
    // by more than a scale step are corrupt, and the error names the first.
    let max_x = f64::from_le_bytes(seed[179..187].try_into().unwrap());
    let p = patch("bounds.las", 179, &(max_x - 1.0).to_le_bytes());
    fails(
        &kerrain(&["info", s(&p)]),
        &[
            "bounds.las",
            "corrupt: point ",
            "outside the header's bounds",
        ],
    );
    // A corrupted header size (byte 94) is reported as such.
    let p = patch("hsize.las", 94, &100u16.to_le_bytes());
    fails(
        &kerrain(&["info", s(&p)]),
        &["hsize.las", "its size (byte 94) is 100"],
    );
    // A point count (byte 107) the file cannot hold.
    let p = patch("count.las", 107, &1_000_000u32.to_le_bytes());
    fails(
        &kerrain(&["info", s(&p)]),
        &["count.las", "declares 1000000 points", "the file holds 40"],
    );
    // The same file truncated after 25 points is reported with what it holds.
    let mut b = seed.clone();
    let offset = u32::from_le_bytes(seed[96..100].try_into().unwrap()) as usize;
    let record = u16::from_le_bytes(seed[105..107].try_into().unwrap()) as usize;
    b.truncate(offset + 25 * record + 3);
    let p = d.path("cut.las");
    std::fs::write(&p, &b).unwrap();
    fails(
        &kerrain(&["info", s(&p)]),
        &["cut.las", "declares 40 points", "holds 25"],
    );
}

#[test]
fn text_files_with_boms_nuls_synonyms_and_decimal_commas() {
    let d = Dir::new("hostile-text");
    for (name, text) in [
        ("a.csv", "id,easting,northing,elev\n7,1,2,3\n8,4,5,6\n"),
        ("b.csv", "id,x,y,height\n7,1,2,3\n8,4,5,6\n"),
        ("c.csv", "\"id\",\"x\",\"y\",\"z\"\n7,1,2,3\n8,4,5,6\n"),
        ("d.csv", "\u{feff}x y z\n1 2 3\n4 5 6\n"),
    ] {
        let p = d.write(name, text);
        let out = kerrain(&["info", "--json", s(&p)]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(
            v["bounds"],
            serde_json::json!([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            "{name}"
        );
    }
    let p = d.write("comma.txt", "5,12;9,50;0,02\n6,12;9,50;0,03\n");
    fails(
        &kerrain(&["info", s(&p)]),
        &["comma.txt:1", "'5,12' has a decimal comma"],
    );
    let p = d.write("nul.xyz", "1 2 3\n\0\0\0\n");
    let err = fails(&kerrain(&["info", s(&p)]), &["nul.xyz:2", "NUL byte"]);
    assert!(!err.contains('\0'));
    let p = d.write("noz.csv", "id,x,y,intensity\n1,2,3,4\n");
    fails(
        &kerrain(&["info", s(&p)]),
        &["noz.csv:1", "does not name x, y and z"],
    );
}

#[test]
fn reduce_refuses_a_cell_too_small_for_its_coordinates_and_bad_transforms() {
    let d = Dir::new("hostile-reduce");
    let out = d.path("o.xyz");
    let r = kerrain(&["reduce", DATA, "--cell", "1e-13", "--out", s(&out)]);
    fails(
        &r,
        &[
            "lone_star_crop.xyz",
            "point 0",
            "cell index",
            "use a larger cell",
        ],
    );
    for t in ["0,0,0,0,0,0,0", "0,0,0,nan,0,0,1", "nan,0,0,0,0,0,1"] {
        let r = kerrain(&[
            "reduce",
            SEED_MCAP,
            "--fixed-transform",
            t,
            "--out",
            s(&out),
        ]);
        fails(&r, &["--fixed-transform"]);
    }
    assert!(!out.exists());
}

#[test]
fn bad_job_numbers_are_refused_before_learning_naming_key_and_limit() {
    let d = Dir::new("hostile-job");
    let far = d.write("far.xyz", "0 0 0\n1e160 0 1\n0 1e160 2\n1e160 1e160 3\n");
    let cases: Vec<(String, &str, Vec<&str>)> = vec![
        (
            "RES1e-6".into(),
            "",
            vec![
                "job.toml:6",
                "output.resolution",
                "4096 cells per tile side",
            ],
        ),
        (
            "RES1e-300".into(),
            "",
            vec!["output.resolution", "limit of"],
        ),
        (
            "extent = [0.0, 0.0, 1e7, 1e7]".into(),
            "",
            vec!["job.toml:8", "output.extent", "above the limit of"],
        ),
        (
            "extent = [0.0, 0.0, 10.0, 10.0]".into(),
            "",
            vec![
                "output.extent",
                "holds none of the 621 points after reduction",
            ],
        ),
        (
            "nodata = 1e40".into(),
            "",
            vec!["job.toml:8", "output.nodata", "finite"],
        ),
        (
            String::new(),
            "threads = 100000",
            vec!["tiling.threads", "limit of 1024"],
        ),
        (
            String::new(),
            "buffer = nan",
            vec!["tiling.buffer", "finite"],
        ),
        (
            String::new(),
            "[mls]\nlevel_gap = -1.0",
            vec!["mls.level_gap", "positive"],
        ),
        (
            String::new(),
            "[mls]\noverhang_radius = 1e9",
            vec!["mls.overhang_radius", "between 0 and 100"],
        ),
        (
            String::new(),
            "[check]\ntest = \"missing.xyz\"",
            vec!["check.test", "missing.xyz"],
        ),
    ];
    for (output, tiling, needles) in cases {
        let job = job(&d, "job.toml", DATA, &output, tiling);
        if let Some(res) = output.strip_prefix("RES") {
            let text = std::fs::read_to_string(&job).unwrap();
            let text = text.replace("resolution = 0.1", &format!("resolution = {res}"));
            std::fs::write(&job, text.replace(&output, "")).unwrap();
        }
        let out = kerrain(&["run", s(&job)]);
        let err = fails(&out, &needles);
        assert!(!err.contains("learning"), "{err}");
        assert!(!d.path("out").exists(), "nothing may be written: {err}");
    }
    for (crs, needle) in [
        ("EPSG:0", "not a coordinate reference system code"),
        ("EPSG:32767", "32767 means user-defined"),
        ("EPSG:4326", "geographic (degrees)"),
    ] {
        let text = std::fs::read_to_string(job(&d, "job.toml", DATA, "", ""))
            .unwrap()
            .replace("EPSG:32612", crs);
        let crs_job = d.write("job.toml", &text);
        fails(&kerrain(&["run", s(&crs_job)]), &["output.crs", needle]);
    }
    // Finite but extreme coordinates: refused by the reduction's cell index, no panic.
    let far_job = job(&d, "far.toml", s(&far), "", "");
    fails(
        &kerrain(&["run", s(&far_job)]),
        &["far.xyz: point 1 at (1e160, 0.0)", "cell index 1.000e161"],
    );
    // A NaN transform on MCAP input.
    let nan_job = job(&d, "nan.toml", SEED_MCAP, "", "");
    let text = std::fs::read_to_string(&nan_job).unwrap().replace(
        "[output]",
        "transform = [nan, 0, 0, 0, 0, 0, 1]\n\n[output]",
    );
    std::fs::write(&nan_job, text).unwrap();
    fails(
        &kerrain(&["run", s(&nan_job)]),
        &["input.transform", "non-finite"],
    );
    assert!(!d.path("out").exists());
}

#[test]
fn a_run_killed_after_k_tiles_resumes_them_and_a_damaged_checkpoint_is_recomputed() {
    let d = Dir::new("hostile-kill-tiles");
    let job = job(&d, "job.toml", DATA, "", "");
    let reference = d.path("reference");
    assert!(run(&job, &reference, &[]).status.success());
    assert_eq!(report(&reference)["tiles"], 9);
    let out = d.path("killed");
    for k in [1usize, 4, 8] {
        let _ = std::fs::remove_dir_all(&out);
        let killed = run(
            &job,
            &out,
            &[("KERRAIN_FAULT_KILL_AFTER_TILES", &k.to_string())],
        );
        assert_eq!(
            killed.status.signal(),
            Some(9),
            "killed by SIGKILL after {k} tiles"
        );
        assert!(!out.join("elevation.tif").exists(), "no set before the end");
        let status = kerrain(&["status", s(&job), "--out", s(&out)]);
        let text = String::from_utf8_lossy(&status.stdout);
        assert!(text.contains(&format!("{k} of 9 tiles done")), "{text}");
        assert!(run(&job, &out, &[]).status.success());
        assert_eq!(
            report(&out)["tiles_reused"],
            k,
            "after a kill after {k} tiles"
        );
        assert!(
            set(&out)[..2] == set(&reference)[..2],
            "rasters after a kill after {k}"
        );
        assert_eq!(leftovers(&out), Vec::<String>::new());
    }
    // Two payload bytes of a checkpoint flipped: the checksum says recompute.
    let tile = out.join("tiles/tile-00004.bin");
    let mut b = std::fs::read(&tile).unwrap();
    let n = b.len();
    b[n - 9] ^= 0x01;
    b[n - 30] ^= 0x80;
    std::fs::write(&tile, &b).unwrap();
    assert!(run(&job, &out, &[]).status.success());
    assert_eq!(report(&out)["tiles_reused"], 8);
    assert!(set(&out)[..2] == set(&reference)[..2]);
}

#[test]
fn a_run_killed_or_failing_while_writing_its_set_leaves_the_old_set_intact() {
    let d = Dir::new("hostile-kill-set");
    let old_job = job(&d, "old.toml", DATA, "", "");
    let new_job = job(&d, "new.toml", DATA, "nodata = -7777.0", "");
    let out = d.path("out");
    assert!(run(&old_job, &out, &[]).status.success());
    let old = set(&out);
    for point in ["elevation-written", "before-switch"] {
        let killed = run(&new_job, &out, &[("KERRAIN_FAULT_KILL_AT", point)]);
        assert_eq!(killed.status.signal(), Some(9), "killed at {point}");
        assert!(
            set(&out) == old,
            "the old set changed after a kill at {point}"
        );
    }
    // A file-size limit (ulimit -f, 1 KiB blocks in bash) is hit while writing: a clear
    // error, exit 1, the old set intact.
    let limited = Command::new("bash")
        .args(["-c", "ulimit -f 2; exec \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_kerrain"))
        .args(["run", s(&new_job), "--out", s(&out), "--threads", "1"])
        .output()
        .unwrap();
    fails(&limited, &["File too large"]);
    assert!(
        set(&out) == old,
        "the old set changed after a file-size limit"
    );
    // The next run removes what the dead ones left and switches to its own set.
    assert!(run(&new_job, &out, &[]).status.success());
    let new = set(&out);
    assert!(
        new[0] != old[0] && new[1] != old[1],
        "the new rasters differ (nodata)"
    );
    assert_eq!(leftovers(&out), Vec::<String>::new());
    assert_eq!(report(&out)["job"], s(&new_job));
}

/// The files of a model directory, by name.
fn model_files(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(out.join("model"))
        .unwrap()
        .flatten()
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (name, std::fs::read(e.path()).unwrap())
        })
        .collect();
    files.sort();
    files
}

#[test]
fn a_learn_killed_while_learning_leaves_the_previous_model_intact() {
    let d = Dir::new("hostile-kill-learn");
    let old_job = job(&d, "old.toml", DATA, "", "");
    d.write("seed.toml", "[two_scale]\ngap_seed = 1\n");
    let new_job = job(
        &d,
        "new.toml",
        DATA,
        "",
        "\n[model]\npreset = \"seed.toml\"\n",
    );
    let out = d.path("out");
    let stage = |stage: &str, job: &Path, env: &[(&str, &str)]| {
        Command::new(env!("CARGO_BIN_EXE_kerrain"))
            .args([stage, s(job), "--out", s(&out)])
            .env("TMPDIR", d.path(""))
            .envs(env.iter().copied())
            .output()
            .unwrap()
    };
    for st in ["plan", "learn"] {
        assert!(stage(st, &old_job, &[]).status.success(), "{st}");
    }
    let old = model_files(&out);
    assert_eq!(old.len(), 2, "model.bin and its thinned points");
    assert!(stage("plan", &new_job, &[]).status.success());
    for point in ["learn-sorted", "learn-thinned-written"] {
        let killed = stage("learn", &new_job, &[("KERRAIN_FAULT_KILL_AT", point)]);
        assert_eq!(killed.status.signal(), Some(9), "killed at {point}");
        assert!(
            model_files(&out) == old,
            "the model changed after a kill at {point}"
        );
    }
    // The next learn writes its own model and leaves nothing of the killed ones in the
    // model's directory.
    assert!(stage("learn", &new_job, &[]).status.success());
    let new = model_files(&out);
    assert_eq!(
        new.len(),
        2,
        "{:?}",
        new.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert!(
        new[0].0 == "model.bin" && new[0].1 != old[0].1,
        "another model"
    );
    assert!(new[1] == old[1], "the same thinned points");
}

/// A map large enough to be learned off its sorted points (more than the 40,000 points
/// learned in memory) and smooth enough that its coarse trend is tabulated: a lattice of
/// 215 x 215 points 0.5 m apart, jittered, over a gentle relief.
fn smooth_map(d: &Dir) -> PathBuf {
    let mut text = String::new();
    for i in 0..215 {
        for j in 0..215 {
            let (fi, fj) = (i as f64, j as f64);
            let x = 0.5 * fi + 0.13 * (7.1 * fj + 3.3 * fi).sin();
            let y = 0.5 * fj + 0.13 * (5.3 * fi + 1.7 * fj).cos();
            let z = 0.02 * x + 3.0 * (x / 40.0).sin() * (y / 35.0).cos();
            text.push_str(&format!("{x:.3} {y:.3} {z:.4}\n"));
        }
    }
    d.write("smooth.xyz", &text)
}

/// The default model's trend table lives in `model/trend-<hash>.bin`: a tile worker that
/// finds it damaged or missing refuses clearly, `kerrain learn` makes it again, and the
/// rasters are the same bytes as before.
#[test]
fn a_damaged_or_missing_trend_table_is_refused_and_learned_again() {
    let d = Dir::new("hostile-trend-table");
    let points = smooth_map(&d);
    let job = d.write(
        "job.toml",
        &format!(
            "[input]\npath = \"{}\"\n\n[output]\ndir = \"out\"\nresolution = 0.5\ncrs = \"EPSG:32612\"\n",
            s(&points)
        ),
    );
    let out = d.path("out");
    let stage = |stage: &str| {
        Command::new(env!("CARGO_BIN_EXE_kerrain"))
            .args([stage, s(&job), "--out", s(&out)])
            .env("TMPDIR", d.path(""))
            .output()
            .unwrap()
    };
    let ok = |stage_name: &str| {
        let o = stage(stage_name);
        assert!(
            o.status.success(),
            "{stage_name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    for st in ["plan", "learn", "tiles", "stitch"] {
        ok(st);
    }
    let rasters = || ["elevation.tif", "variance.tif"].map(|f| std::fs::read(out.join(f)).unwrap());
    let before = rasters();
    let tables: Vec<PathBuf> = std::fs::read_dir(out.join("model"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("trend-")
        })
        .collect();
    assert_eq!(tables.len(), 1, "the trend table was detached to its file");
    let table = &tables[0];
    let mut bytes = std::fs::read(table).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x10;
    std::fs::write(table, &bytes).unwrap();
    std::fs::remove_dir_all(out.join("tiles")).unwrap();
    let err = fails(&stage("tiles"), &["trend-", "damaged", "kerrain learn"]);
    assert!(err.contains(&table.file_name().unwrap().to_string_lossy().to_string()));
    std::fs::remove_file(table).unwrap();
    fails(
        &stage("tiles"),
        &["trend-", "cannot read the model's trend table"],
    );
    for st in ["learn", "tiles", "stitch"] {
        ok(st);
    }
    assert!(table.exists(), "learned again under the same hash");
    assert!(rasters() == before, "the same rasters");
}

#[test]
fn a_second_run_of_a_locked_output_directory_fails_clearly() {
    let d = Dir::new("hostile-lock");
    let job = job(&d, "job.toml", DATA, "", "");
    let out = d.path("out");
    std::fs::create_dir_all(&out).unwrap();
    let lock = std::fs::File::create(out.join(".kerrain.lock")).unwrap();
    // SAFETY: flock on a descriptor this test owns; released when `lock` is dropped.
    assert_eq!(unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) }, 0);
    std::fs::write(out.join(".kerrain.lock"), "4242").unwrap();
    let second = run(&job, &out, &[]);
    fails(&second, &["another kerrain run (pid 4242)", "out"]);
    drop(lock);
    assert!(run(&job, &out, &[]).status.success());
}

/// The job parser under seeded mutations: numbers replaced by hostile values, lines
/// deleted or duplicated, bytes flipped. `kerrain status` (load, ingest, tiling; no
/// learning) under a 2 GB address-space limit (`prlimit --as`) must exit 0 or 1 with one
/// error line, never panic (101) or die of a signal.
#[test]
fn mutated_job_files_end_in_ok_or_one_line_errors() {
    let d = Dir::new("hostile-job-mutation");
    let base = std::fs::read_to_string(job(
        &d,
        "base.toml",
        DATA,
        "extent = [515378.5, 4918348.4, 515381.7, 4918352.4]\nnodata = -9999.0",
        "buffer = 1.0\nthreads = 2\n[mls]\ncell = 0.1\nlevel_gap = 0.5\n",
    ))
    .unwrap();
    let values = [
        "0",
        "-1",
        "1e-300",
        "1e300",
        "nan",
        "inf",
        "-inf",
        "4294967296",
        "1e40",
        "\"x\"",
        "[]",
        "18446744073709551616",
        "0.0000001",
    ];
    let lines: Vec<&str> = base.lines().collect();
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = |n: usize| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % n as u64) as usize
    };
    let (mut ok, mut errors) = (0, 0);
    for case in 0..300 {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        for _ in 0..1 + next(2) {
            let k = next(l.len());
            match next(4) {
                0 | 1 => {
                    if let Some((key, _)) = l[k].split_once(" = ") {
                        l[k] = format!("{key} = {}", values[next(values.len())]);
                    }
                }
                2 => {
                    l.remove(k);
                }
                _ => {
                    let dup = l[k].clone();
                    l.insert(k, dup);
                }
            }
        }
        let mut text = l.join("\n").into_bytes();
        if next(4) == 0 {
            let k = next(text.len());
            text[k] ^= 1 << next(8);
        }
        let path = d.path("case.toml");
        std::fs::write(&path, &text).unwrap();
        let out = Command::new("prlimit")
            .args([
                "--as=2000000000",
                env!("CARGO_BIN_EXE_kerrain"),
                "status",
                s(&path),
            ])
            .output()
            .expect("prlimit (util-linux)");
        let err = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => ok += 1,
            Some(1) => {
                assert_eq!(err.trim_end().lines().count(), 1, "case {case}: {err}");
                assert!(err.starts_with("kerrain: error: "), "case {case}: {err}");
                errors += 1;
            }
            code => panic!(
                "case {case}: exit {code:?} (signal {:?}): {err}\n{}",
                out.status.signal(),
                String::from_utf8_lossy(&text)
            ),
        }
    }
    println!("job mutation: 300 cases, {ok} Ok, {errors} one-line errors, 0 panics");
    assert_eq!(ok + errors, 300);
    assert!(ok > 0 && errors > 0, "{ok} Ok, {errors} errors");
}
