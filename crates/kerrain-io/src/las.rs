//! LAS 1.2-1.4 and LAZ through the `las` crate (point formats 0-10; scale and offset
//! applied by it). A file that holds fewer points than its header declares is an error,
//! not a short read.
//!
//! Checked before the `las` crate sees the file (`precheck`): an uncompressed file must
//! hold the point records its header declares; a LAZ chunk table may not declare more
//! chunks than the file's bytes can hold (the `laz` crate allocates the table from that
//! count); an extended VLR may not be longer than the file. After the header: every scale
//! factor and offset must be finite and every scale non-zero. Every point must be finite
//! and lie inside the header's bounds, give or take one scale step.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use las::{PointData, PointDataBuilder, Reader};

use crate::limits;
use crate::points::{PointChunk, PointReader};
use crate::IoError;

/// Little-endian numbers at byte offsets of a header.
fn le<const N: usize>(b: &[u8], at: usize) -> Option<[u8; N]> {
    b.get(at..at + N)?.try_into().ok()
}

/// The checks of the raw header that keep the `las` and `laz` crates from allocating by a
/// corrupt count: see the module doc. A header too short to check is left to the `las`
/// crate, which reports it.
pub(crate) fn precheck(path: &Path) -> Result<(), IoError> {
    let err = |m: String| IoError::new(path, None, m);
    let mut file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
    let file_len = file.metadata().map_err(|e| IoError::os(path, e))?.len();
    let mut head = vec![0u8; 375];
    let got = file.read(&mut head).map_err(|e| IoError::os(path, e))?;
    head.truncate(got);
    let (Some(offset), Some([format]), Some(record), Some(legacy)) = (
        le::<4>(&head, 96).map(u32::from_le_bytes),
        le::<1>(&head, 104),
        le::<2>(&head, 105).map(u16::from_le_bytes),
        le::<4>(&head, 107).map(u32::from_le_bytes),
    ) else {
        return Ok(());
    };
    if &head[..4] != b"LASF" {
        return Ok(());
    }
    let minor = head[25];
    let (offset, record) = (u64::from(offset), u64::from(record));
    // The header's own size (byte 94): at least the version's, at most the point offset.
    if let Some(size) = le::<2>(&head, 94).map(u16::from_le_bytes) {
        let least = match minor {
            0..=2 => 227,
            3 => 235,
            _ => 375,
        };
        if size < least || u64::from(size) > offset {
            return Err(err(format!(
                "corrupt header: its size (byte 94) is {size}, a LAS 1.{minor} header takes {least} bytes and the point data starts at byte {offset}"
            )));
        }
    }
    let declared = match le::<8>(&head, 247) {
        Some(b) if minor >= 4 && legacy == 0 => u64::from_le_bytes(b),
        _ => u64::from(legacy),
    };
    if declared
        .checked_mul(record)
        .and_then(|b| b.checked_add(offset))
        .is_none()
    {
        return Err(err(format!(
            "corrupt: the header declares {declared} points of {record} bytes, more than any file holds"
        )));
    }
    if minor >= 4 {
        if let (Some(start), Some(count)) = (
            le::<8>(&head, 235).map(u64::from_le_bytes),
            le::<4>(&head, 243).map(u32::from_le_bytes),
        ) {
            if count > 0 {
                // An EVLR: 60 bytes of header, its length (u64) at byte 20 of them.
                let mut b = [0u8; 8];
                let len = file
                    .seek(SeekFrom::Start(start.saturating_add(20)))
                    .and_then(|_| file.read_exact(&mut b))
                    .map(|_| u64::from_le_bytes(b));
                if let Ok(len) = len {
                    if start.saturating_add(60).saturating_add(len) > file_len {
                        return Err(err(format!(
                            "corrupt: the extended VLR at byte {start} declares {len} bytes, beyond the file's {file_len}"
                        )));
                    }
                }
            }
        }
    }
    let compressed = format & 0x80 != 0;
    if !compressed {
        let available = file_len.saturating_sub(offset) / record.max(1);
        if record > 0 && declared > available {
            return Err(err(format!(
                "truncated: the header declares {declared} points of {record} bytes from byte {offset}, the file holds {available}"
            )));
        }
        return Ok(());
    }
    // LAZ: the point data starts with the chunk table's offset (or -1, then the offset is
    // the file's last 8 bytes); the table starts with a version and the chunk count.
    let mut b = [0u8; 8];
    let mut table = file
        .seek(SeekFrom::Start(offset))
        .and_then(|_| file.read_exact(&mut b))
        .map(|_| i64::from_le_bytes(b));
    if matches!(table, Ok(t) if t <= offset as i64) {
        table = file
            .seek(SeekFrom::End(-8))
            .and_then(|_| file.read_exact(&mut b))
            .map(|_| i64::from_le_bytes(b));
    }
    let Ok(table) = table else { return Ok(()) };
    if table <= offset as i64 {
        return Ok(());
    }
    let table = table as u64;
    if table.saturating_add(8) > file_len {
        return Err(err(format!(
            "truncated: the LAZ chunk table offset {table} lies beyond the file's {file_len} bytes"
        )));
    }
    let mut c = [0u8; 8];
    file.seek(SeekFrom::Start(table))
        .and_then(|_| file.read_exact(&mut c))
        .map_err(|e| IoError::os(path, e))?;
    let chunks = u64::from(u32::from_le_bytes(c[4..8].try_into().expect("4 bytes")));
    let room = table.saturating_sub(offset) / limits::LAZ_CHUNK_MIN_BYTES;
    if chunks > room {
        return Err(err(format!(
            "corrupt: the LAZ chunk table at byte {table} declares {chunks} chunks, more than the {} bytes of point data can hold",
            table.saturating_sub(offset)
        )));
    }
    let Some(vlr) = laz_vlr(&mut file, &head, offset) else {
        return Ok(());
    };
    let vlr =
        laz::LazVlr::read_from(&vlr[..]).map_err(|e| err(format!("corrupt: the LAZ VLR: {e}")))?;
    if vlr.items().is_empty() || vlr.items_size() != record {
        return Err(err(format!(
            "corrupt: the LAZ VLR's {} items take {} bytes per point, the header's point records {record}",
            vlr.items().len(),
            vlr.items_size()
        )));
    }
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| IoError::os(path, e))?;
    let chunks = laz::laszip::ChunkTable::read_from(&mut file, &vlr)
        .map_err(|e| err(format!("corrupt: the LAZ chunk table: {e}")))?;
    // The decompressor starts a new chunk every chunk's points for as many points as the
    // header declares: more than the table holds would decode the table as a chunk.
    let capacity: u64 = if vlr.uses_variable_size_chunks() {
        // Saturating: a corrupt table's counts may add past u64.
        chunks
            .as_ref()
            .iter()
            .fold(0u64, |sum, c| sum.saturating_add(c.point_count))
    } else {
        chunks.len() as u64 * u64::from(vlr.chunk_size())
    };
    if declared > capacity {
        return Err(err(format!(
            "corrupt: the header declares {declared} points, the LAZ chunk table's {} chunks hold at most {capacity}",
            chunks.len()
        )));
    }
    if vlr.items()[0].version() >= 3 {
        check_layers(&mut file, &vlr, chunks.as_ref(), offset, table).map_err(err)?;
    }
    Ok(())
}

