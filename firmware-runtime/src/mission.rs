//! `flightd fly --mission FILE`, the shell around [`crate::control::mission`]: read and check
//! the mission file (`nav_core::mission::MissionFile`), build its known map, check start and
//! goal on it, plan the initial path with the planner network (the rollout `flightd plan`
//! runs, `PlanRules::ALL`), and re-plan from where the vehicle is when the navigator asks.
//!
//! Everything up to the initial plan happens before the link is opened: a mission that cannot
//! be flown is refused with the file and the field named, and nothing is armed.
//!
//! The learned planner does not always reach the goal (97.9 % of held-out maps for the shipped
//! model); when it does not, the A* path on the same known map and lattice is flown instead,
//! with a warning, and counted (`planner_fallbacks`). A re-plan whose start is refused (off the
//! map, inside an inflated known obstacle: the avoidance policy may have flown close to one) or
//! that finds no path keeps the old path ([`ReplanError`]).
//!
//! Re-plans run on their own thread ([`ReplanWorker`]) while the control loop keeps flying the
//! old path; the new path is taken in at a fixed tick, the one before the next policy decision,
//! waiting there if the plan is not done (so in lockstep the flight does not depend on how
//! fast the planner ran). A re-plan allocates (the rollout's window and path); the avoid
//! phase's ticks with no re-plan in flight do not.

use std::path::{Path, PathBuf};

use nav_core::mission::{arena_frame, check_on_map, path_to_metres, MissionError, MissionFile, MissionMaps, NavConfig, MAX_WAYPOINTS};
use nav_core::plan::{astar, LatticePath, PlanRules};
use nav_core::raster::{GridMap, MapFrame, MAP_H, MAP_W};

use crate::control::mission::{MissionFlight, MissionStats};
use crate::plan::model::PlannerNet;
use crate::plan::rollout::{greedy_rollout, Outcome};
use crate::plan::PlanCmdError;

/// Planner decisions per plan (the paper's evaluation budget, `flightd plan`'s default).
pub const MISSION_MAX_STEPS: usize = 100;

/// Why a mission cannot be flown. Every message names the mission file and the field.
#[derive(Debug, thiserror::Error)]
pub enum MissionSetupError {
    /// The file, a value in it, or its start/goal on the known map (`nav_core::mission`).
    #[error(transparent)]
    Mission(#[from] Box<MissionError>),
    /// The scenario named by `known_map.scenario` cannot be read.
    #[error("{mission}: known_map.scenario: {source}")]
    Scenario {
        /// The mission file.
        mission: PathBuf,
        /// What is wrong with the scenario file (names it and its field).
        source: Box<nav_core::scenario::ScenarioError>,
    },
    /// The picture named by `known_map.picture` cannot be used.
    #[error("{mission}: known_map.picture: {source}")]
    Picture {
        /// The mission file.
        mission: PathBuf,
        /// What is wrong with the picture.
        source: Box<PlanCmdError>,
    },
    /// The planner model cannot be loaded, or it produced non-finite Q-values.
    #[error("{mission}: planning the initial path: {source}")]
    Planner {
        /// The mission file.
        mission: PathBuf,
        /// The model's error (names the model file and the fix).
        source: Box<PlanCmdError>,
    },
    /// The initial path cannot be flown by the navigator.
    #[error("{mission}: the initial path from start_ned_m to goal_ned_m has {waypoints} waypoints; the navigator holds at most {MAX_WAYPOINTS} (move the goal closer)")]
    PathTooLong {
        /// The mission file.
        mission: PathBuf,
        /// Waypoints of the path.
        waypoints: usize,
    },
}

/// A mission file read and checked on its known map (no model loaded yet).
#[derive(Debug, Clone)]
pub struct CheckedMission {
    /// The file's contents.
    pub file: MissionFile,
    /// Where it was read from.
    pub path: PathBuf,
    /// The known map, 120 x 160 px, 1 = occupied (a scenario's known footprints inflated by
    /// `known_map.margin_m`; a picture as drawn).
    pub grid: GridMap,
    /// How map-frame metres map onto the grid.
    pub frame: MapFrame,
    /// The A* path from start to goal on the known map.
    pub astar: LatticePath,
}

/// Reads `mission_path` and checks it: schema and values, the known map (scenario or
/// picture, paths relative to the mission file), start on the map and off known obstacles,
/// goal off known obstacles and reachable (A*).
pub fn check(mission_path: &Path) -> Result<CheckedMission, MissionSetupError> {
    let file = MissionFile::load(mission_path).map_err(Box::new)?;
    let k = &file.known_map;
    let centre = k.centre_ned_m.unwrap_or([0.0, 0.0]);
    let (grid, frame) = if let Some(scenario) = &k.scenario {
        let scenario_path = MissionFile::resolve(mission_path, scenario);
        let scenario = nav_core::scenario::Scenario::load(&scenario_path).map_err(|e| MissionSetupError::Scenario { mission: mission_path.into(), source: Box::new(e) })?;
        let frame = match (k.m_per_px, k.centre_ned_m) {
            (None, None) => arena_frame(scenario.half_extent_m),
            (m_per_px, _) => MapFrame::centred(centre[0], centre[1], m_per_px.unwrap_or(arena_frame(scenario.half_extent_m).m_per_px)),
        };
        (MissionMaps::of(&scenario, frame, k.margin_m).known, frame)
    } else {
        let picture = MissionFile::resolve(mission_path, k.picture.as_deref().unwrap_or(Path::new("")));
        let grid = crate::plan::known_map::read_map_png(&picture).map_err(|e| MissionSetupError::Picture { mission: mission_path.into(), source: Box::new(e) })?;
        // validate() guarantees m_per_px for a picture.
        (grid, MapFrame::centred(centre[0], centre[1], k.m_per_px.unwrap_or(crate::plan::DEFAULT_PICTURE_M_PER_PX)))
    };
    let astar = check_on_map(&file, mission_path, &grid, &frame).map_err(Box::new)?;
    Ok(CheckedMission { file, path: mission_path.into(), grid, frame, astar })
}

/// A path to fly, from one plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    /// Waypoints, map frame (north, east), m, the plan's start first, the goal last.
    pub waypoints_m: Vec<(f32, f32)>,
    /// The learned planner did not reach the goal: this is the A* path.
    pub fallback: bool,
    /// How the learned planner's rollout ended.
    pub outcome: Outcome,
    /// Wall time of the plan (network and A*), ms.
    pub planning_ms: f64,
}

