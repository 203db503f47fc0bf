//! Shared helpers of the `mission_*` tests: a per-test folder and a small walled world.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh folder for one test under the cargo target tmpdir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("mission").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A known rectangle of `kind` centred at (x, y) north, east (m), half sizes hx, hy (m).
pub fn rect(x: f32, y: f32, hx: f32, hy: f32, kind: &str) -> serde_json::Value {
    serde_json::json!({
        "kind": kind, "known": true,
        "footprint": {"shape": "rect", "x": x, "y": y, "hx": hx, "hy": hy, "yaw": 0.0},
        "bottom_m": 0.0, "top_m": 6.0, "colour": [150, 146, 140], "texture": "bricks"
    })
}

/// Writes `dir/world.json`: a 40 m walled arena with a known building at (5, 5) and a closed known box around (10, -10).
pub fn write_scenario(dir: &Path) {
    let mut obstacles = vec![
        rect(20.0, 0.0, 0.5, 20.5, "wall"),
        rect(-20.0, 0.0, 0.5, 20.5, "wall"),
        rect(0.0, 20.0, 20.5, 0.5, "wall"),
        rect(0.0, -20.0, 20.5, 0.5, "wall"),
        rect(5.0, 5.0, 2.0, 2.0, "building"),
    ];
    for (x, y, hx, hy) in [(14.0, -10.0, 0.3, 4.3), (6.0, -10.0, 0.3, 4.3), (10.0, -6.0, 4.3, 0.3), (10.0, -14.0, 4.3, 0.3)] {
        obstacles.push(rect(x, y, hx, hy, "wall"));
    }
    let s = serde_json::json!({
        "half_extent_m": 20.0,
        "spawn": {"north_m": -12.0, "east_m": 0.0, "yaw_rad": 0.0},
        "obstacles": obstacles,
    });
    std::fs::write(dir.join("world.json"), serde_json::to_string_pretty(&s).unwrap()).unwrap();
}

