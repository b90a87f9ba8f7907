//! Float32 GeoTIFF writer: 256 x 256 DEFLATE tiles with the floating-point predictor,
//! ModelPixelScale and ModelTiepoint for the grid (pixel-is-area), GeoKeys for an EPSG CRS,
//! GDAL_NODATA, the band's description and unit in GDAL_METADATA; Cloud-Optimized by
//! default ([`Layout`]), BigTIFF past 4 GiB. GDAL reads these files and its COG validator
//! accepts them (checked in CI by `tests/python/check_geotiff.py` and `check_cog.py`), and
//! so does the `tiff` crate's decoder (tests/run.rs and the tests below).

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use flate2::write::ZlibEncoder;
use kerrain_geom::RasterGrid;

use crate::{write_atomic, IoError};

mod file;

use file::{write_file, FilePlan, Head, LevelSize};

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

/// How the file is laid out (a job's `output.format`: `cog` or `gtiff`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// Cloud-Optimized GeoTIFF: the raster and its overviews (each half the size of the one
    /// before, rounding up, down to the first that fits in one tile; each cell the mean of
    /// the valid raster cells under it), every IFD at the start of the file in that order,
    /// then the tiles of the smallest overview first and the raster's last, each tile
    /// framed by its size before and its last 4 bytes after, as GDAL's COG driver writes
    /// and declares in the structural metadata that precedes the first IFD.
    #[default]
    Cog,
    /// The raster only, no overviews (the same layout otherwise).
    #[serde(rename = "gtiff")]
    Plain,
}

/// What the band holds, written as GDAL band metadata (`gdalinfo` shows it as the band's
/// description and unit).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BandInfo {
    pub description: String,
    pub unit: String,
}

/// One level of the pyramid: level 0 is the raster, level k + 1 halves level k.
struct Level {
    cols: usize,
    rows: usize,
    /// Each compressed tile's (offset, length) in the spill file, row-major; `None` until
    /// the tile is written.
    tiles: Vec<Option<(u64, u64)>>,
}

impl Level {
    fn tile_cols(&self) -> usize {
        self.cols.div_ceil(TILE)
    }
}

fn levels(grid: &RasterGrid, layout: Layout) -> Vec<Level> {
    let mut dims = vec![(grid.cols, grid.rows)];
    while let Some(&(c, r)) = dims.last() {
        if layout == Layout::Plain || c.max(r) <= TILE {
            break;
        }
        dims.push((c.div_ceil(2), r.div_ceil(2)));
    }
    dims.into_iter()
        .map(|(cols, rows)| Level {
            cols,
            rows,
            tiles: vec![None; cols.div_ceil(TILE) * rows.div_ceil(TILE)],
        })
        .collect()
}

/// Per cell of a tile, the sum and count of the valid raster cells under it.
type Sums = Vec<(f64, u64)>;

/// Writes a tiled Float32 GeoTIFF without ever holding the raster whole: the raster's
/// `TILE x TILE` tiles arrive in any order ([`GeoTiffWriter::push_tile`]), or its rows in
/// order ([`GeoTiffWriter::push_rows`], one band of `TILE` rows held); each tile (cells
/// past the raster edge hold `nodata`) is DEFLATE-compressed with the floating-point
/// predictor and spilled to a temporary file. [`GeoTiffWriter::finish`] builds the
/// overviews from the spilled tiles, one tile of each level at a time (each overview cell
/// the mean of the valid raster cells under it), and writes the file ([`Layout`]) — the
/// `tiff` crate's directory encoder writes the header and the IFDs, whose values and tiles
/// follow them — under a temporary name and renames it into place. Dropped unfinished, it
/// leaves nothing behind.
pub struct GeoTiffWriter {
    path: PathBuf,
    grid: RasterGrid,
    crs: Epsg,
    nodata: f32,
    band_info: Option<BandInfo>,
    spill_path: PathBuf,
    spill: BufWriter<File>,
    spilled: u64,
    levels: Vec<Level>,
    /// Rows given to [`GeoTiffWriter::push_rows`] and not yet cut into tiles.
    band: Vec<f32>,
    rows_pushed: usize,
}

