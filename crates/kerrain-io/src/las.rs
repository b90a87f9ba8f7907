//! LAS 1.2-1.4 and LAZ through the `las` crate (point formats 0-10; scale and offset
//! applied by it). A file that holds fewer points than its header declares is an error,
//! not a short read.

use std::path::{Path, PathBuf};

use las::{PointData, PointDataBuilder, Reader};

use crate::points::{PointChunk, PointReader};
use crate::IoError;

pub struct LasReader {
    path: PathBuf,
    reader: Reader,
    buffer: PointData,
    declared: u64,
    read: u64,
    compressed: bool,
}

impl LasReader {
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let reader = Reader::from_path(path).map_err(|e| IoError::new(path, None, las_msg(&e)))?;
        let declared = reader.header().number_of_points();
        let compressed = reader.header().point_format().is_compressed;
        let buffer = PointDataBuilder::new().for_header(reader.header()).build();
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            buffer,
            declared,
            read: 0,
            compressed,
        })
    }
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
        let header = self.reader.header();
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
                    "truncated: the header declares {} points, reading failed after {got}",
                    self.declared
                ),
            )
        };
        let n = self
            .reader
            .fill_points(want, &mut self.buffer)
            .map_err(|e| match e {
                las::Error::Io(_) => truncated(&self.path, at),
                e => IoError::new(&self.path, None, format!("point {at}: {e}")),
            })?;
        if n == 0 {
            return Err(truncated(&self.path, at));
        }
        self.read += n;
        let pd = &self.buffer;
        let xyz: Vec<[f64; 3]> = pd
            .x()
            .zip(pd.y())
            .zip(pd.z())
            .map(|((x, y), z)| [x, y, z])
            .collect();
        if let Some(i) = xyz.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(IoError::new(
                &self.path,
                None,
                format!("point {}: non-finite coordinate", at + i as u64),
            ));
        }
        Ok(Some(PointChunk {
            xyz,
            class: Some(pd.classification().collect()),
        }))
    }
}
