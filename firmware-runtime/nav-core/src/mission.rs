//! Semi-known navigation (the paper's title): a *mission* takes the vehicle from a start to a
//! goal through a world whose map knows some obstacles (buildings, boxes, the arena walls) while
//! only the camera sees the others (trees, poles, billboards).
//!
//! Three pieces, all pure:
//! - [`MissionFile`]: the mission file's schema (TOML, unknown fields refused) and its checks
//!   against the known map ([`check_on_map`]): the start on the map and off known obstacles, the
//!   goal off known obstacles and reachable on the known map. Every error names the field.
//! - [`generate`]: the seeded held-out and validation missions ([`MISSION_HELD_OUT_SEED_START`],
//!   [`MISSION_VALIDATION_SEED_START`]) on the benchmark worlds of [`crate::world`], with a goal
//!   whose known-map path passes unknown obstacles, so avoidance has work to do.
//! - [`Navigator`]: the arbitration rule between the global path and the avoidance policy, one
//!   decision per [`crate::avoid::DECISION_INTERVAL_S`]; deterministic, allocation-free.
//!
//! ## The arbitration rule
//! Every decision the navigator turns the path into a *path action*: the Table 4 action whose
//! yaw rate is nearest to `clamp(heading_error / track_time_s, +-0.5 rad/s)`, the heading error
//! being the bearing to the point `lookahead_m` ahead along the path minus the vehicle's yaw.
//! The avoidance policy scores the five actions (its Q-values, from the camera window). Its
//! *acceptable* actions are those within `q_tolerance` of its best.
//! - **Follow**: the path action is acceptable: fly it.
//! - **Avoid take-over**: the path action is not acceptable: fly the acceptable action whose yaw
//!   rate is nearest to the path action's (the goal direction breaks ties among what the policy
//!   finds safe). Entering this mode is an event ([`NavEvent::AvoidTakeover`]).
//! - **Clear**: after `clear_decisions` decisions in a row with the path action acceptable again,
//!   back to Follow, and the navigator asks for a re-plan from where the vehicle is
//!   ([`Decision::replan`]; the caller plans and calls [`Navigator::set_path`]).
//! - **Turn in place**: following, with the heading error above `turn_in_place_rad` (at the
//!   start, after a re-plan that points back, or beside the goal), the vehicle hovers and turns at
//!   Table 4's largest yaw rate toward the path instead of flying a 4 m-radius circle into
//!   whatever is beside it (within `goal_turn_radius_m` of the goal, in either mode: an orbit
//!   around the goal never ends) ([`Decision::command`] then has zero forward speed). Hovering, the
//!   policy is not asked: nothing moves toward an obstacle.
//! - Following, a vehicle more than `replan_off_path_m` from its path also asks for a re-plan.
//! - Within `goal_radius_m` of the goal the mission is over ([`NavEvent::GoalReached`]).
//!
//! Without Q-values (`decide(.., None)`) the navigator only follows: the "planner only" system.
//! Given the straight line to the goal as its path, it is the "avoidance only, steering to the
//! goal bearing" system. The fused system is the planner's path plus the Q-values.
//!
//! Frames and units: positions (north, east) in m, local NED of the map (the scenario's world
//! frame); yaw in rad from north towards east; yaw rates in rad/s, body FRD (positive turns right).

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::avoid::{AVOID_ACTIONS, AVOID_ACTIONS_N};
use crate::geometry::wrap_pi;
use crate::plan::{astar, LatticePath, PlanError, STEP_PX};
use crate::raster::{GridMap, MapFrame, MAP_H};
use crate::scenario::{nearest_obstacle_distance, Family, Scenario, FLIGHT_ALTITUDE_M, WALL_HALF_THICKNESS_M};

/// First seed of the held-out missions: the final claims fly 5,000,000 .. (family seed % 3).
/// Never used to choose a setting.
pub const MISSION_HELD_OUT_SEED_START: u64 = 5_000_000;
/// First seed of the validation missions, 4,000,000 ..: where the arbitration's settings are chosen.
pub const MISSION_VALIDATION_SEED_START: u64 = 4_000_000;

/// Default inflation of known footprints for a mission's map, m: the 0.25 m collision sphere,
/// plus room for the 4 m turn radius of Table 4 (2 m/s at 0.5 rad/s) to round a lattice corner.
pub const MISSION_MARGIN_M: f32 = 1.0;

/// Default distance from the goal that ends a mission, m (horizontal).
pub const GOAL_RADIUS_M: f32 = 2.0;

/// Most waypoints a [`Navigator`] path holds: a planner path of 100 steps, its start and the goal.
pub const MAX_WAYPOINTS: usize = 128;

/// The family of mission seed `seed`: `Family::ALL[seed % 3]`, the envs' rule.
pub fn family_of_seed(seed: u64) -> Family {
    Family::ALL[(seed % 3) as usize]
}

/// The map frame of a generated arena: centred on the origin, the whole walled arena in the
/// map's 120 rows, out to one wall thickness beyond the walls' centre lines (`flightd plan`'s
/// default for a scenario).
pub fn arena_frame(half_extent_m: f32) -> MapFrame {
    MapFrame::centred(0.0, 0.0, 2.0 * (half_extent_m + 2.0 * WALL_HALF_THICKNESS_M) / MAP_H as f32)
}

