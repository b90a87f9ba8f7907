//! The plan stage: the input read once and reduced, the grid, the support radius, the
//! tiling, and the reduced points in a store under `plan/` in the output directory:
//!
//! - `points-<hash>.bin`: every reduced point in reduction order (what `learn` reads);
//! - `buckets-<hash>.bin`: each tile's points (window plus buffer) one after the other,
//!   so a tile reads its own bucket and nothing else;
//! - `manifest.json`: the plan key, the input's size and modification time, the grid,
//!   the tiling, the footprint and each tile's bucket (offset, count), naming the two
//!   files by their hashes. Written last, by one rename: a plan killed at any instant
//!   leaves the previous manifest and the files it names intact.
//!
//! The later stages read the manifest, never the input; they refuse a manifest whose plan
//! key is not the job's (another job, or an input changed since).

use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use kerrain_geom::{ConvexHull, RasterGrid, Xy};
use kerrain_io::mcap::{McapOptions, Rigid};
use kerrain_model::{fingerprint, Fingerprint};
use kerrain_tiles::{Tile, Tiling};
use serde::{Deserialize, Serialize};

use crate::banded::{self, Banded, RawSpill, Scratch, POINT_BYTES};
use crate::checks::PointSummary;
use crate::ingest::{ingest_banded, IngestCounts, IngestOptions};
use crate::job::{key_error, Loaded};
use crate::learn::{Model, Reading};
use crate::Observer;

/// Version of the manifest and of the point files' layout.
const PLAN_FORMAT: u32 = 2;
const POINTS_MAGIC: &[u8; 8] = b"KRNPNTS\0";
const HEADER_BYTES: usize = 8 + 4 + 8;
/// Where a point file's header holds its number of points.
const COUNT_OFFSET: u64 = 8 + 4;
/// Tiles of a row whose buckets are gathered at a time ([`write_buckets`]).
const BUCKET_GROUP_TILES: usize = 16;
/// The reader's chunk when ingesting (points).
const INGEST_CHUNK: usize = 1 << 16;

/// The input file as the plan saw it: a change of size or modification time makes the
/// plan stale without reading the file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputStamp {
    pub path: PathBuf,
    pub bytes: u64,
    pub modified_ns: u128,
}

impl InputStamp {
    pub fn of(path: &Path) -> Result<Self> {
        let meta =
            std::fs::metadata(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let modified_ns = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        Ok(Self {
            path: path.to_path_buf(),
            bytes: meta.len(),
            modified_ns,
        })
    }
}

/// One tile's bucket in the buckets file.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Bucket {
    /// Index of its first point in the buckets file.
    pub first: u64,
    pub count: u64,
}

/// What the plan stage wrote (`plan/manifest.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: u32,
    /// [`plan_key`] of the job that made it.
    pub key: u64,
    pub input: InputStamp,
    pub counts: IngestCounts,
    /// Reduced points and the hash of their bytes (the key of what `learn` learns from).
    pub points: u64,
    pub points_hash: u64,
    pub buckets_hash: u64,
    pub extent: [f64; 4],
    pub resolution: f64,
    /// Tile core side and overlap (cells), buffer and support radius (m).
    pub core: usize,
    pub overlap: usize,
    pub buffer: f64,
    pub support: f64,
    /// The reduced points' median nearest-neighbour spacing (m): the training set's
    /// length unit, which `learn` takes from here.
    pub spacing: f64,
    /// The map's footprint (convex hull of the points), counter-clockwise.
    pub footprint: Vec<Xy>,
    /// The hash of the saved model the plan was made for when the job keeps its model
    /// (`model.keep`): the support radius is that model's, and tiles accept it although it
    /// was learned from other points.
    pub kept_model: Option<u64>,
    pub buckets: Vec<Bucket>,
    pub seconds: f64,
}