impl GeoTiffWriter {
    /// A writer of a [`Layout::Cog`] file without band metadata.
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
            band_info: None,
            spill_path,
            spill: BufWriter::new(spill),
            spilled: 0,
            levels: levels(grid, Layout::Cog),
            band: Vec::new(),
            rows_pushed: 0,
        })
    }

    /// The file's layout; set before the first rows or tiles.
    pub fn layout(mut self, layout: Layout) -> Self {
        assert!(
            self.rows_pushed == 0 && self.spilled == 0,
            "layout set before the first rows or tiles"
        );
        self.levels = levels(&self.grid, layout);
        self
    }

    /// The band's description and unit (e.g. `elevation`, `m`).
    pub fn describe(mut self, description: &str, unit: &str) -> Self {
        self.band_info = Some(BandInfo {
            description: description.to_string(),
            unit: unit.to_string(),
        });
        self
    }

    /// Appends whole rows (row-major, `grid.cols` values each) below those already given;
    /// each band of `TILE` rows goes out as tiles once complete.
    pub fn push_rows(&mut self, rows: &[f32]) -> Result<(), IoError> {
        let cols = self.grid.cols;
        assert_eq!(rows.len() % cols, 0, "whole rows");
        let n = rows.len() / cols;
        if self.rows_pushed + n > self.grid.rows {
            return Err(IoError::new(
                &self.path,
                None,
                format!(
                    "{} rows given for a raster of {}",
                    self.rows_pushed + n,
                    self.grid.rows
                ),
            ));
        }
        for row in rows.chunks(cols) {
            if self.band.is_empty() {
                // Reserved at its size: a band grown by doubling would hold up to twice it.
                self.band
                    .reserve_exact(TILE.min(self.grid.rows - self.rows_pushed) * cols);
            }
            self.band.extend_from_slice(row);
            self.rows_pushed += 1;
            if self.band.len() == TILE * cols || self.rows_pushed == self.grid.rows {
                let band = std::mem::take(&mut self.band);
                let tile_row = (self.rows_pushed - 1) / TILE;
                let band_rows = band.len() / cols;
                let mut cells = Vec::with_capacity(TILE * TILE);
                for tc in 0..cols.div_ceil(TILE) {
                    let (c0, c1) = (tc * TILE, ((tc + 1) * TILE).min(cols));
                    cells.clear();
                    for r in 0..band_rows {
                        cells.extend_from_slice(&band[r * cols + c0..r * cols + c1]);
                    }
                    self.push_tile(tile_row, tc, &cells)?;
                }
            }
        }
        Ok(())
    }

    /// The raster's tile `(tile_row, tile_col)`: its cells inside the raster, row-major
    /// (`TILE` columns wide but at the raster's last column, `TILE` rows tall but at its
    /// last row). Each tile once, in any order.
    pub fn push_tile(
        &mut self,
        tile_row: usize,
        tile_col: usize,
        cells: &[f32],
    ) -> Result<(), IoError> {
        let level = &self.levels[0];
        let (rows, cols) = tile_size(level, tile_row, tile_col);
        let at = tile_row * level.tile_cols() + tile_col;
        if rows == 0 || cols == 0 || cells.len() != rows * cols || level.tiles[at].is_some() {
            return Err(IoError::new(
                &self.path,
                None,
                format!(
                    "tile ({tile_row}, {tile_col}) of {} values given: not a tile of a {} x {} raster, or given twice",
                    cells.len(),
                    self.grid.rows,
                    self.grid.cols
                ),
            ));
        }
        let mut tile = vec![self.nodata; TILE * TILE];
        for (r, row) in cells.chunks(cols).enumerate() {
            tile[r * TILE..r * TILE + cols].copy_from_slice(row);
        }
        self.spill_tile(0, at, &tile)
    }

    fn spill_tile(&mut self, k: usize, at: usize, tile: &[f32]) -> Result<(), IoError> {
        let packed = compress(tile).map_err(|e| IoError::os(&self.spill_path, e))?;
        self.spill
            .write_all(&packed)
            .map_err(|e| IoError::os(&self.spill_path, e))?;
        self.levels[k].tiles[at] = Some((self.spilled, packed.len() as u64));
        self.spilled += packed.len() as u64;
        Ok(())
    }

    /// Tile `(tr, tc)` of level `k` as the sums and counts of the valid raster cells under
    /// each of its cells, every overview tile below it written on the way. A cell's sum
    /// adds its four cells of the level below row by row, west to east, from (0, 0).
    fn sums(&mut self, spill: &mut File, k: usize, tr: usize, tc: usize) -> Result<Sums, IoError> {
        let spill_err = |e| IoError::os(&self.spill_path, e);
        let nodata = self.nodata;
        if k == 0 {
            let at = tr * self.levels[0].tile_cols() + tc;
            let (offset, len) = self.levels[0].tiles[at].expect("every raster tile is given");
            let mut blob = vec![0u8; len as usize];
            spill.seek(SeekFrom::Start(offset)).map_err(spill_err)?;
            spill.read_exact(&mut blob).map_err(spill_err)?;
            let values = decompress(&blob).map_err(spill_err)?;
            return Ok(values
                .into_iter()
                .map(|v| {
                    if !v.is_nan() && v != nodata {
                        (f64::from(v), 1)
                    } else {
                        (0.0, 0)
                    }
                })
                .collect());
        }
        let mut sums = vec![(0.0, 0); TILE * TILE];
        let below = &self.levels[k - 1];
        let (below_rows, below_cols) = (below.rows, below.cols);
        let (below_tr, below_tc) = (below.rows.div_ceil(TILE), below.tile_cols());
        for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let (ctr, ctc) = (2 * tr + a, 2 * tc + b);
            if ctr >= below_tr || ctc >= below_tc {
                continue;
            }
            let child = self.sums(spill, k - 1, ctr, ctc)?;
            // The child's cells inside its level (those past the edge are not added).
            let rows = (below_rows - ctr * TILE).min(TILE);
            let cols = (below_cols - ctc * TILE).min(TILE);
            for r in 0..rows.div_ceil(2) {
                for c in 0..cols.div_ceil(2) {
                    let acc = &mut sums[(a * TILE / 2 + r) * TILE + b * TILE / 2 + c];
                    for rr in 2 * r..(2 * r + 2).min(rows) {
                        for cc in 2 * c..(2 * c + 2).min(cols) {
                            let (s, n) = child[rr * TILE + cc];
                            acc.0 += s;
                            acc.1 += n;
                        }
                    }
                }
            }
        }
        let tile: Vec<f32> = sums
            .iter()
            .map(|&(s, n)| {
                if n == 0 {
                    nodata
                } else {
                    (s / n as f64) as f32
                }
            })
            .collect();
        let at = tr * self.levels[k].tile_cols() + tc;
        self.spill_tile(k, at, &tile)?;
        Ok(sums)
    }

    /// Writes the GeoTIFF (atomically) once every row has been given: classic TIFF, or
    /// BigTIFF when the file would pass 4 GiB.
    pub fn finish(self) -> Result<(), IoError> {
        self.write_out(false)
    }

    fn write_out(mut self, force_big: bool) -> Result<(), IoError> {
        let given = self.levels[0].tiles.iter().filter(|t| t.is_some()).count();
        let all = self.levels[0].tiles.len();
        if given != all {
            return Err(IoError::new(
                &self.path,
                None,
                format!(
                    "only {given} of {all} tiles given ({} of {} rows)",
                    self.rows_pushed, self.grid.rows
                ),
            ));
        }
        let spill_path = self.spill_path.clone();
        let spill_err = |e| IoError::os(&spill_path, e);
        self.spill.flush().map_err(spill_err)?;
        let mut spill = File::open(&self.spill_path).map_err(spill_err)?;
        // The overviews from the raster's tiles, down from the smallest (one tile).
        let top = self.levels.len() - 1;
        if top > 0 {
            self.sums(&mut spill, top, 0, 0)?;
            self.spill.flush().map_err(spill_err)?;
        }
        let head = Head {
            grid: self.grid,
            crs: self.crs,
            nodata: self.nodata,
            band_info: self.band_info.clone(),
        };
        let sizes: Vec<LevelSize> = self
            .levels
            .iter()
            .map(|l| LevelSize {
                cols: l.cols,
                rows: l.rows,
                tiles: l
                    .tiles
                    .iter()
                    .map(|t| t.expect("every tile written").1)
                    .collect(),
            })
            .collect();
        let spans: Vec<Vec<(u64, u64)>> = self
            .levels
            .iter()
            .map(|l| {
                l.tiles
                    .iter()
                    .map(|t| t.expect("every tile written"))
                    .collect()
            })
            .collect();
        let plan = FilePlan::choose(&head, &sizes, force_big);
        write_atomic(&self.path, |w| {
            write_file(w, &plan, |k, t| {
                let (offset, len) = spans[k][t];
                let mut blob = vec![0u8; len as usize];
                spill.seek(SeekFrom::Start(offset))?;
                spill.read_exact(&mut blob)?;
                Ok(blob)
            })
        })
    }
}