/// The data of the `laszip encoded` VLR (record 22204) among the VLRs between the header
/// (whose size is at byte 94) and the point data at `offset`.
fn laz_vlr(file: &mut std::fs::File, head: &[u8], offset: u64) -> Option<Vec<u8>> {
    let mut at = u64::from(u16::from_le_bytes(le::<2>(head, 94)?));
    let count = u32::from_le_bytes(le::<4>(head, 100)?);
    for _ in 0..count {
        let mut h = [0u8; 54];
        file.seek(SeekFrom::Start(at)).ok()?;
        file.read_exact(&mut h).ok()?;
        let len = u64::from(u16::from_le_bytes([h[20], h[21]]));
        if at + 54 + len > offset {
            return None;
        }
        if h[2..16].starts_with(b"laszip encoded") && u16::from_le_bytes([h[18], h[19]]) == 22204 {
            let mut data = vec![0u8; len as usize];
            file.read_exact(&mut data).ok()?;
            return Some(data);
        }
        at += 54 + len;
    }
    None
}

/// Layered LAZ (point formats 6-10): every chunk starts with its first point, the point
/// count and one u32 byte count per layer; the `laz` crate allocates each layer's buffer
/// from that count, so each must fit the chunk's bytes (as the chunk table gives them).
fn check_layers(
    file: &mut std::fs::File,
    vlr: &laz::LazVlr,
    chunks: &[laz::laszip::ChunkTableEntry],
    offset: u64,
    table: u64,
) -> Result<(), String> {
    let mut start = offset + 8;
    for (k, chunk) in chunks.iter().enumerate() {
        let end = start.saturating_add(chunk.byte_count);
        if end > table {
            return Err(format!(
                "corrupt: LAZ chunk {k} of {} bytes at byte {start} runs past the chunk table at byte {table}",
                chunk.byte_count
            ));
        }
        check_chunk_layers(file, vlr, start, chunk.byte_count)
            .map_err(|m| format!("corrupt: LAZ chunk {k} {m}"))?;
        start = end;
    }
    Ok(())
}

