//! A mission's planning, as `flightd fly --mission` runs it: the initial path goes from
//! `start_ned_m` to `goal_ned_m` (the learned planner's, or A*'s when it does not reach the
//! goal, counted), a re-plan on the planner thread starts where the vehicle is and ends at the
//! goal, and a re-plan from inside an inflated known obstacle or off the map is refused (the
//! caller keeps the old path) instead of planning a path that starts with a collision.

mod mission_support;

use firmware_runtime::mission::{MissionRun, ReplanError, ReplanWorker};
use mission_support::{scratch, write_scenario};

fn planner_model() -> std::path::PathBuf {
    let dir = std::env::var_os("FLIGHTD_TEST_MODELS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| firmware_runtime::config::workspace_root().join("target/test-models"));
    let model = dir.join("planner.onnx");
    assert!(model.exists(), "{} missing: .venv/bin/python -m train export --init random --seed 0 --out {}", model.display(), dir.display());
    model
}

#[test]
fn mission_replans_from_the_vehicle_or_keeps_the_old_path() {
    let dir = scratch("replans");
    write_scenario(&dir);
    let mission = dir.join("mission.toml");
    std::fs::write(&mission, "start_ned_m = [-12.0, 0.0]\ngoal_ned_m = [12.0, -2.0]\n[known_map]\nscenario = \"world.json\"\n").unwrap();
    let mut run = MissionRun::prepare(&mission, &planner_model()).unwrap();
    let initial = &run.planned[0];
    let (first, last) = (initial.waypoints_m[0], *initial.waypoints_m.last().unwrap());
    assert!((first.0 + 12.0).abs() < 0.3 && first.1.abs() < 0.3, "{first:?}");
    assert_eq!(last, (12.0, -2.0));
    assert_eq!(run.flight.stats().planner_fallbacks, u32::from(initial.fallback));

    let mut worker = ReplanWorker::spawn(run.planner.take().unwrap()).unwrap();
    assert!(worker.submit((-2.0, -8.0)));
    assert!(!worker.submit((0.0, 0.0)), "one re-plan in flight at a time");
    let planned = worker.wait().unwrap().unwrap();
    let first = planned.waypoints_m[0];
    assert!((first.0 + 2.0).abs() < 0.3 && (first.1 + 8.0).abs() < 0.3, "{first:?}");
    assert_eq!(*planned.waypoints_m.last().unwrap(), (12.0, -2.0));
    assert!(worker.wait().is_none(), "nothing in flight");
    // Inside the known building (inflated by the default margin): refused, old path kept.
    worker.submit((5.0, 6.5));
    assert!(matches!(worker.wait(), Some(Err(ReplanError::InsideObstacle(..)))));
    worker.submit((300.0, 0.0));
    let e = worker.wait().unwrap().unwrap_err();
    assert!(matches!(e, ReplanError::OffMap(..)) && e.to_string().contains("off the known map"), "{e}");
}