/// Whether `o` stands in the way at flight altitude (a canopy above it does not).
fn at_flight_altitude(o: &crate::scenario::Obstacle) -> bool {
    o.bottom_m < FLIGHT_ALTITUDE_M + 0.5 && o.top_m > FLIGHT_ALTITUDE_M - 0.5
}

/// The two maps of a world: what the planner knows and the whole truth, both inflated by
/// `margin_m` and rasterised in `frame`.
#[derive(Debug, Clone)]
pub struct MissionMaps {
    /// Known obstacles only (what `flightd` plans on).
    pub known: GridMap,
    /// Known and unknown obstacles at flight altitude (the A* reference for path length).
    pub full: GridMap,
    /// How local NED metres map onto both grids.
    pub frame: MapFrame,
}

impl MissionMaps {
    /// Rasterises `scenario`'s obstacles into `frame`, grown by `margin_m`.
    pub fn of(scenario: &Scenario, frame: MapFrame, margin_m: f32) -> MissionMaps {
        let (mut known, mut full) = (GridMap::new(), GridMap::new());
        for o in &scenario.obstacles {
            if o.known {
                known.rasterise(&frame, &o.footprint, margin_m);
            }
            if o.known || at_flight_altitude(o) {
                full.rasterise(&frame, &o.footprint, margin_m);
            }
        }
        MissionMaps { known, full, frame }
    }
}

/// Length of a lattice path in metres: its steps, plus the last leg to the goal.
pub fn lattice_length_m(path: &LatticePath, frame: &MapFrame, goal_px: (f32, f32)) -> f32 {
    let last = path.positions.last().copied().unwrap_or(goal_px);
    let leg = ((last.0 - goal_px.0).powi(2) + (last.1 - goal_px.1).powi(2)).sqrt();
    (path.steps() as f32 * STEP_PX + leg) * frame.m_per_px
}

/// A lattice path as waypoints in local NED metres, `goal_m` appended when the lattice stopped
/// short of it (within [`GOAL_RADIUS_PX`]).
pub fn path_to_metres(path: &LatticePath, frame: &MapFrame, goal_m: (f32, f32)) -> Vec<(f32, f32)> {
    let mut out: Vec<(f32, f32)> = path.positions.iter().map(|&(r, c)| frame.to_m(r, c)).collect();
    if out.last().is_none_or(|&(n, e)| (n - goal_m.0).abs() > 1e-3 || (e - goal_m.1).abs() > 1e-3) {
        out.push(goal_m);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The mission file
// ---------------------------------------------------------------------------------------------

/// The mission file (TOML). Paths inside it are relative to the file's folder.
///
/// ```toml
/// start_ned_m = [-12.0, 3.5]     # where the vehicle takes off, map frame (local NED), m
/// goal_ned_m = [20.0, -8.0]      # where it lands
/// goal_radius_m = 2.0            # optional
/// max_duration_s = 180.0         # optional: flight time after take-off before it lands anyway
/// [known_map]
/// scenario = "world.json"        # its known obstacles (known = true) are the map
/// margin_m = 1.0                 # optional inflation of known footprints
/// ```
/// or, instead of `scenario`, `picture = "map.png"` with `m_per_px` and `centre_ned_m`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    /// Take-off point in the map's frame (local NED north, east), m. The vehicle's local
    /// position at take-off is taken to be this point.
    pub start_ned_m: [f32; 2],
    /// Goal (north, east), m, map frame.
    pub goal_ned_m: [f32; 2],
    /// Horizontal distance from the goal that completes the mission, m.
    #[serde(default = "default_goal_radius")]
    pub goal_radius_m: f32,
    /// Flight time after take-off before the mission gives up and lands, s.
    #[serde(default = "default_max_duration")]
    pub max_duration_s: f32,
    /// Where the known obstacles come from.
    pub known_map: KnownMapSpec,
}

fn default_goal_radius() -> f32 {
    GOAL_RADIUS_M
}
fn default_max_duration() -> f32 {
    240.0
}
fn default_margin() -> f32 {
    MISSION_MARGIN_M
}

/// `[known_map]` of a mission file: exactly one of `scenario` and `picture`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnownMapSpec {
    /// Scenario file (.json / .toml) whose known obstacles form the map.
    #[serde(default)]
    pub scenario: Option<PathBuf>,
    /// Map picture (160 x 120 PNG, dark = occupied), used as drawn.
    #[serde(default)]
    pub picture: Option<PathBuf>,
    /// Inflation of a scenario's known footprints, m.
    #[serde(default = "default_margin")]
    pub margin_m: f32,
    /// Edge length of one pixel, m. Default: a scenario's arena fits the 120 rows; required for a picture.
    #[serde(default)]
    pub m_per_px: Option<f32>,
    /// Map centre (north, east), m. Default (0, 0).
    #[serde(default)]
    pub centre_ned_m: Option<[f32; 2]>,
}

