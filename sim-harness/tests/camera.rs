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

fn pole(north_m: f32, east_m: f32, r: f32) -> Obstacle {
    Obstacle { kind: ObstacleKind::Pole, known: false, footprint: Footprint::Circle { x: north_m, y: east_m, r }, bottom_m: 0.0, top_m: 5.0, colour: [90, 60, 40], texture: Texture::Plain }
}

fn scene(obstacles: Vec<Obstacle>) -> Scenario {
    Scenario { family: None, seed: None, half_extent_m: 40.0, spawn: Spawn { north_m: 0.0, east_m: 0.0, yaw_rad: 0.0 }, goal_ned_m: None, obstacles }
}

#[test]
fn eye_level_ranges_equal_the_depth_image_along_the_horizon() {
    // Two poles ahead, one left of the axis, one right; the horizontal ray at camera height is
    // the horizon row of the depth image (rows 119 and 120 straddle it: 0.5 px off level).
    let sc = scene(vec![pole(8.0, -2.0, 0.6), pole(15.0, 3.0, 1.0)]);
    let mut cam = Camera::new(CameraConfig::default()).unwrap();
    let pose = CameraPose { north_m: 0.0, east_m: 0.0, altitude_m: 1.5, yaw_rad: 0.0 };
    let mut depth = vec![0f32; 320 * 240];
    cam.render(&sc, &pose, None, Some(&mut depth));
    let mut ranges = vec![0f32; 320];
    cam.eye_level_ranges(&sc, &pose, &mut ranges);
    let max_r = CameraConfig::default().max_range_m;
    let mut hit_cols = 0;
    for c in 0..320 {
        let d = depth[120 * 320 + c];
        if ranges[c] < max_r {
            hit_cols += 1;
            // Depth runs along the pixel's ray, 0.5 px (0.18 deg) below level: equal to 1e-4.
            assert!((d - ranges[c]).abs() < 0.01 * ranges[c], "column {c}: eye-level {} vs depth {d}", ranges[c]);
        }
    }
    assert!(hit_cols > 20, "the poles cover only {hit_cols} columns");
    // 2 m left at 8 m: 14 deg left of the axis, column 160 - 160 tan(14 deg) = 120; nearest surface 7.65 m.
    assert!(ranges[110..130].iter().all(|r| (*r - 7.65).abs() < 0.4), "left pole not where it should be: {:?}", &ranges[100..140]);
}

#[test]
fn only_obstacles_in_view_and_not_hidden_are_marked_visible() {
    // 0: ahead; 1: directly behind 0 and smaller (hidden); 2: behind the camera; 3: far right, outside the 90 deg view.
    let sc = scene(vec![pole(6.0, 0.0, 1.0), pole(12.0, 0.0, 0.5), pole(-6.0, 0.0, 1.0), pole(1.0, 8.0, 0.5)]);
    let mut cam = Camera::new(CameraConfig::default()).unwrap();
    let mut seen = vec![false; 4];
    cam.mark_visible(&sc, &CameraPose { north_m: 0.0, east_m: 0.0, altitude_m: 1.5, yaw_rad: 0.0 }, &mut seen);
    assert_eq!(seen, vec![true, false, false, false]);
    // Turned right by 90 deg the fourth comes into view and the first leaves it.
    let mut seen = vec![false; 4];
    cam.mark_visible(&sc, &CameraPose { north_m: 0.0, east_m: 0.0, altitude_m: 1.5, yaw_rad: std::f32::consts::FRAC_PI_2 }, &mut seen);
    assert_eq!(seen, vec![false, false, false, true]);
}
