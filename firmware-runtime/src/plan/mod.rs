//! `flightd plan`: global path planning on a known map (paper 3.2, Table 1, Fig. 10).
//!
//! ```text
//! known map (scenario's known obstacles | 160x120 PNG)        -- known_map.rs (I/O + frame)
//!   -> nav_core::raster::GridMap (the shared rasteriser, obstacles inflated by --margin-m)
//!   -> start/goal checks: inside the frame, off obstacles, A* finds a path  (before any model)
//!   -> greedy rollout: window of 5 observations -> planner D3RQN (tract) -> argmax heading
//!      -> nav_core::plan::plan_step, until reached / collided / --max-steps  -- rollout.rs
//!   -> JSON on stdout (last line), Fig. 10-style PNG                        -- picture.rs
//! ```
//!
//! Units: positions given and printed in local NED metres (north, east); map pixels are
//! (row, col) with row 0 the north edge and column 0 the west edge, `m_per_px` metres square.
//!
//! Exit status: 0 only when the planner reached the goal. An invalid or unreachable start/goal
//! is refused before the network runs. When the network fails to reach the goal (it collided,
//! or `--max-steps` ran out) the partial path is still printed (`"reached": false`) and drawn,
//! and the command exits non-zero: a caller must not fly a path that does not end at the goal.

pub mod known_map;
pub mod model;
pub mod picture;
pub mod rollout;

use std::path::{Path, PathBuf};

use nav_core::plan::astar;
use nav_core::plan::PlanError;

use crate::inference::backend::ModelError;
use known_map::{Endpoint, KnownMap};
use rollout::Outcome;

/// Default obstacle inflation for scenario footprints, m: the simulator's 0.25 m collision
/// sphere plus 0.25 m of clearance.
pub const DEFAULT_MARGIN_M: f32 = 0.5;
/// Default resolution for a map picture, m per px (a 160x120 picture then covers 80 m x 60 m).
pub const DEFAULT_PICTURE_M_PER_PX: f32 = 0.5;

/// Arguments of `flightd plan`.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("known_map").required(true).args(["scenario", "map"])))]
pub struct PlanArgs {
    /// Scenario file (.json or .toml, the `sitl scenario` format) whose known obstacles
    /// (`known = true`) form the map. Default start: its spawn; default goal: its `goal_ned_m`.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Map picture instead of a scenario: a 160 x 120 px PNG (8-bit grey, grey+alpha, RGB or
    /// RGBA), row 0 = north edge, column 0 = west edge, dark (luma < 128) = occupied. Used as
    /// drawn (no inflation): draw obstacles already grown by the vehicle radius.
    #[arg(long, value_name = "FILE.png")]
    pub map: Option<PathBuf>,
    /// Start, local NED (north, east), m. Default: the scenario's spawn.
    #[arg(long, num_args = 2, value_names = ["NORTH_M", "EAST_M"], allow_negative_numbers = true)]
    pub start: Option<Vec<f32>>,
    /// Goal, local NED (north, east), m. Default: the scenario's `goal_ned_m`.
    #[arg(long, num_args = 2, value_names = ["NORTH_M", "EAST_M"], allow_negative_numbers = true)]
    pub goal: Option<Vec<f32>>,
    /// Planner ONNX with its `.card.json` beside it: the streaming graph (kind `planner_stream`)
    /// or the window graph (`planner`). Default: `planner_stream.onnx` in the model folder
    /// (`$FLIGHTD_MODELS`, else `<workspace>/onnx-models`).
    #[arg(long, value_name = "PATH")]
    pub model: Option<PathBuf>,
    /// Most planner steps (7 px each) before giving up; the paper's evaluation uses 100.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub max_steps: u32,
    /// Edge length of one map pixel, m. Default: a scenario's whole walled arena fits the
    /// 120 rows (2 * (half_extent_m + 1) / 120); a map picture: 0.5.
    #[arg(long, value_name = "M")]
    pub m_per_px: Option<f32>,
    /// Map centre, local NED (north, east), m. Default: (0, 0), the arena centre of a
    /// scenario (and where a map picture's centre lies).
    #[arg(long, num_args = 2, value_names = ["NORTH_M", "EAST_M"], allow_negative_numbers = true)]
    pub centre: Option<Vec<f32>>,
    /// Inflation of the scenario's known footprints, m (vehicle radius + clearance).
    /// Scenarios only; default 0.5.
    #[arg(long, value_name = "M")]
    pub margin_m: Option<f32>,
    /// Known-map rules on top of the network's scores: `all` (default) never steps into a
    /// known obstacle (`mask_overrides`), takes a step that reaches the goal
    /// (`goal_step_overrides`) and leaves a loop for a position not yet flown
    /// (`no_revisit_overrides`); `mask-goal` the first two; `mask` is the obstacle mask
    /// alone; `none` flies the raw argmax even into an obstacle (the plan ends `collided`).
    #[arg(long, value_name = "all|mask-goal|mask|none", default_value = "all", value_parser = |s: &str| nav_core::plan::PlanRules::from_name(s))]
    pub rules: nav_core::plan::PlanRules,
    /// Where to write the picture of the map, start, goal and path (PNG, 640 x 480). Without
    /// it no picture is written (nothing lands in the working directory by default).
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<PathBuf>,
    /// Threads for the planner network (1 to 16): on the arena its large matrix products and
    /// its first convolution are split across them with the same output bits as on one
    /// (`inference::split`); on tract, its own pool. Default: 2, or 1 on a one-core machine.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=16))]
    pub threads: Option<u32>,
}

