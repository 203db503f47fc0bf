//! On a solvable known map, `flightd plan` validates the request, runs the planner network in
//! tract on the [1, 5, 3, 120, 160] window, and either reaches the goal (exit 0) or reports
//! honestly that it did not (exit 1, `"reached": false`), printing a well-formed path in both
//! cases: every waypoint one 7 px heading step from the last, none crossing a known obstacle,
//! metres and pixels in agreement. The untrained test model usually does not reach the goal,
//! so reaching is asserted only with a shipped model (`onnx-models/planner.onnx`), and the
//! rollout itself (window order, transition, stopping) is checked with an A* oracle in place
//! of the network.

mod plan_support;

use std::path::Path;

use firmware_runtime::plan::model::PlannerNet;
use firmware_runtime::plan::rollout::{greedy_rollout, HeadingQ, Outcome, OBS_LEN, PLAN_WINDOW};
use firmware_runtime::plan::{prepare, PlanCmdError};
use nav_core::plan::{heading_delta, PlanRules, GOAL_RADIUS_PX, HEADINGS, STEP_PX};
use nav_core::raster::{GridMap, MapFrame, MAP_H, MAP_W};
use plan_support::*;

/// A wall down the middle from the north edge, open in the south: the straight line from
/// start (row 60, col 20) to goal (row 60, col 140) is blocked, a detour exists.
fn wall_with_gap() -> GridMap {
    let mut g = GridMap::new();
    g.fill_rect_px(0, 78, 90, 84);
    g
}

fn f32s(v: &serde_json::Value) -> Vec<[f32; 2]> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|p| [p[0].as_f64().unwrap() as f32, p[1].as_f64().unwrap() as f32])
        .collect()
}

/// Checks the printed plan against the map it was planned on; returns `reached`.
fn check_report(run: &Run, grid: &GridMap, frame: &MapFrame, start_px: (f32, f32), goal_ned_m: [f32; 2], max_steps: usize) -> bool {
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
    let j = run.json();
    let reached = j["reached"].as_bool().expect("reached is a bool");
    assert_eq!(run.success, reached, "exit 0 exactly when the goal was reached; stderr:\n{}", run.stderr);
    if !reached {
        assert_eq!(run.code, Some(1));
        assert!(run.stderr.contains("did not reach the goal"), "{}", run.stderr);
    }
    let steps = j["steps"].as_u64().unwrap() as usize;
    let astar_steps = j["astar_steps"].as_u64().unwrap() as usize;
    assert!((1..=max_steps).contains(&steps), "steps {steps}");
    assert!(astar_steps >= 1);
    assert!(j["planning_ms"].as_f64().unwrap() > 0.0, "tract ran: {j}");
    assert!((j["m_per_px"].as_f64().unwrap() as f32 - frame.m_per_px).abs() < 1e-6);
    assert!(j["model"].as_str().unwrap().ends_with(".onnx"));
    let px = f32s(&j["waypoints_px"]);
    let ned = f32s(&j["waypoints_ned_m"]);
    let headings: Vec<usize> = j["headings"].as_array().unwrap().iter().map(|h| h.as_u64().unwrap() as usize).collect();
    assert_eq!(px.len(), ned.len());
    assert_eq!(px.len(), headings.len() + 1, "one waypoint per step that moved, plus the start");
    assert!((px[0][0] - start_px.0).abs() < 1e-3 && (px[0][1] - start_px.1).abs() < 1e-3, "path starts at the start: {:?}", px[0]);
    for (p, n) in px.iter().zip(&ned) {
        let (north, east) = frame.to_m(p[0], p[1]);
        assert!((north - n[0]).abs() < 1e-3 && (east - n[1]).abs() < 1e-3, "px {p:?} is NED ({north}, {east}), printed {n:?}");
    }
    for (w, &k) in px.windows(2).zip(&headings) {
        assert!(k < HEADINGS);
        let (dr, dc) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let (hr, hc) = heading_delta(k);
        assert!((dr - hr).abs() < 1e-3 && (dc - hc).abs() < 1e-3, "step {w:?} is not heading {k}");
        assert!(((dr * dr + dc * dc).sqrt() - STEP_PX).abs() < 1e-3, "waypoints one 7 px step apart: {w:?}");
        assert!(grid.segment_free((w[0][0], w[0][1]), (w[1][0], w[1][1])), "step {w:?} crosses a known obstacle");
    }
    let goal_px = frame.to_px(goal_ned_m[0], goal_ned_m[1]);
    let last = px[px.len() - 1];
    let to_goal = ((last[0] - goal_px.0).powi(2) + (last[1] - goal_px.1).powi(2)).sqrt();
    match j["outcome"].as_str().unwrap() {
        "reached" => assert!(reached && to_goal <= GOAL_RADIUS_PX + 1e-3),
        "collided" => assert!(!reached && steps == headings.len() + 1, "the colliding step is counted, not drawn"),
        "max_steps" => assert!(!reached && steps == max_steps && headings.len() == max_steps),
        other => panic!("outcome {other}"),
    }
    reached
}

