//! Float32 GeoTIFF writer: 256 x 256 DEFLATE tiles, ModelPixelScale and ModelTiepoint for
//! the grid (pixel-is-area), GeoKeys for an EPSG CRS, GDAL_NODATA. GDAL reads these files
//! (checked in CI by `tests/python/check_geotiff.py`) and so does the `tiff` crate's
//! decoder (tests/run.rs).

use std::fs::File;
use std::io::{BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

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

/// Writes a tiled Float32 GeoTIFF row band by row band, so a raster never has to be held
/// whole: rows arrive in order ([`GeoTiffWriter::push_rows`]); each completed band of
/// `TILE` rows is cut into `TILE x TILE` tiles (cells past the raster edge hold `nodata`),
/// DEFLATE-compressed and spilled to a temporary file. [`GeoTiffWriter::finish`] writes
/// the file — the `tiff` crate's directory encoder writes the tags, the tiles are copied
/// in one by one (its image encoder writes strips only) — under a temporary name and
/// renames it into place. Dropped unfinished, it leaves nothing behind.
pub struct GeoTiffWriter {
    path: PathBuf,
    grid: RasterGrid,
    crs: Epsg,
    nodata: f32,
    spill_path: PathBuf,
    spill: BufWriter<File>,
    /// Length of each compressed tile in the spill file, in file order.
    tiles: Vec<u64>,
    /// Rows received but not yet compressed (fewer than `TILE`).
    band: Vec<f32>,
    rows_done: usize,
}

impl GeoTiffWriter {
    pub fn create(path: &Path, grid: &RasterGrid, crs: Epsg, nodata: f32) -> Result<Self, IoError> {
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let name = name.ok_or_else(|| IoError::new(path, None, "not a file name"))?;
        let spill_path = dir
            .unwrap_or(Path::new("."))
            .join(format!(".{name}.tiles-{}", std::process::id()));
        let spill = File::create(&spill_path).map_err(|e| IoError::os(&spill_path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            grid: *grid,
            crs,
            nodata,
            spill_path,
            spill: BufWriter::new(spill),
            tiles: Vec::new(),
            band: Vec::with_capacity(TILE * grid.cols),
            rows_done: 0,
        })
    }

    /// Appends whole rows (row-major, `grid.cols` values each) below those already given.
    pub fn push_rows(&mut self, rows: &[f32]) -> Result<(), IoError> {
        let cols = self.grid.cols;
        assert_eq!(rows.len() % cols, 0, "whole rows");
        let n = rows.len() / cols;
        if self.rows_done + n > self.grid.rows {
            return Err(IoError::new(
                &self.path,
                None,
                format!(
                    "{} rows given for a raster of {}",
                    self.rows_done + n,
                    self.grid.rows
                ),
            ));
        }
        for row in rows.chunks(cols) {
            self.band.extend_from_slice(row);
            self.rows_done += 1;
            if self.band.len() == TILE * cols || self.rows_done == self.grid.rows {
                self.flush_band()?;
            }
        }
        Ok(())
    }

    fn flush_band(&mut self) -> Result<(), IoError> {
        let cols = self.grid.cols;
        let rows = self.band.len() / cols;
        let mut tile = vec![self.nodata; TILE * TILE];
        let mut raw = Vec::with_capacity(4 * TILE * TILE);
        for tx in 0..cols.div_ceil(TILE) {
            tile.fill(self.nodata);
            let (c0, c1) = (tx * TILE, ((tx + 1) * TILE).min(cols));
            for r in 0..rows {
                tile[r * TILE..r * TILE + c1 - c0]
                    .copy_from_slice(&self.band[r * cols + c0..r * cols + c1]);
            }
            raw.clear();
            // The directory encoder writes the file in native byte order.
            raw.extend(tile.iter().flat_map(|v| v.to_ne_bytes()));
            // Level 1 (fast): the default level 6 makes writing several times slower for
            // files only a few percent smaller (docs/results/performance.md).
            let mut z = ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            let packed = z.write_all(&raw).and_then(|_| z.finish());
            let packed = packed.map_err(|e| IoError::os(&self.spill_path, e))?;
            self.spill
                .write_all(&packed)
                .map_err(|e| IoError::os(&self.spill_path, e))?;
            self.tiles.push(packed.len() as u64);
        }
        self.band.clear();
        Ok(())
    }

    /// Writes the GeoTIFF (atomically) once every row has been given.
    pub fn finish(mut self) -> Result<(), IoError> {
        if self.rows_done != self.grid.rows {
            return Err(IoError::new(
                &self.path,
                None,
                format!("only {} of {} rows given", self.rows_done, self.grid.rows),
            ));
        }
        let spill_err = |e| IoError::os(&self.spill_path, e);
        self.spill.flush().map_err(spill_err)?;
        let mut spill = File::open(&self.spill_path).map_err(spill_err)?;
        let (grid, crs, nodata, tiles) = (self.grid, self.crs, self.nodata, &self.tiles);
        let path = self.path.clone();
        write_atomic(&path, |w| {
            let blobs = tiles.iter().map(|&len| {
                let mut blob = vec![0u8; len as usize];
                spill.read_exact(&mut blob).map(|_| blob)
            });
            assemble(w, &grid, crs, nodata, blobs).map_err(std::io::Error::other)
        })
    }
}

impl Drop for GeoTiffWriter {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.spill_path);
    }
}

