//! GIVEN a mission flown by the controller (`Controller::with_mission`), WHEN the policy finds
//! every action acceptable, THEN the navigator's path actions fly the vehicle along the path
//! (waypoint notices with index and total), the goal lands it, and the map position is
//! `start_ned_m` + the local displacement since take-off whatever the autopilot's local origin;
//! WHEN the policy rejects the path action, THEN it takes over (notice) and flies its own
//! acceptable action; WHEN `max_duration_s` runs out, THEN it lands with a timeout notice.
//! These are the decisions a mission flight is made of; the hil-test flies them in the SITL.

mod common;

use common::{flight_config, DT};
use firmware_runtime::control::flight::{Controller, Notice, Phase};
use firmware_runtime::control::mission::{MissionFlight, MissionNotice};
use firmware_runtime::control::ports::{AutopilotCommand, AutopilotEvent, AutopilotHeartbeat};
use nav_core::mission::NavConfig;

/// A PX4-like autopilot flying the body setpoints kinematically, its local origin elsewhere.
struct Kinematic {
    base_mode: u8,
    custom_mode: u32,
    origin: (f32, f32),
    pos: (f32, f32),
    down_m: f32,
    yaw: f32,
    setpoints: u32,
}

impl Kinematic {
    fn events(&self) -> Vec<AutopilotEvent> {
        vec![
            AutopilotEvent::Heartbeat(AutopilotHeartbeat { system_id: 1, component_id: 1, base_mode: self.base_mode, custom_mode: self.custom_mode }),
            AutopilotEvent::LocalPosition { north_m: self.origin.0 + self.pos.0, east_m: self.origin.1 + self.pos.1, down_m: self.down_m },
            AutopilotEvent::Yaw { yaw_rad: self.yaw },
        ]
    }
}

fn tick(ctl: &mut Controller, ap: &mut Kinematic, t: f64, notices: &mut Vec<Notice>) {
    ctl.observe(t, &ap.events());
    ctl.note_frame(t);
    let out = ctl.outputs(t);
    if let Some(sp) = out.setpoint {
        ap.setpoints += 1;
        let b = sp.body;
        let dt = DT as f32;
        ap.yaw += b.yaw_rate_rps * dt;
        ap.pos.0 += b.forward_mps * ap.yaw.cos() * dt;
        ap.pos.1 += b.forward_mps * ap.yaw.sin() * dt;
        ap.down_m += b.down_mps * dt;
    }
    match out.command {
        Some(AutopilotCommand::SetOffboard) if ap.setpoints >= 15 => ap.custom_mode = 6 << 16,
        Some(AutopilotCommand::Arm) => ap.base_mode |= 128,
        Some(AutopilotCommand::Land) => ap.custom_mode = (4 << 16) | (6 << 24),
        _ => {}
    }
    while let Some(n) = ctl.take_notice() {
        notices.push(n);
    }
}

fn mission(path: &[(f32, f32)], max_s: f64) -> Controller {
    let goal = *path.last().unwrap();
    Controller::with_mission(flight_config(), MissionFlight::new(NavConfig::default(), path[0], goal, path, max_s, 0).unwrap())
}

fn autopilot() -> Kinematic {
    Kinematic { base_mode: 1, custom_mode: 3 << 16, origin: (100.0, -40.0), pos: (0.0, 0.0), down_m: 0.0, yaw: 0.0, setpoints: 0 }
}

/// Flies until `until` or `seconds`; the policy's Q-values each decision come from `q`.
fn fly(ctl: &mut Controller, ap: &mut Kinematic, seconds: f64, q: impl Fn(&Controller) -> [f32; 5], until: impl Fn(&Controller) -> bool) -> Vec<Notice> {
    let mut notices = Vec::new();
    let (mut t, mut avoid_ticks) = (0.0, 0u32);
    while t < seconds && !until(ctl) {
        tick(ctl, ap, t, &mut notices);
        if ctl.phase() == Phase::Avoid {
            if avoid_ticks % 6 == 0 {
                ctl.on_q(&q(ctl));
            }
            avoid_ticks += 1;
        }
        t += DT;
    }
    notices
}

#[test]
fn mission_follows_path_and_lands_at_goal() {
    let path = [(-10.0, 5.0), (-10.0, 15.0), (0.0, 15.0)];
    let mut ctl = mission(&path, 120.0);
    let mut ap = autopilot();
    let notices = fly(&mut ctl, &mut ap, 60.0, |_| [1.0; 5], |c| c.phase() == Phase::Land);
    assert_eq!(ctl.phase(), Phase::Land, "{notices:?}");
    let stats = ctl.mission_stats().unwrap();
    assert!(stats.goal_reached && stats.final_goal_distance_m <= 2.0, "{stats:?}");
    assert_eq!(stats.takeovers, 0);
    // The map position: start + displacement, although the local origin is at (100, -40).
    let (n, e) = ctl.mission().unwrap().map_position().unwrap();
    assert!(((n - path[0].0) - ap.pos.0).abs() < 1e-3 && ((e - path[0].1) - ap.pos.1).abs() < 1e-3);
    assert!(((n - 0.0).powi(2) + (e - 15.0).powi(2)).sqrt() <= 2.5, "landing at ({n}, {e})");
    assert!(notices.contains(&Notice::Mission(MissionNotice::Waypoint { index: 1, total: 3 })), "{notices:?}");
    let goal = notices.iter().position(|n| *n == Notice::Mission(MissionNotice::GoalReached)).expect("goal notice");
    let land = notices.iter().position(|n| *n == Notice::Land).expect("land notice");
    assert!(goal < land, "{notices:?}");
    assert!(stats.flown_path_m > 15.0 && stats.flown_path_m < 40.0, "{stats:?}");
}

