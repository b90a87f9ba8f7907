//! A [`GlobalFit`] as a file: `MAGIC`, a format version, the FNV-1a hash of the payload,
//! then the payload in bincode (the method, the config, the caller's key of the data it
//! was learned from and the fit). A file whose magic, version or hash does not match is
//! an error, never a model; a fit is refused for another method or config.

use crate::{GlobalFit, Method, ModelConfig, ModelError};

/// The revision of the model's numerics: whatever a tile computes with the same points,
/// window and saved model changes only with it. It must change whenever the numerics do
/// (a test of kerrain-pipeline pins it to the hash of a reference tile's output), so that
/// tiles computed by another revision are recomputed, never mixed into one raster.
pub const MODEL_REVISION: u32 = 11;

const MAGIC: &[u8; 8] = b"KRNMODEL";
const FORMAT_VERSION: u32 = 7;
/// Magic, format version and payload hash.
const HEADER_BYTES: usize = 8 + 4 + 8;
/// Most bytes a saved model's payload is decoded into (bincode's bound on the lengths in
/// it; the payload's hash is checked before it is decoded).
const PAYLOAD_MAX: usize = 1 << 32;

/// FNV-1a over `parts`, each followed by its length (so `["ab", "c"]` and `["a", "bc"]`
/// differ).
pub fn fingerprint(parts: &[&[u8]]) -> u64 {
    let mut h = Fingerprint::new();
    for part in parts {
        h.update(part);
        h.end_part();
    }
    h.value()
}

/// A writer that hashes what passes through it (one part of a [`Fingerprint`]).
struct Hashed<'w, W> {
    inner: &'w mut W,
    hash: Fingerprint,
}

impl<W: std::io::Write> std::io::Write for Hashed<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A fingerprint is a writer that only hashes: what is written is one part, fed piece by
/// piece.
impl std::io::Write for Fingerprint {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.update(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// [`fingerprint`] fed a part piece by piece: the same hash as the whole part at once.
#[derive(Clone, Copy, Debug)]
pub struct Fingerprint {
    hash: u64,
    part_len: u64,
}

impl Default for Fingerprint {
    fn default() -> Self {
        Self::new()
    }
}

impl Fingerprint {
    pub fn new() -> Self {
        Self {
            hash: 0xcbf2_9ce4_8422_2325,
            part_len: 0,
        }
    }

    fn byte(&mut self, b: u8) {
        self.hash ^= b as u64;
        self.hash = self.hash.wrapping_mul(0x100_0000_01b3);
    }

    /// More bytes of the current part.
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.byte(b);
        }
        self.part_len += bytes.len() as u64;
    }

    /// Ends the current part (its length goes into the hash).
    pub fn end_part(&mut self) {
        for b in self.part_len.to_le_bytes() {
            self.byte(b);
        }
        self.part_len = 0;
    }

    pub fn value(&self) -> u64 {
        self.hash
    }
}

/// A fit read back from its file.
pub struct SavedFit {
    pub fit: GlobalFit,
    /// The caller's key of the data the fit was learned from (given to [`GlobalFit::to_bytes`]).
    pub data: u64,
    /// The hash of the file's payload: the model's identity.
    pub hash: u64,
}

/// What a saved fit serves and reports, stored ahead of the fit so that it is read without
/// decoding the fit (whose thinned points and coarse trend grow with the map).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitHead {
    #[serde(with = "crate::config::method_name")]
    pub method: Method,
    pub config: ModelConfig,
    /// [`GlobalFit::spacing`].
    pub spacing: f64,
    /// [`GlobalFit::noise_var`].
    pub noise_var: Option<f64>,
}

impl FitHead {
    /// An error unless the fit serves `method` with `cfg`: learned with the same config,
    /// and for the same method or as stationary hyperparameters only (which every GP
    /// method completes from its training set).
    pub fn check_for(&self, method: Method, cfg: &ModelConfig) -> Result<(), ModelError> {
        if self.method != method && !(self.method == Method::Standard && method.is_gp()) {
            return Err(ModelError::ForeignFit(format!(
                "method {}, not {}",
                self.method, method
            )));
        }
        if self.config != *cfg {
            return Err(ModelError::ForeignFit(format!(
                "another model config (method {})",
                self.method
            )));
        }
        Ok(())
    }
}

/// A saved fit's head read back from its file ([`GlobalFit::head_from_reader`]).
pub struct SavedHead {
    pub head: FitHead,
    pub data: u64,
    pub hash: u64,
}

#[derive(serde::Serialize)]
struct PayloadRef<'a> {
    revision: u32,
    data: u64,
    head: FitHead,
    fit: &'a GlobalFit,
}

#[derive(serde::Deserialize)]
struct Payload {
    revision: u32,
    data: u64,
    head: FitHead,
    fit: GlobalFit,
}

/// The beginning of a [`Payload`].
#[derive(serde::Deserialize)]
struct PayloadHead {
    revision: u32,
    data: u64,
    head: FitHead,
}