/// The plan read back: the manifest and what it describes.
pub struct Planned {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub grid: RasterGrid,
    pub tiling: Tiling,
    /// Cells inside it get a value however far the nearest point (with the default model).
    pub footprint: ConvexHull,
}

/// The key of everything the plan depends on: the input (path, size, modification time),
/// the reduction, the grid, the tiling and the model (the support radius comes from it).
/// Output-only settings (crs, nodata, max_gap, `[check]`, threads) are not in it.
pub fn plan_key(loaded: &Loaded) -> Result<u64> {
    let j = &loaded.job;
    let stamp = InputStamp::of(&loaded.input)?;
    let settings = format!(
        "{PLAN_FORMAT}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{}|{:?}|{}|{}",
        j.input,
        j.mls,
        j.output.resolution,
        j.output.extent,
        j.tiling.core,
        j.tiling.buffer,
        stamp.path,
        stamp.bytes,
        loaded.model,
        loaded.method.name(),
        stamp.modified_ns
    );
    Ok(fingerprint(&[settings.as_bytes()]))
}

/// The saved model a job with `model.keep` keeps: the one in its output directory, if it
/// was learned for the job's method and config.
pub fn kept_model(loaded: &Loaded) -> Option<Model> {
    if !loaded.job.model.keep {
        return None;
    }
    Model::read(&loaded.out_dir, Reading::Head)
        .ok()
        .flatten()
        .filter(|m| m.check_for(loaded).is_ok())
}

fn manifest_path(out: &Path) -> PathBuf {
    out.join("plan").join("manifest.json")
}

