//! `kerrain info` and `kerrain reduce`: the readers and the multi-level surface filter.

use std::time::Instant;

use anyhow::Result;
use kerrain_io::mcap::{McapOptions, Rigid};
use kerrain_io::points;
use kerrain_pipeline::ingest::{ingest, IngestCounts, IngestOptions};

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
    if let Some(r) = a.overhang_radius {
        let max = kerrain_pipeline::checks::MAX_OVERHANG_RADIUS;
        anyhow::ensure!(
            (0.0..=max).contains(&r),
            "--overhang-radius: must be between 0 and {max} m, got {r}"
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
        overhang_radius: a.overhang_radius,
        chunk: a.chunk,
    };
    let (
        out,
        IngestCounts {
            read,
            kept,
            cells,
            overhangs,
        },
    ) = ingest(&a.file, &options)?;
    let header = format!(
        "# {}: {read} points read, {kept} after class selection and crop, {cells} cells of {} m, {overhangs} over another surface dropped",
        crate::command_line(),
        a.cell
    );
    kerrain_io::xyz::write_points(&a.out, &header, &out, Some(3))?;
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "kerrain: reduce: {read} points read, {kept} kept, {cells} cells, {overhangs} over another surface dropped, {:.2} s ({:.0} points/s)",
        secs,
        read as f64 / secs.max(1e-9)
    );
    Ok(())
}
