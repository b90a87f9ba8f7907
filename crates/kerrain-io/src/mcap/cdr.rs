//! The CDR encoding of ROS 2 messages: a reading cursor, and a writer for the tests.

/// A little CDR cursor; alignment is relative to the end of the 4-byte encapsulation.
pub(super) struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

impl<'a> Cdr<'a> {
    pub(super) fn new(data: &'a [u8]) -> Result<Self, String> {
        if data.len() < 4 {
            return Err("shorter than the CDR encapsulation header".into());
        }
        let (little, max_align) = match (data[0], data[1]) {
            (0, 0) => (false, 8),
            (0, 1) => (true, 8),
            (0, 6) => (false, 4),
            (0, 7) => (true, 4),
            (a, b) => {
                return Err(format!(
                "encapsulation 0x{a:02x}{b:02x} is not CDR or PLAIN_CDR2 (delimited and parameter-list encodings are not supported)"
            ))
            }
        };
        Ok(Self {
            data,
            pos: 4,
            little,
            max_align,
        })
    }

    pub(super) fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let a = align.min(self.max_align);
        let rel = self.pos - 4;
        self.pos += (a - rel % a) % a;
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| format!("ends at byte {} inside a field", self.data.len()))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    pub(super) fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    pub(super) fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    pub(super) fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().expect("8 bytes");
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    pub(super) fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.take(n, 1)?;
        Ok(String::from_utf8_lossy(b.strip_suffix(&[0]).unwrap_or(b)).into_owned())
    }

    /// `builtin_interfaces/Time` as nanoseconds, then `frame_id`.
    pub(super) fn header(&mut self) -> Result<(i64, String), String> {
        let sec = self.u32()? as i32 as i64;
        let nsec = self.u32()? as i64;
        Ok((sec * 1_000_000_000 + nsec, self.string()?))
    }
}

/// A CDR writer for the tests: `encapsulation` is the 2nd header byte (1 = CDR LE,
/// 6 = PLAIN_CDR2 BE, ...).
#[cfg(test)]
pub(super) struct Enc {
    pub(super) b: Vec<u8>,
    pub(super) little: bool,
    max_align: usize,
}

#[cfg(test)]
impl Enc {
    pub(super) fn new(encapsulation: u8) -> Self {
        Self {
            b: vec![0, encapsulation, 0, 0],
            little: encapsulation % 2 == 1,
            max_align: if encapsulation >= 6 { 4 } else { 8 },
        }
    }
    fn pad(&mut self, a: usize) {
        while !(self.b.len() - 4).is_multiple_of(a.min(self.max_align)) {
            self.b.push(0)
        }
    }
    pub(super) fn u8(&mut self, v: u8) {
        self.b.push(v)
    }
    pub(super) fn u32(&mut self, v: u32) {
        self.pad(4);
        let bytes = if self.little {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.b.extend(bytes)
    }
    pub(super) fn f64(&mut self, v: f64) {
        self.pad(8);
        let bytes = if self.little {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.b.extend(bytes)
    }
    pub(super) fn string(&mut self, t: &str) {
        self.u32(t.len() as u32 + 1);
        self.b.extend(t.as_bytes());
        self.b.push(0)
    }
}