impl Drop for GeoTiffWriter {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.spill_path);
    }
}

/// A tile as stored: each row through the floating-point predictor (TIFF predictor 3: the
/// row's values as big-endian bytes split into byte planes, most significant first, each
/// byte then replaced by its difference from the one before), then zlib.
fn compress(tile: &[f32]) -> std::io::Result<Vec<u8>> {
    let mut raw = vec![0u8; 4 * tile.len()];
    for (row, out) in tile.chunks(TILE).zip(raw.chunks_mut(4 * TILE)) {
        let n = row.len();
        for (i, v) in row.iter().enumerate() {
            for (j, b) in v.to_be_bytes().into_iter().enumerate() {
                out[j * n + i] = b;
            }
        }
        for i in (1..out.len()).rev() {
            out[i] = out[i].wrapping_sub(out[i - 1]);
        }
    }
    // Level 1 (fast): the default level 6 makes writing several times slower for files
    // only a few percent smaller (docs/results/performance.md).
    let mut z = ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(&raw)?;
    z.finish()
}

/// [`compress`] undone: a tile's values.
fn decompress(packed: &[u8]) -> std::io::Result<Vec<f32>> {
    let mut raw = Vec::with_capacity(4 * TILE * TILE);
    flate2::read::ZlibDecoder::new(packed).read_to_end(&mut raw)?;
    if raw.len() != 4 * TILE * TILE {
        return Err(std::io::Error::other("a spilled tile of the wrong size"));
    }
    let mut tile = Vec::with_capacity(TILE * TILE);
    for row in raw.chunks_mut(4 * TILE) {
        for i in 1..row.len() {
            row[i] = row[i].wrapping_add(row[i - 1]);
        }
        let n = row.len() / 4;
        tile.extend(
            (0..n)
                .map(|i| f32::from_be_bytes([row[i], row[n + i], row[2 * n + i], row[3 * n + i]])),
        );
    }
    Ok(tile)
}

