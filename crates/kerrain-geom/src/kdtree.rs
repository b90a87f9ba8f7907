//! A k-d tree for nearest-neighbour queries far from the points.

use crate::Xy;

/// Ranges of at most this many points are scanned rather than split.
const LEAF: usize = 8;

/// Points in a balanced 2-d tree, split at the median of the wider side of each range.
/// A nearest query visits about `log n` ranges however far it lies from the points, where
/// a [`crate::GridIndex`] scans every empty cell between: the tree is for queries deep in
/// gaps. Built once; queries do not allocate.
#[derive(Clone, Debug)]
pub struct KdTree {
    /// The points' indices, arranged so that each range's median splits it.
    order: Vec<u32>,
    /// The split axis of the range whose median sits at each position of `order`.
    axis: Vec<u8>,
    points: Vec<Xy>,
}

impl KdTree {
    pub fn new(points: &[Xy]) -> Self {
        assert!(
            points.len() < u32::MAX as usize,
            "too many points for one tree"
        );
        let mut tree = Self {
            order: (0..points.len() as u32).collect(),
            axis: vec![0; points.len()],
            points: points.to_vec(),
        };
        tree.split(0, points.len());
        tree
    }

    /// Arranges `order[lo..hi]` about its median along the wider side of its box, then
    /// its two halves in turn.
    fn split(&mut self, lo: usize, hi: usize) {
        if hi - lo <= LEAF {
            return;
        }
        let (mut min, mut max) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for &i in &self.order[lo..hi] {
            let p = self.points[i as usize];
            for k in 0..2 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let a = usize::from(max[1] - min[1] > max[0] - min[0]);
        let mid = (lo + hi) / 2;
        let points = &self.points;
        // By coordinate, then by index: a total order, whatever the points.
        self.order[lo..hi].select_nth_unstable_by(mid - lo, |&i, &j| {
            points[i as usize][a]
                .total_cmp(&points[j as usize][a])
                .then(i.cmp(&j))
        });
        self.axis[mid] = a as u8;
        self.split(lo, mid);
        self.split(mid + 1, hi);
    }

    /// The nearest point to `q` as `(index, distance)` (the lowest index on a tie), as
    /// [`crate::GridIndex::nearest`] gives it.
    pub fn nearest(&self, q: Xy) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        self.search(q, 0, self.order.len(), &mut best);
        best.map(|(i, d2)| (i, d2.sqrt()))
    }

    fn search(&self, q: Xy, lo: usize, hi: usize, best: &mut Option<(usize, f64)>) {
        let mut visit = |i: u32| {
            let p = self.points[i as usize];
            let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
            let j = i as usize;
            if best.is_none_or(|(b, bd2)| d2 < bd2 || (d2 == bd2 && j < b)) {
                *best = Some((j, d2));
            }
        };
        if hi - lo <= LEAF {
            self.order[lo..hi].iter().for_each(|&i| visit(i));
            return;
        }
        let mid = (lo + hi) / 2;
        let a = self.axis[mid] as usize;
        let split = self.points[self.order[mid] as usize][a];
        visit(self.order[mid]);
        let diff = q[a] - split;
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, best);
        // The far side's points lie at least |diff| away: equal distances are visited too,
        // for the lowest index on a tie.
        if best.is_none_or(|(_, bd2)| diff * diff <= bd2) {
            self.search(q, far.0, far.1, best);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GridIndex;

    #[test]
    fn the_tree_finds_what_the_grid_finds_ties_included() {
        // A jittered lattice with repeated points and exact ties, queried near and far.
        let mut points = Vec::new();
        let mut next = crate::lcg(7);
        for i in 0..40 {
            for j in 0..25 {
                let jitter = if (i + j) % 3 == 0 { 0.0 } else { 0.3 * next() };
                points.push([i as f64 + jitter, j as f64 - jitter]);
            }
        }
        points.extend_from_within(..50);
        let grid = GridIndex::new(&points, 0.7);
        let tree = KdTree::new(&points);
        for k in 0..2000 {
            let q = if k % 4 == 0 {
                // On the lattice and half-way between: ties.
                [(k % 83) as f64 * 0.5, (k % 59) as f64 * 0.5]
            } else {
                [-60.0 + 160.0 * next(), -60.0 + 150.0 * next()]
            };
            assert_eq!(tree.nearest(q), grid.nearest(q), "query {q:?}");
        }
        assert_eq!(KdTree::new(&[]).nearest([0.0, 0.0]), None);
    }
}