/// Why a re-plan was refused (the old path is kept).
#[derive(Debug, thiserror::Error)]
pub enum ReplanError {
    /// The vehicle's map position is off the known map.
    #[error("re-plan start (north {0:.2} m, east {1:.2} m) is off the known map")]
    OffMap(f32, f32),
    /// The vehicle's map position lies inside an (inflated) known obstacle.
    #[error("re-plan start (north {0:.2} m, east {1:.2} m) lies inside a known obstacle (inflated by known_map.margin_m)")]
    InsideObstacle(f32, f32),
    /// Neither the planner nor A* found a path.
    #[error("no path from (north {0:.2} m, east {1:.2} m) to the goal on the known map")]
    NoPath(f32, f32),
    /// The path is longer than the navigator holds.
    #[error("the new path has {0} waypoints; the navigator holds at most {MAX_WAYPOINTS}")]
    TooLong(usize),
    /// The planner network failed.
    #[error("planner: {0}")]
    Planner(Box<PlanCmdError>),
}

/// The planner network on a mission's known map.
pub struct MissionPlanner {
    checked: CheckedMission,
    net: PlannerNet,
    model: PathBuf,
}

impl MissionPlanner {
    /// Loads the planner model (card checked) for a checked mission.
    pub fn load(checked: CheckedMission, model: &Path) -> Result<Self, MissionSetupError> {
        let net = PlannerNet::load(model).map_err(|e| MissionSetupError::Planner { mission: checked.path.clone(), source: Box::new(e) })?;
        Ok(MissionPlanner { checked, net, model: model.into() })
    }

    /// The checked mission.
    pub fn mission(&self) -> &CheckedMission {
        &self.checked
    }

    /// The planner model file.
    pub fn model(&self) -> &Path {
        &self.model
    }

    fn goal(&self) -> (f32, f32) {
        let g = self.checked.file.goal_ned_m;
        (g[0], g[1])
    }

