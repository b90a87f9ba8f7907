//! COPC (cloud-optimized LAZ: LAZ 1.4 whose chunks are the nodes of an octree, `.copc.laz`)
//! through the `las` crate's `CopcReader`: node by node in file order, so memory is one
//! node; with an area, only the nodes whose octree bounds meet it are decompressed, and
//! of those only the points inside are kept. The file passes the LAS checks first
//! ([`crate::las`]); the hierarchy must declare the header's point count and nodes inside
//! the file, none decompressing to more than [`limits::COPC_NODE_BYTES_MAX`] bytes, each
//! with layer sizes that fit its bytes (the `laz` crate allocates by them).

use std::path::{Path, PathBuf};

use las::copc::Entry;

use crate::las::{check_chunk_layers, checked_bounds, checked_points, header_crs, precheck};
use crate::limits;
use crate::points::{PointChunk, PointReader};
use crate::IoError;

/// One level of the octree: its depth, nodes holding points and their points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OctreeLevel {
    pub level: i32,
    pub nodes: u64,
    pub points: u64,
}

pub struct CopcReader {
    path: PathBuf,
    reader: las::CopcReader<'static, std::io::BufReader<std::fs::File>>,
    /// The header's bounds widened by one scale step.
    bounds: [f64; 6],
    /// `[xmin, ymin, xmax, ymax]` to read, or everything.
    area: Option<[f64; 4]>,
    /// The nodes to read (those meeting the area), in file order.
    nodes: Vec<Entry>,
    next_node: usize,
    /// The current node's points not yet handed out.
    pending: PointChunk,
    /// Points decoded so far (numbering for error messages).
    decoded: u64,
    declared: u64,
    levels: Vec<OctreeLevel>,
}

impl CopcReader {
    /// Opens `path`; `area` limits what is read to `[xmin, ymin, xmax, ymax]`.
    pub fn open(path: &Path, area: Option<[f64; 4]>) -> Result<Self, IoError> {
        precheck(path)?;
        let err = |m: String| IoError::new(path, None, m);
        let reader = las::CopcReader::from_path(path)
            .map_err(|e| err(format!("not a readable COPC file: {e}")))?;
        let header = reader.header();
        let bounds = checked_bounds(path, header)?;
        let declared = header.number_of_points();
        let info = header
            .copc_info_vlr()
            .ok_or_else(|| err("not a COPC file: no COPC info VLR".into()))?;
        let file_len = std::fs::metadata(path)
            .map_err(|e| IoError::os(path, e))?
            .len();
        let mut nodes: Vec<Entry> = reader
            .hierarchy_entries()
            .filter(|e| e.point_count > 0)
            .collect();
        nodes.sort_by_key(|e| e.offset);
        let laz = header
            .laz_vlr()
            .map_err(|e| err(format!("corrupt: the LAZ VLR: {e}")))?;
        let record = u64::from(header.point_format().len());
        let mut file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
        let mut levels: Vec<OctreeLevel> = Vec::new();
        let mut total = 0u64;
        for e in &nodes {
            let k = e.key;
            let name = format!("octree node {}-{}-{}-{}", k.l, k.x, k.y, k.z);
            let inside = e.byte_size > 0
                && e.offset
                    .checked_add(e.byte_size as u64)
                    .is_some_and(|end| end <= file_len);
            if !inside || e.point_count as u64 * record > limits::COPC_NODE_BYTES_MAX {
                return Err(err(format!(
                    "corrupt: {name} declares {} points of {record} bytes in {} bytes at byte {} (file of {file_len} bytes; a node may decompress to {} bytes)",
                    e.point_count, e.byte_size, e.offset,
                    limits::COPC_NODE_BYTES_MAX
                )));
            }
            if laz.items().first().is_some_and(|i| i.version() >= 3) {
                check_chunk_layers(&mut file, &laz, e.offset, e.byte_size as u64)
                    .map_err(|m| err(format!("corrupt: {name} {m}")))?;
            }
            total += e.point_count as u64;
            match levels.iter_mut().find(|l| l.level == k.l) {
                Some(l) => {
                    l.nodes += 1;
                    l.points += e.point_count as u64;
                }
                None => levels.push(OctreeLevel {
                    level: k.l,
                    nodes: 1,
                    points: e.point_count as u64,
                }),
            }
        }
        levels.sort_by_key(|l| l.level);
        if total != declared {
            return Err(err(format!(
                "corrupt: the octree holds {total} points, the header declares {declared}"
            )));
        }
        if let Some(a) = area {
            nodes.retain(|e| {
                let b = e.key.bounds(&info);
                b.min.x <= a[2] && b.max.x >= a[0] && b.min.y <= a[3] && b.max.y >= a[1]
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            bounds,
            area,
            nodes,
            next_node: 0,
            pending: PointChunk {
                xyz: Vec::new(),
                class: Some(Vec::new()),
            },
            decoded: 0,
            declared,
            levels,
        })
    }

    /// The octree's levels, root first.
    pub fn levels(&self) -> &[OctreeLevel] {
        &self.levels
    }

    /// Decodes the next node into `pending` (its points inside the area).
    fn read_node(&mut self) -> Result<(), IoError> {
        let e = self.nodes[self.next_node];
        self.next_node += 1;
        let k = e.key;
        let pd = self.reader.read_entry(&e).map_err(|err| {
            IoError::new(
                &self.path,
                None,
                format!(
                    "corrupt: decoding octree node {}-{}-{}-{} failed: {err}",
                    k.l, k.x, k.y, k.z
                ),
            )
        })?;
        let header = self.reader.header();
        let mut chunk = checked_points(&self.path, header, &self.bounds, self.decoded, &pd)?;
        self.decoded += chunk.len() as u64;
        if let Some(a) = self.area {
            let class = chunk.class.take().unwrap_or_default();
            let (xyz, class) = chunk
                .xyz
                .into_iter()
                .zip(class)
                .filter(|(p, _)| p[0] >= a[0] && p[0] <= a[2] && p[1] >= a[1] && p[1] <= a[3])
                .unzip();
            chunk = PointChunk {
                xyz,
                class: Some(class),
            };
        }
        self.pending = chunk;
        Ok(())
    }
}

impl PointReader for CopcReader {
    fn format(&self) -> &'static str {
        "copc"
    }