impl Planned {
    /// The plan in `out`, if there is one of this format: `Ok(None)` when missing.
    pub fn read(out: &Path) -> Result<Option<Self>> {
        let path = manifest_path(out);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("{}: cannot read", path.display())),
        };
        let manifest: Manifest = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a plan manifest", path.display()))?;
        if manifest.format != PLAN_FORMAT {
            bail!(
                "{}: plan format {}, this kerrain writes {PLAN_FORMAT}: run `kerrain plan` again",
                path.display(),
                manifest.format
            );
        }
        let grid = RasterGrid::covering(manifest.extent, manifest.resolution);
        let tiling = Tiling::new(grid, manifest.core, manifest.overlap, manifest.buffer);
        if tiling.tiles.len() != manifest.buckets.len() {
            bail!(
                "{}: {} buckets for {} tiles",
                path.display(),
                manifest.buckets.len(),
                tiling.tiles.len()
            );
        }
        let footprint = ConvexHull::of(manifest.footprint.iter().copied());
        Ok(Some(Self {
            dir: out.to_path_buf(),
            manifest,
            grid,
            tiling,
            footprint,
        }))
    }

    /// The plan in `loaded`'s output directory, refused unless this job made it from the
    /// input as it is now.
    pub fn for_job(loaded: &Loaded) -> Result<Self> {
        let out = &loaded.out_dir;
        let Some(p) = Self::read(out)? else {
            bail!(
                "{}: no plan; run `kerrain plan {}` first",
                out.display(),
                loaded.path.display()
            );
        };
        if p.manifest.key != plan_key(loaded)? || !p.keeps(loaded) {
            bail!(
                "{}: planned by another job or from another version of {} (plan key differs); run `kerrain plan {}` again",
                manifest_path(out).display(),
                loaded.input.display(),
                loaded.path.display()
            );
        }
        Ok(p)
    }

    fn file(&self, kind: &str, hash: u64) -> PathBuf {
        self.dir
            .join("plan")
            .join(format!("{kind}-{hash:016x}.bin"))
    }

    /// Every reduced point, in reduction order, checked against the manifest's hash.
    pub fn points(&self) -> Result<Vec<[f64; 3]>> {
        let mut points = Vec::new();
        self.for_each_points(&mut |run| {
            points.extend_from_slice(run);
            Ok(())
        })?;
        Ok(points)
    }

    /// Every reduced point, in reduction order, handed to `each` a run at a time, then
    /// checked against the manifest's hash (an error after the last run if it fails).
    pub fn for_each_points(&self, each: &mut dyn FnMut(&[[f64; 3]]) -> Result<()>) -> Result<()> {
        self.stream_points(|block| each(&banded::decode(block)))
    }

    /// Whether the points file is whole and matches the manifest's hash (read block by
    /// block: the map's points are never held).
    pub fn points_intact(&self) -> bool {
        self.stream_points(|_| Ok(())).is_ok()
    }

    /// The points file's body block by block (whole points), then checked: its header,
    /// its length and its hash against the manifest's.
    fn stream_points(&self, mut each: impl FnMut(&[u8]) -> Result<()>) -> Result<()> {
        let path = self.file("points", self.manifest.points_hash);
        let ctx = || format!("{}: cannot read the plan's points", path.display());
        let mut f = File::open(&path).with_context(ctx)?;
        let mut header = [0u8; HEADER_BYTES];
        f.read_exact(&mut header).with_context(ctx)?;
        let mut hash = Fingerprint::new();
        let (mut block, mut total) = (vec![0u8; POINT_BYTES << 16], 0u64);
        if header_matches(&header, self.manifest.points) {
            loop {
                let mut got = 0;
                while got < block.len() {
                    match f.read(&mut block[got..]).with_context(ctx)? {
                        0 => break,
                        n => got += n,
                    }
                }
                hash.update(&block[..got]);
                total += got as u64;
                each(&block[..got - got % POINT_BYTES])?;
                if got < block.len() {
                    break;
                }
            }
        }
        hash.end_part();
        if !header_matches(&header, self.manifest.points)
            || total != self.manifest.points * POINT_BYTES as u64
        {
            bail!(
                "{}: not a complete point file of this plan; run `kerrain plan` again",
                path.display()
            );
        }
        if hash.value() != self.manifest.points_hash {
            bail!(
                "{}: does not match the manifest's hash; run `kerrain plan` again",
                path.display()
            );
        }
        Ok(())
    }

    /// The points of `tile` (its window plus buffer), read from its bucket alone.
    pub fn tile_points(&self, tile: &Tile) -> Result<Vec<[f64; 3]>> {
        let b = self.manifest.buckets[tile.id];
        let path = self.file("buckets", self.manifest.buckets_hash);
        let ctx = || format!("{}: cannot read tile {}'s bucket", path.display(), tile.id);
        let mut f = File::open(&path).with_context(ctx)?;
        let mut header = [0u8; HEADER_BYTES];
        f.read_exact(&mut header).with_context(ctx)?;
        let total = u64::from_le_bytes(header[12..20].try_into().expect("8 bytes"));
        let end = b.first.checked_add(b.count);
        if &header[..8] != POINTS_MAGIC || end.is_none_or(|e| e > total) {
            bail!("{}: not the buckets file of this plan", path.display());
        }
        f.seek(SeekFrom::Start(
            HEADER_BYTES as u64 + b.first * POINT_BYTES as u64,
        ))
        .with_context(ctx)?;
        let mut body = vec![0u8; b.count as usize * POINT_BYTES];
        f.read_exact(&mut body).with_context(ctx)?;
        Ok(banded::decode(&body))
    }

    /// Whether the plan was made with the model `loaded` keeps (`model.keep`), or from the
    /// points that model was learned from (the same support radius either way).
    pub fn keeps(&self, loaded: &Loaded) -> bool {
        kept_model(loaded).is_none_or(|m| {
            self.manifest.kept_model == Some(m.hash) || m.data == self.manifest.points_hash
        })
    }

    /// Points per tile (the shard balance's weights).
    pub fn tile_counts(&self) -> Vec<u64> {
        self.manifest.buckets.iter().map(|b| b.count).collect()
    }
}

