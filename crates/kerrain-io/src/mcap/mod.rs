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
//! and decompressed chunk by [`limits::mcap_record_limit`](crate::limits::mcap_record_limit) of the file's size; a cloud's
//! `height x width` points of `point_step` bytes in rows of `row_step` bytes must fit the
//! data bytes present (checked arithmetic), every field must lie inside `point_step`, a
//! field name may appear once; a transform's quaternion must be finite and non-zero and
//! every point must be finite after the transforms.

mod cdr;
mod cloud;
mod records;
mod tf;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::records::Record;

use crate::points::{PointChunk, PointReader};
use crate::IoError;
use cloud::{decode_cloud, Cloud};
use records::Records;
pub use tf::Rigid;
use tf::{decode_tf, TfTree};

const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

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
