//! The default model's trend table in a file of its own, `model/trend-<hash>.bin`: the
//! coarse trend at its lattice nodes over the map, which grows with the map's area, read by
//! rectangle so that a tile reads only the nodes its queries need. The saved model records
//! the nodes' count and hash, not their values.
//!
//! Layout (little-endian): magic, format, count (u64), then the values (f64), row by row
//! of the table, as learn fills them. The hash is the fingerprint of the values' bytes; it
//! names the file.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::ops::Range;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use kerrain_model::{Fingerprint, KeepTable, ModelError, TrendNodes};

const MAGIC: &[u8; 8] = b"KRNTREND";
const FORMAT: u32 = 1;
const HEADER_BYTES: u64 = 8 + 4 + 8;

pub fn trend_path(model_dir: &Path, hash: u64) -> PathBuf {
    model_dir.join(format!("trend-{hash:016x}.bin"))
}

/// Writes a table's values as learn fills them: to a scratch file first, then, at the
/// end, into `model_dir` under their hash (atomically: a learn killed before leaves no
/// table file half-written).
pub struct TrendWriter {
    model_dir: PathBuf,
    scratch: PathBuf,
    w: BufWriter<File>,
    count: u64,
    hash: Fingerprint,
    bytes: Vec<u8>,
}

impl TrendWriter {
    pub fn create(model_dir: &Path, scratch: &Path) -> Result<Self> {
        let w = BufWriter::new(
            File::create(scratch)
                .with_context(|| format!("{}: cannot create", scratch.display()))?,
        );
        Ok(Self {
            model_dir: model_dir.to_path_buf(),
            scratch: scratch.to_path_buf(),
            w,
            count: 0,
            hash: Fingerprint::new(),
            bytes: Vec::new(),
        })
    }

    pub fn push(&mut self, values: &[f64]) -> Result<()> {
        self.bytes.clear();
        self.bytes
            .extend(values.iter().flat_map(|v| v.to_le_bytes()));
        self.hash.update(&self.bytes);
        self.count += values.len() as u64;
        self.w
            .write_all(&self.bytes)
            .with_context(|| format!("{}: cannot write", self.scratch.display()))
    }

    /// Moves the values into the model directory; their hash.
    pub fn finish(mut self) -> Result<u64> {
        let ctx = |p: &Path| format!("{}: scratch file of the trend table", p.display());
        self.w.flush().with_context(|| ctx(&self.scratch))?;
        drop(self.w);
        self.hash.end_part();
        let hash = self.hash.value();
        let mut r = BufReader::new(File::open(&self.scratch).with_context(|| ctx(&self.scratch))?);
        let count = self.count;
        kerrain_io::write_atomic(&trend_path(&self.model_dir, hash), |w| {
            w.write_all(MAGIC)?;
            w.write_all(&FORMAT.to_le_bytes())?;
            w.write_all(&count.to_le_bytes())?;
            std::io::copy(&mut r, w)?;
            Ok(())
        })?;
        let _ = std::fs::remove_file(&self.scratch);
        Ok(hash)
    }
}

/// The learn stage's keeper of the trend table: a [`TrendWriter`] into the model's directory.
pub struct KeepInTrendFile(pub Option<TrendWriter>);

impl KeepTable for KeepInTrendFile {
    fn push(&mut self, values: &[f64]) -> Result<(), ModelError> {
        let w = self
            .0
            .as_mut()
            .ok_or_else(|| ModelError::Table("already finished".into()))?;
        w.push(values)
            .map_err(|e| ModelError::Table(format!("{e:#}")))
    }

    fn finish(&mut self) -> Result<u64, ModelError> {
        let w = self
            .0
            .take()
            .ok_or_else(|| ModelError::Table("already finished".into()))?;
        w.finish().map_err(|e| ModelError::Table(format!("{e:#}")))
    }
}

/// Removes the trend-table files in `model_dir` other than `keep`'s.
pub fn remove_others(model_dir: &Path, keep: Option<u64>) {
    crate::thinned::remove_others_named(
        model_dir,
        "trend-",
        keep.map(|h| trend_path(model_dir, h)),
    );
}

/// A trend-table file opened for reading by rectangle, of a table `cols` nodes wide.
pub struct TrendFile {
    path: PathBuf,
    file: File,
    count: u64,
    cols: usize,
}

