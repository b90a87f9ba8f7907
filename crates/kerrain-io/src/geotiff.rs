//! Float32 GeoTIFF writer: 256 x 256 DEFLATE tiles, ModelPixelScale and ModelTiepoint for
//! the grid (pixel-is-area), GeoKeys for an EPSG CRS, GDAL_NODATA. GDAL reads these files
//! (checked in CI by `tests/python/check_geotiff.py`) and so does the `tiff` crate's
//! decoder (tests/run.rs).

use std::io::{Cursor, Write};
use std::path::Path;

use flate2::write::ZlibEncoder;
use kerrain_geom::RasterGrid;
use tiff::encoder::TiffEncoder;
use tiff::tags::Tag;

use crate::{write_atomic, IoError};

/// An `EPSG:n` code, as GeoKeys can name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Epsg(pub u16);

impl Epsg {
    /// Parses `EPSG:n` (case-insensitive), or WKT (1 or 2) whose CRS names its EPSG code:
    /// the `AUTHORITY["EPSG","n"]` or `ID["EPSG",n]` directly inside the outermost node
    /// (inner ones name the datum, units or base CRS). GeoKeys can only carry a code.
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        if s.contains('[') {
            return Self::from_wkt(s);
        }
        let (auth, code) = s.split_once(':')?;
        if !auth.eq_ignore_ascii_case("epsg") {
            return None;
        }
        code.trim().parse().ok().map(Epsg)
    }

    fn from_wkt(wkt: &str) -> Option<Self> {
        let mut depth = 0usize;
        let mut found = None;
        let bytes = wkt.as_bytes();
        for (i, &b) in bytes.iter().enumerate() {
            match b {
                b'[' | b'(' => {
                    depth += 1;
                    if depth == 2 {
                        let name_start = wkt[..i]
                            .rfind(|c: char| !c.is_ascii_alphabetic())
                            .map_or(0, |k| k + 1);
                        let name = &wkt[name_start..i];
                        if name.eq_ignore_ascii_case("AUTHORITY") || name.eq_ignore_ascii_case("ID")
                        {
                            let end = wkt[i..].find([']', ')'])? + i;
                            let mut parts = wkt[i + 1..end]
                                .split(',')
                                .map(|p| p.trim().trim_matches('"'));
                            if parts.next()?.eq_ignore_ascii_case("EPSG") {
                                found = parts.next()?.parse().ok().map(Epsg);
                            }
                        }
                    }
                }
                b']' | b')' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        found
    }

    /// EPSG's geographic 2D CRS codes lie in 4000-4999 (4326 WGS 84, 4269 NAD83, ...).
    fn is_geographic(self) -> bool {
        (4000..5000).contains(&self.0)
    }
}

/// Side of the square tiles (pixels), a multiple of 16 as TIFF requires.
pub const TILE: usize = 256;

/// Encodes `data` (row-major, `grid.rows x grid.cols`) as a tiled GeoTIFF in memory:
/// `TILE x TILE` tiles in row-major order, each DEFLATE-compressed (cells past the raster
/// edge hold `nodata`). The `tiff` crate's directory encoder writes the tags; the tiles
/// are written by hand because its image encoder writes strips only.
pub fn encode(grid: &RasterGrid, data: &[f32], crs: Epsg, nodata: f32) -> Result<Vec<u8>, String> {
    assert_eq!(data.len(), grid.len(), "one value per cell");
    let err = |e: tiff::TiffError| e.to_string();
    let (cols, rows) = (grid.cols, grid.rows);
    let mut bytes = Cursor::new(Vec::new());
    let mut enc = TiffEncoder::new(&mut bytes).map_err(err)?;
    let mut dir = enc.image_directory().map_err(err)?;
    let (mut offsets, mut counts) = (Vec::new(), Vec::new());
    let mut tile = vec![nodata; TILE * TILE];
    let mut raw = Vec::with_capacity(4 * TILE * TILE);
    for ty in 0..rows.div_ceil(TILE) {
        for tx in 0..cols.div_ceil(TILE) {
            tile.fill(nodata);
            let (c0, c1) = (tx * TILE, ((tx + 1) * TILE).min(cols));
            for (r, row) in (ty * TILE..((ty + 1) * TILE).min(rows)).enumerate() {
                tile[r * TILE..r * TILE + c1 - c0]
                    .copy_from_slice(&data[row * cols + c0..row * cols + c1]);
            }
            raw.clear();
            // The directory encoder writes the file in native byte order.
            raw.extend(tile.iter().flat_map(|v| v.to_ne_bytes()));
            let mut z = ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(&raw).map_err(|e| e.to_string())?;
            let packed = z.finish().map_err(|e| e.to_string())?;
            let offset = dir.write_data(&packed[..]).map_err(err)?;
            offsets.push(u32::try_from(offset).map_err(|_| "raster over 4 GB".to_string())?);
            counts.push(packed.len() as u32);
        }
    }
    dir.write_tag(Tag::ImageWidth, cols as u32).map_err(err)?;
    dir.write_tag(Tag::ImageLength, rows as u32).map_err(err)?;
    dir.write_tag(Tag::BitsPerSample, 32u16).map_err(err)?;
    dir.write_tag(Tag::Compression, 8u16).map_err(err)?; // DEFLATE (zlib)
    dir.write_tag(Tag::PhotometricInterpretation, 1u16)
        .map_err(err)?; // BlackIsZero
    dir.write_tag(Tag::SamplesPerPixel, 1u16).map_err(err)?;
    dir.write_tag(Tag::PlanarConfiguration, 1u16).map_err(err)?;
    dir.write_tag(Tag::TileWidth, TILE as u32).map_err(err)?;
    dir.write_tag(Tag::TileLength, TILE as u32).map_err(err)?;
    dir.write_tag(Tag::TileOffsets, &offsets[..]).map_err(err)?;
    dir.write_tag(Tag::TileByteCounts, &counts[..])
        .map_err(err)?;
    dir.write_tag(Tag::SampleFormat, 3u16).map_err(err)?; // IEEE float
    dir.write_tag(
        Tag::Unknown(33550),
        &[grid.resolution, grid.resolution, 0.0][..],
    )
    .map_err(err)?;
    dir.write_tag(
        Tag::Unknown(33922),
        &[0.0, 0.0, 0.0, grid.left, grid.top, 0.0][..],
    )
    .map_err(err)?;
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
    dir.write_tag(Tag::Unknown(34735), &keys[..]).map_err(err)?;
    let nodata_text = if nodata.is_nan() {
        "nan".to_string()
    } else {
        format!("{nodata}")
    };
    dir.write_tag(Tag::Unknown(42113), nodata_text.as_str())
        .map_err(err)?;
    dir.finish().map_err(err)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crs_from_codes_and_from_the_outermost_wkt_authority() {
        assert_eq!(Epsg::parse("epsg: 32632"), Some(Epsg(32632)));
        let wkt1 = r#"PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","32632"]]"#;
        assert_eq!(Epsg::parse(wkt1), Some(Epsg(32632)));
        let wkt2 = r#"PROJCRS["WGS 84 / UTM zone 12N",BASEGEOGCRS["WGS 84",ID["EPSG",4326]],CONVERSION["UTM zone 12N",ID["EPSG",16012]],ID["EPSG",32612]]"#;
        assert_eq!(Epsg::parse(wkt2), Some(Epsg(32612)));
        // A WKT without its own code cannot be written as GeoKeys.
        assert_eq!(Epsg::parse(r#"LOCAL_CS["site",UNIT["metre",1]]"#), None);
        assert_eq!(Epsg::parse("UTM32"), None);
    }

    #[test]
    fn tiles_cover_a_raster_of_any_size_and_decode_to_the_input() {
        let grid = RasterGrid {
            left: 500_000.0,
            top: 4_000_300.0,
            resolution: 0.5,
            cols: 300,
            rows: 270,
        };
        let data: Vec<f32> = (0..grid.len())
            .map(|i| {
                if i % 97 == 0 {
                    -9999.0
                } else {
                    (i as f32).sqrt()
                }
            })
            .collect();
        let bytes = encode(&grid, &data, Epsg(32632), -9999.0).unwrap();
        let mut dec = tiff::decoder::Decoder::new(Cursor::new(bytes)).unwrap();
        assert_eq!(dec.dimensions().unwrap(), (300, 270));
        assert_eq!(dec.tile_count().unwrap(), 4);
        match dec.read_image().unwrap() {
            tiff::decoder::DecodingResult::F32(v) => assert!(v == data),
            _ => panic!("not Float32"),
        }
    }
}