/// The layer byte counts of the layered LAZ chunk of `byte_count` bytes at `start` fit it
/// (see [`check_layers`]); the error says how not.
pub(crate) fn check_chunk_layers(
    file: &mut std::fs::File,
    vlr: &laz::LazVlr,
    start: u64,
    byte_count: u64,
) -> Result<(), String> {
    use laz::LazItemType as T;
    let mut layers = 0u64;
    for item in vlr.items() {
        layers += match item.item_type() {
            T::Point14 => 9,
            T::RGB14 | T::WavePacket14 => 1,
            T::RGBNIR14 => 2,
            T::Byte14(n) => u64::from(n),
            other => return Err(format!("holds the LAZ item {other:?} in a layered file")),
        };
    }
    let mut sizes = vec![0u8; 4 * layers as usize];
    file.seek(SeekFrom::Start(start + vlr.items_size() + 4))
        .and_then(|_| file.read_exact(&mut sizes))
        .map_err(|_| "ends inside its layer sizes".to_string())?;
    let total: u64 = sizes
        .chunks(4)
        .map(|b| u64::from(u32::from_le_bytes(b.try_into().expect("4 bytes"))))
        .sum();
    if total > byte_count {
        return Err(format!(
            "declares {total} bytes of layers, more than its {byte_count} bytes"
        ));
    }
    Ok(())
}

pub struct LasReader {
    path: PathBuf,
    reader: Reader,
    /// `[xmin, ymin, zmin, xmax, ymax, zmax]` widened by one scale step.
    bounds: [f64; 6],
    buffer: PointData,
    declared: u64,
    read: u64,
    compressed: bool,
}

impl LasReader {
    pub fn open(path: &Path) -> Result<Self, IoError> {
        precheck(path)?;
        let reader = Reader::from_path(path).map_err(|e| IoError::new(path, None, las_msg(&e)))?;
        let bounds = checked_bounds(path, reader.header())?;
        let declared = reader.header().number_of_points();
        let compressed = reader.header().point_format().is_compressed;
        let buffer = PointDataBuilder::new().for_header(reader.header()).build();
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            bounds,
            buffer,
            declared,
            read: 0,
            compressed,
        })
    }
}

/// The header's bounds `[xmin, ymin, zmin, xmax, ymax, zmax]` widened by one scale step,
/// once its scale factors and offsets are checked.
pub(crate) fn checked_bounds(path: &Path, header: &las::Header) -> Result<[f64; 6], IoError> {
    let t = header.transforms();
    for (axis, t) in [("x", t.x), ("y", t.y), ("z", t.z)] {
        if !(t.scale.is_finite() && t.scale != 0.0 && t.offset.is_finite()) {
            return Err(IoError::new(
                path,
                None,
                format!(
                    "corrupt header: {axis} scale factor {} / offset {} (the scale must be finite and non-zero)",
                    t.scale, t.offset
                ),
            ));
        }
    }
    let b = header.bounds();
    let step = |s: f64, lo: f64, hi: f64| s.abs() + 1e-9 * lo.abs().max(hi.abs());
    let (sx, sy, sz) = (
        step(t.x.scale, b.min.x, b.max.x),
        step(t.y.scale, b.min.y, b.max.y),
        step(t.z.scale, b.min.z, b.max.z),
    );
    Ok([
        b.min.x - sx,
        b.min.y - sy,
        b.min.z - sz,
        b.max.x + sx,
        b.max.y + sy,
        b.max.z + sz,
    ])
}

