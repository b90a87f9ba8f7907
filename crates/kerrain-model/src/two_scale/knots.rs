//! Knots of the coarse trend: one per occupied block, at the block's mean position and
//! median height, and the plane through them.

use kerrain_geom::{PlaneFit, Xy};

/// One knot per occupied block of side `block`: the block's mean x, y and median z, the
/// blocks in order of their (column, row) index. The points are sorted by block once (24
/// bytes each) rather than gathered into a list per block: at one block per spacing nearly
/// every point opens a block of its own.
pub(super) fn block_knots(xy: &[Xy], z: &[f64], block: f64) -> (Vec<Xy>, Vec<f64>) {
    let mut keyed: Vec<((i64, i64), usize)> = xy
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (
                ((p[0] / block).floor() as i64, (p[1] / block).floor() as i64),
                i,
            )
        })
        .collect();
    // Unique by the index: the members of a block stay in index order.
    keyed.sort_unstable();
    let mut zs = Vec::new();
    keyed
        .chunk_by(|a, b| a.0 == b.0)
        .map(|members| {
            let n = members.len() as f64;
            let cx = members.iter().map(|&(_, i)| xy[i][0]).sum::<f64>() / n;
            let cy = members.iter().map(|&(_, i)| xy[i][1]).sum::<f64>() / n;
            zs.clear();
            zs.extend(members.iter().map(|&(_, i)| z[i]));
            zs.sort_by(f64::total_cmp);
            let m = zs.len();
            let median = if m % 2 == 1 {
                zs[m / 2]
            } else {
                0.5 * (zs[m / 2 - 1] + zs[m / 2])
            };
            ([cx, cy], median)
        })
        .unzip()
}

/// Least-squares plane `z = c0 + c1 x + c2 y`; a constant when the points are collinear.
pub(super) fn fit_plane(xy: &[Xy], z: &[f64]) -> [f64; 3] {
    let fit = PlaneFit::new(|add| {
        for (p, &v) in xy.iter().zip(z) {
            add(p[0], p[1], v);
        }
    });
    if fit.det() <= 1e-12 * (fit.sxx * fit.syy).max(f64::MIN_POSITIVE) {
        return [fit.mean[2], 0.0, 0.0];
    }
    fit.plane()
}

/// The least-squares plane through the knots; their mean height when fewer than 3.
pub(super) fn knot_plane(knots: &[Xy], z: &[f64]) -> [f64; 3] {
    if knots.len() >= 3 {
        fit_plane(knots, z)
    } else {
        [z.iter().sum::<f64>() / z.len().max(1) as f64, 0.0, 0.0]
    }
}

pub(super) fn plane_at(plane: &[f64; 3], q: Xy) -> f64 {
    plane[0] + plane[1] * q[0] + plane[2] * q[1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knots_are_block_medians() {
        let xy = [[0.1, 0.1], [0.2, 0.3], [0.3, 0.2], [1.5, 0.5]];
        let z = [1.0, 5.0, 2.0, 7.0];
        let (k, kz) = block_knots(&xy, &z, 1.0);
        assert_eq!(kz, vec![2.0, 7.0]);
        assert!((k[0][0] - 0.2).abs() < 1e-12 && (k[1][0] - 1.5).abs() < 1e-12);
        let plane = fit_plane(
            &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            &[1.0, 3.0, 0.0, 2.0],
        );
        assert!(
            (plane[0] - 1.0).abs() < 1e-12
                && (plane[1] - 2.0).abs() < 1e-12
                && (plane[2] + 1.0).abs() < 1e-12
        );
    }
}
