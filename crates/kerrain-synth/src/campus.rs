//! A campus-like scene scanned from a robot: ground with a slope, a terrace step, kerbs
//! along a road, a stair flight and a ramp; buildings seen only as walls and gaps; trees
//! whose canopies overhang the ground; scanner shadows behind buildings; point density that
//! falls with range from the robot's path.
//!
//! Default size ([`Campus::new`] with scale 1): 300 x 150 m and about 530,000 points, the
//! paper's campus map. `scale` multiplies the area (sides by `sqrt(scale)`) and the points.
//! Deterministic for a seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// An axis-aligned building footprint `[xmin, ymin, xmax, ymax]` and its roof height.
#[derive(Clone, Copy, Debug)]
pub struct Building {
    pub rect: [f64; 4],
    pub height: f64,
}

#[derive(Clone, Debug)]
pub struct Campus {
    pub width: f64,
    pub depth: f64,
    pub buildings: Vec<Building>,
    /// Trees: centre and canopy radius.
    pub trees: Vec<([f64; 2], f64)>,
    /// Scan positions along the robot's path.
    pub path: Vec<[f64; 2]>,
    /// Total points to emit.
    pub points: usize,
}

/// The largest distance (m) between the robot's neighbouring lanes: that of the default
/// 150 m deep campus (its road and two edges), with room for rounding.
const MAX_LANE_GAP: f64 = 70.0;

impl Campus {
    pub fn new(scale: f64, seed: u64) -> Self {
        let k = scale.max(1e-3).sqrt();
        // Whole metres, so that a 10 cm grid fits the scene exactly.
        let (width, depth) = ((300.0 * k).round().max(20.0), (150.0 * k).round().max(10.0));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Buildings in a loose grid, clear of the central road (y ~ depth / 2).
        let mut buildings = Vec::new();
        let mut x = 15.0;
        while x < width - 40.0 {
            for side in [0.0, 1.0] {
                let w = rng.random_range(15.0..35.0);
                let d = rng.random_range(12.0..30.0);
                let y0 = if side == 0.0 {
                    depth / 2.0 - 12.0 - d
                } else {
                    depth / 2.0 + 12.0
                };
                if rng.random::<f64>() < 0.8 && y0 > 5.0 && y0 + d < depth - 5.0 {
                    buildings.push(Building {
                        rect: [x, y0, x + w, y0 + d],
                        height: rng.random_range(6.0..20.0),
                    });
                }
            }
            x += rng.random_range(45.0..65.0);
        }
        let mut trees = Vec::new();
        while trees.len() < (40.0 * scale.max(1e-3)) as usize {
            let c = [rng.random_range(0.0..width), rng.random_range(0.0..depth)];
            let inside = buildings.iter().any(|b| {
                c[0] > b.rect[0] - 4.0
                    && c[0] < b.rect[2] + 4.0
                    && c[1] > b.rect[1] - 4.0
                    && c[1] < b.rect[3] + 4.0
            });
            if !inside {
                trees.push((c, rng.random_range(2.0..5.0)));
            }
        }
        // The robot drives along the road and back along both edges of the campus, and on a
        // deeper campus along as many lanes between as keep neighbouring lanes at most
        // `MAX_LANE_GAP` apart: a larger scale is more of the same campus, not wider gaps.
        let mut lanes = vec![depth / 2.0, 8.0, depth - 8.0];
        let extra = ((depth / 2.0 - 8.0) / MAX_LANE_GAP).ceil().max(1.0) as usize - 1;
        for k in 1..=extra {
            let step = (depth / 2.0 - 8.0) * k as f64 / (extra + 1) as f64;
            lanes.extend([8.0 + step, depth - 8.0 - step]);
        }
        let mut path = Vec::new();
        for lane in lanes {
            let mut x = 5.0;
            while x < width - 5.0 {
                path.push([x, lane]);
                x += 5.0;
            }
        }
        Self {
            width,
            depth,
            buildings,
            trees,
            path,
            points: (530_000.0 * scale.max(1e-3)) as usize,
        }
    }

    /// The ground height (m) at `x, y`; `None` inside a building.
    pub fn ground(&self, x: f64, y: f64) -> Option<f64> {
        if self.building_at(x, y).is_some() {
            return None;
        }
        let (w, d) = (self.width, self.depth);
        let mut z = 0.01 * x + 0.5 * (x / 40.0).sin() * (y / 30.0).cos();
        // Terrace: the north part is 0.8 m higher, with a stair flight and a ramp.
        let terrace = 0.75 * d;
        let stairs = (0.3 * w, 0.3 * w + 4.0);
        let ramp = (0.6 * w, 0.6 * w + 3.0);
        if y > terrace {
            z += 0.8;
        } else if y > terrace - 2.4 && x > stairs.0 && x < stairs.1 {
            // 8 steps of 0.1 m over 2.4 m.
            z += 0.1 * ((y - (terrace - 2.4)) / 0.3).floor();
        } else if y > terrace - 8.0 && x > ramp.0 && x < ramp.1 {
            z += 0.8 * (y - (terrace - 8.0)) / 8.0;
        }
        // Kerbs: the road (|y - d/2| < 4) is 0.12 m below the pavements.
        if (y - d / 2.0).abs() < 4.0 {
            z -= 0.12;
        }
        Some(z)
    }