impl PlanArgs {
    /// `--threads`, or its default: 2 where the machine has two cores or more, else 1.
    pub fn threads(&self) -> usize {
        self.threads.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get().min(2)), |t| t as usize)
    }
}

/// Why planning failed. Every message names the thing and the fix.
#[derive(Debug, thiserror::Error)]
pub enum PlanCmdError {
    /// A file could not be read or written.
    #[error("{path}: {cause} (check the path and permissions)")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause (shown in the message, so not also reported as the error's source).
        cause: std::io::Error,
    },
    /// The scenario file cannot be read, does not parse, or holds a value out of range; the
    /// message names the file and the field (`nav_core::scenario`, the simulator's own schema).
    #[error(transparent)]
    Scenario(#[from] nav_core::scenario::ScenarioError),
    /// The map picture cannot be used.
    #[error("{path}: not a usable map picture: {message} (a map file is a 160 x 120 px PNG, 8-bit grey/RGB(A), row 0 = north, dark = occupied)")]
    MapPicture {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An argument value is out of range or combined with one it does not go with.
    #[error("{flag}: {message}")]
    Argument {
        /// The flag, e.g. `--m-per-px`.
        flag: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// No start or goal was given and the scenario has none.
    #[error("no {which} given: pass --{which} NORTH_M EAST_M (local NED, m){hint}")]
    MissingEndpoint {
        /// Start or goal.
        which: Endpoint,
        /// Where a scenario would have supplied it.
        hint: &'static str,
    },
    /// Start or goal lies outside the map frame.
    #[error(
        "{which} (north {north_m} m, east {east_m} m) lies outside the map, which covers north {north_min_m:.2}..{north_max_m:.2} m and east {east_min_m:.2}..{east_max_m:.2} m at {m_per_px} m/px (move the {which}, or change the frame with --centre / --m-per-px)"
    )]
    OutsideMap {
        /// Start or goal.
        which: Endpoint,
        /// Given north, m (local NED).
        north_m: f32,
        /// Given east, m (local NED).
        east_m: f32,
        /// South edge of the map, m.
        north_min_m: f32,
        /// North edge of the map, m.
        north_max_m: f32,
        /// West edge of the map, m.
        east_min_m: f32,
        /// East edge of the map, m.
        east_max_m: f32,
        /// Map resolution, m per px.
        m_per_px: f32,
    },
    /// Start or goal lies on an occupied map cell (after inflation).
    #[error("{which} (north {north_m} m, east {east_m} m, map px row {row}, col {col}) lies inside {what} (move the {which}{fix})")]
    InsideObstacle {
        /// Start or goal.
        which: Endpoint,
        /// Given north, m (local NED).
        north_m: f32,
        /// Given east, m (local NED).
        east_m: f32,
        /// Map row, px.
        row: i32,
        /// Map column, px.
        col: i32,
        /// Which obstacle, e.g. `scenario obstacles[4] (building), inflated by 0.5 m`.
        what: String,
        /// The second possible fix, e.g. `, or lower --margin-m`.
        fix: &'static str,
    },
    /// A* over the same lattice found no path: the network is not asked.
    #[error(
        "goal unreachable: no path from start (north, east) {start_ned_m:?} m to goal {goal_ned_m:?} m on the 12-heading, 7 px lattice that avoids the known obstacles (checked with A* before running the planner); the goal is walled off or every gap is narrower than the inflated obstacles allow (choose another goal, check the map, or lower --margin-m)"
    )]
    Unreachable {
        /// Start, local NED (north, east), m.
        start_ned_m: [f32; 2],
        /// Goal, local NED (north, east), m.
        goal_ned_m: [f32; 2],
    },
    /// No planner model at the path.
    #[error("{path}: planner model not found (trained models ship as <workspace>/onnx-models/planner_stream.onnx and planner.onnx; pass --model PATH, e.g. an untrained test model from `.venv/bin/python -m train export --init random --seed 0 --out target/test-models`)")]
    ModelMissing {
        /// The path looked for.
        path: PathBuf,
    },
    /// The planner model or its card was refused, or tract failed (shown in the message, so
    /// not also reported as the error's source).
    #[error("planner model: {0}")]
    Model(ModelError),
    /// A streaming planner was asked for a step that does not continue its rollout.
    #[error("{path}: the streaming planner was asked for step {step} but its rollout is at step {expected}; a rollout starts at step 0 and asks for every step in order (a caller bug: report it)")]
    StreamOrder {
        /// The model.
        path: PathBuf,
        /// The step asked for.
        step: usize,
        /// The step that continues the rollout.
        expected: usize,
    },
    /// The network produced NaN or infinite Q-values.
    #[error("{path}: planner Q-values at step {step} are not finite ({q:?}); the model is broken (re-export it with `train export`)")]
    NonFiniteQ {
        /// The model.
        path: PathBuf,
        /// Step index (0 = first decision).
        step: usize,
        /// The Q-values.
        q: Vec<f32>,
    },
    /// The network ran but did not reach the goal; the partial path was printed and drawn.
    #[error(
        "planner did not reach the goal ({outcome} after {steps} steps; A* needs {astar_steps}); the partial path was printed with \"reached\": false{png} (an untrained model rarely reaches it: use a trained onnx-models/planner_stream.onnx, or raise --max-steps)"
    )]
    NotReached {
        /// How the rollout ended.
        outcome: Outcome,
        /// Steps taken.
        steps: usize,
        /// A* optimum, steps.
        astar_steps: usize,
        /// ", and drawn in FILE" when a picture was written, else empty.
        png: String,
    },
}

