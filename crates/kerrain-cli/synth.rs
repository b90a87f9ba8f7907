use std::io::Write;

use anyhow::{bail, Result};
use kerrain_io::write_atomic;
use kerrain_synth::paper;

use crate::cli::SynthArgs;

pub fn run(a: &SynthArgs) -> Result<()> {
    match a.scene.as_str() {
        "paper" => {}
        "surface" => return surface(a),
        other => bail!("unknown scene '{other}' (expected: paper, surface)"),
    }
    let s = paper::sample(a.noise, a.removed, a.seed);
    std::fs::create_dir_all(&a.out)?;
    let header = format!(
        "# kerrain synth paper --noise {} --removed {} --seed {}\n",
        a.noise, a.removed, a.seed
    );
    write_atomic(&a.out.join("train.xyz"), |w: &mut dyn Write| {
        writeln!(w, "{header}# columns: x y z (noisy)")?;
        for p in &s.train {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        Ok(())
    })?;
    write_atomic(&a.out.join("grid.xyz"), |w: &mut dyn Write| {
        writeln!(
            w,
            "{header}# columns: x y z (noise-free truth), all 441 cells"
        )?;
        for p in paper::grid() {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        Ok(())
    })?;
    write_atomic(&a.out.join("removed.txt"), |w: &mut dyn Write| {
        writeln!(
            w,
            "{header}# grid indices (row-major, 0-based) of the removed cells"
        )?;
        for r in &s.removed {
            writeln!(w, "{r}")?;
        }
        Ok(())
    })?;
    Ok(())
}

fn surface(a: &SynthArgs) -> Result<()> {
    let pts = kerrain_synth::surface::jittered(a.points, a.density, a.noise, a.seed);
    std::fs::create_dir_all(&a.out)?;
    write_atomic(&a.out.join("train.xyz"), |w: &mut dyn Write| {
        writeln!(
            w,
            "# kerrain synth surface --points {} --density {} --noise {} --seed {}",
            a.points, a.density, a.noise, a.seed
        )?;
        for p in &pts {
            writeln!(w, "{} {} {}", p[0], p[1], p[2])?;
        }
        Ok(())
    })?;
    Ok(())
}
