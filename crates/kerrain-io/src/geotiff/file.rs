//! The file itself: the IFDs of the raster and its overviews, the structural metadata
//! GDAL's COG driver declares, and the tiles after them, at offsets planned before a byte is
//! written (classic TIFF or BigTIFF).

use std::io::{Seek, Write};

use tiff::decoder::ifd::Entry;
use tiff::encoder::{TiffEncoder, TiffKind};
use tiff::tags::{Tag, Type};
use tiff::Directory;

use super::{BandInfo, Epsg, TILE};
use kerrain_geom::RasterGrid;

/// GDAL's band metadata tag (XML: description and unit per band), not named by the `tiff`
/// crate.
const GDAL_METADATA: Tag = Tag::Unknown(42112);

/// Largest file written as classic TIFF, whose offsets are 32-bit; larger ones are BigTIFF.
const CLASSIC_MAX: u64 = u32::MAX as u64;

/// What every IFD describes, whatever the level.
pub(super) struct Head {
    pub(super) grid: RasterGrid,
    pub(super) crs: Epsg,
    pub(super) nodata: f32,
    pub(super) band_info: Option<BandInfo>,
}

/// A level's size and its compressed tiles' lengths (row-major).
pub(super) struct LevelSize {
    pub(super) cols: usize,
    pub(super) rows: usize,
    pub(super) tiles: Vec<u64>,
}

/// One TIFF field: its tag, type, count and value bytes (native byte order, as the
/// `tiff` crate writes the header).
struct Field {
    tag: Tag,
    ty: Type,
    count: u64,
    bytes: Vec<u8>,
}

impl Field {
    fn shorts(tag: Tag, v: &[u16]) -> Self {
        let bytes = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
        Self {
            tag,
            ty: Type::SHORT,
            count: v.len() as u64,
            bytes,
        }
    }
    fn long(tag: Tag, v: u32) -> Self {
        Self {
            tag,
            ty: Type::LONG,
            count: 1,
            bytes: v.to_ne_bytes().to_vec(),
        }
    }
    fn doubles(tag: Tag, v: &[f64]) -> Self {
        let bytes = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
        Self {
            tag,
            ty: Type::DOUBLE,
            count: v.len() as u64,
            bytes,
        }
    }
    fn ascii(tag: Tag, s: &str) -> Self {
        let mut bytes = s.as_bytes().to_vec();
        bytes.push(0);
        Self {
            tag,
            ty: Type::ASCII,
            count: bytes.len() as u64,
            bytes,
        }
    }
    /// Offsets or byte counts: LONG in classic TIFF, LONG8 in BigTIFF.
    fn offsets(tag: Tag, v: &[u64], big: bool) -> Self {
        let (ty, bytes) = if big {
            (
                Type::LONG8,
                v.iter().flat_map(|x| x.to_ne_bytes()).collect(),
            )
        } else {
            let narrow = v.iter().flat_map(|&x| (x as u32).to_ne_bytes());
            (Type::LONG, narrow.collect())
        };
        Self {
            tag,
            ty,
            count: v.len() as u64,
            bytes,
        }
    }
}

/// The fields of level `k`'s IFD, with its tiles at `offsets`.
fn fields(head: &Head, k: usize, level: &LevelSize, offsets: &[u64], big: bool) -> Vec<Field> {
    let mut f = vec![
        Field::long(Tag::ImageWidth, level.cols as u32),
        Field::long(Tag::ImageLength, level.rows as u32),
        Field::shorts(Tag::BitsPerSample, &[32]),
        Field::shorts(Tag::Compression, &[8]), // DEFLATE (zlib)
        Field::shorts(Tag::PhotometricInterpretation, &[1]), // BlackIsZero
        Field::shorts(Tag::SamplesPerPixel, &[1]),
        Field::shorts(Tag::PlanarConfiguration, &[1]),
        Field::shorts(Tag::Predictor, &[3]), // floating point
        Field::long(Tag::TileWidth, TILE as u32),
        Field::long(Tag::TileLength, TILE as u32),
        Field::offsets(Tag::TileOffsets, offsets, big),
        Field::offsets(Tag::TileByteCounts, &level.tiles, big),
        Field::shorts(Tag::SampleFormat, &[3]), // IEEE float
    ];
    let nodata = if head.nodata.is_nan() {
        "nan".to_string()
    } else {
        format!("{}", head.nodata)
    };
    f.push(Field::ascii(Tag::GdalNodata, &nodata));
    if k > 0 {
        f.push(Field::long(Tag::NewSubfileType, 1)); // a reduced-resolution image
        return f;
    }
    let (g, crs) = (&head.grid, head.crs);
    f.push(Field::doubles(
        Tag::ModelPixelScaleTag,
        &[g.resolution, g.resolution, 0.0],
    ));
    f.push(Field::doubles(
        Tag::ModelTiepointTag,
        &[0.0, 0.0, 0.0, g.left, g.top, 0.0],
    ));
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
    f.push(Field::shorts(Tag::GeoKeyDirectoryTag, &keys));
    if let Some(b) = &head.band_info {
        f.push(Field::ascii(GDAL_METADATA, &gdal_metadata(b)));
    }
    f
}

