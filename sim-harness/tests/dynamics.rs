//! Flight-dynamics properties the rest of the stack relies on: the controller holds altitude,
//! tracks the policy's 2 m/s forward step and its yaw rates, collisions are reported, and a
//! run is bit-for-bit repeatable. A policy trained on a vehicle that drifts or overshoots
//! would learn the controller's faults instead of obstacle avoidance.

use nav_core::geometry::Footprint;
use sim_harness::{Command, Obstacle, ObstacleKind, Scenario, Sim, SimConfig, Spawn, Texture, VelFrame};

fn open_field(obstacles: Vec<Obstacle>) -> Scenario {
    Scenario { family: None, seed: None, half_extent_m: 50.0, spawn: Spawn { north_m: 0.0, east_m: 0.0, yaw_rad: 0.0 }, goal_ned_m: None, obstacles }
}

fn hovering(sc: &Scenario, alt: f32) -> Sim {
    let mut sim = Sim::new(sc, SimConfig::default()).unwrap();
    sim.teleport(0.0, 0.0, alt, 0.0);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [0.0; 3], yaw_rate_rps: 0.0 });
    sim
}

#[test]
fn hover_holds_altitude_within_10cm_over_10s() {
    let sc = open_field(vec![]);
    let mut sim = hovering(&sc, 1.5);
    let mut worst = 0.0f32;
    for _ in 0..(10 * 250) {
        sim.step();
        worst = worst.max((-sim.state().position_ned_m[2] - 1.5).abs());
    }
    assert!(worst < 0.1, "altitude error reached {worst} m");
    let p = sim.state().position_ned_m;
    assert!(p[0].abs() < 0.1 && p[1].abs() < 0.1, "drifted to {p:?}");
}

#[test]
fn forward_step_of_2mps_settles_within_1_5s_with_under_10pct_overshoot() {
    let sc = open_field(vec![]);
    let mut sim = hovering(&sc, 1.5);
    sim.step_for(1.0);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [2.0, 0.0, 0.0], yaw_rate_rps: 0.0 });
    let mut peak = 0.0f32;
    let mut last_outside = 0.0;
    let mut alt_err = 0.0f32;
    for i in 0..(4 * 250) {
        sim.step();
        let s = sim.state();
        let v = s.velocity_ned_mps[0];
        peak = peak.max(v);
        if (v - 2.0).abs() > 0.1 {
            last_outside = (i + 1) as f32 / 250.0;
        }
        alt_err = alt_err.max((-s.position_ned_m[2] - 1.5).abs());
    }
    assert!(last_outside <= 1.5, "settled (within 5%) only after {last_outside} s");
    assert!(peak < 2.2, "overshoot to {peak} m/s");
    assert!(alt_err < 0.2, "altitude sagged by {alt_err} m during the step");
}

#[test]
fn yaw_rate_setpoint_of_0_5_rads_is_tracked_within_5pct() {
    let sc = open_field(vec![]);
    let mut sim = hovering(&sc, 1.5);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [2.0, 0.0, 0.0], yaw_rate_rps: 0.5 });
    sim.step_for(1.0);
    let y0 = sim.state().euler_rad[2];
    sim.step_for(2.0);
    let y1 = sim.state().euler_rad[2];
    let mut dy = y1 - y0;
    if dy < 0.0 {
        dy += std::f32::consts::TAU;
    }
    let rate = dy / 2.0;
    assert!((rate - 0.5).abs() < 0.025, "yaw rate {rate} rad/s");
    // Negative rates turn the other way (left).
    let mut sim = hovering(&sc, 1.5);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [0.0; 3], yaw_rate_rps: -0.25 });
    sim.step_for(2.0);
    assert!(sim.state().euler_rad[2] < -0.3, "yaw {}", sim.state().euler_rad[2]);
}

#[test]
fn local_ned_velocity_is_flown_in_the_world_frame_regardless_of_heading() {
    let sc = open_field(vec![]);
    let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
    sim.teleport(0.0, 0.0, 1.5, 1.0);
    sim.set_command(Command::Velocity { frame: VelFrame::LocalNed, v_mps: [0.0, 1.5, 0.0], yaw_rate_rps: 0.0 });
    sim.step_for(3.0);
    let v = sim.state().velocity_ned_mps;
    assert!(v[0].abs() < 0.1 && (v[1] - 1.5).abs() < 0.1, "{v:?}");
}

#[test]
fn flying_into_a_pole_is_reported_as_a_collision_with_that_pole() {
    let pole = Obstacle { kind: ObstacleKind::Pole, known: false, footprint: Footprint::Circle { x: 6.0, y: 0.0, r: 0.15 }, bottom_m: 0.0, top_m: 5.0, colour: [200, 60, 50], texture: Texture::Stripes };
    let sc = open_field(vec![pole]);
    let mut sim = hovering(&sc, 1.5);
    assert!(sim.nearest_obstacle_m() > 5.8 && sim.nearest_obstacle_m() < 5.9);
    sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [2.0, 0.0, 0.0], yaw_rate_rps: 0.0 });
    for _ in 0..(6 * 250) {
        sim.step();
        if sim.collision().is_some() {
            break;
        }
    }
    let c = sim.collision().expect("no collision reported");
    assert_eq!(c.obstacle, 0);
    assert!(c.time_s > 2.0 && c.time_s < 5.0, "collision at {} s", c.time_s);
}

#[test]
fn take_off_from_the_ground_and_landing_are_not_collisions() {
    let sc = open_field(vec![]);
    let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
    sim.step_for(0.5);
    assert!(sim.state().landed);
    sim.set_command(Command::Position { ned_m: [0.0, 0.0, -2.0], yaw_rad: 0.0 });
    sim.step_for(5.0);
    assert!((sim.state().position_ned_m[2] + 2.0).abs() < 0.1, "{:?}", sim.state().position_ned_m);
    assert!(!sim.state().landed);
    sim.set_command(Command::Velocity { frame: VelFrame::LocalNed, v_mps: [0.0, 0.0, 0.7], yaw_rate_rps: 0.0 });
    sim.step_for(5.0);
    assert!(sim.state().landed, "{:?}", sim.state());
    assert!(sim.collision().is_none());
}

#[test]
fn same_scenario_and_commands_give_bit_identical_trajectories() {
    let sc = Scenario::generate(sim_harness::Family::Forest, 5);
    let run = || {
        let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
        sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
        let mut out = Vec::new();
        for k in 0..20 {
            sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [2.0, 0.0, 0.0], yaw_rate_rps: [0.0, 0.5, -0.25][k % 3] });
            sim.step_for(0.4);
            out.push(sim.state().position_ned_m);
        }
        out
    };
    assert_eq!(run(), run());
}