/// Whether `header` is a point file's of this format with `points` points.
fn header_matches(header: &[u8], points: u64) -> bool {
    header.len() >= HEADER_BYTES
        && &header[..8] == POINTS_MAGIC
        && header[8..12] == PLAN_FORMAT.to_le_bytes()
        && header[12..20] == points.to_le_bytes()
}

/// A point file's header: magic, format, number of points.
fn write_header(w: &mut impl Write, points: u64) -> std::io::Result<()> {
    w.write_all(POINTS_MAGIC)?;
    w.write_all(&PLAN_FORMAT.to_le_bytes())?;
    w.write_all(&points.to_le_bytes())
}

/// Writes each tile's bucket (its points in point order), tile after tile, into `path`
/// and appends the buckets to `buckets`; returns the hash of the points' bytes. The points
/// are first sorted on disk (in `scratch`) into groups of [`BUCKET_GROUP_TILES`] tiles of a
/// row, so that what is held is one group's points, not a row's across the map's width.
fn write_buckets(
    path: &Path,
    points: &Banded,
    tiling: &Tiling,
    scratch: &Scratch,
    buckets: &mut Vec<Bucket>,
) -> Result<u64> {
    let columns = tiling.rows().next().map_or(0, |r| r.len());
    let groups = columns.div_ceil(BUCKET_GROUP_TILES) as i64;
    let group_of =
        |t: usize| (t / columns) as i64 * groups + ((t % columns) / BUCKET_GROUP_TILES) as i64;
    let mut spill = RawSpill::create(scratch.file("groups.bin"))?;
    let mut ids = Vec::new();
    points.for_each_band(|band| {
        for &p in band {
            tiling.tiles_holding(p, &mut ids);
            // `ids` increase, so a point's groups come in order and each is pushed once.
            let mut last = None;
            for g in ids.iter().map(|&t| group_of(t)) {
                if last != Some(g) {
                    spill.push(g, p)?;
                    last = Some(g);
                }
            }
        }
        Ok(())
    })?;
    let file = File::create(path).with_context(|| path.display().to_string())?;
    let mut w = std::io::BufWriter::new(file);
    write_header(&mut w, 0)?;
    let mut hash = Fingerprint::new();
    let (mut first, mut bytes) = (0u64, Vec::new());
    let mut write = |members: &[[f64; 3]]| -> Result<()> {
        bytes.clear();
        banded::encode(members, &mut bytes);
        hash.update(&bytes);
        w.write_all(&bytes)?;
        buckets.push(Bucket {
            first,
            count: members.len() as u64,
        });
        first += members.len() as u64;
        Ok(())
    };
    // Tiles of one group are consecutive ids; groups come in increasing order, so the
    // buckets go out in tile order, with empty ones for tiles no point reaches.
    let mut next = 0;
    spill.for_each_band(|g, group| {
        let tiles: Vec<usize> = (next..tiling.tiles.len())
            .take_while(|&t| group_of(t) <= g)
            .collect();
        let mut members: Vec<Vec<[f64; 3]>> = vec![Vec::new(); tiles.len()];
        for &p in group.iter() {
            tiling.tiles_holding(p, &mut ids);
            for &t in &ids {
                if group_of(t) == g {
                    members[t - next].push(p);
                }
            }
        }
        next += tiles.len();
        members.iter().try_for_each(|m| write(m))
    })?;
    for _ in next..tiling.tiles.len() {
        write(&[])?;
    }
    hash.end_part();
    // The header's point count, known now.
    let mut file = w.into_inner().map_err(|e| e.into_error())?;
    file.seek(SeekFrom::Start(COUNT_OFFSET))?;
    file.write_all(&first.to_le_bytes())?;
    file.sync_all()?;
    Ok(hash.value())
}

/// This job's plan in its output directory when it is up to date (same plan key, files
/// intact): then the plan stage has nothing to do.
pub fn current(loaded: &Loaded) -> Result<Option<Planned>> {
    let key = plan_key(loaded)?;
    Ok(Planned::read(&loaded.out_dir)
        .ok()
        .flatten()
        .filter(|p| p.manifest.key == key && p.keeps(loaded) && p.points_intact()))
}

