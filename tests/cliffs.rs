//! Cliffs: at a quarry's near-vertical faces (10-50 m over 0.8 m, `kerrain synth quarry`)
//! the default model keeps the step where it has data and does not pull the benches beside
//! a face towards a smooth trend across it.

use kerrain_synth::quarry::Quarry;

use crate::util::{predict_cmd, read_prediction, Dir};

/// Mean squared error of `pred` against the scene's ground at the points `keep` selects.
fn mse(q: &Quarry, pred: &[[f64; 4]], keep: impl Fn([f64; 2]) -> bool) -> (f64, usize) {
    let e: Vec<f64> = pred
        .iter()
        .filter(|p| keep([p[0], p[1]]))
        .map(|p| (p[2] - q.ground(p[0], p[1])).powi(2))
        .collect();
    (e.iter().sum::<f64>() / e.len().max(1) as f64, e.len())
}

#[test]
fn quarry_faces_stay_sharp_and_do_not_bend_the_benches_beside_them() {
    let d = Dir::new("cliffs");
    let noise = 0.05;
    let q = Quarry::new(0);
    let points = q.scan(12_000, noise, 0);
    // Held out: one point in ten, and every point within 30 m of a point on the third
    // face (a gap the face crosses).
    let (r3, _) = q.faces[2];
    let on_face = q.toward_centre(r3);
    let (mut train, mut test) = (String::new(), String::new());
    for (k, p) in points.iter().enumerate() {
        let line = format!("{:.3} {:.3} {:.4}\n", p[0], p[1], p[2]);
        if k % 10 == 0 || (p[0] - on_face[0]).hypot(p[1] - on_face[1]) < 30.0 {
            test += &line;
        } else {
            train += &line;
        }
    }
    let (train, test) = (d.write("train.xyz", &train), d.write("test.xyz", &test));
    let pred = |method: &str, at: &std::path::Path, name: &str| {
        let out = d.path(name);
        let o = predict_cmd(&train, at, &out, &["--method", method]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        read_prediction(&out)
    };
    // At its own points, beyond a metre of a face, the map is the ground within the noise.
    let at_data = pred("adaptive", &train, "at-data.pred");
    let (bench, n) = mse(&q, &at_data, |p| q.face_distance(p[0], p[1]) > 1.0);
    println!(
        "at the data beyond 1 m of a face: rmse {:.4} m over {n} points",
        bench.sqrt()
    );
    assert!(
        bench.sqrt() < 1.5 * noise,
        "rmse {} at the data",
        bench.sqrt()
    );
    // Held out, beside the faces: no worse than linear interpolation, which cannot smooth,
    // while the stationary GP (one smooth kernel) is.
    let (adaptive, tin) = (
        pred("adaptive", &test, "a.pred"),
        pred("tin", &test, "t.pred"),
    );
    let smooth = pred("standard", &test, "s.pred");
    for (lo, hi) in [(0.0, 5.0), (5.0, 20.0)] {
        let band = |p: [f64; 2]| (lo..hi).contains(&q.face_distance(p[0], p[1]));
        let ((a, n), (t, _)) = (mse(&q, &adaptive, band), mse(&q, &tin, band));
        let (g, _) = mse(&q, &smooth, band);
        println!(
            "held out {lo}-{hi} m from a face: {n} points, MSE adaptive {a:.2}, tin {t:.2}, standard {g:.2}"
        );
        assert!(a <= 1.05 * t, "{lo}-{hi} m: adaptive {a} against tin {t}");
        assert!(
            g > 1.3 * t,
            "{lo}-{hi} m: the stationary GP {g} against tin {t}"
        );
    }
}