    fn declared_points(&self) -> Option<u64> {
        // With an area, fewer points are read than the file holds.
        self.area.is_none().then_some(self.declared)
    }

    fn declared_bounds(&self) -> Option<[f64; 6]> {
        let b = self.reader.header().bounds();
        Some([b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z])
    }

    fn crs(&self) -> Option<String> {
        header_crs(self.reader.header())
    }

    fn octree(&self) -> Option<Vec<OctreeLevel>> {
        Some(self.levels.clone())
    }

    fn next_chunk(&mut self, max: usize) -> Result<Option<PointChunk>, IoError> {
        while self.pending.is_empty() {
            if self.next_node == self.nodes.len() {
                return Ok(None);
            }
            self.read_node()?;
        }
        let n = max.max(1).min(self.pending.len());
        let xyz: Vec<[f64; 3]> = self.pending.xyz.drain(..n).collect();
        let class = self.pending.class.as_mut().map(|c| c.drain(..n).collect());
        Ok(Some(PointChunk { xyz, class }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(r: &mut CopcReader) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        while let Some(c) = r.next_chunk(100).unwrap() {
            out.extend(c.xyz);
        }
        out
    }

    /// `tests/data/seed-copc.copc.laz`: 623 points written by copclib
    /// (`tests/python/make_copc.py`) in 20 nodes over three levels.
    #[test]
    fn an_area_decodes_only_the_nodes_meeting_it_and_keeps_the_points_inside() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/seed-copc.copc.laz");
        let mut whole = CopcReader::open(&path, None).unwrap();
        let levels: Vec<(i32, u64, u64)> = whole
            .levels()
            .iter()
            .map(|l| (l.level, l.nodes, l.points))
            .collect();
        assert_eq!(levels, [(0, 1, 39), (1, 6, 117), (2, 13, 467)]);
        let everything = all(&mut whole);
        assert_eq!(everything.len(), 623);
        // The south-west quarter of the points' bounds.
        let b = whole.declared_bounds().unwrap();
        let area = [b[0], b[1], (b[0] + b[3]) / 2.0, (b[1] + b[4]) / 2.0];
        let mut part = CopcReader::open(&path, Some(area)).unwrap();
        assert!(part.nodes.len() < whole.nodes.len(), "nodes pruned");
        let inside: Vec<[f64; 3]> = everything
            .iter()
            .copied()
            .filter(|p| p[0] >= area[0] && p[0] <= area[2] && p[1] >= area[1] && p[1] <= area[3])
            .collect();
        let mut got = all(&mut part);
        let key = |p: &[f64; 3]| (p[0].to_bits(), p[1].to_bits(), p[2].to_bits());
        got.sort_by_key(key);
        let mut want = inside;
        want.sort_by_key(key);
        assert!(!want.is_empty() && got == want);
        assert_eq!(
            part.declared_points(),
            None,
            "an area reads fewer than declared"
        );
    }
}
