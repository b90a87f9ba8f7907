//! ROS 2 `sensor_msgs/msg/PointCloud2` in MCAP files (the `mcap` crate's sans-io linear
//! reader: the file is streamed, memory is one record plus the points of one cloud).
//!
//! Supported, exactly:
//! * message encoding `cdr`; encapsulation CDR (XCDR1) and PLAIN_CDR2 (XCDR2, final types),
//!   little or big endian. Delimited or parameter-list encodings (D_CDR2, PL_CDR) are
//!   rejected with an error naming the message.
//! * fields `x`, `y`, `z` of datatype FLOAT32 (7) or FLOAT64 (8) at any offsets; any
//!   `point_step` / `row_step` (padding and extra fields such as `intensity` are skipped);
//!   `is_bigendian`; points with a non-finite coordinate are skipped (unorganised clouds
//!   mark missing returns that way).
//! * topics chosen by name (default: every PointCloud2 topic); the others are ignored.
//! * frames: a fixed transform from the caller, and/or `tf2_msgs/msg/TFMessage` on `/tf`
//!   and `/tf_static`: each cloud is brought from its `header.frame_id` into the target
//!   frame at its `header.stamp`, through the chain of parents, using for every link the
//!   latest transform stamped at or before the cloud (the earliest if none is; static
//!   links at any time). No interpolation between transforms.
//!
//! Checked, against hostile files: the reader validates chunk CRCs before yielding a
//! chunk's records (and the data section CRC), and bounds every record, compressed chunk
//! and decompressed chunk by [`limits::mcap_record_limit`] of the file's size; a cloud's
//! `height x width` points of `point_step` bytes in rows of `row_step` bytes must fit the
//! data bytes present (checked arithmetic), every field must lie inside `point_step`, a
//! field name may appear once; a transform's quaternion must be finite and non-zero and
//! every point must be finite after the transforms.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::limits;
use crate::points::{PointChunk, PointReader};
use crate::IoError;

const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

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

/// Which clouds to read and where to put them.
#[derive(Clone, Debug, Default)]
pub struct McapOptions {
    /// Topics to read; empty = every PointCloud2 topic.
    pub topics: Vec<String>,
    /// Bring clouds into this frame with the file's TF messages.
    pub target_frame: Option<String>,
    /// Applied last (after TF), e.g. the map pose of a log without TF.
    pub fixed: Option<Rigid>,
}

/// A little CDR cursor; alignment is relative to the end of the 4-byte encapsulation.
struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, String> {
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

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let a = align.min(self.max_align);
        let rel = self.pos - 4;
        self.pos += (a - rel % a) % a;
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| format!("ends at byte {} inside a field", self.data.len()))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().expect("8 bytes");
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.take(n, 1)?;
        Ok(String::from_utf8_lossy(b.strip_suffix(&[0]).unwrap_or(b)).into_owned())
    }

    /// `builtin_interfaces/Time` as nanoseconds, then `frame_id`.
    fn header(&mut self) -> Result<(i64, String), String> {
        let sec = self.u32()? as i32 as i64;
        let nsec = self.u32()? as i64;
        Ok((sec * 1_000_000_000 + nsec, self.string()?))
    }
}

/// A decoded cloud: its stamp, frame and the finite points in its own frame.
struct Cloud {
    stamp: i64,
    frame: String,
    points: Vec<[f64; 3]>,
}

