//! One interface over every point format: a [`PointReader`] yields [`PointChunk`]s of at
//! most a requested size, so a caller's memory is bounded by the chunk, not the file.
//! [`open`] picks the reader by extension: `.las`/`.laz`, `.mcap` (every PointCloud2
//! topic, in the clouds' own frames), anything else as text (XYZ/CSV).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{las, mcap, xyz, IoError};

/// Points in file order: absolute `x, y, z` (scale and offset applied) and, where the
/// format has one, the ASPRS classification.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointChunk {
    pub xyz: Vec<[f64; 3]>,
    pub class: Option<Vec<u8>>,
}

impl PointChunk {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
}

/// A source of point chunks.
pub trait PointReader {
    /// `"xyz"`, `"las"`, `"laz"` or `"mcap"`.
    fn format(&self) -> &'static str;
    /// The next at most `max` points; `None` at the end.
    fn next_chunk(&mut self, max: usize) -> Result<Option<PointChunk>, IoError>;
    /// The point count the file declares, when it declares one.
    fn declared_points(&self) -> Option<u64> {
        None
    }
    /// `[xmin, ymin, zmin, xmax, ymax, zmax]` as the file's header declares them.
    fn declared_bounds(&self) -> Option<[f64; 6]> {
        None
    }
    /// Topics with their schema and message count (MCAP), after reading.
    fn topics(&self) -> Option<BTreeMap<String, (String, u64)>> {
        None
    }
    /// The file's coordinate reference system, as `EPSG:n` or WKT, when it names one.
    /// COPC: the octree's levels (depth, nodes, points).
    fn octree(&self) -> Option<Vec<crate::copc::OctreeLevel>> {
        None
    }

    fn crs(&self) -> Option<String> {
        None
    }
}

/// Opens `path` with the reader its extension names (MCAP: every PointCloud2 topic, in
/// the clouds' own frames).
pub fn open(path: &Path) -> Result<Box<dyn PointReader>, IoError> {
    open_with(path, &mcap::McapOptions::default())
}

/// [`open`] with the MCAP topic and frame choices.
pub fn open_with(
    path: &Path,
    mcap_options: &mcap::McapOptions,
) -> Result<Box<dyn PointReader>, IoError> {
    open_area(path, mcap_options, None)
}

/// [`open_with`], reading only the points inside `area` (`[xmin, ymin, xmax, ymax]`) where
/// the format can seek to them (COPC: the octree nodes meeting it); other readers read
/// everything and leave the cropping to the caller.
pub fn open_area(
    path: &Path,
    mcap_options: &mcap::McapOptions,
    area: Option<[f64; 4]>,
) -> Result<Box<dyn PointReader>, IoError> {
    if path.is_dir() {
        return Err(IoError::new(
            path,
            None,
            "is a directory, expected a point file",
        ));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let copc = path.file_name().is_some_and(|n| {
        n.to_string_lossy()
            .to_ascii_lowercase()
            .ends_with(".copc.laz")
    });
    match ext.as_str() {
        "laz" if copc => Ok(Box::new(crate::copc::CopcReader::open(path, area)?)),
        "las" | "laz" => Ok(Box::new(las::LasReader::open(path)?)),
        "mcap" => Ok(Box::new(mcap::McapReader::open(
            path,
            mcap_options.clone(),
        )?)),
        _ => Ok(Box::new(xyz::TextReader::open(path)?)),
    }
}

/// Reads every point of `path` (any format [`open`] knows).
pub fn read_all(path: &Path) -> Result<Vec<[f64; 3]>, IoError> {
    let mut reader = open(path)?;
    let mut out = Vec::new();
    while let Some(chunk) = reader.next_chunk(1 << 16)? {
        out.extend(chunk.xyz);
    }
    if out.is_empty() {
        return Err(IoError::new(path, None, "holds no points"));
    }
    Ok(out)
}

/// What `kerrain info` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct Info {
    pub path: PathBuf,
    pub format: &'static str,
    pub points: u64,
    /// `[xmin, ymin, zmin, xmax, ymax, zmax]`; `None` for an empty file.
    pub bounds: Option<[f64; 6]>,
    pub crs: Option<String>,
    /// Point count per ASPRS class, when the format has classes.
    pub classes: Option<BTreeMap<u8, u64>>,
    /// Topic -> (schema, messages), for MCAP.
    pub topics: Option<BTreeMap<String, (String, u64)>>,
    /// COPC: the octree's levels.
    pub octree: Option<Vec<crate::copc::OctreeLevel>>,
}

/// Reads `path` once and summarises it. A text or MCAP file without a point is an error
/// (a LAS header that declares 0 points is not).
pub fn info(path: &Path) -> Result<Info, IoError> {
    let mut reader = open(path)?;
    let mut points = 0u64;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut classes: Option<BTreeMap<u8, u64>> = None;
    while let Some(chunk) = reader.next_chunk(1 << 16)? {
        points += chunk.len() as u64;
        for p in &chunk.xyz {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if let Some(c) = &chunk.class {
            let counts = classes.get_or_insert_with(BTreeMap::new);
            for &v in c {
                *counts.entry(v).or_default() += 1;
            }
        }
    }
    if points == 0 && reader.declared_points().is_none() {
        return Err(IoError::new(path, None, "holds no points"));
    }
    if let Some(declared) = reader.declared_points() {
        if declared != points {
            return Err(IoError::new(
                path,
                None,
                format!("header declares {declared} points but {points} were read"),
            ));
        }
    }
    Ok(Info {
        path: path.to_path_buf(),
        format: reader.format(),
        points,
        bounds: (points > 0).then(|| [lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]]),
        crs: reader.crs(),
        classes,
        topics: reader.topics(),
        octree: reader.octree(),
    })
}
