//! The record layer: the file streamed through the `mcap` crate's sans-io linear reader,
//! with chunk and data-section CRCs checked, every record bounded by the file's size and
//! every length inside a record checked before it is parsed.

use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::limits;
use crate::IoError;

/// Streams the records of an MCAP file.
pub(super) struct Records {
    path: PathBuf,
    file: std::fs::File,
    reader: LinearReader,
}

impl Records {
    pub(super) fn open(path: &Path) -> Result<Self, IoError> {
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
    pub(super) fn each(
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

pub(super) fn mcap_err(path: &Path, e: mcap::McapError) -> IoError {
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
