//! Every bound the readers put on a number read from a file before it sizes an allocation,
//! in one place (docs/INPUTS.md lists them with the checks that use them).

/// Largest MCAP record, compressed chunk or decompressed chunk accepted (bytes).
pub const MCAP_RECORD_MAX: usize = 256 << 20;

/// An MCAP record, compressed chunk or decompressed chunk may not be longer than this many
/// times the file's own size (nor than [`MCAP_RECORD_MAX`]), with a floor of
/// [`MCAP_RECORD_FLOOR`]: a 17-byte file cannot make the reader buffer gigabytes.
pub const MCAP_RECORD_PER_FILE_BYTE: usize = 64;

/// The least record length limit, whatever the file's size (bytes).
pub const MCAP_RECORD_FLOOR: usize = 1 << 20;

/// Longest TF chain followed from a cloud's frame to the target frame.
pub const TF_CHAIN_MAX: usize = 64;

/// Smallest LAZ chunk in bytes counted when bounding a chunk table by the file's size: a
/// LAZ chunk holds at least one compressed point, which takes more than this.
pub const LAZ_CHUNK_MIN_BYTES: u64 = 4;

/// Most bytes one COPC octree node may decompress to (points x record length): a node is
/// decompressed whole, so this bounds the reader's buffer (COPC writers keep nodes near
/// 100,000 points, a few MB).
pub const COPC_NODE_BYTES_MAX: u64 = 48 << 20;

/// Longest line of a text point file (bytes).
pub const TEXT_LINE_MAX: usize = 1 << 20;

/// The record length limit for an MCAP file of `file_len` bytes.
pub fn mcap_record_limit(file_len: u64) -> usize {
    let by_file = usize::try_from(file_len)
        .unwrap_or(usize::MAX)
        .saturating_mul(MCAP_RECORD_PER_FILE_BYTE);
    by_file.clamp(MCAP_RECORD_FLOOR, MCAP_RECORD_MAX)
}
