//! The sparse path against the dense reference, and robustness on awkward inputs.

use crate::util::{kerrain, predict_cmd, read_prediction, s, Dir};

fn header_value(path: &std::path::Path, key: &str) -> f64 {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .find_map(|l| {
            l.strip_prefix(&format!("# {key} "))
                .map(|v| v.parse().unwrap())
        })
        .unwrap()
}

fn predict(d: &Dir, train: &str, at: &str, out: &str, extra: &[&str]) -> Vec<[f64; 4]> {
    let out_path = d.path(out);
    let run = predict_cmd(train.as_ref(), at.as_ref(), &out_path, extra);
    assert!(
        run.status.success(),
        "{out} {extra:?}: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    read_prediction(&out_path)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

/// Same tapered problem, dense and sparse factorisations: means, variances (exact mode)
/// and log marginal likelihoods (which contain the log-determinant) agree to 1e-8.
#[test]
fn dense_and_sparse_agree_on_the_same_tapered_problem() {
    let d = Dir::new("dense-vs-sparse");
    let cfg = d.write(
        "tapered.toml",
        "[solver]\ntaper_factor = 3.0\nvariance = \"exact\"\n",
    );
    let synth = kerrain(&[
        "synth",
        "paper",
        "--noise",
        "0.2",
        "--removed",
        "0.15",
        "--seed",
        "3",
        "--out",
        s(&d.0),
    ]);
    assert!(synth.status.success());
    let paper_train = d.path("train.xyz");
    let paper_grid = d.path("grid.xyz");
    let crop =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/lone_star_crop.xyz");
    let crop_q = d.write(
        "crop.q",
        &(0..60)
            .map(|i| {
                format!(
                    "{} {}\n",
                    515378.7 + (i % 10) as f64 * 0.39,
                    4918348.5 + (i / 10) as f64 * 0.61
                )
            })
            .collect::<String>(),
    );
    for (name, train, at) in [
        ("paper", &paper_train, &paper_grid),
        ("crop", &crop, &crop_q),
    ] {
        for method in ["standard", "bounded-linear"] {
            let tag = format!("{name}-{method}");
            let base = ["--method", method, "--config", s(&cfg)];
            let dense = predict(
                &d,
                s(train),
                s(at),
                &format!("{tag}.dense"),
                &[&base[..], &["--solver", "dense"]].concat(),
            );
            let sparse = predict(
                &d,
                s(train),
                s(at),
                &format!("{tag}.sparse"),
                &[&base[..], &["--solver", "sparse"]].concat(),
            );
            let vmax = dense.iter().fold(0.0f64, |m, r| m.max(r[3]));
            for (a, b) in dense.iter().zip(&sparse) {
                assert!(rel(a[2], b[2]) < 1e-8, "{tag}: mean {} vs {}", a[2], b[2]);
                assert!(
                    (a[3] - b[3]).abs() < 1e-8 * vmax,
                    "{tag}: variance {} vs {}",
                    a[3],
                    b[3]
                );
            }
            let (ld, ls) = (
                header_value(&d.path(&format!("{tag}.dense")), "lml"),
                header_value(&d.path(&format!("{tag}.sparse")), "lml"),
            );
            assert!(rel(ld, ls) < 1e-8, "{tag}: lml {ld} vs {ls}");
        }
    }
}

/// Local-conditioning variances are never below the exact ones and stay close.
#[test]
fn local_variance_bounds_the_exact_one_from_above() {
    let d = Dir::new("local-variance");
    let exact = d.write("exact.toml", "[solver]\nvariance = \"exact\"\n");
    let crop =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/lone_star_crop.xyz");
    let q = d.write(
        "q",
        &(0..400)
            .map(|i| {
                format!(
                    "{} {}\n",
                    515378.6 + (i % 20) as f64 * 0.2,
                    4918348.4 + (i / 20) as f64 * 0.2
                )
            })
            .collect::<String>(),
    );
    let e = predict(&d, s(&crop), s(&q), "exact", &["--config", s(&exact)]);
    let l = predict(&d, s(&crop), s(&q), "local", &[]);
    let mut worst: f64 = 0.0;
    for (a, b) in e.iter().zip(&l) {
        assert!(
            (a[2] - b[2]).abs() <= 1e-12 * a[2].abs(),
            "means are exact in both modes"
        );
        assert!(
            b[3] >= a[3] - 1e-12 * a[3].max(1e-12),
            "local {} below exact {}",
            b[3],
            a[3]
        );
        worst = worst.max((b[3] - a[3]) / a[3]);
    }
    assert!(
        worst < 0.05,
        "local variance within 5 % of exact, worst {worst:.3}"
    );
}

#[test]
fn awkward_inputs_give_finite_answers_or_clear_errors() {
    let d = Dir::new("robust");
    let q = d.write("q", "0.5 0.5\n3 3\n10 -2\n");
    let cases = [
        (
            "duplicates",
            "0 0 1\n0 0 2\n1 0 1\n1 0 1.5\n0 1 1\n1 1 1\n2 2 3\n2 0 1\n0 2 2\n",
        ),
        ("collinear", "0 0 1\n1 1 2\n2 2 3\n3 3 4\n4 4 5\n5 5 6\n"),
        (
            "flat",
            "0 0 5\n1 0 5\n2 0 5\n0 1 5\n1 1 5\n2 1 5\n0 2 5\n1 2 5\n2 2 5\n",
        ),
    ];
    for (name, text) in cases {
        let train = d.write(name, text);
        for method in ["standard", "bounded-linear", "tin"] {
            for solver in ["dense", "sparse"] {
                let rows = predict(
                    &d,
                    s(&train),
                    s(&q),
                    &format!("{name}-{method}-{solver}"),
                    &["--method", method, "--solver", solver],
                );
                for r in &rows {
                    assert!(r[2].is_finite(), "{name} {method} {solver}: {r:?}");
                    if method != "tin" {
                        assert!(
                            r[3].is_finite() && r[3] >= 0.0,
                            "{name} {method} {solver}: {r:?}"
                        );
                    }
                }
                if name == "flat" {
                    assert!(
                        rows.iter().all(|r| (r[2] - 5.0).abs() < 1e-6),
                        "flat stays flat: {rows:?}"
                    );
                }
            }
        }
    }
    // UTM-sized offsets: the same answer as the data near the origin, shifted.
    let local = "0 0 1\n1 0 1.5\n2 0 2.0\n0 1 1.2\n1 1 2.9\n2 1 2.2\n0 2 1.4\n1 2 1.9\n2 2 2.4\n1.5 1.5 2.2\n";
    let shifted: String = local
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|f| f.parse().unwrap()).collect();
            format!("{} {} {}\n", v[0] + 512345.0, v[1] + 5012345.0, v[2])
        })
        .collect();
    let a = d.write("local.xyz", local);
    let b = d.write("utm.xyz", &shifted);
    let qa = d.write("qa", "0.5 0.5\n1.2 1.7\n");
    let qb = d.write("qb", "512345.5 5012345.5\n512346.2 5012346.7\n");
    let pa = predict(&d, s(&a), s(&qa), "pa", &[]);
    let pb = predict(&d, s(&b), s(&qb), "pb", &[]);
    for (x, y) in pa.iter().zip(&pb) {
        assert!(
            (x[2] - y[2]).abs() < 1e-6 && (x[3] - y[3]).abs() < 1e-6,
            "{x:?} vs {y:?}"
        );
    }
    // A tile with one point is ill-posed: a clear error.
    let one = d.write("one.xyz", "1 1 1\n");
    let out = kerrain(&[
        "predict",
        "--train",
        s(&one),
        "--at",
        s(&q),
        "--out",
        s(&d.path("one.out")),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 3 training points, found 1"));
}