#[test]
fn plan_solvable_map_reaches_goal_or_reports() {
    let model = planner_model();
    let dir = scratch("solvable");
    let grid = wall_with_gap();
    let map = write_map(&dir, "map.png", &grid);
    let run = flightd_plan(
        &dir,
        &["--map", map.to_str().unwrap(), "--start", "0", "-30", "--goal", "0", "30", "--model", model.to_str().unwrap(), "--png", "out.png"],
    );
    let reached = check_report(&run, &grid, &frame(), (60.0, 20.0), [0.0, 30.0], 100);
    // Straight line: ceil((120 - 5) / 7) = 17 steps; the wall forces a longer path.
    assert!(run.json()["astar_steps"].as_u64().unwrap() > 17);
    assert_eq!(png_size(&dir.join("out.png")), (640, 480), "the picture is written whether or not the goal was reached");
    eprintln!("untrained test model, wall map: reached = {reached}, {} after {} steps", run.json()["outcome"], run.json()["steps"]);

    // An open map from another start: the untrained model walks further before it stops, so
    // more of its steps are checked.
    let open = GridMap::new();
    let map = write_map(&dir, "open.png", &open);
    let run = flightd_plan(
        &dir,
        &["--map", map.to_str().unwrap(), "--start", "20", "-30", "--goal", "0", "30", "--model", model.to_str().unwrap(), "--png", "open.png.out.png"],
    );
    let reached = check_report(&run, &open, &frame(), (20.0, 20.0), [0.0, 30.0], 100);
    eprintln!("untrained test model, open map: reached = {reached}, {} after {} steps", run.json()["outcome"], run.json()["steps"]);

    // Without --png nothing is written: the working directory holds what it held before.
    let quiet = scratch("no-png");
    let map = write_map(&quiet, "open.png", &open);
    let before: Vec<_> = std::fs::read_dir(&quiet).unwrap().map(|e| e.unwrap().file_name()).collect();
    let run = flightd_plan(&quiet, &["--map", map.to_str().unwrap(), "--start", "20", "-30", "--goal", "0", "30", "--model", model.to_str().unwrap()]);
    assert!(run.json()["png"].is_null(), "{}", run.stdout);
    let after: Vec<_> = std::fs::read_dir(&quiet).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(before, after, "flightd plan without --png wrote into its working directory");
}

