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
/// The faces' radii start this much (m) short of the square's centre, seen from the pit;
/// each face lies a bench's width beyond the one before.
const FIRST_BENCH_SHORT: f64 = 120.0;
/// The hillside's rise per metre east and north.
const HILLSIDE_SLOPE: [f64; 2] = [0.02, 0.01];
/// A spoil heap: a Gaussian bump of this height (m) at this centre (m), `exp(-r² / SPREAD)`
/// (`SPREAD` in m², a standard deviation of 20 m).
const SPOIL_HEIGHT: f64 = 3.0;
const SPOIL_CENTRE: [f64; 2] = [60.0, 330.0];
const SPOIL_SPREAD: f64 = 800.0;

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
        // The benches start short of the square's centre, seen from the pit.
        let mut radius = distance - FIRST_BENCH_SHORT;
        let faces = (0..FACES)
            .map(|_| {
                radius += uniform(BENCH_WIDTHS);
                (radius, uniform(FACE_HEIGHTS))
            })
            .collect();
        Self { centre, faces }
    }

    /// The ground's height at `x, y`: the hillside, lower by each face's height inside its
    /// circle (linearly across the face's width), plus the spoil heap.
    pub fn ground(&self, x: f64, y: f64) -> f64 {
        let r = (x - self.centre[0]).hypot(y - self.centre[1]);
        let mut z = HILLSIDE_SLOPE[0] * x + HILLSIDE_SLOPE[1] * y;
        for &(radius, height) in &self.faces {
            z -= height * ((radius - r) / FACE_WIDTH + 0.5).clamp(0.0, 1.0);
        }
        let (dx, dy) = (x - SPOIL_CENTRE[0], y - SPOIL_CENTRE[1]);
        z + SPOIL_HEIGHT * (-(dx.powi(2) + dy.powi(2)) / SPOIL_SPREAD).exp()
    }

    /// The point at `radius` from the pit centre on the line towards the square's centre
    /// (on a face where `radius` is the face's).
    pub fn toward_centre(&self, radius: f64) -> [f64; 2] {
        let c = self.centre;
        let u = [0.5 * SIDE - c[0], 0.5 * SIDE - c[1]];
        let n = u[0].hypot(u[1]);
        [c[0] + radius * u[0] / n, c[1] + radius * u[1] / n]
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
                let at = |t: f64| {
                    let p = q.toward_centre(t);
                    q.ground(p[0], p[1])
                };
                let drop = at(radius + FACE_WIDTH) - at(radius - FACE_WIDTH);
                assert!(
                    (drop - height).abs() < 0.2,
                    "seed {seed}: {drop} vs {height}"
                );
            }
        }
    }
}
