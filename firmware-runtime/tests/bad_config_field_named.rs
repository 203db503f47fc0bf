//! A config error must name the field and what is allowed, so a wrong value is fixed before
//! flight instead of flying with a silently ignored or clamped setting.

use std::path::Path;

use firmware_runtime::config::{Config, ConfigError};

fn err(text: &str) -> String {
    Config::from_toml(Path::new("test.toml"), text).unwrap_err().to_string()
}

#[test]
fn bad_config_field_named() {
    let e = err("[control]\nloop_rate_hz = 12.0\n");
    assert!(e.contains("control.loop_rate_hz") && e.contains("whole number"), "{e}");
    let e = err("[control]\ncruise_speed_mps = -1.0\n");
    assert!(e.contains("control.cruise_speed_mps") && e.contains("(0, 5]"), "{e}");
    let e = err("[failsafe]\nheartbeat_timeout_s = 0.1\n");
    assert!(e.contains("failsafe.heartbeat_timeout_s") && e.contains("[1, 30]"), "{e}");
    let e = err("[link]\nendpoint = \"tcp:1.2.3.4\"\n");
    assert!(e.contains("link.endpoint") && e.contains("udpin:HOST:PORT"), "{e}");
    let e = err("[link]\nsystem_id = 0\n");
    assert!(e.contains("link.system_id") && e.contains("1..=255"), "{e}");
    let e = err("[models]\ninference_threads = 0\n");
    assert!(e.contains("models.inference_threads") && e.contains("1..=64"), "{e}");
    let e = err("[control]\ntakeoff_altitude_m = 1.0\nrest_height_m = 0.9\n");
    assert!(e.contains("control.rest_height_m") && e.contains("below control.takeoff_altitude_m"), "{e}");
    let e = err("[control]\nrest_height_m = -0.1\n");
    assert!(e.contains("control.rest_height_m") && e.contains("[0, 2]"), "{e}");
    let e = err("[camera]\nsource = \"replay\"\n");
    assert!(e.contains("camera.replay_dir"), "{e}");
    // Unknown fields and wrong types are named by the TOML parser.
    let e = err("[control]\nloop_rate = 15.0\n");
    assert!(e.contains("loop_rate"), "{e}");
    let e = err("[control]\ntakeoff_altitude_m = \"high\"\n");
    assert!(e.contains("takeoff_altitude_m"), "{e}");
    let e = err("speed = 2\n");
    assert!(e.contains("speed"), "{e}");
    assert!(matches!(Config::from_toml(Path::new("t.toml"), "[control]\nclock = \"sundial\"\n"), Err(ConfigError::Parse { .. })));
}

#[test]
fn empty_config_is_the_sitl_default() {
    let c = Config::from_toml(Path::new("t.toml"), "").unwrap();
    assert_eq!(c, Config::default());
    assert_eq!(c.link.endpoint, "udpin:0.0.0.0:14540");
    assert_eq!(c.decision_every_ticks(), 6);
}

#[test]
fn example_config_is_the_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("flightd.example.toml");
    assert_eq!(Config::load(&path).unwrap(), Config::default(), "flightd.example.toml drifted from Config::default()");
}