/// Errors of a mission file. Every message names the file and the field, and says what to do.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The file could not be read.
    #[error("{path}: {cause} (check the path and permissions)")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
    /// Not valid TOML for the schema; the parser's message names the field and line.
    #[error("{path}: not a valid mission file: {message} (see firmware-runtime/README.md, 'Missions')")]
    Parse {
        /// File.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A value parsed but cannot be flown.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Field, e.g. `goal_ned_m`.
        field: &'static str,
        /// What is wrong and what to do.
        message: String,
    },
}

impl MissionFile {
    /// Parses and checks the values of a mission file's `text`; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<MissionFile, MissionError> {
        let m: MissionFile = toml::from_str(text).map_err(|e| MissionError::Parse { path: path.into(), message: e.to_string() })?;
        m.validate(path)?;
        Ok(m)
    }

    /// Reads and checks a mission file.
    pub fn load(path: &Path) -> Result<MissionFile, MissionError> {
        let text = std::fs::read_to_string(path).map_err(|cause| MissionError::Io { path: path.into(), cause })?;
        Self::parse(&text, path)
    }

    /// The mission as TOML text (fails only for a path that is not UTF-8).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Checks values that parse but make no sense (before any map is read).
    pub fn validate(&self, path: &Path) -> Result<(), MissionError> {
        let bad = |field: &'static str, message: &str| Err(MissionError::Invalid { path: path.into(), field, message: message.into() });
        if !self.start_ned_m.iter().all(|v| v.is_finite()) {
            return bad("start_ned_m", "must be two finite numbers [north, east] (m)");
        }
        if !self.goal_ned_m.iter().all(|v| v.is_finite()) {
            return bad("goal_ned_m", "must be two finite numbers [north, east] (m)");
        }
        if !(self.goal_radius_m.is_finite() && self.goal_radius_m > 0.0 && self.goal_radius_m <= 20.0) {
            return bad("goal_radius_m", "must be in (0, 20] m");
        }
        if !(self.max_duration_s.is_finite() && self.max_duration_s > 0.0) {
            return bad("max_duration_s", "must be a positive number of seconds");
        }
        let k = &self.known_map;
        match (&k.scenario, &k.picture) {
            (Some(_), Some(_)) => return bad("known_map", "give either `scenario` or `picture`, not both"),
            (None, None) => return bad("known_map", "give `scenario = \"FILE.json\"` (its known obstacles) or `picture = \"FILE.png\"`"),
            (None, Some(_)) if k.m_per_px.is_none() => return bad("known_map.m_per_px", "a picture needs its resolution in m per px"),
            _ => {}
        }
        if !(k.margin_m.is_finite() && (0.0..=5.0).contains(&k.margin_m)) {
            return bad("known_map.margin_m", "must be in [0, 5] m");
        }
        if let Some(r) = k.m_per_px {
            if !(r.is_finite() && r > 0.0) {
                return bad("known_map.m_per_px", "must be a positive number of m per px");
            }
        }
        if let Some(c) = k.centre_ned_m {
            if !c.iter().all(|v| v.is_finite()) {
                return bad("known_map.centre_ned_m", "must be two finite numbers [north, east] (m)");
            }
        }
        Ok(())
    }

    /// A path in the mission file resolved against the file's folder.
    pub fn resolve(mission_path: &Path, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.into()
        } else {
            mission_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }
}

/// Checks a mission's start and goal on its known map: on the map, off (inflated) known
/// obstacles, and the goal reachable by A* on the 12-heading lattice. Returns the A* path on the
/// known map. The error names `start_ned_m` or `goal_ned_m`.
pub fn check_on_map(m: &MissionFile, path: &Path, map: &GridMap, frame: &MapFrame) -> Result<LatticePath, MissionError> {
    let bad = |field: &'static str, message: String| MissionError::Invalid { path: path.into(), field, message };
    let inside = |(r, c): (f32, f32)| r >= 0.0 && c >= 0.0 && r < MAP_H as f32 && c < crate::raster::MAP_W as f32;
    let s = frame.to_px(m.start_ned_m[0], m.start_ned_m[1]);
    let g = frame.to_px(m.goal_ned_m[0], m.goal_ned_m[1]);
    let extent = |f: &MapFrame| {
        let (n0, e0) = f.to_m(MAP_H as f32, 0.0);
        let (n1, e1) = f.to_m(0.0, crate::raster::MAP_W as f32);
        format!("north {n0:.1}..{n1:.1} m, east {e0:.1}..{e1:.1} m")
    };
    if !inside(s) {
        return Err(bad("start_ned_m", format!("{:?} is off the known map ({}); move the start or the map's centre", m.start_ned_m, extent(frame))));
    }
    if !inside(g) {
        return Err(bad("goal_ned_m", format!("{:?} is off the known map ({}); move the goal or the map's centre", m.goal_ned_m, extent(frame))));
    }
    match astar(map, s, g) {
        Ok(p) => Ok(p),
        Err(PlanError::StartBlocked) => Err(bad("start_ned_m", format!("{:?} lies inside a known obstacle (inflated by known_map.margin_m); move it", m.start_ned_m))),
        Err(PlanError::GoalBlocked) => Err(bad("goal_ned_m", format!("{:?} lies inside a known obstacle (inflated by known_map.margin_m); move it", m.goal_ned_m))),
        Err(PlanError::Unreachable) => Err(bad("goal_ned_m", format!("{:?} cannot be reached from the start on the known map (A* found no path); move the goal or check the map", m.goal_ned_m))),
    }
}