impl GlobalFit {
    /// The method it was learned for.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The median point spacing (m) of the points it was learned from: the length unit of
    /// its map (what the support radius derives from).
    pub fn spacing(&self) -> f64 {
        self.frame.spacing
    }

    /// The config it was learned with.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// An error unless this fit serves `method` with `cfg`: learned with the same config,
    /// and for the same method or as stationary hyperparameters only (which every GP
    /// method completes from its training set).
    pub fn check_for(&self, method: Method, cfg: &ModelConfig) -> Result<(), ModelError> {
        self.head().check_for(method, cfg)
    }

    /// What this fit serves and reports ([`FitHead`]).
    pub fn head(&self) -> FitHead {
        FitHead {
            method: self.method,
            config: self.config.clone(),
            spacing: self.spacing(),
            noise_var: self.noise_var(),
        }
    }

    /// The file's bytes; `data` is the caller's key of the data it was learned from.
    pub fn to_bytes(&self, data: u64) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        self.write_to(data, &mut out)
            .expect("a fit serialises into memory");
        out.into_inner()
    }

    /// [`GlobalFit::to_bytes`]'s bytes written to `w` as they are encoded (a model that
    /// carries tens of megabytes of thinned points is never held twice): the header with
    /// a blank hash, the payload through a streaming hash, then the hash filled in.
    pub fn write_to<W: std::io::Write + std::io::Seek>(
        &self,
        data: u64,
        w: &mut W,
    ) -> std::io::Result<()> {
        let payload = PayloadRef {
            revision: MODEL_REVISION,
            data,
            head: self.head(),
            fit: self,
        };
        let start = w.stream_position()?;
        w.write_all(MAGIC)?;
        w.write_all(&FORMAT_VERSION.to_le_bytes())?;
        w.write_all(&[0u8; 8])?;
        let mut hashed = Hashed {
            inner: &mut *w,
            hash: Fingerprint::new(),
        };
        bincode::serde::encode_into_std_write(&payload, &mut hashed, bincode::config::standard())
            .map_err(std::io::Error::other)?;
        let mut hash = hashed.hash;
        hash.end_part();
        let end = w.stream_position()?;
        w.seek(std::io::SeekFrom::Start(start + HEADER_BYTES as u64 - 8))?;
        w.write_all(&hash.value().to_le_bytes())?;
        w.seek(std::io::SeekFrom::Start(end))?;
        Ok(())
    }

    /// A fit from the bytes of [`GlobalFit::to_bytes`]; an error names what does not match.
    pub fn from_bytes(bytes: &[u8]) -> Result<SavedFit, ModelError> {
        Self::from_reader(std::io::Cursor::new(bytes))
    }

    /// A fit from a reader of [`GlobalFit::to_bytes`]'s bytes (a file): read once for the
    /// hash, which must match before anything is decoded, then decoded as it is read (the
    /// file's bytes are never held).
    pub fn from_reader<R: std::io::Read + std::io::Seek>(r: R) -> Result<SavedFit, ModelError> {
        let (hash, body_len, mut counted) = checked(r)?;
        let config = bincode::config::standard().with_limit::<PAYLOAD_MAX>();
        let p: Payload = bincode::serde::decode_from_std_read(&mut counted, config)
            .map_err(|e| saved_error(&format!("cannot decode: {e}")))?;
        if counted.read != body_len {
            return Err(saved_error("trailing bytes after the model"));
        }
        revision_is_ours(p.revision)?;
        if p.head != p.fit.head() {
            return Err(saved_error("its head does not describe its fit"));
        }
        Ok(SavedFit {
            fit: p.fit,
            data: p.data,
            hash,
        })
    }

    /// Only the head of a saved fit ([`FitHead`]): the file checked whole as by
    /// [`GlobalFit::from_reader`], the fit not decoded.
    pub fn head_from_reader<R: std::io::Read + std::io::Seek>(
        r: R,
    ) -> Result<SavedHead, ModelError> {
        let (hash, _, mut counted) = checked(r)?;
        let config = bincode::config::standard().with_limit::<PAYLOAD_MAX>();
        let p: PayloadHead = bincode::serde::decode_from_std_read(&mut counted, config)
            .map_err(|e| saved_error(&format!("cannot decode: {e}")))?;
        revision_is_ours(p.revision)?;
        Ok(SavedHead {
            head: p.head,
            data: p.data,
            hash,
        })
    }
}

fn saved_error(m: &str) -> ModelError {
    ModelError::Saved(m.to_string())
}

fn revision_is_ours(revision: u32) -> Result<(), ModelError> {
    if revision != MODEL_REVISION {
        return Err(saved_error(&format!(
            "learned by model revision {revision}, this kerrain is revision {MODEL_REVISION}"
        )));
    }
    Ok(())
}

