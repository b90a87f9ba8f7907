//! `kerrain predict`: output format and bad input.

use crate::util::{kerrain, predict_cmd, read_prediction, s, Dir};

const TRAIN: &str = "# a tilted plane with a bump\n\
0 0 1.0\n1 0 1.5\n2 0 2.0\n0 1 1.2\n1 1 2.9\n2 1 2.2\n0 2 1.4\n1 2 1.9\n2 2 2.4\n";

fn assert_fails_cleanly(out: &std::process::Output, needles: &[&str], target: &std::path::Path) {
    assert!(!out.status.success(), "expected failure");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one-line error, got: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "error '{err}' should mention '{n}'");
    }
    assert!(!target.exists(), "no output may be written on error");
}

#[test]
fn predict_writes_one_row_per_query_in_query_order() {
    let d = Dir::new("order");
    let train = d.write("train.xyz", TRAIN);
    let at = d.write("q.xy", "# queries\n1.5 0.5 extra\n0 0\n2.5 2.5\n1 1\n");
    for method in [
        "standard",
        "bounded-linear",
        "bounded-inverse",
        "direct-inverse",
        "tin",
        "idw",
        "nearest",
    ] {
        let out_path = d.path(&format!("{method}.txt"));
        let out = predict_cmd(&train, &at, &out_path, &["--method", method]);
        assert!(
            out.status.success(),
            "{method}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows = read_prediction(&out_path);
        let xy: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
        assert_eq!(
            xy,
            vec![[1.5, 0.5], [0.0, 0.0], [2.5, 2.5], [1.0, 1.0]],
            "{method}"
        );
        for r in &rows {
            assert!(r[2].is_finite(), "{method}: mean {r:?}");
            if method == "tin" || method == "idw" || method == "nearest" {
                assert!(r[3].is_nan(), "baselines have no variance");
            } else {
                assert!(r[3].is_finite() && r[3] >= 0.0, "{method}: variance {r:?}");
            }
        }
    }
}

#[test]
fn with_noise_adds_the_learned_noise_variance() {
    let d = Dir::new("noise");
    let smooth: String = (0..64)
        .map(|i| {
            let (x, y) = ((i % 8) as f64 * 0.5, (i / 8) as f64 * 0.5);
            format!(
                "{x} {y} {}\n",
                (x * 0.8).sin() + 0.3 * y + 0.01 * ((i * 37 % 11) as f64 - 5.0)
            )
        })
        .collect();
    let train = d.write("train.xyz", &smooth);
    let at = d.write("q.xy", "0.5 0.5\n15 15\n");
    let latent = d.path("latent.txt");
    let noisy = d.path("noisy.txt");
    for (p, extra) in [(&latent, None), (&noisy, Some("--with-noise"))] {
        let mut args = vec![
            "predict",
            "--train",
            s(&train),
            "--at",
            s(&at),
            "--out",
            s(p),
            "--method",
            "standard",
        ];
        args.extend(extra);
        assert!(kerrain(&args).status.success());
    }
    let text = std::fs::read_to_string(&latent).unwrap();
    let noise: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("# hyperparameters: "))
        .and_then(|l| {
            l.split_whitespace()
                .skip_while(|w| *w != "noise_var")
                .nth(1)
        })
        .unwrap()
        .parse()
        .unwrap();
    let (a, b) = (read_prediction(&latent), read_prediction(&noisy));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x[2], y[2]);
        assert!((y[3] - x[3] - noise).abs() <= 1e-12 * y[3].max(1.0));
    }
    // Far from the data the latent variance approaches the prior signal variance.
    assert!(a[1][3] > a[0][3]);
}

#[test]
fn same_input_gives_the_same_bytes() {
    let d = Dir::new("determinism");
    let train = d.write("train.xyz", TRAIN);
    let at = d.write("q.xy", "0.5 0.5\n1.7 0.2\n");
    let (o1, o2) = (d.path("1.txt"), d.path("2.txt"));
    for o in [&o1, &o2] {
        assert!(kerrain(&[
            "predict",
            "--train",
            s(&train),
            "--at",
            s(&at),
            "--out",
            s(o)
        ])
        .status
        .success());
    }
    assert_eq!(std::fs::read(&o1).unwrap(), std::fs::read(&o2).unwrap());
}