/// Rows and columns of tile `(tr, tc)` of `level` inside it (0 past its edge).
fn tile_size(level: &Level, tr: usize, tc: usize) -> (usize, usize) {
    (
        level.rows.saturating_sub(tr * TILE).min(TILE),
        level.cols.saturating_sub(tc * TILE).min(TILE),
    )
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

    /// Every image of the file, as the `tiff` crate decodes it: (width, height, values).
    fn images(path: &Path) -> Vec<(u32, u32, Vec<f32>)> {
        let mut dec = tiff::decoder::Decoder::new(File::open(path).unwrap()).unwrap();
        let mut out = Vec::new();
        loop {
            let (w, h) = dec.dimensions().unwrap();
            match dec.read_image().unwrap() {
                tiff::decoder::DecodingResult::F32(v) => out.push((w, h, v)),
                _ => panic!("not Float32"),
            }
            if !dec.more_images() {
                return out;
            }
            dec.next_image().unwrap();
        }
    }

    #[test]
    fn overviews_average_the_valid_cells_down_to_one_tile_in_classic_and_bigtiff() {
        // 600 x 530: overviews 300 x 265, 150 x 133; odd edges and NoData (NaN too).
        let grid = RasterGrid {
            left: 0.0,
            top: 530.0,
            resolution: 1.0,
            cols: 600,
            rows: 530,
        };
        let nodata = -9999.0;
        let data: Vec<f32> = (0..grid.len())
            .map(|i| match i % 7 {
                0 => nodata,
                3 if i % 5 == 0 => f32::NAN,
                _ => ((i % 600) as f32 * 0.25 + (i / 600) as f32).sin() * 10.0,
            })
            .collect();
        let valid = |v: f32| !v.is_nan() && v != nodata;
        // The mean of the valid raster cells under each cell of an overview `f` times smaller.
        let mean_of = |f: usize, cols: usize, rows: usize| -> Vec<f32> {
            let mut out = Vec::new();
            for r in 0..rows {
                for c in 0..cols {
                    let (mut s, mut n) = (0.0f64, 0u64);
                    for rr in r * f..((r + 1) * f).min(grid.rows) {
                        for cc in c * f..((c + 1) * f).min(grid.cols) {
                            let v = data[rr * grid.cols + cc];
                            if valid(v) {
                                s += f64::from(v);
                                n += 1;
                            }
                        }
                    }
                    out.push(if n == 0 {
                        nodata
                    } else {
                        (s / n as f64) as f32
                    });
                }
            }
            out
        };
        let dir = std::env::temp_dir().join(format!("kerrain-overviews-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for big in [false, true] {
            let path = dir.join(format!("big-{big}.tif"));
            let mut w = GeoTiffWriter::create(&path, &grid, Epsg(32632), nodata).unwrap();
            for rows in data.chunks(grid.cols * 33) {
                w.push_rows(rows).unwrap();
            }
            w.write_out(big).unwrap();
            let magic = std::fs::read(&path).unwrap()[2];
            assert_eq!(magic, if big { 43 } else { 42 }, "BigTIFF or classic");
            let images = images(&path);
            let dims: Vec<(u32, u32)> = images.iter().map(|i| (i.0, i.1)).collect();
            assert_eq!(dims, [(600, 530), (300, 265), (150, 133)]);
            assert!(images[0]
                .2
                .iter()
                .zip(&data)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            for (k, (w, h, v)) in images.iter().enumerate().skip(1) {
                let want = mean_of(1 << k, *w as usize, *h as usize);
                // Mean of means with counts: the same sums, in another order.
                let close = v.iter().zip(&want).all(|(a, b)| (a - b).abs() <= 1e-5);
                assert!(close, "overview {k}");
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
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
        assert!(dec.more_images(), "an overview");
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
