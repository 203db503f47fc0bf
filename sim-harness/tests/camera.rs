//! Camera properties: the depth image agrees with the geometry, frames are deterministic,
//! obstacles look different from background, and the renderer is fast enough to train on
//! (speed itself is measured by `sitl bench` and the criterion bench, not asserted here).

use nav_core::geometry::Footprint;
use sim_harness::{CameraConfig, CameraPose, Camera, Family, Obstacle, ObstacleKind, Scenario, Sim, SimConfig, Spawn, Texture};

#[test]
fn depth_at_image_centre_equals_distance_to_the_wall_ahead() {
    let wall = Obstacle { kind: ObstacleKind::Building, known: true, footprint: Footprint::Rect { x: 10.0, y: 0.0, hx: 0.5, hy: 10.0, yaw: 0.0 }, bottom_m: 0.0, top_m: 10.0, colour: [120, 120, 120], texture: Texture::Bricks };
    let sc = Scenario { family: None, seed: None, half_extent_m: 40.0, spawn: Spawn { north_m: 0.0, east_m: 0.0, yaw_rad: 0.0 }, goal_ned_m: None, obstacles: vec![wall] };
    let mut cam = Camera::new(CameraConfig::default()).unwrap();
    let mut depth = vec![0f32; 320 * 240];
    cam.render(&sc, &CameraPose { north_m: 0.0, east_m: 0.0, altitude_m: 1.5, yaw_rad: 0.0 }, None, Some(&mut depth));
    let centre = depth[120 * 320 + 160];
    assert!((centre - 9.5).abs() < 0.05, "centre depth {centre}");
    // Turned away from the wall: sky above the horizon, ground below.
    cam.render(&sc, &CameraPose { north_m: 0.0, east_m: 0.0, altitude_m: 1.5, yaw_rad: std::f32::consts::PI }, None, Some(&mut depth));
    assert_eq!(depth[10 * 320 + 160], CameraConfig::default().max_range_m);
    // Bottom row: slope (120 - 239.5) / f with f = 160 px at 90 deg; the ray meets the ground
    // 1.5 / slope m ahead, at a range of that times sqrt(1 + slope^2).
    let slope: f32 = 119.5 / 160.0;
    let want = 1.5 / slope * (1.0 + slope * slope).sqrt();
    let below = depth[239 * 320 + 160];
    assert!((below - want).abs() < 0.01, "ground depth {below}, want {want}");
}

#[test]
fn same_pose_renders_identical_frames_and_obstacles_change_the_image() {
    let sc = Scenario::generate(Family::Dense, 2);
    let mut sim = Sim::new(&sc, SimConfig::default()).unwrap();
    sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
    let mut a = vec![0u8; 320 * 240 * 3];
    let mut b = vec![0u8; 320 * 240 * 3];
    sim.render_rgb(&mut a);
    sim.render_rgb(&mut b);
    assert_eq!(a, b);
    let empty = Scenario { obstacles: vec![], ..sc.clone() };
    let mut sim2 = Sim::new(&empty, SimConfig::default()).unwrap();
    sim2.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
    sim2.render_rgb(&mut b);
    let differing = a.chunks(3).zip(b.chunks(3)).filter(|(x, y)| x != y).count();
    assert!(differing > 320 * 240 / 20, "only {differing} px differ");
}

#[test]
fn domain_randomisation_changes_the_look_by_seed_but_not_the_depth() {
    let sc = Scenario::generate(Family::Forest, 3);
    let mut cfg = SimConfig::default();
    cfg.camera.randomise = true;
    let mut sim = Sim::new(&sc, cfg).unwrap();
    sim.teleport(sc.spawn.north_m, sc.spawn.east_m, 1.5, sc.spawn.yaw_rad);
    let (mut a, mut b) = (vec![0u8; 320 * 240 * 3], vec![0u8; 320 * 240 * 3]);
    let (mut da, mut db) = (vec![0f32; 320 * 240], vec![0f32; 320 * 240]);
    sim.randomise_camera(1);
    sim.render_rgb_depth(&mut a, &mut da);
    sim.randomise_camera(2);
    sim.render_rgb_depth(&mut b, &mut db);
    assert_ne!(a, b);
    assert_eq!(da, db);
}
