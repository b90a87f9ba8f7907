//! A lidar-like test surface for benchmarks: points on a jittered grid of a given
//! density over a gentle slope with a curved step and a straight kerb, plus noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Height of the surface at `x, y` for a square of side `side` (m).
pub fn height(x: f64, y: f64, side: f64) -> f64 {
    let slope = 0.02 * x;
    let step = if (x - 0.3 * side).hypot(y - 0.3 * side) < 0.25 * side {
        0.5
    } else {
        0.0
    };
    let kerb = if y > 0.7 * side { 0.15 } else { 0.0 };
    slope + step + kerb
}

/// `n` points at `density` points/m² (jitter 40 % of the spacing), noise std `noise`.
pub fn jittered(n: usize, density: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let spacing = 1.0 / density.sqrt();
    let cols = (n as f64).sqrt().ceil() as usize;
    let side = cols as f64 * spacing;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise.max(0.0)).expect("finite noise");
    (0..n)
        .map(|i| {
            let x = ((i % cols) as f64 + 0.5 + 0.4 * (rng.random::<f64>() - 0.5)) * spacing;
            let y = ((i / cols) as f64 + 0.5 + 0.4 * (rng.random::<f64>() - 0.5)) * spacing;
            [x, y, height(x, y, side) + normal.sample(&mut rng)]
        })
        .collect()
}
