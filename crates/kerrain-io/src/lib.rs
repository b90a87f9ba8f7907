//! Readers and writers.
//!
//! * [`points`]: one chunked reader interface over every point format, chosen by the
//!   file's extension: [`xyz`] (text: XYZ, CSV; also query lists `x y`), [`las`] (LAS and
//!   LAZ) and [`mcap`] (ROS 2 PointCloud2 messages, with their TF frames).
//! * [`geotiff`]: the tiled Float32 GeoTIFF writer for the elevation and variance rasters.
//! * [`write_atomic`]: every output is written to a temporary name beside the target and
//!   renamed into place, so an interrupted run never leaves a file that looks complete.

pub mod copc;
pub mod geotiff;
pub mod las;
pub mod limits;
pub mod mcap;
pub mod points;
pub mod xyz;

use std::fmt;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// A read or write failure, naming the file and, where it applies, the line.
#[derive(Debug, thiserror::Error)]
pub struct IoError {
    pub path: PathBuf,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for IoError {
    /// One line: control characters of the message (bytes of a corrupt file quoted in it)
    /// are escaped.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: ", self.path.display(), l)?,
            None => write!(f, "{}: ", self.path.display())?,
        }
        for c in self.message.chars() {
            if c.is_control() {
                write!(f, "{}", c.escape_debug())?;
            } else {
                write!(f, "{c}")?;
            }
        }
        Ok(())
    }
}

impl IoError {
    pub fn new(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }

    fn os(path: &Path, e: std::io::Error) -> Self {
        Self::new(path, None, e.to_string())
    }
}

/// Writes `path` through `fill` via a temporary file in the same directory, then renames.
/// On any error the temporary file is removed and `path` is untouched.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<(), IoError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| IoError::new(path, None, "not a file name"))?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::os(path, e)
    })
}
