//! `kerrain info` and `kerrain reduce`: the readers and the multi-level surface filter.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use kerrain_geom::MlsReducer;
use kerrain_io::mcap::{McapOptions, Rigid};
use kerrain_io::points::{self, PointChunk};

use crate::cli::{InfoArgs, ReduceArgs};

pub fn info(a: &InfoArgs) -> Result<()> {
    let info = points::info(&a.file)?;
    if a.json {
        let classes = info.classes.as_ref().map(|c| {
            c.iter()
                .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
                .collect::<serde_json::Map<_, _>>()
        });
        let obj = serde_json::json!({
            "file": info.path.display().to_string(),
            "format": info.format,
            "points": info.points,
            "bounds": info.bounds,
            "crs": info.crs,
            "classes": classes,
            "topics": info.topics.as_ref().map(|t| t.iter().map(|(k, (schema, n))| {
                (k.clone(), serde_json::json!({"schema": schema, "messages": n}))
            }).collect::<serde_json::Map<_, _>>()),
            "octree": info.octree.as_ref().map(|o| o.iter().map(|l| {
                serde_json::json!({"level": l.level, "nodes": l.nodes, "points": l.points})
            }).collect::<Vec<_>>()),
        });
        println!("{obj}");
        return Ok(());
    }
    println!("file:    {}", info.path.display());
    println!("format:  {}", info.format);
    println!("points:  {}", info.points);
    if let Some(b) = info.bounds {
        println!("x:       {:.3} .. {:.3}", b[0], b[3]);
        println!("y:       {:.3} .. {:.3}", b[1], b[4]);
        println!("z:       {:.3} .. {:.3}", b[2], b[5]);
    }
    println!("crs:     {}", info.crs.as_deref().unwrap_or("(none)"));
    if let Some(c) = &info.classes {
        let list: Vec<String> = c.iter().map(|(k, v)| format!("{k}:{v}")).collect();
        println!("classes: {}", list.join(" "));
    }
    if let Some(t) = &info.topics {
        for (topic, (schema, n)) in t {
            println!("topic:   {topic} ({schema}, {n} messages)");
        }
    }
    for l in info.octree.iter().flatten() {
        println!(
            "octree:  level {} ({} nodes, {} points)",
            l.level, l.nodes, l.points
        );
    }
    Ok(())
}

/// Keeps the points whose class passes; text formats have no classes and pass whole.
fn select(chunk: PointChunk, keep: &[u8], drop: &[u8]) -> Vec<[f64; 3]> {
    match chunk.class {
        None => chunk.xyz,
        Some(class) => chunk
            .xyz
            .into_iter()
            .zip(class)
            .filter(|(_, c)| (keep.is_empty() || keep.contains(c)) && !drop.contains(c))
            .map(|(p, _)| p)
            .collect(),
    }
}

/// What the ingest stage (reader, class filter, crop, multi-level surface reduction) is
/// asked to do; shared by `kerrain reduce` and jobs.
#[derive(Clone, Debug, Default)]
pub struct IngestOptions {
    pub classes: Vec<u8>,
    pub drop_classes: Vec<u8>,
    pub crop: Option<[f64; 4]>,
    pub mcap: McapOptions,
    pub cell: f64,
    pub level_gap: Option<f64>,
    pub statistic: kerrain_geom::MlsStatistic,
    pub chunk: usize,
}

/// Counts of the ingest stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct IngestCounts {
    pub read: u64,
    pub kept: u64,
    pub cells: usize,
}

/// Reads `file` chunk by chunk and reduces it: the lowest point of each cell's lowest level.
pub fn ingest(file: &Path, o: &IngestOptions) -> Result<(Vec<[f64; 3]>, IngestCounts)> {
    anyhow::ensure!(
        o.cell > 0.0 && o.cell.is_finite(),
        "cell size must be positive, got {}",
        o.cell
    );
    let inside = |p: &[f64; 3]| {
        o.crop
            .is_none_or(|c| p[0] >= c[0] && p[0] <= c[2] && p[1] >= c[1] && p[1] <= c[3])
    };
    let mut reader = points::open_area(file, &o.mcap, o.crop)?;
    // Cells align to multiples of the cell size: at the header's minimum snapped down to
    // the grid where the file declares bounds (a point's cell then comes from a small
    // offset, rounded as by a reduction measured from the data's corner), else at (0, 0).
    // The 1e-6 keeps a minimum on a grid line (515368.6 / 0.1 = 5153685.99999...) on that
    // line.
    let snap = |v: f64| (v / o.cell + 1e-6).floor() * o.cell;
    let origin = reader
        .declared_bounds()
        .map_or([0.0, 0.0], |b| [snap(b[0]), snap(b[1])]);
    let mut mls = MlsReducer::new(o.cell, origin, o.level_gap, o.statistic);
    let mut counts = IngestCounts::default();
    while let Some(chunk) = reader.next_chunk(o.chunk.max(1))? {
        crate::checks::points(file, counts.read, &chunk.xyz, o.cell, origin)?;
        counts.read += chunk.len() as u64;
        let mut pts = select(chunk, &o.classes, &o.drop_classes);
        pts.retain(inside);
        counts.kept += pts.len() as u64;
        mls.push(&pts);
    }
    anyhow::ensure!(counts.read > 0, "{}: holds no points", file.display());
    counts.cells = mls.cells();
    Ok((mls.finish(), counts))
}

pub fn reduce(a: &ReduceArgs) -> Result<()> {
    let start = Instant::now();
    let fixed = match &a.fixed_transform {
        None => None,
        Some(v) => {
            let pose: [f64; 7] = v.as_slice().try_into().map_err(|_| {
                anyhow::anyhow!(
                    "--fixed-transform: need tx,ty,tz,qx,qy,qz,qw (7 numbers), got {}",
                    v.len()
                )
            })?;
            Rigid::checked(
                [pose[0], pose[1], pose[2]],
                [pose[3], pose[4], pose[5], pose[6]],
            )
            .map_err(|m| anyhow::anyhow!("--fixed-transform: {m}"))?;
            Some(Rigid::from_pose(pose))
        }
    };
    if let Some(g) = a.level_gap {
        anyhow::ensure!(
            g > 0.0 && g.is_finite(),
            "--level-gap: must be positive and finite, got {g}"
        );
    }
    let crop = match &a.crop {
        None => None,
        Some(c) => {
            anyhow::ensure!(
                c.len() == 4 && c[0] < c[2] && c[1] < c[3],
                "--crop: need xmin,ymin,xmax,ymax with xmin < xmax and ymin < ymax, got {c:?}"
            );
            Some([c[0], c[1], c[2], c[3]])
        }
    };
    let options = IngestOptions {
        classes: a.classes.clone(),
        drop_classes: a.drop_classes.clone(),
        crop,
        mcap: McapOptions {
            topics: a.topics.clone(),
            target_frame: a.frame.clone(),
            fixed,
        },
        cell: a.cell,
        level_gap: a.level_gap,
        statistic: a.statistic.into(),
        chunk: a.chunk,
    };
    let (out, IngestCounts { read, kept, cells }) = ingest(&a.file, &options)?;
    let header = format!(
        "# {}: {read} points read, {kept} after class selection and crop, {cells} cells of {} m",
        crate::command_line(),
        a.cell
    );
    kerrain_io::xyz::write_points(&a.out, &header, &out, Some(3))?;
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "kerrain: reduce: {read} points read, {kept} kept, {cells} cells, {:.2} s ({:.0} points/s)",
        secs,
        read as f64 / secs.max(1e-9)
    );
    Ok(())
}