impl From<ModelError> for PlanCmdError {
    fn from(e: ModelError) -> Self {
        PlanCmdError::Model(e)
    }
}

/// What `flightd plan` prints (one JSON object, the last line of stdout).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlanReport {
    /// Whether the last waypoint lies within `nav_core::plan::GOAL_RADIUS_PX` of the goal.
    pub reached: bool,
    /// How the rollout ended: `reached`, `collided` (the chosen step would hit a known obstacle
    /// or leave the map; that step is not in the path) or `max_steps`.
    pub outcome: Outcome,
    /// Planner steps taken (each 7 px along one of the 12 headings), collision step included.
    pub steps: usize,
    /// A*'s optimal step count on the same lattice.
    pub astar_steps: usize,
    /// Waypoints, start first, local NED (north, east), m.
    pub waypoints_ned_m: Vec<[f32; 2]>,
    /// The same waypoints as map pixels (row, col), continuous.
    pub waypoints_px: Vec<[f32; 2]>,
    /// Heading index (0 = north, clockwise, 30 degrees apart) of each step that moved.
    pub headings: Vec<usize>,
    /// Goal, local NED (north, east), m.
    pub goal_ned_m: [f32; 2],
    /// Map resolution, m per px.
    pub m_per_px: f32,
    /// The map frame (north edge and west edge in m, resolution).
    pub frame: nav_core::raster::MapFrame,
    /// Wall time of the planner network (arena or tract), summed over steps, ms (load excluded).
    pub planning_ms: f64,
    /// Threads the planner network ran on (`--threads`).
    pub threads: usize,
    /// The known-map rules flown (`--rules`): all, mask-goal, mask or none.
    pub rules: &'static str,
    /// Whether headings into known obstacles were masked (`--rules none` turns it off).
    pub masked: bool,
    /// Steps where the mask replaced the network's colliding choice.
    pub mask_overrides: usize,
    /// Steps where a heading reaching the goal replaced the network's choice.
    pub goal_step_overrides: usize,
    /// Steps where a heading to a position not yet flown replaced the network's choice.
    pub no_revisit_overrides: usize,
    /// Wall time to load and optimise the model, ms.
    pub model_load_ms: f64,
    /// The planner model file.
    pub model: String,
    /// The picture written (`--png`), or null.
    pub png: Option<String>,
}

