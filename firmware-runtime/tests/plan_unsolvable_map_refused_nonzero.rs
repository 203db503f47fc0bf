//! A goal the known map walls off is refused before the network runs: `flightd plan` exits
//! non-zero with a message saying the goal is unreachable (A* on the same 12-heading lattice
//! decides it), prints no path and writes no picture. A learned planner cannot prove a goal
//! unreachable, so without this check an unsolvable request would look like a bad model.

mod plan_support;

use nav_core::raster::GridMap;
use plan_support::*;

#[test]
fn plan_unsolvable_map_refused_nonzero() {
    let model = planner_model();
    let dir = scratch("unsolvable");
    // A closed box (4 px thick walls) around the goal at (row 60, col 80).
    let mut grid = GridMap::new();
    grid.fill_rect_px(40, 60, 44, 100);
    grid.fill_rect_px(76, 60, 80, 100);
    grid.fill_rect_px(40, 60, 80, 64);
    grid.fill_rect_px(40, 96, 80, 100);
    let map = write_map(&dir, "boxed.png", &grid);
    let [gn, ge] = ned_args((60.0, 80.0));
    let [sn, se] = ned_args((10.0, 10.0));
    let run = flightd_plan(&dir, &["--map", map.to_str().unwrap(), "--start", &sn, &se, "--goal", &gn, &ge, "--model", model.to_str().unwrap()]);
    run.assert_refused(&["unreachable", "A*"]);
    assert!(!dir.join("plan.png").exists(), "no picture for a refused request");

    // Decided before the model is even looked at.
    let run = flightd_plan(&dir, &["--map", map.to_str().unwrap(), "--start", &sn, &se, "--goal", &gn, &ge, "--model", "/nonexistent/planner.onnx"]);
    run.assert_refused(&["unreachable"]);
}

#[test]
fn plan_walled_off_scenario_goal_refused_nonzero() {
    let dir = scratch("unsolvable_scenario");
    let scenario = vector("walled_goal.json");
    let run = flightd_plan(&dir, &["--scenario", scenario.to_str().unwrap(), "--model", planner_model().to_str().unwrap()]);
    run.assert_refused(&["unreachable"]);
}

/// A 2 m gap in the box: closed by 1.2 m of inflation on each side, open with 0.25 m.
#[test]
fn plan_gap_closed_by_margin_is_unreachable() {
    let model = planner_model();
    let dir = scratch("margin");
    let mut value: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(vector("walled_goal.json")).unwrap()).unwrap();
    // The box's south wall (north 8 m, east -14..-6 m) becomes two pieces with a 2 m gap at east -11..-9.
    let obstacles = value["obstacles"].as_array_mut().unwrap();
    let south = obstacles.iter().position(|o| o["footprint"]["x"] == 8.0 && o["footprint"]["y"] == -10.0).expect("south wall of the box");
    let mut west_piece = obstacles[south].clone();
    west_piece["footprint"]["y"] = (-12.625).into();
    west_piece["footprint"]["hy"] = 1.625.into();
    let mut east_piece = obstacles[south].clone();
    east_piece["footprint"]["y"] = (-7.375).into();
    east_piece["footprint"]["hy"] = 1.625.into();
    obstacles[south] = west_piece;
    obstacles.push(east_piece);
    let file = dir.join("gap.json");
    std::fs::write(&file, serde_json::to_string_pretty(&value).unwrap()).unwrap();

    let closed = flightd_plan(&dir, &["--scenario", file.to_str().unwrap(), "--margin-m", "1.2", "--model", model.to_str().unwrap()]);
    closed.assert_refused(&["unreachable", "--margin-m"]);
    let open = flightd_plan(&dir, &["--scenario", file.to_str().unwrap(), "--margin-m", "0.25", "--model", model.to_str().unwrap()]);
    assert!(!open.stderr.contains("unreachable"), "{}", open.stderr);
    let j = open.json();
    assert_eq!(j["reached"].as_bool().unwrap(), open.success, "{}", open.stderr);
    assert!(j["astar_steps"].as_u64().unwrap() > 0);
}