impl TrendFile {
    /// Opens `model_dir`'s table of `count` nodes in rows of `cols`, with hash `hash`,
    /// checked whole (its header, its length and its hash; read once).
    pub fn open(model_dir: &Path, count: u64, cols: usize, hash: u64) -> Result<Self> {
        let path = trend_path(model_dir, hash);
        let ctx = || format!("{}: cannot read the model's trend table", path.display());
        let file = File::open(&path).with_context(ctx)?;
        let length = file.metadata().with_context(ctx)?.len();
        let mut r = BufReader::new(&file);
        let mut header = [0u8; HEADER_BYTES as usize];
        r.read_exact(&mut header).with_context(ctx)?;
        let expected = count
            .checked_mul(8)
            .and_then(|b| b.checked_add(HEADER_BYTES));
        if &header[..8] != MAGIC
            || header[8..12] != FORMAT.to_le_bytes()
            || header[12..20] != count.to_le_bytes()
            || expected != Some(length)
            || cols == 0
            || count % cols as u64 != 0
        {
            bail!(
                "{}: not the trend table of {count} nodes the model names; run `kerrain learn` again",
                path.display()
            );
        }
        let mut fingerprint = Fingerprint::new();
        let mut block = vec![0u8; 1 << 16];
        loop {
            let n = r.read(&mut block).with_context(ctx)?;
            if n == 0 {
                break;
            }
            fingerprint.update(&block[..n]);
        }
        fingerprint.end_part();
        if fingerprint.value() != hash {
            bail!(
                "{}: damaged (its hash does not match); run `kerrain learn` again",
                path.display()
            );
        }
        drop(r);
        Ok(Self {
            path,
            file,
            count,
            cols,
        })
    }
}

impl TrendNodes for TrendFile {
    fn len(&self) -> usize {
        self.count as usize
    }

    fn rectangle(&self, cols: Range<usize>, rows: Range<usize>) -> Result<Vec<f64>, ModelError> {
        let total_rows = self.count as usize / self.cols;
        if cols.end > self.cols || rows.end > total_rows || cols.start > cols.end {
            return Err(ModelError::Table(format!(
                "{}: nodes {cols:?} x {rows:?} outside the table",
                self.path.display()
            )));
        }
        let mut values = Vec::with_capacity(cols.len() * rows.len());
        let mut bytes = vec![0u8; cols.len() * 8];
        for row in rows {
            let at = HEADER_BYTES + ((row * self.cols + cols.start) * 8) as u64;
            self.file
                .read_exact_at(&mut bytes, at)
                .map_err(|e| ModelError::Table(format!("{}: {e}", self.path.display())))?;
            values.extend(
                bytes
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))),
            );
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangles_read_back_are_the_values_written_and_damage_is_refused() {
        let dir = std::env::temp_dir().join(format!("kerrain-trend-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (cols, rows) = (7, 5);
        let values: Vec<f64> = (0..cols * rows).map(|k| (k as f64).sin()).collect();
        let mut w = TrendWriter::create(&dir, &dir.join("scratch")).unwrap();
        // Pushed in runs of rows, as learn fills the table.
        w.push(&values[..2 * cols]).unwrap();
        w.push(&values[2 * cols..]).unwrap();
        let hash = w.finish().unwrap();
        assert!(!dir.join("scratch").exists());
        let file = TrendFile::open(&dir, (cols * rows) as u64, cols, hash).unwrap();
        let got = file.rectangle(2..5, 1..4).unwrap();
        let values_at = &values;
        let expected: Vec<f64> = (1..4)
            .flat_map(|r| (2..5).map(move |c| values_at[r * cols + c]))
            .collect();
        assert_eq!(got, expected);
        assert_eq!(file.rectangle(0..cols, 0..rows).unwrap(), values);
        assert!(file.rectangle(0..cols + 1, 0..1).is_err());
        assert!(TrendFile::open(&dir, (cols * rows) as u64 + 1, cols, hash).is_err());
        // One value changed: the hash no longer matches.
        let path = trend_path(&dir, hash);
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        assert!(TrendFile::open(&dir, (cols * rows) as u64, cols, hash).is_err());
        remove_others(&dir, None);
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