// ---------------------------------------------------------------------------------------------
// Generated missions
// ---------------------------------------------------------------------------------------------

/// How the mission generator picks a goal in a benchmark world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionGen {
    /// Straight-line start-goal distance range, m.
    pub distance_m: [f32; 2],
    /// Least distance of the goal from any obstacle surface (known or not) at flight altitude, m.
    pub goal_clearance_m: f32,
    /// An unknown obstacle within this distance of the known-map A* path counts as on the path, m.
    pub near_path_m: f32,
    /// Fewest unknown obstacles on the known-map path.
    pub min_unknown_on_path: u32,
    /// Goal draws before the seed is given up.
    pub tries: u32,
}

/// The generator's frozen settings: changing them moves every mission, which
/// `nav-core/tests/golden_missions.rs` catches.
pub const MISSION_GEN: MissionGen = MissionGen { distance_m: [25.0, 50.0], goal_clearance_m: 3.0, near_path_m: 1.0, min_unknown_on_path: 1, tries: 400 };

/// A generated mission: the whole world (known and unknown obstacles) with the goal set, and
/// what the generator measured.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratedMission {
    /// The world, `goal_ned_m` set; its spawn is the start.
    pub scenario: Scenario,
    /// Unknown obstacles within [`MissionGen::near_path_m`] of the known-map A* path.
    pub unknown_on_path: u32,
    /// A* steps on the known map.
    pub astar_known_steps: u32,
}

impl GeneratedMission {
    /// The mission file of this mission, its known map in `scenario_file` (a path relative to
    /// the mission file's folder).
    pub fn mission_file(&self, scenario_file: &Path) -> MissionFile {
        let s = &self.scenario;
        let g = s.goal_ned_m.unwrap_or([s.spawn.north_m, s.spawn.east_m]);
        MissionFile {
            start_ned_m: [s.spawn.north_m, s.spawn.east_m],
            goal_ned_m: g,
            goal_radius_m: GOAL_RADIUS_M,
            max_duration_s: default_max_duration(),
            known_map: KnownMapSpec { scenario: Some(scenario_file.into()), picture: None, margin_m: MISSION_MARGIN_M, m_per_px: None, centre_ned_m: None },
        }
    }
}

/// Unknown obstacles at flight altitude within `near_m` of the polyline `path_m` (m).
pub fn unknown_near_path(scenario: &Scenario, path_m: &[(f32, f32)], near_m: f32) -> u32 {
    let mut n = 0;
    for o in scenario.obstacles.iter().filter(|o| !o.known && at_flight_altitude(o)) {
        let hit = path_m.windows(2).any(|w| {
            let (a, b) = (w[0], w[1]);
            let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            let k = (len / 0.25).ceil().max(1.0) as u32;
            (0..=k).any(|i| {
                let t = i as f32 / k as f32;
                o.footprint.signed_distance(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)) <= near_m
            })
        });
        n += u32::from(hit);
    }
    n
}

/// The mission of `seed` in `family`: the benchmark world [`Scenario::generate`] of that seed
/// (unchanged, its spawn the start) with a goal drawn by [`MISSION_GEN`]. `None` when no draw
/// qualified (a world too closed for it).
pub fn generate(family: Family, seed: u64) -> Option<GeneratedMission> {
    generate_with(family, seed, &MISSION_GEN)
}

/// [`generate`] with explicit settings.
pub fn generate_with(family: Family, seed: u64, g: &MissionGen) -> Option<GeneratedMission> {
    let mut scenario = Scenario::generate(family, seed);
    let frame = arena_frame(scenario.half_extent_m);
    let maps = MissionMaps::of(&scenario, frame, MISSION_MARGIN_M);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d15_5109_0000_0000 ^ ((family as u64 + 1) << 48));
    let (sn, se) = (scenario.spawn.north_m, scenario.spawn.east_m);
    let start_px = frame.to_px(sn, se);
    let inner = scenario.half_extent_m - WALL_HALF_THICKNESS_M - 3.0;
    for _ in 0..g.tries {
        let (gn, ge) = (rng.random_range(-inner..inner), rng.random_range(-inner..inner));
        let d = ((gn - sn).powi(2) + (ge - se).powi(2)).sqrt();
        if d < g.distance_m[0] || d > g.distance_m[1] {
            continue;
        }
        if nearest_obstacle_distance(&scenario, gn, ge, FLIGHT_ALTITUDE_M) < g.goal_clearance_m {
            continue;
        }
        let goal_px = frame.to_px(gn, ge);
        let Ok(path) = astar(&maps.known, start_px, goal_px) else { continue };
        let metres = path_to_metres(&path, &frame, (gn, ge));
        let unknown = unknown_near_path(&scenario, &metres, g.near_path_m);
        if unknown < g.min_unknown_on_path {
            continue;
        }
        scenario.goal_ned_m = Some([gn, ge]);
        return Some(GeneratedMission { scenario, unknown_on_path: unknown, astar_known_steps: path.steps() as u32 });
    }
    None
}