#[test]
fn plan_scenario_known_obstacles_form_the_map() {
    let model = planner_model();
    let dir = scratch("scenario");
    let scenario = vector("wall_with_gap.json");
    let args = parse_args(&["--scenario", scenario.to_str().unwrap()]);
    let problem = prepare(&args).unwrap_or_else(|e| panic!("{e}"));
    // Defaults: the whole 20 m arena (walls to 20.5 m) in 120 rows; start = spawn, goal = goal_ned_m.
    let frame = problem.map.frame;
    assert!((frame.m_per_px - 42.0 / 120.0).abs() < 1e-6);
    assert_eq!(problem.start_ned_m, [-12.0, -10.0]);
    assert_eq!(problem.goal_ned_m, [12.0, -10.0]);
    let occupied = |n: f32, e: f32| {
        let (r, c) = frame.to_px(n, e);
        problem.map.grid.occupied(r as i32, c as i32)
    };
    assert!(occupied(0.0, -3.0), "known building rasterised");
    assert!(occupied(0.9, 5.0), "inflated by the 0.5 m default margin (0.5 m half width + 0.4 m)");
    assert!(occupied(20.0, 0.0) && occupied(0.0, -20.0), "boundary walls are known");
    assert!(!occupied(6.0, -10.0) && !occupied(-5.0, -10.0), "unknown trunk and pole are not on the map");
    assert!(problem.astar_steps > 12, "A* goes round the wall's east end: {}", problem.astar_steps);

    let run = flightd_plan(&dir, &["--scenario", scenario.to_str().unwrap(), "--model", model.to_str().unwrap(), "--png", "scenario.png"]);
    check_report(&run, &problem.map.grid, &frame, problem.start_px, problem.goal_ned_m, 100);
    assert_eq!(run.json()["astar_steps"].as_u64().unwrap() as usize, problem.astar_steps);

    // The same scenario as TOML gives the same map.
    let value: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&scenario).unwrap()).unwrap();
    let mut value = value;
    value.as_object_mut().unwrap().retain(|_, v| !v.is_null());
    let toml_file = dir.join("wall_with_gap.toml");
    std::fs::write(&toml_file, toml::to_string(&value).unwrap()).unwrap();
    let from_toml = prepare(&parse_args(&["--scenario", toml_file.to_str().unwrap()])).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(from_toml.map.grid, problem.map.grid);
}

/// Stands in for the network: the A* heading of each step gets the largest Q. Records every
/// window it is shown.
struct Oracle {
    actions: Vec<usize>,
    windows: Vec<Vec<f32>>,
}

impl HeadingQ for Oracle {
    fn q(&mut self, window: &[f32], step: usize) -> Result<[f32; HEADINGS], PlanCmdError> {
        self.windows.push(window.to_vec());
        let mut q = [0.0; HEADINGS];
        q[self.actions[step]] = 1.0;
        Ok(q)
    }
    fn model(&self) -> &Path {
        Path::new("oracle")
    }
}

#[test]
fn plan_rollout_follows_the_argmax_heading_with_training_window() {
    let dir = scratch("oracle");
    let map = write_map(&dir, "map.png", &wall_with_gap());
    let problem = prepare(&parse_args(&["--map", map.to_str().unwrap(), "--start", "0", "-30", "--goal", "0", "30"])).unwrap();
    let path = nav_core::plan::astar(&problem.map.grid, problem.start_px, problem.goal_px).unwrap();
    let mut oracle = Oracle { actions: path.actions.clone(), windows: vec![] };
    let roll = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 100, PlanRules::NONE, &mut oracle).unwrap();
    assert_eq!(roll.outcome, Outcome::Reached);
    assert_eq!(roll.steps, problem.astar_steps);
    assert_eq!(roll.positions_px, path.positions);
    assert_eq!(roll.headings, path.actions);

    // Window: [5, 3, 120, 160] oldest first, filled with the first observation at the start.
    let w = &oracle.windows;
    assert_eq!(w.len(), roll.steps);
    assert!(w.iter().all(|x| x.len() == PLAN_WINDOW * OBS_LEN));
    let frame_of = |x: &Vec<f32>, i: usize| x[i * OBS_LEN..(i + 1) * OBS_LEN].to_vec();
    for i in 1..PLAN_WINDOW {
        assert_eq!(frame_of(&w[0], i), frame_of(&w[0], 0), "first window = 5 copies of the first observation");
    }
    let plane = MAP_H * MAP_W;
    let pos_mark = |obs: &[f32], p: (f32, f32)| obs[2 * plane + p.0 as usize * MAP_W + p.1 as usize];
    let newest = frame_of(&w[1], PLAN_WINDOW - 1);
    assert_eq!(pos_mark(&newest, roll.positions_px[1]), 1.0, "newest observation marks the position after step 1");
    assert_eq!(frame_of(&w[1], 0), frame_of(&w[0], 0), "older entries keep the first observation");
    assert_eq!(frame_of(&w[2], PLAN_WINDOW - 2), newest, "and the window shifts by one per step");
    let goal = problem.goal_px;
    assert_eq!(newest[plane + goal.0 as usize * MAP_W + goal.1 as usize], 1.0, "goal channel");
    assert_eq!(newest[10 * MAP_W + 80], 1.0, "obstacle channel");

    // A step budget shorter than the path stops with max_steps.
    let mut oracle = Oracle { actions: path.actions.clone(), windows: vec![] };
    let short = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 3, PlanRules::NONE, &mut oracle).unwrap();
    assert_eq!((short.outcome, short.steps, short.positions_px.len()), (Outcome::MaxSteps, 3, 4));
}

