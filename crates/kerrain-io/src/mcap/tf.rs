//! Rigid transforms, `tf2_msgs/msg/TFMessage` decoding and the tree of frames that
//! brings a cloud into the target frame.

use std::collections::HashMap;

use super::cdr::Cdr;
use crate::limits;

/// A rigid transform `p -> r p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    /// From a pose `[tx, ty, tz, qx, qy, qz, qw]`, as job files and the command line give
    /// a fixed transform: [`Rigid::from_quaternion`] of its first three and last four.
    pub fn from_pose(p: [f64; 7]) -> Self {
        Self::from_quaternion([p[0], p[1], p[2]], [p[3], p[4], p[5], p[6]])
    }

    /// From a translation and a unit quaternion `(x, y, z, w)` (normalised here).
    pub fn from_quaternion(t: [f64; 3], q: [f64; 4]) -> Self {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
        Rigid {
            r: [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - z * w),
                    2.0 * (x * z + y * w),
                ],
                [
                    2.0 * (x * y + z * w),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - x * w),
                ],
                [
                    2.0 * (x * z - y * w),
                    2.0 * (y * z + x * w),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ],
            t,
        }
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// [`Rigid::from_quaternion`] for numbers from a file or a user: every number finite
    /// and the quaternion's norm positive, else an error saying which.
    pub fn checked(t: [f64; 3], q: [f64; 4]) -> Result<Self, String> {
        if !t.iter().chain(&q).all(|v| v.is_finite()) {
            return Err(format!(
                "translation {t:?} / quaternion {q:?} has a non-finite number"
            ));
        }
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if n.is_nan() || n <= 1e-9 {
            return Err(format!("quaternion {q:?} has norm {n:e}, not a rotation"));
        }
        Ok(Self::from_quaternion(t, q))
    }

    /// `self ∘ inner`: first `inner`, then `self`.
    pub fn then_after(&self, inner: &Rigid) -> Rigid {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * inner.r[k][j]).sum();
            }
        }
        Rigid {
            r,
            t: self.apply(inner.t),
        }
    }
}

/// `(parent, child, stamp, parent <- child)` for every transform of a TFMessage.
pub(super) fn decode_tf(data: &[u8]) -> Result<Vec<(String, String, i64, Rigid)>, String> {
    let mut c = Cdr::new(data)?;
    let n = c.u32()? as usize;
    // Each transform takes at least 72 bytes (stamp, two string lengths, 7 f64).
    let mut out = Vec::with_capacity(n.min(data.len() / 72));
    for k in 0..n {
        let (stamp, parent) = c.header()?;
        let child = c.string()?;
        let t = [c.f64()?, c.f64()?, c.f64()?];
        let q = [c.f64()?, c.f64()?, c.f64()?, c.f64()?];
        let rigid = Rigid::checked(t, q)
            .map_err(|m| format!("transform {k} ('{parent}' <- '{child}'): {m}"))?;
        out.push((parent, child, stamp, rigid));
    }
    Ok(out)
}

/// Every link `child -> (parent, [(stamp, transform)] sorted)`, static links at stamp MIN.
#[derive(Default)]
pub(super) struct TfTree {
    links: HashMap<String, (String, Vec<(i64, Rigid)>)>,
}

impl TfTree {
    pub(super) fn add(&mut self, parent: String, child: String, stamp: i64, t: Rigid) {
        let entry = self
            .links
            .entry(child)
            .or_insert_with(|| (parent.clone(), Vec::new()));
        entry.0 = parent;
        entry.1.push((stamp, t));
    }

    pub(super) fn sort(&mut self) {
        for (_, list) in self.links.values_mut() {
            list.sort_by_key(|e| e.0);
        }
    }

    /// `target <- frame` at `stamp`.
    pub(super) fn lookup(&self, frame: &str, target: &str, stamp: i64) -> Result<Rigid, String> {
        let mut total = Rigid::IDENTITY;
        let mut at = frame.to_string();
        for _ in 0..limits::TF_CHAIN_MAX {
            if at == target {
                return Ok(total);
            }
            let (parent, list) = self
                .links
                .get(&at)
                .ok_or_else(|| format!("no transform from frame '{at}' towards '{target}'"))?;
            let k = list.partition_point(|e| e.0 <= stamp);
            let t = list[k.saturating_sub(1)].1;
            total = t.then_after(&total);
            at = parent.clone();
        }
        Err(format!("the TF chain from '{frame}' loops"))
    }
}

#[cfg(test)]
mod tests {
    use super::super::cdr::Enc;
    use super::*;

    #[test]
    fn quaternion_rotation_and_composition() {
        // 90 degrees about z.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let r = Rigid::from_quaternion([1.0, 0.0, 0.0], [0.0, 0.0, h, h]);
        let p = r.apply([1.0, 0.0, 0.0]);
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12);
        let rr = r.then_after(&r);
        let q = rr.apply([1.0, 0.0, 0.0]);
        // r(r(p)) = rot(1, 1, 0) + t = (-1, 1, 0) + (1, 0, 0).
        assert!(q[0].abs() < 1e-12 && (q[1] - 1.0).abs() < 1e-12, "{q:?}");
    }

    #[test]
    fn refuses_zero_and_non_finite_quaternions() {
        assert!(Rigid::checked([0.0; 3], [0.0; 4])
            .unwrap_err()
            .contains("norm 0e0"));
        assert!(Rigid::checked([0.0; 3], [f64::NAN, 0.0, 0.0, 1.0])
            .unwrap_err()
            .contains("non-finite"));
        assert!(Rigid::checked([f64::INFINITY, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).is_err());
        assert_eq!(
            Rigid::checked([0.0; 3], [0.0, 0.0, 0.0, 2.0]).unwrap(),
            Rigid::IDENTITY
        );
    }

    #[test]
    fn decodes_tf_with_the_alignment_of_each_encoding() {
        // "ab" makes the f64s land at offsets that XCDR1 (8) and XCDR2 (4) align differently.
        for encapsulation in [1u8, 7] {
            let mut e = Enc::new(encapsulation);
            e.u32(1);
            e.u32(2);
            e.u32(0);
            e.string("map");
            e.string("ab");
            for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
                e.f64(v);
            }
            let tf = decode_tf(&e.b).unwrap();
            assert_eq!(tf.len(), 1);
            let (parent, child, stamp, t) = &tf[0];
            assert_eq!(
                (parent.as_str(), child.as_str(), *stamp),
                ("map", "ab", 2_000_000_000)
            );
            assert_eq!(t.t, [1.0, 2.0, 3.0], "encapsulation {encapsulation}");
        }
    }
}