#[test]
fn bad_training_input_is_a_one_line_error_naming_file_and_line() {
    let d = Dir::new("bad-train");
    let at = d.write("q.xy", "0 0\n");
    let out_path = d.path("out.txt");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "nonnumeric.xyz",
            "0 0 1\n1 0 one\n2 0 1\n",
            &["nonnumeric.xyz:2", "'one' is not a number"],
        ),
        (
            "nan.xyz",
            "0 0 1\n1 0 1\n# c\n2 0 NaN\n",
            &["nan.xyz:4", "not a finite number"],
        ),
        (
            "inf.xyz",
            "0 0 1\n1 inf 1\n2 0 1\n",
            &["inf.xyz:2", "not a finite number"],
        ),
        (
            "two.xyz",
            "0 0 1\n1 0 1\n",
            &["two.xyz", "at least 3 training points, found 2"],
        ),
        (
            "short.xyz",
            "0 0 1\n1 0\n2 0 1\n",
            &["short.xyz:2", "expected 3 numbers"],
        ),
        (
            "same.xyz",
            "1 1 1\n1 1 2\n1 1 3\n",
            &["same.xyz", "one x, y location"],
        ),
    ];
    for (name, text, needles) in cases {
        let train = d.write(name, text);
        let out = predict_cmd(&train, &at, &out_path, &[]);
        assert_fails_cleanly(&out, needles, &out_path);
    }
    let missing = d.path("missing.xyz");
    let out = predict_cmd(&missing, &at, &out_path, &[]);
    assert_fails_cleanly(&out, &["missing.xyz", "No such file"], &out_path);
    let out = predict_cmd(&d.0, &at, &out_path, &[]);
    assert_fails_cleanly(&out, &["is a directory"], &out_path);
}

#[test]
fn bad_query_and_config_input_is_a_one_line_error() {
    let d = Dir::new("bad-query");
    let train = d.write("train.xyz", TRAIN);
    let out_path = d.path("out.txt");
    let empty = d.write("empty.xy", "# nothing here\n\n");
    let out = predict_cmd(&train, &empty, &out_path, &[]);
    assert_fails_cleanly(&out, &["empty.xy", "no query points"], &out_path);
    let bad = d.write("bad.xy", "0 0\n0 zero\n");
    let out = predict_cmd(&train, &bad, &out_path, &[]);
    assert_fails_cleanly(&out, &["bad.xy:2"], &out_path);
    let at = d.write("q.xy", "0 0\n");
    let unknown = d.write(
        "unknown.toml",
        "[adaptation]\nsigma_min = 0.1\nsigma_mx = 2.0\n",
    );
    let out = predict_cmd(&train, &at, &out_path, &["--config", s(&unknown)]);
    assert_fails_cleanly(&out, &["unknown.toml", "line 3", "sigma_mx"], &out_path);
    let swapped = d.write(
        "swapped.toml",
        "[adaptation]\nsigma_min = 3.0\nsigma_max = 2.0\n",
    );
    let out = predict_cmd(&train, &at, &out_path, &["--config", s(&swapped)]);
    assert_fails_cleanly(
        &out,
        &["swapped.toml", "adaptation.sigma_min", "larger than"],
        &out_path,
    );
}

