//! Tile checkpoints of `kerrain run`: `tiles/tile-NNNNN.bin` in the output directory,
//! `MAGIC`, a format version, an FNV-1a checksum of the payload, then the payload (the
//! tile's id, its checkpoint key (`tiles.rs`), its mean and variance and its cells near
//! the data in bincode). A
//! checkpoint whose checksum, version, id, key or size does not match is recomputed, never
//! used.

use std::path::{Path, PathBuf};

use kerrain_model::fingerprint;
use serde::{Deserialize, Serialize};

const MAGIC: &[u8; 8] = b"KRNTILE\0";
const FORMAT_VERSION: u32 = 4;
/// Most bytes a checkpoint's payload is decoded into (bincode's own bound on the lengths
/// inside it); a tile of the largest side allowed (`checks::TILE_SIDE_MAX`) fits.
const PAYLOAD_MAX: usize = 1 << 30;

/// One finished tile: the window's mean and latent variance (NaN = no value), and which
/// cells lie within the support radius of the tile's points.
#[derive(Serialize, Deserialize)]
pub struct TileResult {
    pub id: u32,
    /// The tile's checkpoint key.
    pub fingerprint: u64,
    pub points: u32,
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
    /// One bit per cell, least significant first: data within the support radius.
    pub near: Vec<u8>,
}

impl TileResult {
    /// A result of `cells` cells without values.
    pub fn empty(id: u32, fingerprint: u64, points: u32, cells: usize) -> Self {
        Self {
            id,
            fingerprint,
            points,
            mean: vec![f32::NAN; cells],
            var: vec![f32::NAN; cells],
            near: vec![0; cells.div_ceil(8)],
        }
    }

    pub fn set_near(&mut self, cell: usize) {
        self.near[cell / 8] |= 1 << (cell % 8);
    }

    /// Per cell, whether the tile had data within the support radius.
    pub fn near(&self) -> Vec<bool> {
        (0..self.mean.len())
            .map(|cell| self.near[cell / 8] & (1 << (cell % 8)) != 0)
            .collect()
    }
}

pub fn encode(t: &TileResult) -> Vec<u8> {
    let body = bincode::serde::encode_to_vec(t, bincode::config::standard())
        .expect("a tile result serialises");
    let mut out = MAGIC.to_vec();
    out.extend(FORMAT_VERSION.to_le_bytes());
    out.extend(fingerprint(&[&body]).to_le_bytes());
    out.extend(body);
    out
}

/// The checkpoint at `path` if it is complete, its checksum matches and it belongs to this
/// job (`fp`) and tile (`id`, `cells`).
pub fn load(path: &Path, id: usize, fp: u64, cells: usize) -> Option<TileResult> {
    let bytes = std::fs::read(path).ok()?;
    let body = bytes.strip_prefix(MAGIC.as_slice())?;
    let (version, body) = body.split_at_checked(4)?;
    if version != FORMAT_VERSION.to_le_bytes() {
        return None;
    }
    let (sum, body) = body.split_at_checked(8)?;
    if sum != fingerprint(&[body]).to_le_bytes() {
        return None;
    }
    let config = bincode::config::standard().with_limit::<PAYLOAD_MAX>();
    let (t, used): (TileResult, usize) = bincode::serde::decode_from_slice(body, config).ok()?;
    (used == body.len()
        && t.id as usize == id
        && t.fingerprint == fp
        && t.mean.len() == cells
        && t.var.len() == cells
        && t.near.len() == cells.div_ceil(8))
    .then_some(t)
}

pub fn path(dir: &Path, id: usize) -> PathBuf {
    dir.join("tiles").join(format!("tile-{id:05}.bin"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flipped_payload_byte_means_recompute() {
        let dir = std::env::temp_dir().join(format!("kerrain-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("tiles")).unwrap();
        let t = TileResult {
            id: 3,
            fingerprint: 77,
            points: 5,
            mean: vec![1.5, 2.5],
            var: vec![0.1, 0.2],
            near: vec![0b10],
        };
        let p = path(&dir, 3);
        let bytes = encode(&t);
        std::fs::write(&p, &bytes).unwrap();
        let loaded = load(&p, 3, 77, 2).unwrap();
        assert_eq!(loaded.mean, vec![1.5, 2.5]);
        assert_eq!(loaded.near(), vec![false, true]);
        assert!(load(&p, 3, 78, 2).is_none(), "another job's fingerprint");
        // Every single payload byte flipped is caught by the checksum.
        for k in 20..bytes.len() {
            let mut bad = bytes.clone();
            bad[k] ^= 0x10;
            std::fs::write(&p, &bad).unwrap();
            assert!(
                load(&p, 3, 77, 2).is_none(),
                "byte {k} flipped was accepted"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