/// A plan computed, not yet written: the reduced points on disk (in the scratch directory,
/// removed when this is dropped), the tiling and the manifest.
pub struct Prepared {
    scratch: Scratch,
    points: Banded,
    tiling: Tiling,
    manifest: Manifest,
}

/// Reads and reduces the input band by band on disk and plans the grid and the tiles
/// (nothing is written to the output directory).
pub fn prepare(loaded: &Loaded) -> Result<Prepared> {
    let start = Instant::now();
    let key = plan_key(loaded)?;
    let stamp = InputStamp::of(&loaded.input)?;
    let j = &loaded.job;
    let options = IngestOptions {
        classes: j.input.classes.clone(),
        drop_classes: j.input.drop_classes.clone(),
        crop: None,
        mcap: McapOptions {
            topics: j.input.topics.clone(),
            target_frame: j.input.frame.clone(),
            fixed: j.input.transform.map(Rigid::from_pose),
        },
        cell: j.mls.cell,
        level_gap: j.mls.level_gap,
        statistic: j.mls.statistic.into(),
        overhang_radius: j.mls.overhang_radius,
        chunk: INGEST_CHUNK,
    };
    let err = |e: crate::checks::KeyError| {
        key_error(&loaded.path, &loaded.text, e.section, e.key, &e.message)
    };
    let res = j.output.resolution;
    // The raster's size from the bounds the input declares (LAS/LAZ headers), before the
    // input is read; the points' own bounds are checked again after the reduction.
    if j.output.extent.is_none() {
        let reader = kerrain_io::points::open_with(&loaded.input, &options.mcap)?;
        let usable = |b: &[f64; 6]| b.iter().all(|v| v.is_finite()) && b[0] <= b[3] && b[1] <= b[4];
        match reader.declared_bounds().filter(usable) {
            Some(b) => {
                let extent = RasterGrid::snapped([b[0], b[1], b[3], b[4]], res);
                crate::checks::grid("output", "resolution", extent, res, j).map_err(|e| {
                    anyhow::anyhow!(
                        "{} (from the header bounds of {})",
                        err(e),
                        loaded.input.display()
                    )
                })?;
            }
            None => crate::checks::tile_side(j).map_err(err)?,
        }
    }
    let scratch = Scratch::new("plan")?;
    let (points, counts) = ingest_banded(&loaded.input, &options, &scratch)?;
    if points.count < 3 {
        bail!(
            "{}: {} points after reduction, need 3",
            loaded.input.display(),
            points.count
        );
    }
    // One pass for what needs every point: bounds, the points inside the extent, the hull
    // (of the bands' hulls' vertices: the same polygon).
    let mut summary = PointSummary::new();
    let mut hull_vertices: Vec<Xy> = Vec::new();
    points.for_each_band(|band| {
        summary.add(j, band);
        let hull = ConvexHull::of(band.iter().map(|p| [p[0], p[1]]));
        hull_vertices.extend_from_slice(hull.vertices());
        Ok(())
    })?;
    let footprint = ConvexHull::of(hull_vertices);
    let (lo, hi) = (summary.lo, summary.hi);
    let extent = j
        .output
        .extent
        .unwrap_or_else(|| RasterGrid::snapped([lo[0], lo[1], hi[0], hi[1]], res));
    let key_name = if j.output.extent.is_some() {
        "extent"
    } else {
        "resolution"
    };
    crate::checks::grid("output", key_name, extent, res, j)
        .and_then(|()| crate::checks::against_points(j, &summary))
        .map_err(err)?;
    let grid = RasterGrid::covering(extent, res);
    let kept = kept_model(loaded);
    // The training set's spacing: in coordinates about the centre of the points' bounds.
    let origin = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let reach = banded::BAND_ROWS as f64 * j.mls.cell;
    let column = banded::BLOCK_COLUMNS as f64 * j.mls.cell;
    let spacing =
        banded::median_spacing(&points, origin, reach, column, &scratch.file("spacing.bin"))?
            .filter(|_| lo != hi)
            .ok_or(kerrain_model::ModelError::Degenerate)
            .with_context(|| loaded.input.display().to_string())?;
    // A kept model keeps its own support radius.
    let support = loaded.model.support_radius(
        loaded.method,
        kept.as_ref().map_or(spacing, |m| m.head.spacing),
    );
    let (core, overlap, buffer) = crate::tiles::tiling_of(loaded, support)?;
    let tiling = Tiling::new(grid, core, overlap, buffer);
    let manifest = Manifest {
        format: PLAN_FORMAT,
        key,
        input: stamp,
        counts,
        points: points.count,
        points_hash: points.hash,
        buckets_hash: 0,
        extent,
        resolution: res,
        core,
        overlap,
        buffer,
        support,
        spacing,
        footprint: footprint.vertices().to_vec(),
        kept_model: kept.map(|m| m.hash),
        buckets: Vec::new(),
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(Prepared {
        scratch,
        points,
        tiling,
        manifest,
    })
}

impl Prepared {
    /// Writes the store and then the manifest into `out` (held by the caller's exclusive
    /// lock), removes earlier plans' point files and reads the plan back, so that every
    /// later stage starts from the bytes on disk. Each tile's bucket is gathered with its
    /// row of tiles from the bands that row reaches.
    pub fn write(self, out: &Path, obs: &dyn Observer) -> Result<Planned> {
        let Prepared {
            scratch,
            points,
            tiling,
            mut manifest,
        } = self;
        let plan_dir = out.join("plan");
        std::fs::create_dir_all(&plan_dir)
            .with_context(|| format!("{}: cannot create", plan_dir.display()))?;
        let points_path = plan_dir.join(format!("points-{:016x}.bin", manifest.points_hash));
        kerrain_io::write_atomic(&points_path, |w| {
            write_header(w, points.count)?;
            points.copy_to(w).map_err(std::io::Error::other)
        })?;
        // The buckets file's hash names it, so it is written under a temporary name first.
        let tmp = plan_dir.join(format!(".buckets.tmp-{}", std::process::id()));
        let buckets_hash =
            match write_buckets(&tmp, &points, &tiling, &scratch, &mut manifest.buckets) {
                Ok(hash) => hash,
                Err(e) => {
                    let _ = std::fs::remove_file(&tmp);
                    return Err(e.context(format!("{}: cannot write the buckets", tmp.display())));
                }
            };
        drop(scratch);
        manifest.buckets_hash = buckets_hash;
        let buckets_path = plan_dir.join(format!("buckets-{buckets_hash:016x}.bin"));
        std::fs::rename(&tmp, &buckets_path)
            .with_context(|| format!("{}: cannot write", buckets_path.display()))?;
        let text = serde_json::to_string_pretty(&manifest)? + "\n";
        kerrain_io::write_atomic(&manifest_path(out), |w| w.write_all(text.as_bytes()))?;
        // Point files of earlier plans are garbage once the manifest names the new ones.
        let keep = [points_path, buckets_path];
        for e in std::fs::read_dir(&plan_dir)?.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if name.ends_with(".bin") && !keep.contains(&p) {
                let _ = std::fs::remove_file(&p);
            }
        }
        let planned = Planned::read(out)?.context("the plan just written")?;
        obs.line(&format!(
            "plan: {} points ({} read), grid {} x {} at {} m, {} tiles, buffer {:.2} m",
            manifest.points,
            manifest.counts.read,
            planned.grid.cols,
            planned.grid.rows,
            planned.grid.resolution,
            planned.tiling.tiles.len(),
            manifest.buffer
        ));
        Ok(planned)
    }
}