#[test]
fn every_shipped_config_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let cfg: kerrain_model::ModelConfig =
                toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            cfg.validate().unwrap();
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn eval_scores_methods_and_labels_test_points() {
    let d = Dir::new("eval");
    let train: String = (0..100)
        .map(|i| {
            let (x, y) = ((i % 10) as f64, (i / 10) as f64);
            format!("{x} {y} {}\n", 0.1 * x + 0.05 * y)
        })
        .collect();
    let train = d.write("train.xyz", &train);
    let test = d.write("test.xyz", "0.5 0.5 0.075\n3.5 3.5 0.525\n8.5 1.5 0.925\n");
    d.write("test_occluded.xyz", "3.5 3.5 0.525\n");
    d.write("test_random.xyz", "0.5 0.5 0.075\n8.5 1.5 0.925\n");
    let prefix = d.path("scores");
    let out = kerrain(&[
        "eval",
        "--train",
        s(&train),
        "--test",
        s(&test),
        "--methods",
        "tin,standard",
        "--out",
        s(&prefix),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = String::from_utf8_lossy(&out.stdout);
    assert!(md.contains("(1 occluded, 2 random)"), "{md}");
    let json: String = std::fs::read_to_string(d.path("scores.json")).unwrap();
    for key in [
        "\"method\": \"tin\"",
        "\"method\": \"standard\"",
        "\"mse_occluded\"",
        "\"nlpd\"",
        "\"cover2\"",
    ] {
        assert!(json.contains(key), "{key} in {json}");
    }
    // TIN is exact on a plane.
    let tin_mse: f64 = json
        .split("\"method\": \"tin\"")
        .nth(1)
        .and_then(|r| r.split("\"mse\": ").nth(1))
        .and_then(|v| v.split([',', '\n']).next())
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(tin_mse < 1e-20, "tin mse {tin_mse}");
}

#[test]
fn figure_writes_a_png() {
    let d = Dir::new("figure");
    let out = d.path("k.png");
    let run = kerrain(&[
        "figure",
        "paper-kernels",
        "--config",
        "configs/paper-synthetic.toml",
        "--out",
        s(&out),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let bad = kerrain(&["figure", "nope", "--out", s(&d.path("x.png"))]);
    assert!(!bad.status.success() && !d.path("x.png").exists());
}

#[test]
fn info_and_reduce_read_text_points_and_reject_bad_files() {
    let d = Dir::new("ingest");
    let csv = d.write(
        "pts.csv",
        "# a survey\nid,z,x,y\n1,3.0,0.01,0.02\n2,1.0,0.03,0.04\n3,9.0,0.5,0.5\n",
    );
    let out = kerrain(&["info", "--json", s(&csv)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["points"], 3);
    assert_eq!(
        v["bounds"],
        serde_json::json!([0.01, 0.02, 1.0, 0.5, 0.5, 9.0])
    );
    let reduced = d.path("reduced.xyz");
    let out = kerrain(&["reduce", s(&csv), "--cell", "0.1", "--out", s(&reduced)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&reduced).unwrap();
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows, ["0.030 0.040 1.000", "0.500 0.500 9.000"]);

    let target = d.path("never.xyz");
    let empty = d.write("empty.xyz", "# only a comment\n");
    let nan = d.write("nan.xyz", "1 2 3\n4 NaN 6\n");
    let not_las = d.write("text.las", "1 2 3\n");
    for (file, needles) in [
        (&empty, &["empty.xyz", "holds no points"][..]),
        (&nan, &["nan.xyz:2", "not a finite number"][..]),
        (&not_las, &["text.las", "LAS"][..]),
        (&d.0, &["is a directory"][..]),
    ] {
        let out = kerrain(&["info", s(file)]);
        assert_fails_cleanly(&out, needles, &target);
        let out = kerrain(&["reduce", s(file), "--out", s(&target)]);
        assert_fails_cleanly(&out, needles, &target);
    }
}

#[test]
fn synth_refuses_numbers_and_options_its_scene_cannot_use() {
    let d = Dir::new("synth-refusals");
    let out = d.path("scene");
    for (args, needle) in [
        (&["quarry", "--noise", "inf"][..], "--noise inf"),
        (&["campus", "--noise=-0.5"], "--noise -0.5"),
        (&["campus", "--scale", "1000"], "--scale 1000"),
        (&["campus", "--scale", "0"], "--scale 0"),
        (&["quarry", "--scale", "2"], "--scale: the quarry scene"),
        (
            &["surface", "--points", "1000000000000"],
            "--points 1000000000000",
        ),
        (&["surface", "--density", "0"], "--density 0"),
        (&["paper", "--removed", "1"], "--removed 1"),
        (&["paper", "--points", "5"], "--points: the paper scene"),
        (&["moon"], "unknown scene 'moon'"),
    ] {
        let mut all = vec!["synth", "--out", s(&out)];
        all.extend_from_slice(args);
        assert_fails_cleanly(&kerrain(&all), &[needle], &out);
    }
}