/// The planner file flightd flies by default, in the model folder: the streaming form of the
/// shipped planner (the same Q as `planner.onnx`'s window graph at about a third of the cost).
pub const DEFAULT_PLANNER: &str = "planner_stream.onnx";

/// Planner model path: `--model`, else [`DEFAULT_PLANNER`] in the model folder.
pub fn model_path(args: &PlanArgs) -> PathBuf {
    args.model.clone().unwrap_or_else(|| crate::config::Config::default().models_dir().join(DEFAULT_PLANNER))
}

fn pair(flag: &'static str, v: &Option<Vec<f32>>) -> Result<Option<[f32; 2]>, PlanCmdError> {
    match v.as_deref() {
        None => Ok(None),
        Some(&[a, b]) if a.is_finite() && b.is_finite() => Ok(Some([a, b])),
        Some(other) => Err(PlanCmdError::Argument { flag, message: format!("{other:?}: needs two finite numbers NORTH_M EAST_M (local NED, m)") }),
    }
}

/// The validated problem: map, frame, start and goal (px and m), A* optimum.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The known map and its frame.
    pub map: KnownMap,
    /// Start, local NED (north, east), m.
    pub start_ned_m: [f32; 2],
    /// Goal, local NED (north, east), m.
    pub goal_ned_m: [f32; 2],
    /// Start, map px (row, col).
    pub start_px: (f32, f32),
    /// Goal, map px (row, col).
    pub goal_px: (f32, f32),
    /// A*'s optimal step count.
    pub astar_steps: usize,
    /// A*'s path, map px, start first (drawn faintly for comparison).
    pub astar_px: Vec<(f32, f32)>,
}

/// Everything before the network: read the map, build the frame, check start and goal, run
/// A*. Errors here mean the request itself is wrong.
pub fn prepare(args: &PlanArgs) -> Result<Problem, PlanCmdError> {
    let centre = pair("--centre", &args.centre)?.unwrap_or([0.0, 0.0]);
    if let Some(m) = args.m_per_px {
        if !(m.is_finite() && m > 0.0) {
            return Err(PlanCmdError::Argument { flag: "--m-per-px", message: format!("{m}: needs a finite number > 0 (m per px)") });
        }
    }
    let (map, spawn, scenario_goal) = match (&args.scenario, &args.map) {
        (Some(path), None) => {
            let margin = args.margin_m.unwrap_or(DEFAULT_MARGIN_M);
            if !(margin.is_finite() && margin >= 0.0) {
                return Err(PlanCmdError::Argument { flag: "--margin-m", message: format!("{margin}: needs a finite number >= 0 (m)") });
            }
            let scenario = known_map::load_scenario(path)?;
            let m_per_px = args.m_per_px.unwrap_or_else(|| known_map::arena_m_per_px(&scenario));
            let frame = nav_core::raster::MapFrame::centred(centre[0], centre[1], m_per_px);
            let spawn = Some([scenario.spawn.north_m, scenario.spawn.east_m]);
            let goal = scenario.goal_ned_m;
            (KnownMap::from_scenario(&scenario, path, frame, margin), spawn, goal)
        }
        (None, Some(path)) => {
            if args.margin_m.is_some() {
                return Err(PlanCmdError::Argument {
                    flag: "--margin-m",
                    message: "applies to --scenario footprints only; a --map picture is used as drawn (draw its obstacles grown by the vehicle radius)".into(),
                });
            }
            let m_per_px = args.m_per_px.unwrap_or(DEFAULT_PICTURE_M_PER_PX);
            let frame = nav_core::raster::MapFrame::centred(centre[0], centre[1], m_per_px);
            (KnownMap::from_png(path, frame)?, None, None)
        }
        _ => return Err(PlanCmdError::Argument { flag: "--scenario/--map", message: "give exactly one known map: --scenario FILE or --map FILE.png".into() }),
    };
    // A scenario always has a spawn (the schema requires it), so only its goal can be missing.
    let hint = |which| match (which, args.scenario.is_some()) {
        (Endpoint::Goal, true) => " (the scenario has no goal_ned_m)",
        _ => "",
    };
    let start = pair("--start", &args.start)?.or(spawn).ok_or(PlanCmdError::MissingEndpoint { which: Endpoint::Start, hint: hint(Endpoint::Start) })?;
    let goal = pair("--goal", &args.goal)?.or(scenario_goal).ok_or(PlanCmdError::MissingEndpoint { which: Endpoint::Goal, hint: hint(Endpoint::Goal) })?;
    // Both inside the frame first, then both off obstacles: the more basic mistake is named.
    let start_px = map.to_px_checked(Endpoint::Start, start)?;
    let goal_px = map.to_px_checked(Endpoint::Goal, goal)?;
    map.check_free(Endpoint::Start, start, start_px)?;
    map.check_free(Endpoint::Goal, goal, goal_px)?;
    let path = astar(&map.grid, start_px, goal_px).map_err(|e| match e {
        // check_free already ran; these two cannot happen but are mapped, not unwrapped.
        PlanError::StartBlocked | PlanError::GoalBlocked | PlanError::Unreachable => PlanCmdError::Unreachable { start_ned_m: start, goal_ned_m: goal },
    })?;
    Ok(Problem { map, start_ned_m: start, goal_ned_m: goal, start_px, goal_px, astar_steps: path.steps(), astar_px: path.positions })
}

