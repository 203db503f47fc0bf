//! `sitl bench`: renderer frames per second and physics real-time factor, measured here and
//! printed as one JSON line.

use crate::control::{Command, VelFrame};
use crate::sim::{Sim, SimConfig};
use crate::world::{Family, Scenario};
use std::time::Instant;

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchConfig {
    /// Frames to render per family.
    pub frames: u32,
    /// Simulated seconds of physics (no rendering) per family.
    pub physics_s: f64,
    /// Scenario seed.
    pub seed: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig { frames: 300, physics_s: 60.0, seed: 1 }
    }
}

/// Results.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchReport {
    /// Frames per second of 320x240 RGB rendering on one core, over all families.
    pub render_fps: f64,
    /// Median frame time, ms.
    pub render_p50_ms: f64,
    /// 99th-percentile frame time, ms.
    pub render_p99_ms: f64,
    /// Simulated seconds per wall second, physics + controller, no rendering.
    pub physics_rtf: f64,
    /// Physics steps per wall second.
    pub physics_steps_per_s: f64,
    /// Frames rendered.
    pub frames: u64,
}

/// Runs the measurement on one thread: the vehicle flies forward at 2 m/s while turning.
pub fn run(cfg: &BenchConfig) -> BenchReport {
    let mut times = Vec::new();
    let mut sim_s = 0.0;
    let mut wall_phys = 0.0;
    let mut steps = 0u64;
    for fam in Family::ALL {
        let sc = Scenario::generate(fam, cfg.seed);
        let mut sim = match Sim::new(&sc, SimConfig::default()) {
            Ok(s) => s,
            Err(_) => continue,
        };
        sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
        sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [2.0, 0.0, 0.0], yaw_rate_rps: 0.5 });
        let mut rgb = vec![0u8; sim.camera_width() * sim.camera_height() * 3];
        for _ in 0..cfg.frames {
            for _ in 0..16 {
                sim.step();
            }
            let t = Instant::now();
            sim.render_rgb(&mut rgb);
            times.push(t.elapsed().as_secs_f64());
        }
        let n = (cfg.physics_s * sim.config().physics_hz as f64) as u64;
        let t = Instant::now();
        for _ in 0..n {
            sim.step();
        }
        wall_phys += t.elapsed().as_secs_f64();
        sim_s += n as f64 * sim.dt_s();
        steps += n;
    }
    let total: f64 = times.iter().sum();
    let mut sorted = times.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| sorted.get(((sorted.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0.0) * 1e3;
    BenchReport {
        render_fps: times.len() as f64 / total.max(1e-9),
        render_p50_ms: pct(0.5),
        render_p99_ms: pct(0.99),
        physics_rtf: sim_s / wall_phys.max(1e-9),
        physics_steps_per_s: steps as f64 / wall_phys.max(1e-9),
        frames: times.len() as u64,
    }
}
