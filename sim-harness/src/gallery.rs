//! `sitl render`: camera frames, depth images and top-down views of each family as PNG.

use crate::sim::{Sim, SimConfig};
use crate::topdown::{write_png, write_rgb_png, ImageError};
use crate::world::{Family, Scenario};
use std::path::{Path, PathBuf};

/// Writes, for each family and seed in `seeds`: `<family>_<seed>_camera.png` (the view from
/// the spawn at 1.5 m), `<family>_<seed>_depth.png` (near = bright, 0-30 m) and
/// `<family>_<seed>_top.png`. Returns the files written.
pub fn write(out_dir: &Path, seeds: &[u64], randomise: bool) -> Result<Vec<PathBuf>, ImageError> {
    std::fs::create_dir_all(out_dir).map_err(|e| ImageError::Write { path: out_dir.into(), message: e.to_string() })?;
    let mut files = Vec::new();
    for fam in Family::ALL {
        for &seed in seeds {
            let sc = Scenario::generate(fam, seed);
            let mut cfg = SimConfig::default();
            cfg.camera.randomise = randomise;
            let mut sim = Sim::new(&sc, cfg).map_err(|e| ImageError::Write { path: out_dir.into(), message: e.to_string() })?;
            sim.randomise_camera(seed);
            sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
            let (w, h) = (sim.camera_width(), sim.camera_height());
            let mut rgb = vec![0u8; w * h * 3];
            let mut depth = vec![0f32; w * h];
            sim.render_rgb_depth(&mut rgb, &mut depth);
            let stem = format!("{}_{}", fam.name(), seed);
            let p = out_dir.join(format!("{stem}_camera.png"));
            write_rgb_png(&p, w as u32, h as u32, &rgb)?;
            files.push(p);
            let drgb: Vec<u8> = depth.iter().flat_map(|&d| {
                let v = (255.0 * (1.0 - (d / 30.0).min(1.0))) as u8;
                [v, v, v]
            }).collect();
            let p = out_dir.join(format!("{stem}_depth.png"));
            write_rgb_png(&p, w as u32, h as u32, &drgb)?;
            files.push(p);
            let p = out_dir.join(format!("{stem}_top.png"));
            write_png(&sc, &[], &p)?;
            files.push(p);
        }
    }
    Ok(files)
}