    /// Plans from `start_px` with the network; falls back to `astar_path` (or A* now) when it
    /// does not reach the goal.
    fn plan_px(&mut self, start_px: (f32, f32), astar_path: Option<LatticePath>) -> Result<Option<PlannedPath>, PlanCmdError> {
        let t = std::time::Instant::now();
        let c = &self.checked;
        let goal_px = c.frame.to_px(c.file.goal_ned_m[0], c.file.goal_ned_m[1]);
        let roll = greedy_rollout(&c.grid, start_px, goal_px, MISSION_MAX_STEPS, PlanRules::ALL, &mut self.net)?;
        let (lattice, fallback) = if roll.outcome == Outcome::Reached {
            (LatticePath { actions: roll.headings.clone(), positions: roll.positions_px.clone() }, false)
        } else {
            match astar_path.or_else(|| astar(&c.grid, start_px, goal_px).ok()) {
                Some(p) => (p, true),
                None => return Ok(None),
            }
        };
        let waypoints_m = path_to_metres(&lattice, &c.frame, self.goal());
        Ok(Some(PlannedPath { waypoints_m, fallback, outcome: roll.outcome, planning_ms: t.elapsed().as_secs_f64() * 1e3 }))
    }

    /// The initial path from the mission's start.
    pub fn plan_initial(&mut self) -> Result<PlannedPath, MissionSetupError> {
        let c = &self.checked;
        let start_px = c.frame.to_px(c.file.start_ned_m[0], c.file.start_ned_m[1]);
        let astar_path = c.astar.clone();
        let mission = c.path.clone();
        let planned = self
            .plan_px(start_px, Some(astar_path))
            .map_err(|e| MissionSetupError::Planner { mission: mission.clone(), source: Box::new(e) })?
            // check_on_map found the A* path, so a plan always comes back.
            .ok_or_else(|| MissionSetupError::Mission(Box::new(MissionError::Invalid { path: mission.clone(), field: "goal_ned_m", message: "cannot be reached on the known map".into() })))?;
        if planned.waypoints_m.len() > MAX_WAYPOINTS {
            return Err(MissionSetupError::PathTooLong { mission, waypoints: planned.waypoints_m.len() });
        }
        Ok(planned)
    }

    /// A re-plan from the map position `pos` (north, east), m.
    pub fn plan_from(&mut self, pos: (f32, f32)) -> Result<PlannedPath, ReplanError> {
        let c = &self.checked;
        let start_px = c.frame.to_px(pos.0, pos.1);
        let on_map = start_px.0 >= 0.0 && start_px.1 >= 0.0 && start_px.0 < MAP_H as f32 && start_px.1 < MAP_W as f32;
        if !on_map {
            return Err(ReplanError::OffMap(pos.0, pos.1));
        }
        if !c.grid.free_at(start_px.0, start_px.1) {
            return Err(ReplanError::InsideObstacle(pos.0, pos.1));
        }
        let planned = self.plan_px(start_px, None).map_err(|e| ReplanError::Planner(Box::new(e)))?.ok_or(ReplanError::NoPath(pos.0, pos.1))?;
        if planned.waypoints_m.len() > MAX_WAYPOINTS {
            return Err(ReplanError::TooLong(planned.waypoints_m.len()));
        }
        Ok(planned)
    }
}

/// A mission ready to fly: the planner for re-plans, the flight state for the controller, the
/// paths planned so far.
pub struct MissionRun {
    /// The planner on the mission's known map (moved onto the [`ReplanWorker`] for the flight).
    pub planner: Option<MissionPlanner>,
    /// The mission file's contents.
    pub file: MissionFile,
    /// The mission file.
    pub path: PathBuf,
    /// The navigator and position state, handed to the controller.
    pub flight: MissionFlight,
    /// Every path flown, the initial one first (map frame, m).
    pub planned: Vec<PlannedPath>,
}

impl MissionRun {
    /// Check `mission_path`, load the planner `model`, plan the initial path (A* when the
    /// network does not reach the goal, with a warning) and set up the navigator with
    /// `NavConfig::default()` and the mission's `goal_radius_m`.
    pub fn prepare(mission_path: &Path, model: &Path) -> Result<MissionRun, MissionSetupError> {
        let checked = check(mission_path)?;
        let mut planner = MissionPlanner::load(checked, model)?;
        let initial = planner.plan_initial()?;
        if initial.fallback {
            tracing::warn!(outcome = %initial.outcome, mission = %mission_path.display(), "the learned planner did not reach the goal: flying the A* path on the known map");
        }
        let f = &planner.mission().file;
        let cfg = NavConfig { goal_radius_m: f.goal_radius_m, ..NavConfig::default() };
        let (start, goal) = ((f.start_ned_m[0], f.start_ned_m[1]), (f.goal_ned_m[0], f.goal_ned_m[1]));
        let flight = MissionFlight::new(cfg, start, goal, &initial.waypoints_m, f64::from(f.max_duration_s), u32::from(initial.fallback))
            .map_err(|e| MissionSetupError::Mission(Box::new(MissionError::Invalid { path: mission_path.into(), field: "goal_ned_m", message: format!("the initial path cannot be flown: {e}") })))?;
        tracing::info!(
            mission = %mission_path.display(),
            waypoints = initial.waypoints_m.len(),
            fallback = initial.fallback,
            planning_ms = initial.planning_ms,
            "mission: initial path planned"
        );
        let (file, path) = (planner.mission().file.clone(), planner.mission().path.clone());
        Ok(MissionRun { planner: Some(planner), file, path, flight, planned: vec![initial] })
    }