#[test]
fn plan_network_runs_on_a_window_of_five_maps() {
    let mut planner = PlannerNet::load(&planner_model()).unwrap_or_else(|e| panic!("{e}"));
    let q = planner.q(&vec![0.0; PLAN_WINDOW * OBS_LEN], 0).unwrap();
    assert!(q.iter().all(|v| v.is_finite()), "{q:?}");
    // No state between runs: a window scores the same before and after another window.
    let window_a: Vec<f32> = (0..PLAN_WINDOW * OBS_LEN).map(|i| ((i * 7919) % 13 == 0) as u8 as f32).collect();
    let window_b: Vec<f32> = (0..PLAN_WINDOW * OBS_LEN).map(|i| ((i * 104729) % 11 == 0) as u8 as f32).collect();
    let first = planner.q(&window_a, 0).unwrap();
    let other = planner.q(&window_b, 1).unwrap();
    let again = planner.q(&window_a, 2).unwrap();
    assert_ne!(first, other, "two different windows should score differently");
    assert_eq!(first, again, "the LSTM state leaked from one run into the next (first {first:?}, other {other:?})");
    let wrong = planner.q(&vec![0.0; OBS_LEN], 0);
    assert!(wrong.is_err(), "a wrong-sized window is an error, not a panic");
}

/// Records the Q-values of every decision of the network it wraps.
struct Recorded<'a> {
    net: &'a mut PlannerNet,
    qs: Vec<[f32; HEADINGS]>,
}

impl HeadingQ for Recorded<'_> {
    fn q(&mut self, window: &[f32], step: usize) -> Result<[f32; HEADINGS], PlanCmdError> {
        let q = self.net.q(window, step)?;
        self.qs.push(q);
        Ok(q)
    }
    fn model(&self) -> &Path {
        self.net.model()
    }
}

/// Flies `window` and `stream` (the two forms of one planner) over the same map; asserts the
/// same path and the same Q at every decision, and returns the path's outcome.
fn same_rollout(window: &Path, stream: &Path, max_steps: usize) -> Outcome {
    let dir = scratch(&format!("stream-{}", window.parent().and_then(|p| p.file_name()).and_then(|n| n.to_str()).unwrap_or("x")));
    let map = write_map(&dir, "map.png", &wall_with_gap());
    let problem = prepare(&parse_args(&["--map", map.to_str().unwrap(), "--start", "0", "-30", "--goal", "0", "30"])).unwrap();
    let mut w = PlannerNet::load(window).unwrap_or_else(|e| panic!("{e}"));
    let mut s = PlannerNet::load(stream).unwrap_or_else(|e| panic!("{e}"));
    assert!(!w.is_stream() && s.is_stream());
    let mut rw = Recorded { net: &mut w, qs: vec![] };
    let a = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, max_steps, PlanRules::ALL, &mut rw).unwrap();
    let qw = rw.qs;
    let mut rs = Recorded { net: &mut s, qs: vec![] };
    let b = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, max_steps, PlanRules::ALL, &mut rs).unwrap();
    assert_eq!((&a.headings, a.outcome), (&b.headings, b.outcome), "window and stream planners flew different paths");
    assert_eq!(qw.len(), rs.qs.len());
    assert!(qw.len() >= 8, "too short a rollout to compare ({} decisions)", qw.len());
    for (k, (x, y)) in qw.iter().zip(&rs.qs).enumerate() {
        let d = x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0f32, f32::max);
        assert!(d <= 1e-4, "decision {k}: window Q {x:?}, stream Q {y:?} (max |diff| {d:e})");
    }
    // and a second rollout on the same net starts afresh (step 0 resets the carried state)
    let again = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, max_steps, PlanRules::ALL, &mut s).unwrap();
    assert_eq!(again.headings, b.headings);
    b.outcome
}

