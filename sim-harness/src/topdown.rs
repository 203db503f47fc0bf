//! Top-down pictures of a scenario (and a trajectory over it) as PNG, so a person can see
//! what the vehicle flew through: known obstacles dark, unknown ones in their own colour.

use crate::world::{ObstacleKind, Scenario};
use std::path::Path;

/// Errors writing pictures.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// File could not be created or written.
    #[error("{path}: {message}")]
    Write {
        /// File.
        path: std::path::PathBuf,
        /// Cause.
        message: String,
    },
}

/// Writes an RGB8 image as PNG.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ImageError> {
    let err = |m: String| ImageError::Write { path: path.into(), message: m };
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
    w.write_image_data(rgb).map_err(|e| err(e.to_string()))
}

/// Pixels per metre of the top-down view.
pub const TOPDOWN_PX_PER_M: f32 = 8.0;

/// Draws the scenario from above, north up, with `trajectory_ned_xy` ((north, east) m) in red,
/// the spawn as a blue dot and the goal (if any) as a green dot. Returns width, height, RGB.
pub fn render(scenario: &Scenario, trajectory_ned_xy: &[(f32, f32)]) -> (u32, u32, Vec<u8>) {
    let half = scenario.half_extent_m + 1.0;
    let size = (2.0 * half * TOPDOWN_PX_PER_M).ceil() as usize;
    let mut img = vec![0u8; size * size * 3];
    let to_px = |n: f32, e: f32| (((half - n) * TOPDOWN_PX_PER_M), ((e + half) * TOPDOWN_PX_PER_M));
    for px in img.chunks_mut(3) {
        px.copy_from_slice(&[214, 222, 196]);
    }
    let mut order: Vec<usize> = (0..scenario.obstacles.len()).collect();
    // Canopies first so trunks show through them.
    order.sort_by_key(|&i| scenario.obstacles[i].kind != ObstacleKind::Canopy);
    for i in order {
        let o = &scenario.obstacles[i];
        let colour = if o.known { [70, 70, 78] } else if o.kind == ObstacleKind::Canopy { [150, 190, 130] } else { o.colour };
        let (cn, ce) = o.footprint.centre();
        let br = o.footprint.bounding_radius() + 0.2;
        let (r0, c0) = to_px(cn + br, ce - br);
        let (r1, c1) = to_px(cn - br, ce + br);
        for r in (r0.floor().max(0.0) as usize)..(r1.ceil().max(0.0) as usize).min(size) {
            for c in (c0.floor().max(0.0) as usize)..(c1.ceil().max(0.0) as usize).min(size) {
                let n = half - (r as f32 + 0.5) / TOPDOWN_PX_PER_M;
                let e = (c as f32 + 0.5) / TOPDOWN_PX_PER_M - half;
                if o.footprint.contains(n, e, 0.0) {
                    img[(r * size + c) * 3..(r * size + c) * 3 + 3].copy_from_slice(&colour);
                }
            }
        }
    }
    let dot = |n: f32, e: f32, rad: f32, col: [u8; 3], img: &mut Vec<u8>| {
        let (r, c) = to_px(n, e);
        let rr = rad.ceil() as i32;
        for dr in -rr..=rr {
            for dc in -rr..=rr {
                if (dr * dr + dc * dc) as f32 > rad * rad {
                    continue;
                }
                let (y, x) = (r as i32 + dr, c as i32 + dc);
                if y >= 0 && x >= 0 && (y as usize) < size && (x as usize) < size {
                    let k = (y as usize * size + x as usize) * 3;
                    img[k..k + 3].copy_from_slice(&col);
                }
            }
        }
    };
    for w in trajectory_ned_xy.windows(2) {
        let steps = (((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt() * TOPDOWN_PX_PER_M * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let f = s as f32 / steps as f32;
            dot(w[0].0 + f * (w[1].0 - w[0].0), w[0].1 + f * (w[1].1 - w[0].1), 1.2, [220, 30, 30], &mut img);
        }
    }
    dot(scenario.spawn.north_m, scenario.spawn.east_m, 4.0, [30, 60, 220], &mut img);
    let (hn, he) = (scenario.spawn.yaw_rad.cos(), scenario.spawn.yaw_rad.sin());
    for s in 0..12 {
        dot(scenario.spawn.north_m + hn * s as f32 * 0.15, scenario.spawn.east_m + he * s as f32 * 0.15, 1.5, [30, 60, 220], &mut img);
    }
    if let Some([gn, ge]) = scenario.goal_ned_m {
        dot(gn, ge, 4.0, [20, 170, 40], &mut img);
    }
    (size as u32, size as u32, img)
}

/// Writes [`render`] to a PNG file.
pub fn write_png(scenario: &Scenario, trajectory_ned_xy: &[(f32, f32)], path: &Path) -> Result<(), ImageError> {
    let (w, h, img) = render(scenario, trajectory_ned_xy);
    write_rgb_png(path, w, h, &img)
}
