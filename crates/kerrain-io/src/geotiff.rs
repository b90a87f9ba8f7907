//! Float32 GeoTIFF writer (the `tiff` crate): DEFLATE strips, ModelPixelScale and
//! ModelTiepoint for the grid (pixel-is-area), GeoKeys for an EPSG CRS, GDAL_NODATA.
//! GDAL reads these files (checked in CI by `tests/python/check_geotiff.py`).
//! Strips, not tiles: the `tiff` crate's high-level encoder writes strips only.

use std::io::Cursor;
use std::path::Path;

use kerrain_geom::RasterGrid;
use tiff::encoder::colortype::Gray32Float;
use tiff::encoder::{Compression, DeflateLevel, TiffEncoder};
use tiff::tags::Tag;

use crate::{write_atomic, IoError};

/// An `EPSG:n` code, as GeoKeys can name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Epsg(pub u16);

impl Epsg {
    /// Parses `EPSG:n` (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        let (auth, code) = s.trim().split_once(':')?;
        if !auth.eq_ignore_ascii_case("epsg") {
            return None;
        }
        code.trim().parse().ok().map(Epsg)
    }

    /// EPSG's geographic 2D CRS codes lie in 4000-4999 (4326 WGS 84, 4269 NAD83, ...).
    fn is_geographic(self) -> bool {
        (4000..5000).contains(&self.0)
    }
}

/// Encodes `data` (row-major, `grid.rows x grid.cols`) as a GeoTIFF in memory.
pub fn encode(grid: &RasterGrid, data: &[f32], crs: Epsg, nodata: f32) -> Result<Vec<u8>, String> {
    assert_eq!(data.len(), grid.len(), "one value per cell");
    let mut bytes = Cursor::new(Vec::new());
    let mut enc = TiffEncoder::new(&mut bytes)
        .map_err(|e| e.to_string())?
        .with_compression(Compression::Deflate(DeflateLevel::Balanced));
    let mut image = enc
        .new_image::<Gray32Float>(grid.cols as u32, grid.rows as u32)
        .map_err(|e| e.to_string())?;
    let rows_per_strip = (65536 / (4 * grid.cols).max(1)).clamp(1, grid.rows.max(1)) as u32;
    image
        .rows_per_strip(rows_per_strip)
        .map_err(|e| e.to_string())?;
    let dir = image.encoder();
    let tag = |e: tiff::TiffError| e.to_string();
    dir.write_tag(
        Tag::Unknown(33550),
        &[grid.resolution, grid.resolution, 0.0][..],
    )
    .map_err(tag)?;
    dir.write_tag(
        Tag::Unknown(33922),
        &[0.0, 0.0, 0.0, grid.left, grid.top, 0.0][..],
    )
    .map_err(tag)?;
    // GeoKeyDirectory: version 1.1.0, then (key, location 0 = inline, count 1, value).
    let (model, crs_key) = if crs.is_geographic() {
        (2u16, 2048u16)
    } else {
        (1, 3072)
    };
    let keys: [u16; 16] = [
        1, 1, 0, 3, //
        1024, 0, 1, model, // GTModelTypeGeoKey
        1025, 0, 1, 1, // GTRasterTypeGeoKey = RasterPixelIsArea
        crs_key, 0, 1, crs.0, // ProjectedCSTypeGeoKey or GeographicTypeGeoKey
    ];
    dir.write_tag(Tag::Unknown(34735), &keys[..]).map_err(tag)?;
    let nodata_text = if nodata.is_nan() {
        "nan".to_string()
    } else {
        format!("{nodata}")
    };
    dir.write_tag(Tag::Unknown(42113), nodata_text.as_str())
        .map_err(tag)?;
    image.write_data(data).map_err(|e| e.to_string())?;
    Ok(bytes.into_inner())
}

/// [`encode`], written atomically to `path`.
pub fn write(
    path: &Path,
    grid: &RasterGrid,
    data: &[f32],
    crs: Epsg,
    nodata: f32,
) -> Result<(), IoError> {
    let bytes = encode(grid, data, crs, nodata).map_err(|m| IoError::new(path, None, m))?;
    write_atomic(path, |w| w.write_all(&bytes))
}