/// `planner_stream.onnx` carries the LSTM state of the windows in flight instead of re-running
/// the window: it must score every decision as `planner.onnx` does, on the test models (a
/// path of untrained choices) and on the shipped ones.
#[test]
fn streaming_planner_gives_the_window_planners_q_at_every_decision() {
    same_rollout(&planner_model(), &planner_stream_model(), 24);
    let shipped = firmware_runtime::config::workspace_root().join("onnx-models");
    let outcome = same_rollout(&shipped.join("planner.onnx"), &shipped.join("planner_stream.onnx"), 100);
    assert_eq!(outcome, Outcome::Reached, "the shipped planner reaches the goal round the wall");
}

/// The streaming planner's state belongs to one rollout: a call that does not continue it is
/// an error naming both steps, never a silently wrong Q.
#[test]
fn streaming_planner_refuses_a_step_that_skips_its_rollout() {
    let mut s = PlannerNet::load(&planner_stream_model()).unwrap_or_else(|e| panic!("{e}"));
    let w = vec![0.0; PLAN_WINDOW * OBS_LEN];
    s.q(&w, 0).unwrap();
    s.q(&w, 1).unwrap();
    let err = s.q(&w, 3).unwrap_err().to_string();
    assert!(err.contains("step 3") && err.contains("step 2") && err.contains("planner_stream.onnx"), "{err}");
    assert!(s.q(&w, 0).is_ok(), "step 0 starts a new rollout");
    assert!(s.q(&vec![0.0; OBS_LEN], 1).is_err(), "a wrong-sized window is an error, not a panic");
}

/// The shipped planner (onnx-models/planner.onnx) flies round a wall to the goal.
#[test]
fn plan_trained_model_reaches_goal_on_a_simple_map() {
    let model = firmware_runtime::config::workspace_root().join("onnx-models/planner.onnx");
    assert!(model.exists(), "{} missing: export the trained planner with `python -m train export --init checkpoint ...`", model.display());
    let dir = scratch("trained");
    let mut grid = GridMap::new();
    grid.fill_rect_px(10, 70, 30, 90);
    let map = write_map(&dir, "map.png", &grid);
    let run = flightd_plan(&dir, &["--map", map.to_str().unwrap(), "--start", "0", "-30", "--goal", "0", "20", "--model", model.to_str().unwrap()]);
    let reached = check_report(&run, &grid, &frame(), (60.0, 20.0), [0.0, 20.0], 100);
    assert!(reached, "the shipped planner must reach the goal on an open map; stderr:\n{}", run.stderr);
}

/// A test network whose scores depend only on the step number.
struct Scripted {
    name: &'static str,
    scores: fn(usize) -> [f32; HEADINGS],
}

impl HeadingQ for Scripted {
    fn q(&mut self, _window: &[f32], step: usize) -> Result<[f32; HEADINGS], PlanCmdError> {
        Ok((self.scores)(step))
    }
    fn model(&self) -> &Path {
        Path::new(self.name)
    }
}

/// Scores east highest, then its neighbours: it flies into the wall.
fn east_only() -> Scripted {
    Scripted { name: "east-only", scores: |_| {
        let mut q = [0.0; HEADINGS];
        (q[3], q[2], q[4], q[1]) = (3.0, 2.0, 2.0, 1.0);
        q
    } }
}

/// Swings east and west on alternate steps, north-east second: greedy, it loops between two cells.
fn pendulum() -> Scripted {
    Scripted { name: "pendulum", scores: |step| {
        let mut q = [0.0; HEADINGS];
        q[if step % 2 == 0 { 3 } else { 9 }] = 3.0;
        q[1] = 2.0;
        q
    } }
}

