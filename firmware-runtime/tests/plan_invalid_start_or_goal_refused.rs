//! A start or goal that cannot be planned from or to (outside the map frame, inside a known
//! obstacle after inflation, missing, not a number) and a map that cannot be read are refused
//! with exit 1 and a message that names the point, the obstacle or file, and the fix, before
//! any model is loaded; nothing panics. Planning from inside a building would otherwise
//! produce a path that starts with a collision.

mod plan_support;

use nav_core::raster::GridMap;
use plan_support::*;

fn boxed_map(dir: &std::path::Path) -> String {
    let mut grid = GridMap::new();
    grid.fill_rect_px(50, 70, 70, 90);
    write_map(dir, "map.png", &grid).to_str().unwrap().to_string()
}

#[test]
fn plan_start_inside_obstacle_refused() {
    let dir = scratch("start_inside");
    let map = boxed_map(&dir);
    let [sn, se] = ned_args((60.0, 80.0));
    let run = flightd_plan(&dir, &["--map", &map, "--start", &sn, &se, "--goal", "0", "30", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["start", "inside", "occupied", "map.png", "move the start"]);

    // In a scenario the message names the obstacle and the margin.
    let scenario = vector("wall_with_gap.json");
    let run = flightd_plan(&dir, &["--scenario", scenario.to_str().unwrap(), "--start", "0.8", "0", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["start", "obstacles[4] (building)", "inflated by 0.5 m", "--margin-m"]);
}

#[test]
fn plan_goal_inside_obstacle_refused() {
    let dir = scratch("goal_inside");
    let map = boxed_map(&dir);
    let [gn, ge] = ned_args((55.0, 75.0));
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30", "--goal", &gn, &ge, "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["goal", "inside", "move the goal"]);
    let scenario = vector("wall_with_gap.json");
    let run = flightd_plan(&dir, &["--scenario", scenario.to_str().unwrap(), "--goal", "-10", "10", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["goal", "obstacles[5] (box)"]);
}

#[test]
fn plan_start_outside_map_refused() {
    let dir = scratch("start_outside");
    let map = boxed_map(&dir);
    // The picture map at 0.5 m/px around (0, 0) covers north -30..30 m, east -40..40 m.
    let run = flightd_plan(&dir, &["--map", &map, "--start", "35", "0", "--goal", "0", "30", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["start (north 35 m, east 0 m) lies outside the map", "north -30.00..30.00 m", "east -40.00..40.00 m", "--m-per-px"]);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30", "--goal", "0", "-40.5", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["goal", "outside the map"]);
    // A wider frame takes it in.
    let run = flightd_plan(&dir, &["--map", &map, "--start", "35", "0", "--goal", "0", "30", "--m-per-px", "1.0", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["planner model not found", "--model"]);
    // Scenario: the default frame holds the arena; far outside it is refused.
    let scenario = vector("wall_with_gap.json");
    let run = flightd_plan(&dir, &["--scenario", scenario.to_str().unwrap(), "--start", "-100", "0", "--model", "/nonexistent.onnx"]);
    run.assert_refused(&["start", "outside the map"]);
}

#[test]
fn plan_missing_or_malformed_input_refused() {
    let dir = scratch("malformed");
    let map = boxed_map(&dir);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30"]);
    run.assert_refused(&["no goal given", "--goal NORTH_M EAST_M"]);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "nan", "0", "--goal", "0", "30"]);
    run.assert_refused(&["--start", "finite"]);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30", "--goal", "0", "30", "--margin-m", "0.5"]);
    run.assert_refused(&["--margin-m", "--scenario footprints only"]);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30", "--goal", "0", "30", "--m-per-px", "0"]);
    run.assert_refused(&["--m-per-px", "> 0"]);
    let run = flightd_plan(&dir, &["--map", &map, "--start", "0", "-30", "--goal", "0", "30", "--rules", "masked"]);
    assert!(!run.success && !run.stderr.contains("panicked"), "{}", run.stderr);
    assert!(run.stderr.contains("--rules") && run.stderr.contains("\"masked\"") && run.stderr.contains("all"), "{}", run.stderr);

    // A picture of the wrong size names the size the planner needs.
    let small = dir.join("small.png");
    firmware_runtime::plan::picture::write_png(&small, 100, 100, png::ColorType::Grayscale, &[255; 100 * 100]).unwrap();
    let run = flightd_plan(&dir, &["--map", small.to_str().unwrap(), "--start", "0", "0", "--goal", "1", "1"]);
    run.assert_refused(&["small.png", "100 x 100 px", "160 x 120"]);
    let run = flightd_plan(&dir, &["--map", dir.join("none.png").to_str().unwrap(), "--start", "0", "0", "--goal", "1", "1"]);
    run.assert_refused(&["none.png"]);

    // A scenario with a misspelt field names it.
    let bad = dir.join("bad.json");
    let text = std::fs::read_to_string(vector("wall_with_gap.json")).unwrap().replacen("\"texture\"", "\"textur\"", 1);
    std::fs::write(&bad, text).unwrap();
    let run = flightd_plan(&dir, &["--scenario", bad.to_str().unwrap()]);
    run.assert_refused(&["bad.json", "textur"]);
    // Neither map: clap's own usage error (exit 2), still no panic.
    let run = flightd_plan(&dir, &["--start", "0", "0", "--goal", "1", "1"]);
    assert!(!run.success && !run.stderr.contains("panicked"), "{}", run.stderr);
}