    /// The summary's `mission` object, from the flight's final statistics.
    pub fn summary(&self, stats: MissionStats) -> MissionSummary {
        let f = &self.file;
        MissionSummary {
            file: self.path.display().to_string(),
            start_ned_m: f.start_ned_m,
            goal_ned_m: f.goal_ned_m,
            stats,
            planning_ms: self.planned.iter().map(|p| p.planning_ms).collect(),
            planned_paths_m: self.planned.iter().map(|p| p.waypoints_m.iter().map(|&(n, e)| [n, e]).collect()).collect(),
        }
    }
}

/// The `mission` object of the flight summary: what a harness scores a flight by (the
/// controller's [`MissionStats`] with the mission's ends and every plan).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MissionSummary {
    /// The mission file.
    pub file: String,
    /// Start, map frame (north, east), m.
    pub start_ned_m: [f32; 2],
    /// Goal, map frame (north, east), m.
    pub goal_ned_m: [f32; 2],
    /// What the mission phase did (goal reached, re-plans, take-overs, distance flown, ...).
    #[serde(flatten)]
    pub stats: MissionStats,
    /// Wall time of each plan, ms (initial first).
    pub planning_ms: Vec<f64>,
    /// Every path flown, initial first: waypoints [north, east], m.
    pub planned_paths_m: Vec<Vec<[f32; 2]>>,
}

type ReplanResult = Result<PlannedPath, ReplanError>;

#[derive(Default)]
struct ReplanSlot {
    job: Option<(f32, f32)>,
    result: Option<ReplanResult>,
    stop: bool,
}

/// The planner on its own thread: one re-plan in flight at a time, handed over through one
/// slot (mutex + condvar), as the inference thread's jobs are.
pub struct ReplanWorker {
    shared: std::sync::Arc<(std::sync::Mutex<ReplanSlot>, std::sync::Condvar)>,
    thread: Option<std::thread::JoinHandle<()>>,
    in_flight: bool,
}

impl ReplanWorker {
    /// Starts the planner thread.
    pub fn spawn(mut planner: MissionPlanner) -> std::io::Result<Self> {
        let shared = std::sync::Arc::new((std::sync::Mutex::new(ReplanSlot::default()), std::sync::Condvar::new()));
        let theirs = shared.clone();
        let thread = std::thread::Builder::new().name("flightd-replan".into()).spawn(move || {
            let (lock, cv) = &*theirs;
            loop {
                let pos = {
                    let mut slot = lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    loop {
                        if slot.stop {
                            return;
                        }
                        if let Some(pos) = slot.job.take() {
                            break pos;
                        }
                        slot = cv.wait(slot).unwrap_or_else(std::sync::PoisonError::into_inner);
                    }
                };
                let result = planner.plan_from(pos);
                let mut slot = lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                slot.result = Some(result);
                cv.notify_all();
            }
        })?;
        Ok(ReplanWorker { shared, thread: Some(thread), in_flight: false })
    }

    /// Starts a re-plan from `pos` (map frame, m); false if one is already in flight.
    pub fn submit(&mut self, pos: (f32, f32)) -> bool {
        if self.in_flight {
            return false;
        }
        let (lock, cv) = &*self.shared;
        lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner).job = Some(pos);
        cv.notify_all();
        self.in_flight = true;
        true
    }

    /// True while a submitted re-plan has not been collected.
    pub fn in_flight(&self) -> bool {
        self.in_flight
    }

    /// Waits for the re-plan in flight; `None` when none is.
    pub fn wait(&mut self) -> Option<ReplanResult> {
        if !self.in_flight {
            return None;
        }
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            if let Some(result) = slot.result.take() {
                self.in_flight = false;
                return Some(result);
            }
            slot = cv.wait(slot).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }
}

impl Drop for ReplanWorker {
    fn drop(&mut self) {
        let (lock, cv) = &*self.shared;
        lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner).stop = true;
        cv.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