/// Always prefers west, away from a goal one step east.
fn west_only() -> Scripted {
    Scripted { name: "west-only", scores: |_| {
        let mut q = [0.0; HEADINGS];
        q[9] = 3.0;
        q
    } }
}

#[test]
fn plan_mask_never_steps_into_a_known_obstacle_and_counts_its_overrides() {
    let dir = scratch("mask");
    let grid = wall_with_gap();
    let map = write_map(&dir, "map.png", &grid);
    let problem = prepare(&parse_args(&["--map", map.to_str().unwrap(), "--start", "0", "-30", "--goal", "0", "30"])).unwrap();
    let raw = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 100, PlanRules::NONE, &mut east_only()).unwrap();
    assert_eq!((raw.outcome, raw.mask_overrides, raw.rules.mask), (Outcome::Collided, 0, false), "the raw argmax hits the wall");
    let masked = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 100, PlanRules::MASK, &mut east_only()).unwrap();
    assert_ne!(masked.outcome, Outcome::Collided);
    assert!(masked.rules.mask && masked.mask_overrides > 0, "{masked:?}");
    assert!(masked.positions_px.len() > raw.positions_px.len(), "the mask let it fly on past the wall's face");
    for w in masked.positions_px.windows(2) {
        assert!(grid.segment_free(w[0], w[1]), "step {:?} -> {:?} crosses a known obstacle", w[0], w[1]);
    }
}

#[test]
fn plan_rules_all_never_flies_a_position_twice_where_the_mask_alone_loops() {
    let dir = scratch("pendulum");
    let map = write_map(&dir, "map.png", &GridMap::new());
    let problem = prepare(&parse_args(&["--map", map.to_str().unwrap(), "--start", "-20", "-30", "--goal", "20", "30"])).unwrap();
    let looped = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 30, PlanRules::MASK, &mut pendulum()).unwrap();
    assert_eq!(looped.outcome, Outcome::MaxSteps);
    let distinct = |p: &[(f32, f32)]| p.iter().enumerate().filter(|(i, a)| p[..*i].iter().all(|b| (a.0 - b.0).hypot(a.1 - b.1) > 1.0)).count();
    assert_eq!(distinct(&looped.positions_px), 2, "the mask alone swings between two cells: {:?}", looped.positions_px);
    let ruled = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 30, PlanRules::ALL, &mut pendulum()).unwrap();
    assert!(ruled.no_revisit_overrides > 0, "{ruled:?}");
    assert_eq!(distinct(&ruled.positions_px), ruled.positions_px.len(), "a position was flown twice: {:?}", ruled.positions_px);
    for w in ruled.positions_px.windows(2) {
        assert!(problem.map.grid.segment_free(w[0], w[1]), "step {:?} -> {:?} leaves the map", w[0], w[1]);
    }
}

#[test]
fn plan_goal_step_reaches_a_goal_one_step_away_that_the_network_flies_past() {
    let dir = scratch("goal-step");
    let map = write_map(&dir, "map.png", &GridMap::new());
    // 3.5 m at 0.5 m/px = 7 px: one step east
    let problem = prepare(&parse_args(&["--map", map.to_str().unwrap(), "--start", "0", "0", "--goal", "0", "3.5"])).unwrap();
    let away = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 5, PlanRules::MASK, &mut west_only()).unwrap();
    assert_ne!(away.outcome, Outcome::Reached);
    let ruled = greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, 5, PlanRules::ALL, &mut west_only()).unwrap();
    assert_eq!((ruled.outcome, ruled.steps, ruled.goal_step_overrides), (Outcome::Reached, 1, 1), "{ruled:?}");
    let end = ruled.positions_px[1];
    let (g, d) = (problem.goal_px, heading_delta(ruled.headings[0]));
    assert!((end.0 - g.0).hypot(end.1 - g.1) <= GOAL_RADIUS_PX && d.1 > 0.0, "one eastward step into the goal radius: {ruled:?}");
}
