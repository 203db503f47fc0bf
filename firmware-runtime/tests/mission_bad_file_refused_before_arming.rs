//! `flightd fly --mission FILE` refuses a mission it cannot fly before it opens the link: an
//! unknown field, a goal inside a known obstacle, a start off the known map and a goal the
//! known map walls off each end the run with exit 1 and a message naming the mission file and
//! the field, and not one datagram reaches the autopilot's port (so nothing that arms was
//! sent). A mission that fails only once airborne would leave a vehicle hovering with no path.

mod mission_support;

use std::net::UdpSocket;
use std::process::Command;
use std::time::Duration;

use mission_support::{scratch, write_scenario};

/// Runs `flightd fly --mission` with `mission` (TOML) against a UDP port standing in for the
/// autopilot; returns (exit code, stderr, datagrams the port received).
fn fly(name: &str, mission: &str, control: &str) -> (Option<i32>, String, usize) {
    let dir = scratch(name);
    write_scenario(&dir);
    let mission_path = dir.join("mission.toml");
    std::fs::write(&mission_path, mission).unwrap();
    let autopilot = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = autopilot.local_addr().unwrap().port();
    let config = dir.join("flightd.toml");
    std::fs::write(&config, format!("[link]\nendpoint = \"udpout:127.0.0.1:{port}\"\n[camera]\naddress = \"127.0.0.1:9\"\n[telemetry]\nlatency_json = \"\"\n[control]\n{control}")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_flightd"))
        .args(["fly", "--config", config.to_str().unwrap(), "--mission", mission_path.to_str().unwrap(), "--max-wall-s", "3"])
        .env("FLIGHTD_MODELS", "/nonexistent-models")
        .output()
        .unwrap();
    autopilot.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    let mut buf = [0u8; 512];
    let mut received = 0;
    while autopilot.recv(&mut buf).is_ok() {
        received += 1;
    }
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), received)
}

fn assert_refused(name: &str, mission: &str, want: &[&str]) {
    assert_refused_with(name, mission, "", want);
}

fn assert_refused_with(name: &str, mission: &str, control: &str, want: &[&str]) {
    let (code, stderr, received) = fly(name, mission, control);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("mission.toml"), "the file is not named: {stderr}");
    for w in want {
        assert!(stderr.contains(w), "{w:?} missing from: {stderr}");
    }
    assert!(stderr.contains("nothing was armed"), "{stderr}");
    assert_eq!(received, 0, "flightd sent {received} datagrams to the autopilot before refusing the mission");
}

const MAP: &str = "[known_map]\nscenario = \"world.json\"\n";

#[test]
fn mission_unknown_field_refused_before_arming() {
    assert_refused("unknown_field", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\ncruise_speed = 3.0\n{MAP}"), &["not a valid mission file", "cruise_speed"]);
    // A typo inside [known_map] too.
    assert_refused("unknown_map_field", "start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\n[known_map]\nscenario = \"world.json\"\nmargin = 1.0\n", &["margin"]);
}

#[test]
fn mission_goal_inside_known_obstacle_refused_before_arming() {
    assert_refused("goal_inside", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [5.0, 5.0]\n{MAP}"), &["goal_ned_m", "inside a known obstacle"]);
}

#[test]
fn mission_start_off_map_refused_before_arming() {
    assert_refused("start_off_map", &format!("start_ned_m = [500.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\n{MAP}"), &["start_ned_m", "off the known map"]);
}

#[test]
fn mission_unreachable_goal_refused_before_arming() {
    assert_refused("unreachable", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [10.0, -10.0]\n{MAP}"), &["goal_ned_m", "cannot be reached"]);
}

#[test]
fn mission_missing_scenario_and_bad_values_refused_before_arming() {
    assert_refused("no_scenario", "start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\n[known_map]\nscenario = \"nowhere.json\"\n", &["known_map.scenario", "nowhere.json"]);
    assert_refused("bad_radius", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\ngoal_radius_m = -1.0\n{MAP}"), &["goal_radius_m"]);
    // A good mission gets as far as the planner model (missing here): still refused, still before arming.
    assert_refused("no_model", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\n{MAP}"), &["planner model not found"]);
}

#[test]
fn mission_with_restart_after_flight_refused_before_arming() {
    assert_refused_with("restart", &format!("start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, 0.0]\n{MAP}"), "after_flight = \"restart\"\n", &["control.after_flight", "flown once"]);
}
