//! Criterion benches per stage: one 320x240 RGB frame per family, one physics step, one
//! 0.4 s avoidance decision (100 physics steps + a frame).

use criterion::{criterion_group, criterion_main, Criterion};
use sim_harness::avoid_env::{AvoidConfig, AvoidEnv};
use sim_harness::{Command, Family, Scenario, Sim, SimConfig, VelFrame};

fn render(c: &mut Criterion) {
    for fam in Family::ALL {
        let sc = Scenario::generate(fam, 1);
        let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
        sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
        let mut rgb = vec![0u8; 320 * 240 * 3];
        c.bench_function(&format!("render_rgb_320x240/{}", fam.name()), |b| b.iter(|| sim.render_rgb(&mut rgb)));
    }
}

fn physics(c: &mut Criterion) {
    let sc = Scenario::generate(Family::Forest, 1);
    let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
    sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [0.0; 3], yaw_rate_rps: 0.3 });
    c.bench_function("physics_step/forest", |b| b.iter(|| sim.step()));
}

fn decision(c: &mut Criterion) {
    let mut env = AvoidEnv::new(AvoidConfig::default());
    let mut seed = 0;
    env.reset(seed).unwrap();
    c.bench_function("avoid_decision_0.4s", |b| {
        b.iter(|| {
            let s = env.step(1).unwrap();
            if s.terminated || s.truncated {
                seed += 1;
                env.reset(seed).unwrap();
            }
        })
    });
}

criterion_group!(benches, render, physics, decision);
criterion_main!(benches);