/// GDAL's band metadata XML: the band's description and unit.
fn gdal_metadata(b: &BandInfo) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
    };
    format!(
        "<GDALMetadata>\n  <Item name=\"DESCRIPTION\" sample=\"0\" role=\"description\">{}</Item>\n  <Item name=\"UNITTYPE\" sample=\"0\" role=\"unittype\">{}</Item>\n</GDALMetadata>\n",
        esc(&b.description),
        esc(&b.unit)
    )
}

/// GDAL's structural metadata, between the header and the first IFD: what a reader may
/// rely on (IFDs first, tiles row-major, each framed by its size and its last 4 bytes).
fn structural_metadata() -> Vec<u8> {
    let mut body = "LAYOUT=IFDS_BEFORE_DATA\nBLOCK_ORDER=ROW_MAJOR\nBLOCK_LEADER=SIZE_AS_UINT4\nBLOCK_TRAILER=LAST_4_BYTES_REPEATED\nKNOWN_INCOMPATIBLE_EDITION=NO\n".to_string();
    let first = |n: usize| format!("GDAL_STRUCTURAL_METADATA_SIZE={n:06} bytes\n");
    // The first IFD must start on an even offset.
    if (first(body.len()).len() + body.len()) % 2 == 1 {
        body.push(' ');
    }
    (first(body.len()) + &body).into_bytes()
}

/// Bytes of the size before each tile and of the last 4 bytes repeated after it.
const FRAME: u64 = 4;

/// Where everything goes: the structural metadata, each level's IFD (raster first), the
/// IFDs' out-of-line values, then the tiles, smallest overview first.
pub(super) struct FilePlan {
    big: bool,
    ghost: Vec<u8>,
    /// Per level: its IFD's fields (tile offsets filled in) and the IFD's offset.
    ifds: Vec<(Vec<Field>, u64)>,
    /// Where the IFDs' out-of-line values start.
    values_at: u64,
    /// Per level, its tiles' offsets.
    tile_at: Vec<Vec<u64>>,
    end: u64,
}

impl FilePlan {
    /// The plan as classic TIFF, or as BigTIFF when asked (`big`) or when a classic file
    /// would pass 4 GiB.
    pub(super) fn choose(head: &Head, sizes: &[LevelSize], big: bool) -> Self {
        let plan = Self::new(head, sizes, big);
        if !big && plan.end > CLASSIC_MAX {
            return Self::new(head, sizes, true);
        }
        plan
    }

    fn new(head: &Head, levels: &[LevelSize], big: bool) -> Self {
        let (header, entry, count_field, next_field) =
            if big { (16, 20, 8, 8) } else { (8, 12, 2, 4) };
        let inline = if big { 8 } else { 4 };
        let ghost = structural_metadata();
        let measure = |tile_at: &[Vec<u64>]| -> Vec<Vec<Field>> {
            let f = |(k, l): (usize, &LevelSize)| fields(head, k, l, &tile_at[k], big);
            levels.iter().enumerate().map(f).collect()
        };
        let zeros: Vec<Vec<u64>> = levels.iter().map(|l| vec![0; l.tiles.len()]).collect();
        let shapes = measure(&zeros);
        // The first IFD right after the structural metadata, the others on a 4-byte
        // boundary (as the directory encoder pads before what a directory writes).
        let mut at = header + ghost.len() as u64;
        let mut ifd_at = Vec::new();
        for f in &shapes {
            if !ifd_at.is_empty() {
                at = at.next_multiple_of(4);
            }
            ifd_at.push(at);
            at += count_field + entry * f.len() as u64 + next_field;
        }
        let values_at = at.next_multiple_of(8);
        let out_of_line = |f: &Field| {
            if f.bytes.len() > inline {
                (f.bytes.len() as u64).next_multiple_of(2)
            } else {
                0
            }
        };
        at = values_at + shapes.iter().flatten().map(out_of_line).sum::<u64>();
        let mut tile_at = zeros;
        for (k, l) in levels.iter().enumerate().rev() {
            for (t, &len) in l.tiles.iter().enumerate() {
                tile_at[k][t] = at + FRAME;
                at += len + 2 * FRAME;
            }
        }
        let ifds = measure(&tile_at).into_iter().zip(ifd_at).collect();
        Self {
            big,
            ghost,
            ifds,
            values_at,
            tile_at,
            end: at,
        }
    }
}

