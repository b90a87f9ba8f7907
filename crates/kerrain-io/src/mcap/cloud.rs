//! `sensor_msgs/msg/PointCloud2` messages decoded from CDR, with the checks that keep a
//! cloud's declared sizes inside its data.

use std::collections::HashMap;

use super::cdr::Cdr;

/// A decoded cloud: its stamp, frame and the finite points in its own frame.
pub(super) struct Cloud {
    pub(super) stamp: i64,
    pub(super) frame: String,
    pub(super) points: Vec<[f64; 3]>,
}

pub(super) fn decode_cloud(data: &[u8]) -> Result<Cloud, String> {
    let mut c = Cdr::new(data)?;
    let (stamp, frame) = c.header()?;
    let height = c.u32()? as usize;
    let width = c.u32()? as usize;
    let nfields = c.u32()? as usize;
    let mut fields = HashMap::new();
    for _ in 0..nfields {
        let name = c.string()?;
        let offset = c.u32()? as usize;
        let datatype = c.u8()?;
        let _count = c.u32()?;
        if fields.insert(name.clone(), (offset, datatype)).is_some() {
            return Err(format!("field '{name}' appears twice"));
        }
    }
    let big = c.u8()? != 0;
    let point_step = c.u32()? as usize;
    let row_step = c.u32()? as usize;
    let len = c.u32()? as usize;
    let bytes = c.take(len, 1)?;
    let mut xyz = [(0usize, 0u8); 3];
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        let &(off, dt) = fields
            .get(*name)
            .ok_or_else(|| format!("has no field '{name}'"))?;
        if dt != 7 && dt != 8 {
            return Err(format!(
                "field '{name}' has datatype {dt}; only FLOAT32 (7) and FLOAT64 (8) are supported"
            ));
        }
        xyz[k] = (off, dt);
    }
    for (&(off, dt), name) in xyz.iter().zip(["x", "y", "z"]) {
        let size = if dt == 7 { 4 } else { 8 };
        if off.checked_add(size).is_none_or(|end| end > point_step) {
            return Err(format!(
                "field '{name}' at offset {off} ({size} bytes) does not fit point_step {point_step}"
            ));
        }
    }
    if height > 0 && width > 0 {
        // Every row holds `width` points; the rows, `row_step` apart, must lie in the data.
        let row_bytes = width.checked_mul(point_step);
        if row_bytes.is_none_or(|b| b > row_step) {
            return Err(format!(
                "row_step {row_step} is shorter than width {width} x point_step {point_step}"
            ));
        }
        let end = (height - 1)
            .checked_mul(row_step)
            .and_then(|e| e.checked_add(row_bytes.expect("checked above")));
        if end.is_none_or(|e| e > bytes.len()) {
            return Err(format!(
                "{height} x {width} points of step {point_step} / row {row_step} do not fit {} data bytes",
                bytes.len()
            ));
        }
    }
    let read = |at: usize, dt: u8| -> f64 {
        if dt == 7 {
            let b: [u8; 4] = bytes[at..at + 4].try_into().expect("checked");
            (if big {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            }) as f64
        } else {
            let b: [u8; 8] = bytes[at..at + 8].try_into().expect("checked");
            if big {
                f64::from_be_bytes(b)
            } else {
                f64::from_le_bytes(b)
            }
        }
    };
    let mut points = Vec::with_capacity(height * width);
    for row in 0..height {
        for col in 0..width {
            let base = row * row_step + col * point_step;
            let p = [
                read(base + xyz[0].0, xyz[0].1),
                read(base + xyz[1].0, xyz[1].1),
                read(base + xyz[2].0, xyz[2].1),
            ];
            if p.iter().all(|v| v.is_finite()) {
                points.push(p);
            }
        }
    }
    Ok(Cloud {
        stamp,
        frame,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::super::cdr::Enc;
    use super::*;

    #[test]
    fn decodes_clouds_in_xcdr1_and_xcdr2_either_endianness() {
        for encapsulation in [0u8, 1, 6, 7] {
            let mut e = Enc::new(encapsulation);
            e.u32(5);
            e.u32(7);
            e.string("lidar");
            e.u32(1);
            e.u32(2);
            e.u32(3);
            for (name, off) in [("x", 0), ("y", 4), ("z", 8)] {
                e.string(name);
                e.u32(off);
                e.u8(7);
                e.u32(1);
            }
            let big = !e.little;
            e.u8(big as u8);
            e.u32(16);
            e.u32(32);
            let mut data = Vec::new();
            for p in [[1.0f32, 2.0, 3.0], [f32::NAN, 0.0, 0.0]] {
                for v in p {
                    data.extend(if big {
                        v.to_be_bytes()
                    } else {
                        v.to_le_bytes()
                    });
                }
                data.extend([0u8; 4]);
            }
            e.u32(data.len() as u32);
            e.b.extend(&data);
            e.u8(1);
            let c = decode_cloud(&e.b).unwrap();
            assert_eq!((c.stamp, c.frame.as_str()), (5_000_000_007, "lidar"));
            assert_eq!(
                c.points,
                vec![[1.0, 2.0, 3.0]],
                "encapsulation {encapsulation}"
            );
        }
        let err = decode_cloud(&[0, 9, 0, 0, 0, 0, 0, 0]).err().unwrap();
        assert!(err.contains("0x0009"), "{err}");
    }

    /// A little-endian XCDR1 cloud with FLOAT32 fields at the given offsets.
    fn cloud(
        height: u32,
        width: u32,
        step: u32,
        row: u32,
        fields: &[(&str, u32)],
        data: &[u8],
    ) -> Vec<u8> {
        let mut e = Enc::new(1);
        e.u32(0);
        e.u32(0);
        e.string("lidar");
        e.u32(height);
        e.u32(width);
        e.u32(fields.len() as u32);
        for &(name, off) in fields {
            e.string(name);
            e.u32(off);
            e.u8(7);
            e.u32(1);
        }
        e.u8(0);
        e.u32(step);
        e.u32(row);
        e.u32(data.len() as u32);
        e.b.extend(data);
        e.u8(1);
        e.b
    }

    #[test]
    fn refuses_clouds_whose_sizes_do_not_fit_their_data() {
        let xyz = [("x", 0), ("y", 4), ("z", 8)];
        let data = [0u8; 12];
        let cases: [(u32, u32, u32, u32, &str); 5] = [
            // The width times the step exceeds the row.
            (
                u32::MAX,
                (1 << 30) + 1,
                12,
                u32::MAX,
                "row_step 4294967295 is shorter than width 1073741825 x point_step 12",
            ),
            (u32::MAX, 1, 12, u32::MAX, "do not fit 12 data bytes"),
            // row_step 0 would alias every row onto the same bytes.
            (
                u32::MAX,
                1,
                12,
                0,
                "row_step 0 is shorter than width 1 x point_step 12",
            ),
            (30_000_000, 1, 12, 0, "row_step 0 is shorter"),
            (
                2,
                1,
                12,
                12,
                "2 x 1 points of step 12 / row 12 do not fit 12 data bytes",
            ),
        ];
        for (h, w, step, row, msg) in cases {
            let err = decode_cloud(&cloud(h, w, step, row, &xyz, &data))
                .err()
                .unwrap();
            assert!(err.contains(msg), "{h} x {w}: {err}");
        }
        let c = decode_cloud(&cloud(1, 1, 12, 12, &xyz, &data)).unwrap();
        assert_eq!(c.points, vec![[0.0, 0.0, 0.0]]);
        let err = decode_cloud(&cloud(
            1,
            1,
            12,
            12,
            &[("x", 0), ("y", 4), ("z", 10)],
            &data,
        ))
        .err()
        .unwrap();
        assert!(
            err.contains("field 'z' at offset 10 (4 bytes) does not fit point_step 12"),
            "{err}"
        );
        let err = decode_cloud(&cloud(
            1,
            1,
            12,
            12,
            &[("x", 0), ("y", 4), ("z", 8), ("x", 4)],
            &data,
        ))
        .err()
        .unwrap();
        assert_eq!(err, "field 'x' appears twice");
    }
}
