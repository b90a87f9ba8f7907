//! Error measures.

/// Mean squared error of `pred` against `truth` at `at` (all entries when `None`).
pub fn mse(pred: &[f64], truth: &[f64], at: Option<&[usize]>) -> Option<f64> {
    let sq = |i: usize| (pred[i] - truth[i]).powi(2);
    let (sum, n) = match at {
        Some(idx) => (idx.iter().map(|&i| sq(i)).sum::<f64>(), idx.len()),
        None => ((0..pred.len()).map(sq).sum::<f64>(), pred.len()),
    };
    (n > 0).then(|| sum / n as f64)
}

/// Fraction of entries (at `at`, or all) where `|truth - mean| <= k sqrt(var)`.
pub fn coverage(
    mean: &[f64],
    var: &[f64],
    truth: &[f64],
    k: f64,
    at: Option<&[usize]>,
) -> Option<f64> {
    let hit = |i: usize| ((truth[i] - mean[i]).abs() <= k * var[i].max(0.0).sqrt()) as usize;
    let (hits, n) = match at {
        Some(idx) => (idx.iter().map(|&i| hit(i)).sum::<usize>(), idx.len()),
        None => ((0..mean.len()).map(hit).sum::<usize>(), mean.len()),
    };
    (n > 0).then(|| hits as f64 / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mse_and_coverage_by_hand() {
        let p = [1.0, 2.0, 3.0];
        let t = [1.0, 0.0, 4.0];
        assert_eq!(mse(&p, &t, None), Some(5.0 / 3.0));
        assert_eq!(mse(&p, &t, Some(&[1])), Some(4.0));
        assert_eq!(mse(&p, &t, Some(&[])), None);
        let v = [0.01, 1.0, 1.0];
        assert_eq!(coverage(&p, &v, &t, 1.0, None), Some(2.0 / 3.0));
        assert_eq!(coverage(&p, &v, &t, 2.0, None), Some(1.0));
    }
}