// ---------------------------------------------------------------------------------------------
// The navigator
// ---------------------------------------------------------------------------------------------

/// Settings of the arbitration rule (module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavConfig {
    /// Distance ahead along the path of the point the vehicle steers to, m.
    pub lookahead_m: f32,
    /// Time to take out the heading error, s: desired yaw rate = error / this, clamped.
    pub track_time_s: f32,
    /// The avoidance policy's actions within this of its best Q are acceptable (Q units).
    pub q_tolerance: f32,
    /// Decisions in a row with the path action acceptable that end a take-over.
    pub clear_decisions: u32,
    /// Distance from the path beyond which following asks for a re-plan, m.
    pub replan_off_path_m: f32,
    /// Distance from the goal that completes the mission, m.
    pub goal_radius_m: f32,
    /// Heading error above which following turns in place (hover, largest yaw rate), rad.
    pub turn_in_place_rad: f32,
    /// Within this distance of the goal, a heading error above `turn_in_place_rad` turns in place
    /// in either mode, m: at 2 m/s and 0.5 rad/s the vehicle cannot turn onto a 2 m goal circle it
    /// passes beside, and would orbit it (validation mission 4,000,008 circled its goal among
    /// trees for 300 decisions).
    pub goal_turn_radius_m: f32,
    /// Re-plan at every end of a take-over; false: only when the take-over left the vehicle more
    /// than `replan_off_path_m` off its path (else it rejoins the path ahead of the obstacle: a
    /// re-plan from beside an unknown obstacle, which the map does not hold, can lead back into it).
    pub replan_on_clear: bool,
}

impl Default for NavConfig {
    fn default() -> Self {
        NavConfig { lookahead_m: 3.0, track_time_s: 1.0, q_tolerance: 1.0, clear_decisions: 3, replan_off_path_m: 4.0, goal_radius_m: GOAL_RADIUS_M, turn_in_place_rad: 1.3, goal_turn_radius_m: 8.0, replan_on_clear: true }
    }
}

/// Who is flying.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum NavMode {
    /// The path action flies.
    Follow,
    /// The avoidance policy took over.
    Avoid,
}

/// Something the ground station should hear about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum NavEvent {
    /// The vehicle passed waypoint `index` of the current path (0 = its start).
    WaypointReached(u16),
    /// The avoidance policy took over (the path action was not acceptable).
    AvoidTakeover,
    /// The take-over ended; a re-plan is asked for.
    Clear,
    /// Following, the vehicle was more than `replan_off_path_m` off its path; a re-plan is asked for.
    OffPath,
    /// Within `goal_radius_m` of the goal.
    GoalReached,
}

/// One decision of the navigator.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Decision {
    /// Table 4 action chosen (the yaw rate of [`Decision::command`]).
    pub action: usize,
    /// What to fly until the next decision: Table 4's `action`, or, turning in place, its yaw
    /// rate at zero forward speed (body FRD, m/s and rad/s).
    pub command: crate::avoid::AvoidAction,
    /// Hovering and turning toward the path (module docs, "Turn in place").
    pub turn_in_place: bool,
    /// The path action (what following alone would fly).
    pub path_action: usize,
    /// Mode after this decision.
    pub mode: NavMode,
    /// Event of this decision, if any.
    pub event: Option<NavEvent>,
    /// The caller should plan from the current position and call [`Navigator::set_path`].
    pub replan: bool,
    /// Distance to the goal, m.
    pub goal_distance_m: f32,
    /// Distance from the current path, m.
    pub off_path_m: f32,
}

/// Why a path was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PathError {
    /// Fewer than two waypoints.
    #[error("a path needs at least two waypoints (start and goal)")]
    TooShort,
    /// More than [`MAX_WAYPOINTS`] waypoints.
    #[error("a path holds at most {MAX_WAYPOINTS} waypoints; got {0}")]
    TooLong(usize),
    /// A waypoint is not finite.
    #[error("waypoint {0} is not finite")]
    NotFinite(usize),
}

/// The arbitration state machine (module docs). Holds its path in a fixed array: deciding and
/// setting a path allocate nothing.
#[derive(Debug, Clone)]
pub struct Navigator {
    cfg: NavConfig,
    goal: (f32, f32),
    path: [(f32, f32); MAX_WAYPOINTS],
    len: usize,
    /// Current segment: from `path[seg]` to `path[seg + 1]`.
    seg: usize,
    mode: NavMode,
    clear_run: u32,
    replans: u32,
    takeovers: u32,
}