/// The points of `pd` (the first numbered `at`), checked finite and inside `bounds`
/// ([`checked_bounds`] of `header`), with their classes.
pub(crate) fn checked_points(
    path: &Path,
    header: &las::Header,
    bounds: &[f64; 6],
    at: u64,
    pd: &PointData,
) -> Result<PointChunk, IoError> {
    let xyz: Vec<[f64; 3]> = pd
        .x()
        .zip(pd.y())
        .zip(pd.z())
        .map(|((x, y), z)| [x, y, z])
        .collect();
    if let Some(i) = xyz.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(IoError::new(
            path,
            None,
            format!("point {}: non-finite coordinate", at + i as u64),
        ));
    }
    let b = bounds;
    let outside = |p: &[f64; 3]| (0..3).any(|k| !(p[k] >= b[k] && p[k] <= b[k + 3]));
    if let Some(i) = xyz.iter().position(outside) {
        let p = xyz[i];
        let h = header.bounds();
        let b = [h.min.x, h.min.y, h.min.z, h.max.x, h.max.y, h.max.z];
        return Err(IoError::new(
            path,
            None,
            format!(
                "corrupt: point {} at ({}, {}, {}) lies outside the header's bounds x {}..{}, y {}..{}, z {}..{} by more than a scale step",
                at + i as u64,
                p[0], p[1], p[2],
                b[0], b[3], b[1], b[4], b[2], b[5]
            ),
        ));
    }
    Ok(PointChunk {
        xyz,
        class: Some(pd.classification().collect()),
    })
}

/// The header's CRS: `EPSG:n` from its GeoTIFF keys, else its WKT.
pub(crate) fn header_crs(header: &las::Header) -> Option<String> {
    if let Ok(Some(geotiff)) = header.get_geotiff_crs() {
        // 32767 is GeoTIFF's "user-defined": the WKT (if any) says more.
        if let Some(code) = geotiff
            .get_projected_crs_geo_key_value()
            .or_else(|| geotiff.get_geodetic_crs_geo_key_value())
            .filter(|&c| c != 32767)
        {
            return Some(format!("EPSG:{code}"));
        }
    }
    header.get_wkt_crs_bytes().map(|b| {
        String::from_utf8_lossy(b)
            .trim_end_matches('\0')
            .to_string()
    })
}

fn las_msg(e: &las::Error) -> String {
    if e.to_string().contains("failed to fill whole buffer") {
        "truncated: the file ends before its header, VLRs or LAZ chunk table do".into()
    } else {
        format!("not a readable LAS/LAZ file: {e}")
    }
}

impl PointReader for LasReader {
    fn format(&self) -> &'static str {
        if self.compressed {
            "laz"
        } else {
            "las"
        }
    }

    fn declared_points(&self) -> Option<u64> {
        Some(self.declared)
    }

    fn declared_bounds(&self) -> Option<[f64; 6]> {
        let b = self.reader.header().bounds();
        Some([b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z])
    }

    fn crs(&self) -> Option<String> {
        header_crs(self.reader.header())
    }

    fn next_chunk(&mut self, max: usize) -> Result<Option<PointChunk>, IoError> {
        let want = (self.declared - self.read).min(max as u64);
        if want == 0 {
            return Ok(None);
        }
        let at = self.read;
        let truncated = |path: &Path, got: u64| {
            IoError::new(
                path,
                None,
                format!(
                    "truncated: the header declares {} points, reading failed in points {got}..{}",
                    self.declared,
                    got + want
                ),
            )
        };
        let n = self
            .reader
            .fill_points(want, &mut self.buffer)
            .map_err(|e| match e {
                las::Error::Io(_) => truncated(&self.path, at),
                e => IoError::new(
                    &self.path,
                    None,
                    format!("corrupt: decoding points {at}..{} failed: {e}", at + want),
                ),
            })?;
        if n == 0 {
            return Err(truncated(&self.path, at));
        }
        self.read += n;
        let chunk = checked_points(
            &self.path,
            self.reader.header(),
            &self.bounds,
            at,
            &self.buffer,
        )?;
        Ok(Some(chunk))
    }
}