/// Checks a saved model's magic, format version and hash (reading it to the end), then
/// hands back the hash, the payload's length and a reader at the payload's start.
fn checked<R: std::io::Read + std::io::Seek>(
    mut r: R,
) -> Result<(u64, u64, Counted<std::io::BufReader<R>>), ModelError> {
    let io = |e: std::io::Error| saved_error(&format!("cannot read: {e}"));
    let mut header = [0u8; HEADER_BYTES];
    let mut got = 0;
    while got < HEADER_BYTES {
        match r.read(&mut header[got..]).map_err(io)? {
            0 => break,
            n => got += n,
        }
    }
    if got < MAGIC.len() || header[..MAGIC.len()] != MAGIC[..] {
        return Err(saved_error("not a kerrain model file"));
    }
    if got < MAGIC.len() + 4 {
        return Err(saved_error("truncated"));
    }
    let version = &header[MAGIC.len()..MAGIC.len() + 4];
    if version != FORMAT_VERSION.to_le_bytes() {
        return Err(saved_error(&format!(
            "format version {version:?}, this kerrain reads {FORMAT_VERSION}"
        )));
    }
    if got < HEADER_BYTES {
        return Err(saved_error("truncated"));
    }
    let mut hash = Fingerprint::new();
    let mut block = vec![0u8; 1 << 20];
    let mut body_len = 0u64;
    loop {
        let n = r.read(&mut block).map_err(io)?;
        if n == 0 {
            break;
        }
        hash.update(&block[..n]);
        body_len += n as u64;
    }
    hash.end_part();
    let hash = hash.value();
    if header[HEADER_BYTES - 8..] != hash.to_le_bytes() {
        return Err(saved_error(
            "its checksum does not match (truncated or damaged)",
        ));
    }
    r.seek(std::io::SeekFrom::Start(HEADER_BYTES as u64))
        .map_err(io)?;
    let counted = Counted {
        inner: std::io::BufReader::new(r),
        read: 0,
    };
    Ok((hash, body_len, counted))
}

/// A reader that counts the bytes it hands out.
struct Counted<R> {
    inner: R,
    read: u64,
}

impl<R: std::io::Read> std::io::Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{predict, Par, Silent, TrainingSet};

    fn points() -> Vec<[f64; 3]> {
        (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 * 0.5, (i / 20) as f64 * 0.5);
                [
                    x,
                    y,
                    (0.3 * x).sin() + 0.1 * y + if x > 5.0 { 0.5 } else { 0.0 },
                ]
            })
            .collect()
    }

    #[test]
    fn a_saved_fit_predicts_the_same_bytes_and_refuses_another_method_or_config() {
        let pts = points();
        let whole = TrainingSet::new(&pts).unwrap();
        let cfg = ModelConfig::default();
        let fit = GlobalFit::learn(&whole, Method::TwoScale, &cfg, &Silent, Par::Seq).unwrap();
        let bytes = fit.to_bytes(42);
        let saved = GlobalFit::from_bytes(&bytes).unwrap();
        assert_eq!(saved.data, 42);
        assert_eq!(saved.fit.to_bytes(42), bytes, "the round trip is exact");
        let head = GlobalFit::head_from_reader(std::io::Cursor::new(&bytes)).unwrap();
        assert_eq!((head.data, head.hash), (42, saved.hash));
        assert_eq!(head.head, fit.head());
        assert!(head.head.noise_var.is_some_and(|v| v > 0.0));
        let part = &pts[..200];
        let queries: Vec<[f64; 2]> = (0..50).map(|i| [0.1 * i as f64, 2.2]).collect();
        let run = |g: &GlobalFit| {
            let train = g.part(part).unwrap();
            let out = predict(&train, Some(g), &queries, Method::TwoScale, &cfg).unwrap();
            (out.mean, out.var.unwrap())
        };
        assert_eq!(run(&fit), run(&saved.fit));
        let train = saved.fit.part(part).unwrap();
        let other = predict(&train, Some(&saved.fit), &queries, Method::Standard, &cfg);
        assert!(matches!(other, Err(ModelError::ForeignFit(_))));
        let mut cfg2 = cfg.clone();
        cfg2.two_scale.block += 1.0;
        let other = predict(&train, Some(&saved.fit), &queries, Method::TwoScale, &cfg2);
        assert!(matches!(other, Err(ModelError::ForeignFit(_))));
        // Damaged files are errors.
        let mut bad = bytes.clone();
        let last = bad.len() - 1;
        bad[last] ^= 1;
        assert!(matches!(
            GlobalFit::from_bytes(&bad),
            Err(ModelError::Saved(_))
        ));
        assert!(GlobalFit::from_bytes(&bytes[..bytes.len() / 2]).is_err());
        let message = |b: &[u8]| match GlobalFit::from_bytes(b) {
            Err(ModelError::Saved(m)) => m,
            other => panic!("{:?}", other.map(|s| s.hash)),
        };
        assert_eq!(message(&bytes[..10]), "truncated");
        assert_eq!(message(b"KRNMOD"), "not a kerrain model file");
        // A byte appended under a hash that covers it: decoded, then refused.
        let mut longer = bytes.clone();
        longer.push(0);
        let hash = fingerprint(&[&longer[HEADER_BYTES..]]);
        longer[HEADER_BYTES - 8..HEADER_BYTES].copy_from_slice(&hash.to_le_bytes());
        assert_eq!(message(&longer), "trailing bytes after the model");
    }
}