/// Plan with `planner` on a prepared problem and build the report (no printing, no picture).
pub fn plan_with(problem: &Problem, planner: &mut dyn rollout::HeadingQ, max_steps: usize, rules: nav_core::plan::PlanRules) -> Result<rollout::Rollout, PlanCmdError> {
    rollout::greedy_rollout(&problem.map.grid, problem.start_px, problem.goal_px, max_steps, rules, planner)
}

/// The report of a rollout on a problem.
pub fn report(problem: &Problem, roll: &rollout::Rollout, model: &Path, model_load_ms: f64, threads: usize, png: Option<&Path>) -> PlanReport {
    let frame = problem.map.frame;
    PlanReport {
        reached: roll.outcome == Outcome::Reached,
        outcome: roll.outcome,
        steps: roll.steps,
        astar_steps: problem.astar_steps,
        waypoints_ned_m: roll
            .positions_px
            .iter()
            .map(|&(r, c)| {
                let (n, e) = frame.to_m(r, c);
                [n, e]
            })
            .collect(),
        waypoints_px: roll.positions_px.iter().map(|&(r, c)| [r, c]).collect(),
        headings: roll.headings.clone(),
        goal_ned_m: problem.goal_ned_m,
        m_per_px: frame.m_per_px,
        frame,
        planning_ms: roll.inference_ms,
        threads,
        rules: roll.rules.name().unwrap_or("custom"),
        masked: roll.rules.mask,
        mask_overrides: roll.mask_overrides,
        goal_step_overrides: roll.goal_step_overrides,
        no_revisit_overrides: roll.no_revisit_overrides,
        model_load_ms,
        model: model.display().to_string(),
        png: png.map(|p| p.display().to_string()),
    }
}

/// Runs `flightd plan`: prepare, load the model, roll out, print the JSON (last line of
/// stdout), write the PNG; `Err(NotReached)` after printing when the goal was not reached.
pub fn run(args: &PlanArgs) -> Result<(), PlanCmdError> {
    let problem = prepare(args)?;
    let model = model_path(args);
    let t0 = std::time::Instant::now();
    let mut planner = model::PlannerNet::load_threads(&model, args.threads())?;
    let model_load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let roll = plan_with(&problem, &mut planner, args.max_steps as usize, args.rules)?;
    let report = report(&problem, &roll, &model, model_load_ms, args.threads(), args.png.as_deref());
    if let Some(png) = &args.png {
        picture::write_plan_png(png, &problem, &roll)?;
    }
    eprintln!(
        "flightd plan: {} after {} steps (A* needs {}), {} waypoints, network {:.1} ms on {} thread(s), picture {}",
        roll.outcome,
        roll.steps,
        problem.astar_steps,
        roll.positions_px.len(),
        roll.inference_ms,
        args.threads(),
        args.png.as_deref().map_or_else(|| "not written (no --png)".to_string(), |p| p.display().to_string())
    );
    let json = serde_json::to_string(&report).map_err(|e| PlanCmdError::Io { path: PathBuf::from("<stdout>"), cause: e.into() })?;
    println!("{json}");
    if roll.outcome != Outcome::Reached {
        return Err(PlanCmdError::NotReached { outcome: roll.outcome, steps: roll.steps, astar_steps: problem.astar_steps, png: args.png.as_deref().map_or_else(String::new, |p| format!(" and drawn in {}", p.display())) });
    }
    Ok(())
}