/// Writes the TIFF: header, the compressed tiles `blobs` (row-major), then the tags.
fn assemble<W: Write + Seek>(
    w: W,
    grid: &RasterGrid,
    crs: Epsg,
    nodata: f32,
    blobs: impl Iterator<Item = std::io::Result<Vec<u8>>>,
) -> Result<(), String> {
    let err = |e: tiff::TiffError| e.to_string();
    let mut enc = TiffEncoder::new(w).map_err(err)?;
    let mut dir = enc.image_directory().map_err(err)?;
    let (mut offsets, mut counts) = (Vec::new(), Vec::new());
    for blob in blobs {
        let blob = blob.map_err(|e| e.to_string())?;
        let offset = dir.write_data(&blob[..]).map_err(err)?;
        offsets.push(u32::try_from(offset).map_err(|_| "raster over 4 GB".to_string())?);
        counts.push(blob.len() as u32);
    }
    dir.write_tag(Tag::ImageWidth, grid.cols as u32)
        .map_err(err)?;
    dir.write_tag(Tag::ImageLength, grid.rows as u32)
        .map_err(err)?;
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
    Ok(())
}

/// Writes `data` (row-major, `grid.rows x grid.cols`) to `path` (see [`GeoTiffWriter`]).
pub fn write(
    path: &Path,
    grid: &RasterGrid,
    data: &[f32],
    crs: Epsg,
    nodata: f32,
) -> Result<(), IoError> {
    assert_eq!(data.len(), grid.len(), "one value per cell");
    let mut w = GeoTiffWriter::create(path, grid, crs, nodata)?;
    w.push_rows(data)?;
    w.finish()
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
    fn rows_streamed_in_any_chunks_decode_to_the_input() {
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
        let dir = std::env::temp_dir().join(format!("kerrain-geotiff-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("streamed.tif");
        let mut w = GeoTiffWriter::create(&path, &grid, Epsg(32632), -9999.0).unwrap();
        // Bands that do not line up with the 256-row tiles.
        for rows in data.chunks(grid.cols * 7) {
            w.push_rows(rows).unwrap();
        }
        w.finish().unwrap();
        let mut dec = tiff::decoder::Decoder::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(dec.dimensions().unwrap(), (300, 270));
        assert_eq!(dec.tile_count().unwrap(), 4);
        match dec.read_image().unwrap() {
            tiff::decoder::DecodingResult::F32(v) => assert!(v == data),
            _ => panic!("not Float32"),
        }
        // Unfinished: an error, no file, no spill left behind.
        let short = dir.join("short.tif");
        let mut w = GeoTiffWriter::create(&short, &grid, Epsg(32632), -9999.0).unwrap();
        w.push_rows(&data[..grid.cols * 10]).unwrap();
        assert!(w.finish().is_err());
        assert!(!short.exists());
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "only streamed.tif remains");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