#[test]
fn mission_rejected_path_action_is_taken_over() {
    let path = [(0.0, 0.0), (30.0, 0.0)];
    let mut ctl = mission(&path, 120.0);
    let mut ap = autopilot();
    // The policy finds only hard-left turns (action 4) safe.
    let notices = fly(&mut ctl, &mut ap, 20.0, |_| [0.0, 0.0, 0.0, 0.0, 100.0], |c| c.mission_stats().is_some_and(|s| s.decisions >= 5));
    assert!(notices.contains(&Notice::Mission(MissionNotice::Takeover)), "{notices:?}");
    assert_eq!(ctl.held_action(), Some(4));
    assert_eq!(ctl.mission_stats().unwrap().takeovers, 1);
}

#[test]
fn mission_timeout_lands_with_a_warning() {
    let path = [(0.0, 0.0), (300.0, 0.0)];
    let mut ctl = mission(&path, 3.0);
    let mut ap = autopilot();
    let notices = fly(&mut ctl, &mut ap, 60.0, |_| [1.0; 5], |c| c.phase() == Phase::Land);
    assert_eq!(ctl.phase(), Phase::Land);
    assert!(ctl.mission_stats().unwrap().timed_out);
    assert!(notices.contains(&Notice::Mission(MissionNotice::Timeout)), "{notices:?}");
    assert_eq!(Notice::Mission(MissionNotice::Timeout).text().as_str(), "flightd: mission timeout, landing");
    assert_eq!(Notice::Mission(MissionNotice::Replanned(17)).text().as_str(), "flightd: re-planned: 17 waypoints");
    assert_eq!(Notice::Mission(MissionNotice::Waypoint { index: 3, total: 12 }).text().as_str(), "flightd: waypoint 3/12 reached");
}

/// A mission whose path lies straight behind the vehicle (it faces north, the path runs south),
/// flown up to the avoid phase: the controller, the autopilot and the tick time.
fn path_behind_at_avoid() -> (Controller, Kinematic, f64) {
    let path = [(0.0, 0.0), (-30.0, 0.0)];
    let mut ctl = mission(&path, 120.0);
    let mut ap = autopilot();
    let mut notices = Vec::new();
    let mut t = 0.0;
    while ctl.phase() != Phase::Avoid {
        tick(&mut ctl, &mut ap, t, &mut notices);
        t += DT;
    }
    (ctl, ap, t)
}

/// One policy decision with every action acceptable, taken in at tick time `t`.
fn decide_all_acceptable(ctl: &mut Controller, ap: &Kinematic, t: f64) {
    ctl.on_q(&[1.0; 5]);
    ctl.observe(t, &ap.events());
    ctl.note_frame(t);
}

#[test]
fn mission_turn_in_place_is_flown_at_zero_forward_speed() {
    let (mut ctl, ap, t) = path_behind_at_avoid();
    decide_all_acceptable(&mut ctl, &ap, t);
    let body = ctl.outputs(t).setpoint.expect("a setpoint").body;
    assert_eq!(body.forward_mps, 0.0, "{body:?}");
    assert!(body.yaw_rate_rps.abs() > 0.0, "{body:?}");
}

#[test]
fn feature_window_restarts_from_the_latest_frame_after_a_turn_in_place() {
    // The path lies behind the vehicle: the first decision turns in place. The window held two
    // frames of features before it; the frame after the turn must fill the whole window (as at a
    // flight's start), not slide in beside hover-turn frames the policy never saw in training.
    let (mut ctl, ap, t) = path_behind_at_avoid();
    let feat = |v: f32| [v; nav_core::avoid::FEATURES];
    assert!(ctl.on_features(&feat(1.0)).is_some());
    let before = *ctl.on_features(&feat(2.0)).expect("a full window");
    assert!(before.iter().any(|f| f[0] == 1.0) && before.iter().any(|f| f[0] == 2.0), "frames slide in before the turn");
    decide_all_acceptable(&mut ctl, &ap, t);
    assert_eq!(ctl.outputs(t).setpoint.expect("a setpoint").body.forward_mps, 0.0, "the decision turns in place");
    let after = *ctl.on_features(&feat(3.0)).expect("a full window");
    assert!(after.iter().all(|f| f.iter().all(|&v| v == 3.0)), "after a turn in place the window holds the latest frame only");
}