fn nearest_on_segment(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> (f32, f32) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 { (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (t, ((a.0 + t * dx - p.0).powi(2) + (a.1 + t * dy - p.1).powi(2)).sqrt())
}

/// The Table 4 action whose yaw rate is nearest to `rate` (rad/s, FRD); ties to the lower index.
pub fn action_nearest_yaw_rate(rate: f32) -> usize {
    let mut best = 0;
    for a in 1..AVOID_ACTIONS_N {
        if (AVOID_ACTIONS[a].yaw_rate_rps - rate).abs() < (AVOID_ACTIONS[best].yaw_rate_rps - rate).abs() {
            best = a;
        }
    }
    best
}

impl Navigator {
    /// A navigator to `goal` (north, east, m) along `path` (its first waypoint where the vehicle is).
    pub fn new(cfg: NavConfig, goal: (f32, f32), path: &[(f32, f32)]) -> Result<Navigator, PathError> {
        let mut nav = Navigator { cfg, goal, path: [(0.0, 0.0); MAX_WAYPOINTS], len: 0, seg: 0, mode: NavMode::Follow, clear_run: 0, replans: 0, takeovers: 0 };
        nav.set_path(path)?;
        nav.replans = 0;
        Ok(nav)
    }

    /// Replaces the path (a re-plan); mode and counters carry on.
    pub fn set_path(&mut self, path: &[(f32, f32)]) -> Result<(), PathError> {
        if path.len() < 2 {
            return Err(PathError::TooShort);
        }
        if path.len() > MAX_WAYPOINTS {
            return Err(PathError::TooLong(path.len()));
        }
        if let Some(i) = path.iter().position(|p| !(p.0.is_finite() && p.1.is_finite())) {
            return Err(PathError::NotFinite(i));
        }
        self.path[..path.len()].copy_from_slice(path);
        self.len = path.len();
        self.seg = 0;
        self.replans += 1;
        Ok(())
    }

    /// The current path's waypoints.
    pub fn path(&self) -> &[(f32, f32)] {
        &self.path[..self.len]
    }

    /// The goal (north, east), m.
    pub fn goal(&self) -> (f32, f32) {
        self.goal
    }

    /// The current segment's index: the waypoint last passed.
    pub fn waypoint(&self) -> usize {
        self.seg
    }

    /// Mode now.
    pub fn mode(&self) -> NavMode {
        self.mode
    }

    /// Paths set after the first (re-plans), and take-overs so far.
    pub fn counts(&self) -> (u32, u32) {
        (self.replans, self.takeovers)
    }

    /// The settings.
    pub fn config(&self) -> &NavConfig {
        &self.cfg
    }

    /// The point `lookahead_m` along the path from the closest point of the current segment.
    fn lookahead_point(&self, t: f32) -> (f32, f32) {
        let mut left = self.cfg.lookahead_m;
        let (a, b) = (self.path[self.seg], self.path[self.seg + 1]);
        let mut from = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for i in self.seg + 1..self.len {
            let to = self.path[i];
            let d = ((to.0 - from.0).powi(2) + (to.1 - from.1).powi(2)).sqrt();
            if d >= left && d > 0.0 {
                let s = left / d;
                return (from.0 + s * (to.0 - from.0), from.1 + s * (to.1 - from.1));
            }
            left -= d;
            from = to;
        }
        self.path[self.len - 1]
    }

    /// One decision at position `pos` (north, east, m) and heading `yaw_rad`, with the avoidance
    /// policy's Q-values `q` (None: follow only).
    pub fn decide(&mut self, pos: (f32, f32), yaw_rad: f32, q: Option<&[f32; AVOID_ACTIONS_N]>) -> Decision {
        let goal_d = ((pos.0 - self.goal.0).powi(2) + (pos.1 - self.goal.1).powi(2)).sqrt();
        // Progress along the path: the nearest of the next few segments (never backwards).
        let (mut best_seg, mut best_t, mut best_d) = (self.seg, 0.0, f32::INFINITY);
        for s in self.seg..(self.seg + 4).min(self.len - 1) {
            let (t, d) = nearest_on_segment(pos, self.path[s], self.path[s + 1]);
            if d < best_d - 1e-4 {
                (best_seg, best_t, best_d) = (s, t, d);
            }
        }
        let mut event = None;
        if best_seg > self.seg {
            event = Some(NavEvent::WaypointReached(best_seg as u16));
        }
        self.seg = best_seg;
        let la = self.lookahead_point(best_t);
        let want = (la.1 - pos.1).atan2(la.0 - pos.0);
        let err = wrap_pi(want - yaw_rad);
        let max_rate = AVOID_ACTIONS.iter().map(|a| a.yaw_rate_rps.abs()).fold(0.0, f32::max);
        let rate = (err / self.cfg.track_time_s).clamp(-max_rate, max_rate);
        let path_action = action_nearest_yaw_rate(rate);
        let mut replan = false;
        let fly = |action: usize| AVOID_ACTIONS[action];
        if goal_d <= self.cfg.goal_radius_m {
            return Decision { action: path_action, command: fly(path_action), turn_in_place: false, path_action, mode: self.mode, event: Some(NavEvent::GoalReached), replan: false, goal_distance_m: goal_d, off_path_m: best_d };
        }
        let near_goal = goal_d <= self.cfg.goal_turn_radius_m;
        if (self.mode == NavMode::Follow || near_goal) && err.abs() > self.cfg.turn_in_place_rad {
            let action = action_nearest_yaw_rate(max_rate.copysign(err));
            let command = crate::avoid::AvoidAction { forward_mps: 0.0, yaw_rate_rps: AVOID_ACTIONS[action].yaw_rate_rps };
            return Decision { action, command, turn_in_place: true, path_action, mode: self.mode, event, replan: false, goal_distance_m: goal_d, off_path_m: best_d };
        }
        let action = match q {
            None => path_action,
            Some(q) => {
                let top = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let ok = |a: usize| q[a] >= top - self.cfg.q_tolerance;
                if ok(path_action) {
                    if self.mode == NavMode::Avoid {
                        self.clear_run += 1;
                        if self.clear_run >= self.cfg.clear_decisions {
                            self.mode = NavMode::Follow;
                            self.clear_run = 0;
                            event = Some(NavEvent::Clear);
                            replan = self.cfg.replan_on_clear || best_d > self.cfg.replan_off_path_m;
                        }
                    }
                    path_action
                } else {
                    if self.mode == NavMode::Follow {
                        self.mode = NavMode::Avoid;
                        self.takeovers += 1;
                        event = Some(NavEvent::AvoidTakeover);
                    }
                    self.clear_run = 0;
                    let want_rate = AVOID_ACTIONS[path_action].yaw_rate_rps;
                    let mut pick = usize::MAX;
                    for a in 0..AVOID_ACTIONS_N {
                        if !ok(a) {
                            continue;
                        }
                        let closer = pick == usize::MAX
                            || (AVOID_ACTIONS[a].yaw_rate_rps - want_rate).abs() < (AVOID_ACTIONS[pick].yaw_rate_rps - want_rate).abs();
                        if closer {
                            pick = a;
                        }
                    }
                    // Non-finite Q-values leave nothing acceptable: the path action (the caller
                    // refuses such output before it gets here, as flightd does).
                    if pick == usize::MAX { path_action } else { pick }
                }
            }
        };
        if !replan && self.mode == NavMode::Follow && best_d > self.cfg.replan_off_path_m {
            replan = true;
            if event.is_none() {
                event = Some(NavEvent::OffPath);
            }
        }
        Decision { action, command: fly(action), turn_in_place: false, path_action, mode: self.mode, event, replan, goal_distance_m: goal_d, off_path_m: best_d }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> Navigator {
        Navigator::new(NavConfig::default(), (0.0, 20.0), &[(0.0, 0.0), (0.0, 20.0)]).unwrap()
    }

    #[test]
    fn path_action_turns_toward_the_path() {
        let mut nav = straight();
        // Heading east (pi/2) along an eastward path: straight.
        assert_eq!(nav.decide((0.0, 1.0), std::f32::consts::FRAC_PI_2, None).action, 0);
        // Heading north: the path is to the right (east), so turn right (positive rate: action 3).
        assert_eq!(nav.decide((0.0, 1.0), 0.0, None).action, 3);
        // Heading south-east (2.2 rad, 0.63 rad off): turn left, flying on.
        let d = nav.decide((0.0, 1.0), 2.2, None);
        assert_eq!((d.action, d.turn_in_place, d.command.forward_mps), (4, false, 2.0));
        // Heading south (pi, more than turn_in_place_rad off): hover and turn left in place.
        let d = nav.decide((0.0, 1.0), std::f32::consts::PI - 0.01, None);
        assert_eq!((d.action, d.turn_in_place, d.command.forward_mps, d.command.yaw_rate_rps), (4, true, 0.0, -0.5));
    }

    #[test]
    fn acceptable_path_action_follows_and_unacceptable_takes_over() {
        let mut nav = straight();
        let yaw = std::f32::consts::FRAC_PI_2;
        let d = nav.decide((0.0, 1.0), yaw, Some(&[10.0, 9.5, 9.0, 8.0, 8.0]));
        assert_eq!((d.action, d.mode, d.event), (0, NavMode::Follow, None));
        // The policy wants right turns; straight is 3 below its best: take-over, nearest acceptable rate.
        let d = nav.decide((0.0, 1.5), yaw, Some(&[5.0, 8.0, 1.0, 7.5, 1.0]));
        assert_eq!((d.action, d.mode, d.event), (1, NavMode::Avoid, Some(NavEvent::AvoidTakeover)));
        // Clear for clear_decisions (3) decisions: back to Follow with a re-plan on the third.
        let q = [10.0, 9.0, 9.0, 9.0, 9.0];
        assert!(!nav.decide((0.0, 2.0), yaw, Some(&q)).replan);
        assert!(!nav.decide((0.0, 2.5), yaw, Some(&q)).replan);
        let d = nav.decide((0.0, 3.0), yaw, Some(&q));
        assert_eq!((d.mode, d.event, d.replan), (NavMode::Follow, Some(NavEvent::Clear), true));
        assert_eq!(nav.counts(), (0, 1));
    }

    #[test]
    fn goal_and_waypoints_and_off_path_are_reported() {
        let mut nav = Navigator::new(NavConfig::default(), (10.0, 10.0), &[(0.0, 0.0), (0.0, 10.0), (10.0, 10.0)]).unwrap();
        assert_eq!(nav.decide((0.0, 9.9), 0.0, None).event, None);
        assert_eq!(nav.decide((1.0, 10.1), 0.0, None).event, Some(NavEvent::WaypointReached(1)));
        let d = nav.decide((5.0, 16.0), 0.0, None);
        assert_eq!((d.event, d.replan), (Some(NavEvent::OffPath), true));
        assert_eq!(nav.decide((9.0, 10.5), 0.0, None).event, Some(NavEvent::GoalReached));
    }

    #[test]
    fn bad_paths_are_refused() {
        assert_eq!(Navigator::new(NavConfig::default(), (0.0, 0.0), &[(0.0, 0.0)]).unwrap_err(), PathError::TooShort);
        assert_eq!(Navigator::new(NavConfig::default(), (0.0, 0.0), &[(0.0, 0.0); 129]).unwrap_err(), PathError::TooLong(129));
        assert_eq!(Navigator::new(NavConfig::default(), (0.0, 0.0), &[(0.0, 0.0), (f32::NAN, 0.0)]).unwrap_err(), PathError::NotFinite(1));
    }

    fn mission(start: [f32; 2], goal: [f32; 2]) -> MissionFile {
        MissionFile {
            start_ned_m: start,
            goal_ned_m: goal,
            goal_radius_m: 2.0,
            max_duration_s: 100.0,
            known_map: KnownMapSpec { scenario: Some("w.json".into()), picture: None, margin_m: 1.0, m_per_px: None, centre_ned_m: None },
        }
    }

    #[test]
    fn mission_file_errors_name_the_field() {
        let p = Path::new("m.toml");
        let e = MissionFile::parse("start_ned_m = [0.0, 0.0]\ngoal_ned_m = [1.0, 1.0]\nspeed = 3\n[known_map]\nscenario = \"w.json\"\n", p).unwrap_err().to_string();
        assert!(e.contains("m.toml: not a valid mission file") && e.contains("speed"), "{e}");
        let e = MissionFile::parse("start_ned_m = [0.0, 0.0]\ngoal_ned_m = [1.0, 1.0]\n[known_map]\n", p).unwrap_err().to_string();
        assert!(e.starts_with("m.toml: known_map: "), "{e}");
        let mut m = mission([0.0, 0.0], [1.0, 1.0]);
        m.goal_radius_m = -1.0;
        assert!(m.validate(p).unwrap_err().to_string().starts_with("m.toml: goal_radius_m: "));
        // A mission round-trips through its TOML text.
        let m = mission([1.5, -2.0], [20.0, 3.0]);
        assert_eq!(MissionFile::parse(&m.to_toml().unwrap(), p).unwrap(), m);
    }

    #[test]
    fn start_off_map_goal_in_obstacle_and_unreachable_goal_are_refused() {
        let s = Scenario::generate(Family::Urban, 5_000_002);
        let frame = arena_frame(s.half_extent_m);
        let maps = MissionMaps::of(&s, frame, MISSION_MARGIN_M);
        let p = Path::new("m.toml");
        let sp = [s.spawn.north_m, s.spawn.east_m];
        let e = check_on_map(&mission([500.0, 0.0], sp), p, &maps.known, &frame).unwrap_err().to_string();
        assert!(e.starts_with("m.toml: start_ned_m: ") && e.contains("off the known map"), "{e}");
        let b = s.obstacles.iter().find(|o| o.known && o.kind != crate::scenario::ObstacleKind::Wall).unwrap().footprint.centre();
        let e = check_on_map(&mission(sp, [b.0, b.1]), p, &maps.known, &frame).unwrap_err().to_string();
        assert!(e.starts_with("m.toml: goal_ned_m: ") && e.contains("inside a known obstacle"), "{e}");
        // A goal walled in on the known map.
        let g = frame.to_px(sp[0] - 20.0 * sp[0].signum(), sp[1]);
        let mut walled = maps.known.clone();
        let (r, c) = (g.0 as i32, g.1 as i32);
        walled.fill_rect_px(r - 6, c - 6, r + 7, c - 4);
        walled.fill_rect_px(r - 6, c + 5, r + 7, c + 7);
        walled.fill_rect_px(r - 6, c - 6, r - 4, c + 7);
        walled.fill_rect_px(r + 5, c - 6, r + 7, c + 7);
        let (gn, ge) = frame.to_m(g.0.floor() + 0.5, g.1.floor() + 0.5);
        let e = check_on_map(&mission(sp, [gn, ge]), p, &walled, &frame).unwrap_err().to_string();
        assert!(e.starts_with("m.toml: goal_ned_m: ") && e.contains("cannot be reached"), "{e}");
    }

    #[test]
    fn generated_missions_have_unknown_obstacles_on_their_known_map_path() {
        for seed in MISSION_HELD_OUT_SEED_START..MISSION_HELD_OUT_SEED_START + 9 {
            let m = generate(family_of_seed(seed), seed).expect("a mission");
            let s = &m.scenario;
            let g = s.goal_ned_m.unwrap();
            let d = ((g[0] - s.spawn.north_m).powi(2) + (g[1] - s.spawn.east_m).powi(2)).sqrt();
            assert!((25.0..=50.0).contains(&d), "seed {seed}: {d} m");
            assert!(m.unknown_on_path >= 1);
            assert_eq!(Some(m.clone()), generate(family_of_seed(seed), seed), "deterministic");
            // The world is the benchmark world of the seed, only the goal added.
            let mut w = s.clone();
            w.goal_ned_m = None;
            assert_eq!(w, Scenario::generate(family_of_seed(seed), seed));
        }
    }
}
