//! The paper's artificial terrain (Fig. 2): 441 points on a 21 x 21 unit grid.
//!
//! The paper gives no formula, only a picture and a description: uniform plateaus at
//! several heights with sharp steps, a curved edge between the lowest two, and a
//! corner in the middle where three heights meet. This layout has all three:
//!
//! ```text
//!  y 20 +-----------------------------+
//!       |           height 3          |
//!  y 10 +--------------+--------------+   <- T-corner at (10, 10): heights 1, 2, 3
//!       | 1    .-'     |              |
//!       |   .-'  0     |   height 2   |
//!       | /  (quarter  |              |
//!     0 +-circle r=8)--+--------------+
//!       0             10             20  x
//! ```
//!
//! Every step falls between two grid lines (see [`height`]), so no sample lies on one.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Grid side: 21 points, coordinates 0..=20.
pub const SIDE: usize = 21;

/// Noise-free height at a location.
pub fn height(x: f64, y: f64) -> f64 {
    if y > 10.0 {
        3.0
    } else if x > 10.0 {
        2.0
    } else if x * x + y * y < 8.0 * 8.0 {
        0.0
    } else {
        1.0
    }
}

/// Grid cell locations in row-major order (y outer, x inner), with their true heights.
pub fn grid() -> Vec<[f64; 3]> {
    (0..SIDE * SIDE)
        .map(|i| {
            let (x, y) = ((i % SIDE) as f64, (i / SIDE) as f64);
            [x, y, height(x, y)]
        })
        .collect()
}

/// One noisy sample of the terrain.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Training points `x, y, z` (z with noise), in grid order, removed cells left out.
    pub train: Vec<[f64; 3]>,
    /// Grid indices of the removed cells, ascending.
    pub removed: Vec<usize>,
}

/// Adds white noise of std `noise` to every cell and removes `round(frac * 441)` cells
/// chosen uniformly, all from `seed` (ChaCha8, so the same on every platform).
pub fn sample(noise: f64, removed_fraction: f64, seed: u64) -> Sample {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise.max(0.0)).expect("finite noise");
    let cells = grid();
    let noisy: Vec<[f64; 3]> = cells
        .iter()
        .map(|c| [c[0], c[1], c[2] + normal.sample(&mut rng)])
        .collect();
    let k = (removed_fraction.clamp(0.0, 1.0) * cells.len() as f64).round() as usize;
    let mut order: Vec<usize> = (0..cells.len()).collect();
    order.shuffle(&mut rng);
    let mut removed = order[..k].to_vec();
    removed.sort_unstable();
    let mut keep = vec![true; cells.len()];
    for &r in &removed {
        keep[r] = false;
    }
    let train = noisy
        .into_iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(p))
        .collect();
    Sample { train, removed }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terrain_has_four_plateaus_and_a_three_height_corner() {
        let g = grid();
        assert_eq!(g.len(), 441);
        let mut heights: Vec<i64> = g.iter().map(|p| p[2] as i64).collect();
        heights.sort();
        heights.dedup();
        assert_eq!(heights, vec![0, 1, 2, 3]);
        let around: Vec<f64> = [(10.0, 10.0), (11.0, 10.0), (10.0, 11.0)]
            .iter()
            .map(|&(x, y)| height(x, y))
            .collect();
        assert_eq!(around, vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn samples_are_seeded() {
        let a = sample(0.1, 0.15, 3);
        let b = sample(0.1, 0.15, 3);
        assert_eq!(a.train, b.train);
        assert_eq!(a.removed.len(), 66);
        assert_eq!(a.train.len(), 441 - 66);
        assert_ne!(a.train, sample(0.1, 0.15, 4).train);
    }
}
