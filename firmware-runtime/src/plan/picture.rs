//! The plan as a picture, in the manner of the paper's Fig. 10: the map (known obstacles dark,
//! inflated as planned), A*'s path thin in light orange for comparison, the planner's path in
//! blue with a dot per waypoint, the start green, the goal red with its 5 px goal radius drawn
//! as a ring, and, when the goal was not reached, the last position as an orange square.
//! North is up; each map pixel is drawn `SCALE` x `SCALE` (640 x 480 in all).

use std::path::Path;

use nav_core::plan::GOAL_RADIUS_PX;
use nav_core::raster::{GridMap, MAP_H, MAP_W};

use super::rollout::{Outcome, Rollout};
use super::{PlanCmdError, Problem};

/// Picture pixels per map pixel.
pub const SCALE: usize = 4;
const FREE: [u8; 3] = [246, 246, 240];
const OCCUPIED: [u8; 3] = [58, 58, 66];
const ASTAR: [u8; 3] = [240, 190, 130];
const PATH: [u8; 3] = [31, 119, 180];
const WAYPOINT: [u8; 3] = [16, 64, 112];
const START: [u8; 3] = [44, 160, 44];
const GOAL: [u8; 3] = [214, 39, 40];
const END: [u8; 3] = [255, 127, 14];

/// An RGB8 canvas.
struct Canvas {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Filled disc of radius `r` picture px at map position `p` (row, col).
    fn disc(&mut self, p: (f32, f32), r: f32, c: [u8; 3]) {
        let (cy, cx) = (p.0 * SCALE as f32, p.1 * SCALE as f32);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f32 <= r * r {
                    self.put(cx as i64 + dx, cy as i64 + dy, c);
                }
            }
        }
    }

    /// Ring of radius `r` picture px.
    fn ring(&mut self, p: (f32, f32), r: f32, c: [u8; 3]) {
        let (cy, cx) = (p.0 * SCALE as f32, p.1 * SCALE as f32);
        let n = (r * 8.0).ceil().max(8.0) as usize;
        for i in 0..n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            self.put((cx + r * a.cos()) as i64, (cy + r * a.sin()) as i64, c);
        }
    }

    /// Line between map positions, `width` picture px wide.
    fn line(&mut self, a: (f32, f32), b: (f32, f32), width: f32, c: [u8; 3]) {
        let len = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() * SCALE as f32;
        let n = (len * 2.0).ceil().max(1.0) as usize;
        for i in 0..=n {
            let s = i as f32 / n as f32;
            self.disc((a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1)), 0.5 * width, c);
        }
    }

    fn square(&mut self, p: (f32, f32), half: i64, c: [u8; 3]) {
        let (cy, cx) = ((p.0 * SCALE as f32) as i64, (p.1 * SCALE as f32) as i64);
        for dy in -half..=half {
            for dx in -half..=half {
                self.put(cx + dx, cy + dy, c);
            }
        }
    }
}

/// The picture of a plan: (width, height, RGB8 row-major).
pub fn render(grid: &GridMap, start: (f32, f32), goal: (f32, f32), astar_px: &[(f32, f32)], roll: &Rollout) -> (u32, u32, Vec<u8>) {
    let (w, h) = (MAP_W * SCALE, MAP_H * SCALE);
    let mut cv = Canvas { w, h, rgb: vec![0; w * h * 3] };
    for y in 0..h {
        for x in 0..w {
            let c = if grid.occupied((y / SCALE) as i32, (x / SCALE) as i32) { OCCUPIED } else { FREE };
            cv.put(x as i64, y as i64, c);
        }
    }
    for seg in astar_px.windows(2) {
        cv.line(seg[0], seg[1], 1.0, ASTAR);
    }
    for seg in roll.positions_px.windows(2) {
        cv.line(seg[0], seg[1], 2.5, PATH);
    }
    for &p in &roll.positions_px[1..] {
        cv.disc(p, 2.5, WAYPOINT);
    }
    cv.ring(goal, GOAL_RADIUS_PX * SCALE as f32, GOAL);
    cv.disc(goal, 6.0, GOAL);
    cv.disc(start, 6.0, START);
    if roll.outcome != Outcome::Reached {
        if let Some(&end) = roll.positions_px.last() {
            cv.square(end, 4, END);
        }
    }
    (w as u32, h as u32, cv.rgb)
}

/// Writes 8-bit `data` (`color` samples per pixel) as a PNG.
pub fn write_png(path: &Path, width: u32, height: u32, color: png::ColorType, data: &[u8]) -> Result<(), PlanCmdError> {
    let err = |e: std::io::Error| PlanCmdError::Io { path: path.into(), cause: e };
    let file = std::fs::File::create(path).map_err(err)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| err(std::io::Error::other(e)))?;
    writer.write_image_data(data).map_err(|e| err(std::io::Error::other(e)))?;
    writer.finish().map_err(|e| err(std::io::Error::other(e)))
}

/// Renders and writes the plan picture to `path`.
pub fn write_plan_png(path: &Path, problem: &Problem, roll: &Rollout) -> Result<(), PlanCmdError> {
    let (w, h, rgb) = render(&problem.map.grid, problem.start_px, problem.goal_px, &problem.astar_px, roll);
    write_png(path, w, h, png::ColorType::Rgb, &rgb)
}