/// Writes the planned file; `tile(k, t)` gives level `k`'s `t`-th compressed tile.
pub(super) fn write_file<W: Write + Seek>(
    w: &mut W,
    plan: &FilePlan,
    tile: impl FnMut(usize, usize) -> std::io::Result<Vec<u8>>,
) -> std::io::Result<()> {
    if plan.big {
        let enc = TiffEncoder::new_big(&mut *w).map_err(std::io::Error::other)?;
        write_ifds(enc, plan)?;
    } else {
        let enc = TiffEncoder::new(&mut *w).map_err(std::io::Error::other)?;
        write_ifds(enc, plan)?;
    }
    write_values_and_tiles(w, plan, tile)
}

/// The header (by the encoder), the structural metadata and the IFDs, whose out-of-line
/// values point past the last IFD.
fn write_ifds<W: Write + Seek, K: TiffKind>(
    mut enc: TiffEncoder<W, K>,
    plan: &FilePlan,
) -> std::io::Result<()> {
    let err = std::io::Error::other;
    let inline = if plan.big { 8 } else { 4 };
    let mut value_at = plan.values_at;
    for (k, (fields, at)) in plan.ifds.iter().enumerate() {
        let mut dir = enc.image_directory().map_err(err)?;
        if k == 0 {
            dir.write_data(&plan.ghost[..]).map_err(err)?;
        }
        let mut entries = Directory::empty();
        for f in fields {
            let mut value = [0u8; 8];
            if f.bytes.len() > inline {
                value = value_at.to_ne_bytes();
                if !plan.big {
                    value[..4].copy_from_slice(&(value_at as u32).to_ne_bytes());
                }
                value_at += (f.bytes.len() as u64).next_multiple_of(2);
            } else {
                value[..f.bytes.len()].copy_from_slice(&f.bytes);
            }
            let entry = if plan.big {
                Entry::new_u64(f.ty, f.count, value)
            } else {
                let four = value[..4].try_into().expect("4 bytes");
                Entry::new(f.ty, f.count as u32, four)
            };
            entries.extend([(f.tag, entry)]);
        }
        dir.extend_from(&entries);
        let written = dir.finish_with_offsets().map_err(err)?;
        if written.pointer.0 != *at {
            return Err(std::io::Error::other(format!(
                "IFD {k} written at {}, planned at {at}",
                written.pointer.0
            )));
        }
    }
    Ok(())
}

/// The IFDs' out-of-line values, then the framed tiles, smallest overview first.
fn write_values_and_tiles<W: Write + Seek>(
    w: &mut W,
    plan: &FilePlan,
    mut tile: impl FnMut(usize, usize) -> std::io::Result<Vec<u8>>,
) -> std::io::Result<()> {
    let inline = if plan.big { 8 } else { 4 };
    let mut at = w.stream_position()?;
    let pad_to = |w: &mut W, at: &mut u64, to: u64| -> std::io::Result<()> {
        w.write_all(&vec![0u8; (to - *at) as usize])?;
        *at = to;
        Ok(())
    };
    pad_to(w, &mut at, plan.values_at)?;
    for f in plan.ifds.iter().flat_map(|(f, _)| f) {
        if f.bytes.len() > inline {
            w.write_all(&f.bytes)?;
            at += f.bytes.len() as u64;
            let even = at.next_multiple_of(2);
            pad_to(w, &mut at, even)?;
        }
    }
    for k in (0..plan.tile_at.len()).rev() {
        for (t, &offset) in plan.tile_at[k].iter().enumerate() {
            let blob = tile(k, t)?;
            if at + FRAME != offset {
                return Err(std::io::Error::other(format!(
                    "tile {t} of level {k} at {}, planned at {offset}",
                    at + FRAME
                )));
            }
            w.write_all(&(blob.len() as u32).to_le_bytes())?;
            w.write_all(&blob)?;
            w.write_all(&blob[blob.len().saturating_sub(4)..])?;
            at += blob.len() as u64 + 2 * FRAME;
        }
    }
    if at != plan.end {
        return Err(std::io::Error::other("file size differs from its plan"));
    }
    Ok(())
}