    fn building_at(&self, x: f64, y: f64) -> Option<&Building> {
        self.buildings
            .iter()
            .find(|b| x >= b.rect[0] && x <= b.rect[2] && y >= b.rect[1] && y <= b.rect[3])
    }

    /// The first building wall the ray from `s` to `p` hits: `(t in 0..1, building)`.
    fn occluder(&self, s: [f64; 2], p: [f64; 2]) -> Option<(f64, &Building)> {
        let (dx, dy) = (p[0] - s[0], p[1] - s[1]);
        let mut best: Option<(f64, &Building)> = None;
        for b in &self.buildings {
            // Slab test of the segment against the rectangle.
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            for (o, dd, lo, hi) in [
                (s[0], dx, b.rect[0], b.rect[2]),
                (s[1], dy, b.rect[1], b.rect[3]),
            ] {
                if dd.abs() < 1e-12 {
                    if o < lo || o > hi {
                        t0 = 2.0;
                    }
                    continue;
                }
                let (a, c) = ((lo - o) / dd, (hi - o) / dd);
                t0 = t0.max(a.min(c));
                t1 = t1.min(a.max(c));
            }
            if t0 <= t1 && t0 <= 1.0 && best.is_none_or(|(t, _)| t0 < t) {
                best = Some((t0, b));
            }
        }
        best
    }

    /// The scan: `points` returns with noise std `noise` (m), as `x y z`.
    pub fn scan(&self, noise: f64, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6361_6d70_7573);
        let normal = Normal::new(0.0, noise.max(0.0)).expect("finite noise");
        let per_position = self.points.div_ceil(self.path.len().max(1));
        let (rmin, rmax) = (1.0f64, 40.0f64);
        let mut out = Vec::with_capacity(self.points);
        for s in &self.path {
            let mut emitted = 0;
            let mut attempts = 0;
            while emitted < per_position && out.len() < self.points && attempts < 20 * per_position
            {
                attempts += 1;
                // Range with pdf ∝ 1/r: density on the ground falls as 1/r².
                let r = rmin * (rmax / rmin).powf(rng.random::<f64>());
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                let p = [s[0] + r * a.cos(), s[1] + r * a.sin()];
                if p[0] < 0.0 || p[1] < 0.0 || p[0] > self.width || p[1] > self.depth {
                    continue;
                }
                let z = match self.occluder(*s, p) {
                    // Behind a wall: the return is on the wall (a shadow on the ground).
                    Some((t, b)) => {
                        let w = [s[0] + t * (p[0] - s[0]), s[1] + t * (p[1] - s[1])];
                        let foot = self.ground_near(w);
                        out.push([w[0], w[1], foot + rng.random_range(0.0..b.height)]);
                        emitted += 1;
                        continue;
                    }
                    None => match self.ground(p[0], p[1]) {
                        Some(z) => z,
                        None => continue,
                    },
                };
                let canopy = self
                    .trees
                    .iter()
                    .any(|(c, rad)| (p[0] - c[0]).hypot(p[1] - c[1]) < *rad);
                let z = if canopy && rng.random::<f64>() < 0.6 {
                    z + rng.random_range(2.5..8.0)
                } else {
                    z
                };
                out.push([p[0], p[1], z + normal.sample(&mut rng)]);
                emitted += 1;
            }
        }
        out
    }

    /// Ground height just outside a wall point (walls stand on the ground).
    fn ground_near(&self, w: [f64; 2]) -> f64 {
        for d in [0.05, 0.2, 0.5, 1.0] {
            for (ox, oy) in [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)] {
                if let Some(z) = self.ground(w[0] + ox, w[1] + oy) {
                    return z;
                }
            }
        }
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_larger_campus_gets_more_lanes_not_wider_gaps() {
        for (scale, lanes) in [(0.5, 3), (1.0, 3), (4.0, 7), (10.0, 9)] {
            let c = Campus::new(scale, 3);
            let mut ys: Vec<f64> = c.path.iter().map(|p| p[1]).collect();
            ys.sort_by(f64::total_cmp);
            ys.dedup();
            assert_eq!(ys.len(), lanes, "scale {scale}: lanes {ys:?}");
            assert!(ys.windows(2).all(|w| w[1] - w[0] <= MAX_LANE_GAP), "{ys:?}");
            assert!(ys[0] == 8.0 && ys[lanes - 1] == c.depth - 8.0);
        }
    }

    #[test]
    fn scene_has_buildings_shadows_canopy_and_falling_density() {
        let c = Campus::new(0.2, 3);
        assert!(!c.buildings.is_empty());
        let pts = c.scan(0.02, 3);
        assert_eq!(pts.len(), c.points);
        assert_eq!(pts, c.scan(0.02, 3), "seeded");
        // Nothing on the ground inside a building; canopy and wall returns above ground.
        let above = pts
            .iter()
            .filter(|p| c.ground(p[0], p[1]).is_none_or(|g| p[2] > g + 1.0))
            .count();
        assert!(above > pts.len() / 100, "{above} elevated returns");
        // Density near the path beats density far from it.
        let near = pts
            .iter()
            .filter(|p| {
                c.path
                    .iter()
                    .any(|s| (p[0] - s[0]).hypot(p[1] - s[1]) < 5.0)
            })
            .count() as f64;
        assert!(near / pts.len() as f64 > 0.3);
    }
}
