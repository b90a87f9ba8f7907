//! A quarry, for how a map behaves at cliffs: benches cut into a gentle hillside and
//! separated by near-vertical faces 10-50 m high, curved around a pit centre off the square,
//! plus a spoil heap; an airborne-like scan of it (uniformly random positions).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Side of the square (m).
pub const SIDE: f64 = 400.0;
/// Horizontal width of every face (m): a drop of 10-50 m over this is a cliff.
pub const FACE_WIDTH: f64 = 0.8;
/// Faces, their heights (m) and the widths of the benches between them (m).
const FACES: usize = 6;
const FACE_HEIGHTS: (f64, f64) = (10.0, 50.0);
const BENCH_WIDTHS: (f64, f64) = (15.0, 40.0);
/// Distance of the pit centre from the square's centre (m): the faces are arcs of radius
/// about this, so their direction varies across the square.
const PIT_DISTANCES: (f64, f64) = (250.0, 450.0);

/// One seeded quarry.
pub struct Quarry {
    /// Pit centre (m); the faces are circles around it.
    pub centre: [f64; 2],
    /// Each face's radius around the pit centre (m, increasing) and height (m).
    pub faces: Vec<(f64, f64)>,
}

impl Quarry {
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = |(lo, hi): (f64, f64)| lo + (hi - lo) * rng.random::<f64>();
        let bearing = uniform((0.0, std::f64::consts::TAU));
        let distance = uniform(PIT_DISTANCES);
        let centre = [
            0.5 * SIDE + distance * bearing.cos(),
            0.5 * SIDE + distance * bearing.sin(),
        ];
        // The benches start 120 m short of the square's centre, seen from the pit.
        let mut radius = distance - 120.0;
        let faces = (0..FACES)
            .map(|_| {
                radius += uniform(BENCH_WIDTHS);
                (radius, uniform(FACE_HEIGHTS))
            })
            .collect();
        Self { centre, faces }
    }

    /// The ground's height at `x, y`: lower by each face's height inside its circle,
    /// linearly across the face's width.
    pub fn ground(&self, x: f64, y: f64) -> f64 {
        let r = (x - self.centre[0]).hypot(y - self.centre[1]);
        let mut z = 0.02 * x + 0.01 * y;
        for &(radius, height) in &self.faces {
            z -= height * ((radius - r) / FACE_WIDTH + 0.5).clamp(0.0, 1.0);
        }
        z + 3.0 * (-((x - 60.0).powi(2) + (y - 330.0).powi(2)) / 800.0).exp()
    }

    /// Horizontal distance from `x, y` to the nearest face's middle (m).
    pub fn face_distance(&self, x: f64, y: f64) -> f64 {
        let r = (x - self.centre[0]).hypot(y - self.centre[1]);
        self.faces
            .iter()
            .map(|&(radius, _)| (r - radius).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// `n` points at uniformly random positions over the square, noise std `noise`.
    pub fn scan(&self, n: usize, noise: f64, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7175_6172);
        let normal = Normal::new(0.0, noise.max(0.0)).expect("finite noise");
        (0..n)
            .map(|_| {
                let (x, y) = (SIDE * rng.random::<f64>(), SIDE * rng.random::<f64>());
                [x, y, self.ground(x, y) + normal.sample(&mut rng)]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_face_crosses_the_square_and_is_a_cliff() {
        for seed in 0..20 {
            let q = Quarry::new(seed);
            // Distances from the pit centre to a 10 m lattice over the square.
            let r: Vec<f64> = (0..=40)
                .flat_map(|i| (0..=40).map(move |j| [10.0 * i as f64, 10.0 * j as f64]))
                .map(|p| (p[0] - q.centre[0]).hypot(p[1] - q.centre[1]))
                .collect();
            let (near, far) = r.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
            for &(radius, height) in &q.faces {
                assert!(
                    near < radius && radius < far,
                    "seed {seed}: face at {radius} m"
                );
                assert!((10.0..=50.0).contains(&height));
                // Across the face the ground drops by its height (less the hillside's slope).
                let (c, d) = (q.centre, radius);
                let at = |t: f64| {
                    let u = [0.5 * SIDE - c[0], 0.5 * SIDE - c[1]];
                    let n = u[0].hypot(u[1]);
                    q.ground(c[0] + t * u[0] / n, c[1] + t * u[1] / n)
                };
                let drop = at(d + FACE_WIDTH) - at(d - FACE_WIDTH);
                assert!(
                    (drop - height).abs() < 0.2,
                    "seed {seed}: {drop} vs {height}"
                );
            }
        }
    }
}