fn decode_cloud(data: &[u8]) -> Result<Cloud, String> {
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

/// `(parent, child, stamp, parent <- child)` for every transform of a TFMessage.
fn decode_tf(data: &[u8]) -> Result<Vec<(String, String, i64, Rigid)>, String> {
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
struct TfTree {
    links: HashMap<String, (String, Vec<(i64, Rigid)>)>,
}

impl TfTree {
    fn add(&mut self, parent: String, child: String, stamp: i64, t: Rigid) {
        let entry = self
            .links
            .entry(child)
            .or_insert_with(|| (parent.clone(), Vec::new()));
        entry.0 = parent;
        entry.1.push((stamp, t));
    }

    fn sort(&mut self) {
        for (_, list) in self.links.values_mut() {
            list.sort_by_key(|e| e.0);
        }
    }

    /// `target <- frame` at `stamp`.
    fn lookup(&self, frame: &str, target: &str, stamp: i64) -> Result<Rigid, String> {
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

/// Streams the records of an MCAP file.
struct Records {
    path: PathBuf,
    file: std::fs::File,
    reader: LinearReader,
}

impl Records {
    fn open(path: &Path) -> Result<Self, IoError> {
        let file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
        let len = file.metadata().map_err(|e| IoError::os(path, e))?.len();
        let options = LinearReaderOptions::default()
            .with_record_length_limit(limits::mcap_record_limit(len))
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true);
        Ok(Self {
            path: path.to_path_buf(),
            file,
            reader: LinearReader::new_with_options(options),
        })
    }

    /// Calls `f` with each record until the end or until `f` returns `Ok(false)`.
    fn each(
        &mut self,
        mut f: impl FnMut(Record<'_>) -> Result<bool, IoError>,
    ) -> Result<bool, IoError> {
        while let Some(event) = self.reader.next_event() {
            let event = event.map_err(|e| mcap_err(&self.path, e))?;
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.reader.insert(n);
                    let got = self
                        .file
                        .read(buf)
                        .map_err(|e| IoError::os(&self.path, e))?;
                    self.reader.notify_read(got);
                }
                LinearReadEvent::Record { data, opcode } => {
                    // Only schemas, channels and messages matter here; the other records
                    // (indexes, statistics, attachments, ...) are not parsed at all.
                    if ![op::SCHEMA, op::CHANNEL, op::MESSAGE].contains(&opcode) {
                        continue;
                    }
                    if !lengths_fit(opcode, data) {
                        return Err(IoError::new(
                            &self.path,
                            None,
                            format!(
                                "corrupt: a record (opcode 0x{opcode:02x}) holds a length beyond its own {} bytes",
                                data.len()
                            ),
                        ));
                    }
                    let rec =
                        mcap::parse_record(opcode, data).map_err(|e| mcap_err(&self.path, e))?;
                    if !f(rec)? {
                        return Ok(true);
                    }
                }
            }
        }
        Ok(false)
    }
}

/// Whether every length-prefixed string, map and byte array of a schema, channel or
/// message record lies inside the record, so that parsing it allocates at most the
/// record's size (the parser reserves what a length says before it reads).
fn lengths_fit(opcode: u8, data: &[u8]) -> bool {
    let u32_at = |at: usize| -> Option<usize> {
        let b = data.get(at..at.checked_add(4)?)?;
        Some(u32::from_le_bytes(b.try_into().ok()?) as usize)
    };
    // The end of the length-prefixed field at `at`, if it fits before `end`.
    let field = |at: usize, end: usize| -> Option<usize> {
        let n = u32_at(at)?;
        at.checked_add(4)?.checked_add(n).filter(|&e| e <= end)
    };
    let end = data.len();
    let fits = || -> Option<()> {
        match opcode {
            op::SCHEMA => {
                let at = field(2, end)?;
                let at = field(at, end)?;
                field(at, end)?;
            }
            op::CHANNEL => {
                let at = field(4, end)?;
                let at = field(at, end)?;
                let map_end = field(at, end)?;
                let mut at = at + 4;
                while at < map_end {
                    at = field(at, map_end)?;
                    at = field(at, map_end)?;
                }
            }
            _ => (data.len() >= 22).then_some(())?,
        }
        Some(())
    };
    fits().is_some()
}

fn mcap_err(path: &Path, e: mcap::McapError) -> IoError {
    let msg = match e {
        mcap::McapError::UnexpectedEof => "truncated: the MCAP file ends inside a record".into(),
        mcap::McapError::BadMagic => "not an MCAP file (bad magic)".into(),
        mcap::McapError::BadChunkCrc { saved, calculated } => format!(
            "corrupt: a chunk's CRC is {calculated:08x}, its header says {saved:08x}"
        ),
        mcap::McapError::RecordTooLarge { opcode, len } => format!(
            "a record (opcode 0x{opcode:02x}) declares {len} bytes, beyond the limit of {} for this file",
            limits::mcap_record_limit(std::fs::metadata(path).map_or(0, |m| m.len()))
        ),
        mcap::McapError::ChunkTooLarge(len) => format!(
            "a chunk declares {len} bytes, beyond the limit of {} for this file",
            limits::mcap_record_limit(std::fs::metadata(path).map_or(0, |m| m.len()))
        ),
        e => format!("not a readable MCAP file: {e}"),
    };
    IoError::new(path, None, msg)
}

#[derive(Clone)]
struct ChannelInfo {
    topic: String,
    schema: String,
    encoding: String,
}

pub struct McapReader {
    path: PathBuf,
    options: McapOptions,
    records: Records,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, ChannelInfo>,
    tf: TfTree,
    pending: Vec<[f64; 3]>,
    messages: u64,
    /// Topic -> (schema, messages seen).
    topics: BTreeMap<String, (String, u64)>,
}

impl McapReader {
    pub fn open(path: &Path, options: McapOptions) -> Result<Self, IoError> {
        let mut tf = TfTree::default();
        if options.target_frame.is_some() {
            // First pass: every transform (they are small), so that a cloud early in
            // the file can use a static transform published later.
            let mut records = Records::open(path)?;
            let mut schemas = HashMap::new();
            let mut channels: HashMap<u16, String> = HashMap::new();
            records.each(|rec| {
                match rec {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c)
                        if schemas.get(&c.schema_id).map(String::as_str) == Some(TF_MESSAGE) =>
                    {
                        channels.insert(c.id, c.topic);
                    }
                    Record::Message { header, data } => {
                        if let Some(topic) = channels.get(&header.channel_id) {
                            let list = decode_tf(&data).map_err(|m| {
                                IoError::new(
                                    path,
                                    None,
                                    format!("TF message {} on {topic}: {m}", header.sequence),
                                )
                            })?;
                            for (parent, child, stamp, t) in list {
                                let stamp = if topic == "/tf_static" {
                                    i64::MIN
                                } else {
                                    stamp
                                };
                                tf.add(parent, child, stamp, t);
                            }
                        }
                    }
                    _ => {}
                }
                Ok(true)
            })?;
            tf.sort();
        }
        Ok(Self {
            path: path.to_path_buf(),
            options,
            records: Records::open(path)?,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            tf,
            pending: Vec::new(),
            messages: 0,
            topics: BTreeMap::new(),
        })
    }
}

impl PointReader for McapReader {
    fn format(&self) -> &'static str {
        "mcap"
    }

    fn topics(&self) -> Option<BTreeMap<String, (String, u64)>> {
        Some(self.topics.clone())
    }

    fn next_chunk(&mut self, max: usize) -> Result<Option<PointChunk>, IoError> {
        while self.pending.len() < max {
            let path = self.path.clone();
            let mut cloud: Option<(Cloud, String)> = None;
            let (schemas, channels, topics) =
                (&mut self.schemas, &mut self.channels, &mut self.topics);
            let opts = &self.options;
            let more = self.records.each(|rec| {
                match rec {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        channels.insert(
                            c.id,
                            ChannelInfo {
                                topic: c.topic,
                                schema,
                                encoding: c.message_encoding,
                            },
                        );
                    }
                    Record::Message { header, data } => {
                        let Some(ch) = channels.get(&header.channel_id) else {
                            return Ok(true);
                        };
                        topics
                            .entry(ch.topic.clone())
                            .or_insert_with(|| (ch.schema.clone(), 0))
                            .1 += 1;
                        let wanted = if opts.topics.is_empty() {
                            ch.schema == POINT_CLOUD2
                        } else {
                            opts.topics.contains(&ch.topic)
                        };
                        if !wanted {
                            return Ok(true);
                        }
                        let fail = |m: String| {
                            IoError::new(
                                &path,
                                None,
                                format!("message {} on {}: {m}", header.sequence, ch.topic),
                            )
                        };
                        if ch.schema != POINT_CLOUD2 {
                            return Err(fail(format!(
                                "schema is '{}', expected {POINT_CLOUD2}",
                                ch.schema
                            )));
                        }
                        if ch.encoding != "cdr" {
                            return Err(fail(format!(
                                "message encoding is '{}', expected cdr",
                                ch.encoding
                            )));
                        }
                        cloud = Some((decode_cloud(&data).map_err(fail)?, ch.topic.clone()));
                        return Ok(false);
                    }
                    _ => {}
                }
                Ok(true)
            })?;
            let Some((cloud, topic)) = cloud else {
                debug_assert!(!more);
                break;
            };
            self.messages += 1;
            let mut t = Rigid::IDENTITY;
            if let Some(target) = &self.options.target_frame {
                t = self
                    .tf
                    .lookup(&cloud.frame, target, cloud.stamp)
                    .map_err(|m| {
                        IoError::new(&self.path, None, format!("cloud on {topic}: {m}"))
                    })?;
            }
            if let Some(f) = &self.options.fixed {
                t = f.then_after(&t);
            }
            let start = self.pending.len();
            self.pending
                .extend(cloud.points.iter().map(|&p| t.apply(p)));
            if let Some(k) = self.pending[start..]
                .iter()
                .position(|p| !p.iter().all(|v| v.is_finite()))
            {
                return Err(IoError::new(
                    &self.path,
                    None,
                    format!(
                        "cloud on {topic}: point {k} is {:?} after the transform, not finite",
                        self.pending[start + k]
                    ),
                ));
            }
        }
        if self.pending.is_empty() {
            return Ok(None);
        }
        let take = self.pending.len().min(max);
        let xyz: Vec<[f64; 3]> = self.pending.drain(..take).collect();
        Ok(Some(PointChunk { xyz, class: None }))
    }
}

#[cfg(test)]
mod tests {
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

    /// A CDR writer for the tests: `encapsulation` is the 2nd header byte (1 = CDR LE,
    /// 6 = PLAIN_CDR2 BE, ...).
    struct Enc {
        b: Vec<u8>,
        little: bool,
        max_align: usize,
    }

    impl Enc {
        fn new(encapsulation: u8) -> Self {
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
        fn u8(&mut self, v: u8) {
            self.b.push(v)
        }
        fn u32(&mut self, v: u32) {
            self.pad(4);
            let bytes = if self.little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.b.extend(bytes)
        }
        fn f64(&mut self, v: f64) {
            self.pad(8);
            let bytes = if self.little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.b.extend(bytes)
        }
        fn string(&mut self, t: &str) {
            self.u32(t.len() as u32 + 1);
            self.b.extend(t.as_bytes());
            self.b.push(0)
        }
    }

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
