//! `quadsim`: the simulator's Python face. Every number a Gymnasium env returns is computed
//! here in Rust (dynamics, rendering, rewards, maps), so training sees exactly what the SITL
//! flies; `train/train/envs.py` only wraps these classes in the Gymnasium API.
//!
//! The module also carries the facts the Python side must not copy: Table 4 (`AVOID_ACTIONS`,
//! `AVOID_ACTION_TABLE`), the planner's 12 headings (`PLAN_HEADINGS`), the decision constants,
//! the scenario families (`FAMILIES`) and the rule that maps a seed to its family
//! (`family_of_seed`). `sim-harness/py/quadsim.pyi` is its typed stub; a test keeps the two in step.
#![deny(missing_docs)]

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim_harness::avoid_batch::AvoidBatch as RsAvoidBatch;
use sim_harness::avoid_env::{AvoidConfig, AvoidEnv as RsAvoidEnv, EVAL_SEED_START};
use sim_harness::avoid_expert::ExpertConfig;
use sim_harness::plan_env::{PlanConfig, PlanEnv as RsPlanEnv};
use sim_harness::{Family, Scenario, Sim, SimConfig};
use nav_core::avoid::AVOID_ACTIONS_N;
use nav_core::fence::{Fence, GuardConfig, Kinematics};
use nav_core::plan::RrtConfig;
use nav_core::raster::{GridMap, MAP_C, MAP_H, MAP_W};

fn parse_family(name: Option<&str>) -> PyResult<Option<Family>> {
    name.map(|n| n.parse::<Family>().map_err(|e| PyValueError::new_err(e.to_string()))).transpose()
}

/// The episode settings of `AvoidEnv` and `AvoidBatch`, each argument checked with a message naming it.
fn avoid_config(family: Option<&str>, decision_interval_s: f32, altitude_m: f32, success_decisions: u32, reward_cap_m: f32, randomise: bool) -> PyResult<AvoidConfig> {
    let family = parse_family(family)?;
    if !(decision_interval_s > 0.0 && decision_interval_s <= 5.0) {
        return Err(PyValueError::new_err(format!("decision_interval_s = {decision_interval_s}: must be in (0, 5] s")));
    }
    if !(0.5..=2.5).contains(&altitude_m) {
        return Err(PyValueError::new_err(format!("altitude_m = {altitude_m}: must be in [0.5, 2.5] m (below the canopies)")));
    }
    let mut sim = SimConfig::default();
    sim.camera.randomise = randomise;
    Ok(AvoidConfig { family, decision_interval_s, altitude_m, success_decisions, reward_cap_m, sim })
}

/// Rust core of QuadAvoid-v0.
#[pyclass(unsendable)]
struct AvoidEnv {
    env: RsAvoidEnv,
}

impl AvoidEnv {
    /// The expert's settings for this env ([`expert_config`] at its decision interval).
    #[allow(clippy::too_many_arguments)]
    fn expert_config(&self, horizon_decisions: Option<u32>, middle_decisions: Option<u32>, margin_m: Option<f32>, clearance_cap_m: Option<f32>, openness_weight: Option<f32>, second_stage: Option<u32>, shift_closed: bool) -> ExpertConfig {
        expert_config(self.env.config().decision_interval_s, horizon_decisions, middle_decisions, margin_m, clearance_cap_m, openness_weight, second_stage, shift_closed)
    }
}

/// The expert's settings at decision interval `decision_interval_s`: the defaults the shipped
/// models were trained with, with each given option overriding one (clamped to what the
/// lookahead supports). Shared by `AvoidEnv` and `AvoidBatch`.
#[allow(clippy::too_many_arguments)]
fn expert_config(decision_interval_s: f32, horizon_decisions: Option<u32>, middle_decisions: Option<u32>, margin_m: Option<f32>, clearance_cap_m: Option<f32>, openness_weight: Option<f32>, second_stage: Option<u32>, shift_closed: bool) -> ExpertConfig {
    let d = ExpertConfig::default();
    ExpertConfig {
        decision_interval_s,
        horizon_decisions: horizon_decisions.unwrap_or(d.horizon_decisions).clamp(1, 100),
        middle_decisions: middle_decisions.unwrap_or(d.middle_decisions).min(99),
        margin_m: margin_m.unwrap_or(d.margin_m).max(0.0),
        clearance_cap_m: clearance_cap_m.unwrap_or(d.clearance_cap_m).max(0.0),
        openness_weight: openness_weight.unwrap_or(d.openness_weight).clamp(0.0, 1.0),
        second_stage: second_stage.unwrap_or(d.second_stage).min(sim_harness::avoid_expert::MAX_SECOND_STAGE as u32),
        shift_closed,
        ..d
    }
}

#[pymethods]
impl AvoidEnv {
    #[new]
    #[pyo3(signature = (family=None, decision_interval_s=0.4, altitude_m=1.5, success_decisions=50, reward_cap_m=10.0, randomise=false))]
    fn new(family: Option<&str>, decision_interval_s: f32, altitude_m: f32, success_decisions: u32, reward_cap_m: f32, randomise: bool) -> PyResult<Self> {
        let cfg = avoid_config(family, decision_interval_s, altitude_m, success_decisions, reward_cap_m, randomise)?;
        Ok(AvoidEnv { env: RsAvoidEnv::new(cfg) })
    }

    /// Starts the episode of `seed`; returns the first frame, uint8 (240, 320, 3).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyAny>> {
        self.env.reset(seed).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        self.frame(py)
    }

    /// Holds `action` for one decision; returns (frame, reward, terminated, truncated, info).
    /// `info["min_obstacle_m"]`: the closest approach to an obstacle during the step, m.
    fn step<'py>(&mut self, py: Python<'py>, action: usize) -> PyResult<(Bound<'py, PyAny>, f32, bool, bool, Bound<'py, PyDict>)> {
        let s = self.env.step(action).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let info = self.info(py)?;
        info.set_item("success", s.truncated)?;
        info.set_item("min_obstacle_m", s.min_obstacle_m)?;
        Ok((self.frame(py)?, s.reward, s.terminated, s.truncated, info))
    }

    /// Holds an explicit body-FRD command for one decision (forward m/s, yaw rate rad/s, within
    /// Table 4's fastest action): a mission navigator's turn in place. Returns what `step` returns.
    fn step_command<'py>(&mut self, py: Python<'py>, forward_mps: f32, yaw_rate_rps: f32) -> PyResult<(Bound<'py, PyAny>, f32, bool, bool, Bound<'py, PyDict>)> {
        let s = self.env.step_command(nav_core::avoid::AvoidAction { forward_mps, yaw_rate_rps }).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let info = self.info(py)?;
        info.set_item("success", s.truncated)?;
        info.set_item("min_obstacle_m", s.min_obstacle_m)?;
        Ok((self.frame(py)?, s.reward, s.terminated, s.truncated, info))
    }

    /// Resets to `seed` and holds `actions` in turn without rendering (a recorded flight
    /// replayed, e.g. to branch it at a decision); stops early if one collides. Returns
    /// (terminated, truncated, decisions) of the last step taken; the frame is left stale.
    fn replay_blind(&mut self, seed: u64, actions: Vec<usize>) -> PyResult<(bool, bool, u32)> {
        self.env.reset(seed).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let mut last = (false, false, 0);
        for a in actions {
            let s = self.env.step_blind(a).map_err(|e| PyValueError::new_err(e.to_string()))?;
            last = (s.terminated, s.truncated, s.decisions);
            if s.terminated || s.truncated {
                break;
            }
        }
        Ok(last)
    }

    /// The privileged expert (defaults, or `margin_m` / `horizon_decisions`) flies blind from
    /// here to the end of the episode; returns (success, decisions). Whether the flight can
    /// still be saved from the current state: outcome labels for the probes.
    #[pyo3(signature = (margin_m=None, horizon_decisions=None))]
    fn expert_rollout(&mut self, margin_m: Option<f32>, horizon_decisions: Option<u32>) -> PyResult<(bool, u32)> {
        let cfg = self.expert_config(horizon_decisions, None, margin_m, None, None, None, false);
        let s = self.env.expert_rollout(&cfg).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((s.truncated, s.decisions))
    }

    /// Starts the episode of `seed` like `reset` without rendering the first frame (it stays
    /// stale until `step`); returns its depth scan, float32 (32,) as `depth_scan`.
    fn reset_scan<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.env.reset_blind(seed).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        self.depth_scan(py, sim_harness::avoid_env::SCAN_BINS)
    }

    /// Current frame, uint8 (240, 320, 3).
    fn frame<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = self.env.config().sim.camera;
        Ok(PyArray1::from_slice(py, self.env.frame()).reshape([c.height as usize, c.width as usize, 3])?.into_any())
    }

    /// Depth of the current view, float32 (240, 320), m along each pixel's ray (sky: the
    /// camera's max range). Privileged (for probes and depth baselines): the camera policy
    /// sees `frame()` only.
    fn depth<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = self.env.config().sim.camera;
        let mut d = vec![0f32; c.width as usize * c.height as usize];
        self.env.render_depth(&mut d).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(PyArray1::from_vec(py, d).reshape([c.height as usize, c.width as usize])?.into_any())
    }

    /// The depth scan of the current view, float32 (bins,) in [0, 1], left to right: per bin
    /// the nearest depth over the horizon band rows `SCAN_BAND_ROWS`, capped at `SCAN_CAP_M`,
    /// divided by it (`sim_harness::avoid_env::AvoidEnv::depth_scan`; only the band is rendered).
    /// The avoidance pipeline's perfect-perception observation. Privileged.
    #[pyo3(signature = (bins=32))]
    fn depth_scan<'py>(&mut self, py: Python<'py>, bins: usize) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let mut out = vec![0f32; bins];
        self.env.depth_scan(&mut out).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Holds `action` for one decision without rendering the RGB frame (which goes stale), then
    /// scans the new view: (depth scan float32 (32,) as `depth_scan`, reward, terminated,
    /// truncated). The same physics as `step`: a perfect-perception flight's decision.
    fn step_scan<'py>(&mut self, py: Python<'py>, action: usize) -> PyResult<(Bound<'py, PyArray1<f32>>, f32, bool, bool)> {
        let mut out = vec![0f32; sim_harness::avoid_env::SCAN_BINS];
        let s = self.env.step_scan(action, &mut out).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, out), s.reward, s.terminated, s.truncated))
    }

    /// Eye-level range scan of the current view, float32 (bins,), m, left to right: each bin
    /// the nearest obstacle over its image columns on the horizontal ray at camera height
    /// (the camera's max range, 60 m, where nothing is hit). Privileged: a perception target.
    #[pyo3(signature = (bins=32))]
    fn range_scan<'py>(&mut self, py: Python<'py>, bins: usize) -> PyResult<Bound<'py, PyAny>> {
        let mut out = vec![0f32; bins];
        self.env.range_scan(&mut out).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyArray1::from_vec(py, out).into_any())
    }

    /// State of the running episode: position_ned (m), nearest_obstacle_m, collision, family, decisions.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let sim = self.env.sim().ok_or_else(|| PyRuntimeError::new_err("call reset() first"))?;
        let d = PyDict::new(py);
        let st = sim.state();
        d.set_item("position_ned", PyArray1::from_slice(py, &st.position_ned_m))?;
        d.set_item("yaw_rad", st.euler_rad[2])?;
        d.set_item("nearest_obstacle_m", sim.nearest_obstacle_m())?;
        d.set_item("collision", sim.collision().is_some())?;
        d.set_item("family", sim.scenario().family.map(|f| f.name()))?;
        d.set_item("time_s", sim.time_s())?;
        Ok(d)
    }

    /// The privileged expert's value of each Table 4 action in the current state (5 floats:
    /// model steps survived plus a clearance bonus < 1; see `sim_harness::avoid_expert`).
    /// Uses the true obstacles, so it labels states for imitation; a camera policy never sees it.
    /// `horizon_decisions`, `middle_decisions`, `margin_m`, `clearance_cap_m`, `openness_weight`,
    /// `second_stage`: lookahead settings (None: the defaults the shipped models were trained with).
    /// `seen_frames`: None looks ahead over every obstacle; k over only those the camera showed
    /// at eye level in one of the last k frames (the visible-only expert).
    /// `steady_motion`: plan as if the vehicle flew straight along its heading at its current
    /// horizontal speed (no yaw rate, no sideslip): an expert that does not know the lagging
    /// motion state a camera policy can only infer from its frames (a diagnostic).
    /// `known_always` (with `seen_frames`): also every known obstacle (the walls, the map's), seen or not.
    /// `shift_closed`: every second-segment length (`ExpertConfig::shift_closed`).
    #[pyo3(signature = (horizon_decisions=None, middle_decisions=None, margin_m=None, seen_frames=None, steady_motion=false, clearance_cap_m=None, openness_weight=None, second_stage=None, known_always=false, shift_closed=false))]
    #[allow(clippy::too_many_arguments)]
    fn expert_values(&self, horizon_decisions: Option<u32>, middle_decisions: Option<u32>, margin_m: Option<f32>, seen_frames: Option<u32>, steady_motion: bool, clearance_cap_m: Option<f32>, openness_weight: Option<f32>, second_stage: Option<u32>, known_always: bool, shift_closed: bool) -> PyResult<Vec<f32>> {
        let sim = self.env.sim().ok_or_else(|| PyRuntimeError::new_err("call reset() first"))?;
        let mut state = sim.state();
        if steady_motion {
            let speed = state.velocity_ned_mps[0].hypot(state.velocity_ned_mps[1]);
            let (sy, cy) = state.euler_rad[2].sin_cos();
            state.velocity_ned_mps[0] = speed * cy;
            state.velocity_ned_mps[1] = speed * sy;
            state.body_rates_rps[2] = 0.0;
        }
        let cfg = self.expert_config(horizon_decisions, middle_decisions, margin_m, clearance_cap_m, openness_weight, second_stage, shift_closed);
        Ok(match seen_frames {
            None => cfg.action_values(sim.scenario(), &state).to_vec(),
            Some(k) => {
                let seen = if known_always { self.env.visible_or_known_scenario(k.max(1)) } else { self.env.visible_scenario(k.max(1)) };
                let sc = seen.ok_or_else(|| PyRuntimeError::new_err("call reset() first"))?;
                cfg.action_values(&sc, &state).to_vec()
            }
        })
    }

    /// The arena's inclusion fence, the inner faces of its boundary walls (known geometry):
    /// (north_min, north_max, east_min, east_max), m, local NED.
    fn fence(&self) -> PyResult<(f32, f32, f32, f32)> {
        let sim = self.env.sim().ok_or_else(|| PyRuntimeError::new_err("call reset() first"))?;
        let f = sim.scenario().boundary_fence();
        Ok((f.north_min_m, f.north_max_m, f.east_min_m, f.east_max_m))
    }

    /// What the autopilot reports of the motion (LOCAL_POSITION_NED, ATTITUDE): (north m,
    /// east m, velocity north m/s, velocity east m/s, yaw rad, yaw rate rad/s), local NED. The
    /// fence guard's input; not an observation of the camera policy.
    fn kinematics(&self) -> PyResult<(f32, f32, f32, f32, f32, f32)> {
        let sim = self.env.sim().ok_or_else(|| PyRuntimeError::new_err("call reset() first"))?;
        let st = sim.state();
        Ok((st.position_ned_m[0], st.position_ned_m[1], st.velocity_ned_mps[0], st.velocity_ned_mps[1], st.euler_rad[2], st.body_rates_rps[2]))
    }

    /// Family the seed selects.
    fn family_for_seed(&self, seed: u64) -> &'static str {
        self.env.family_for_seed(seed).name()
    }
}

/// `n` avoidance episodes stepped together on depth scans, no RGB (`sim_harness::avoid_batch`):
/// the reinforcement-learning env of the avoidance pipeline. Each call spreads the slots over
/// `threads` Rust threads with the GIL released. A slot whose episode ended keeps its last state
/// until `reset` gives it a new seed.
#[pyclass(unsendable)]
struct AvoidBatch {
    batch: RsAvoidBatch,
    interval_s: f32,
}

#[pymethods]
impl AvoidBatch {
    /// `n` slots (1..=4096) with `AvoidEnv`'s settings; `threads` 0: every core.
    #[new]
    #[pyo3(signature = (n, family=None, threads=0, decision_interval_s=0.4, altitude_m=1.5, success_decisions=50, reward_cap_m=10.0))]
    fn new(n: usize, family: Option<&str>, threads: usize, decision_interval_s: f32, altitude_m: f32, success_decisions: u32, reward_cap_m: f32) -> PyResult<Self> {
        let cfg = avoid_config(family, decision_interval_s, altitude_m, success_decisions, reward_cap_m, false)?;
        let batch = RsAvoidBatch::new(n, cfg, threads).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(AvoidBatch { batch, interval_s: decision_interval_s })
    }

    /// Slots in the batch.
    fn __len__(&self) -> usize {
        self.batch.len()
    }

    /// Starts the episode of `seeds[k]` in slot `slots[k]` (all slots in order when `slots` is
    /// None); returns every slot's depth scan, float32 (n, 32).
    #[pyo3(signature = (seeds, slots=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<u64>, slots: Option<Vec<usize>>) -> PyResult<Bound<'py, PyAny>> {
        let b = &mut self.batch;
        py.detach(|| b.reset(&seeds, slots.as_deref())).map_err(|e| PyValueError::new_err(e.to_string()))?;
        self.scans(py)
    }

    /// Holds `actions[k]` in slot `k` for one decision, every slot (each must have a running
    /// episode); returns (scans float32 (n, 32), rewards float32 (n,) eq. 9, terminated bool (n,),
    /// truncated bool (n,), min_obstacle_m float32 (n,): the closest approach during the step).
    fn step<'py>(&mut self, py: Python<'py>, actions: Vec<usize>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<f32>>)> {
        let b = &mut self.batch;
        py.detach(|| b.step(&actions)).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let st = self.batch.steps();
        Ok((
            self.scans(py)?,
            PyArray1::from_iter(py, st.iter().map(|s| s.reward)),
            PyArray1::from_iter(py, st.iter().map(|s| s.terminated)),
            PyArray1::from_iter(py, st.iter().map(|s| s.truncated)),
            PyArray1::from_iter(py, st.iter().map(|s| s.min_obstacle_m)),
        ))
    }

    /// Every slot's current depth scan, float32 (n, 32).
    fn scans<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyArray1::from_slice(py, self.batch.scans()).reshape([self.batch.len(), sim_harness::avoid_env::SCAN_BINS])?.into_any())
    }

    /// The expert's value of each Table 4 action in every slot's state, float32 (n, 5), as
    /// `AvoidEnv.expert_values(margin_m=..., seen_frames=...)` gives it (defaults otherwise).
    #[pyo3(signature = (margin_m=None, seen_frames=None))]
    fn expert_values<'py>(&mut self, py: Python<'py>, margin_m: Option<f32>, seen_frames: Option<u32>) -> PyResult<Bound<'py, PyAny>> {
        let cfg = expert_config(self.interval_s, None, None, margin_m, None, None, None, false);
        let mut out = vec![0f32; self.batch.len() * AVOID_ACTIONS_N];
        let b = &mut self.batch;
        py.detach(|| b.expert_values(&cfg, seen_frames, &mut out)).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyArray1::from_vec(py, out).reshape([self.batch.len(), AVOID_ACTIONS_N])?.into_any())
    }

    /// The scenario family of each slot's running episode.
    fn families(&self) -> Vec<Option<&'static str>> {
        (0..self.batch.len()).map(|i| self.batch.env(i).and_then(|e| e.sim()).and_then(|s| s.scenario().family).map(|f| f.name())).collect()
    }
}

/// The runtime's fence guard (`nav_core::fence`), the same code `flightd` flies: keeps the
/// avoidance policy's choice inside a known rectangular boundary.
#[pyclass]
struct FenceGuard {
    fence: Fence,
    cfg: GuardConfig,
}

#[pymethods]
impl FenceGuard {
    /// `fence`: (north_min, north_max, east_min, east_max), m, local NED; `margin_m`: distance
    /// the predicted path keeps from each edge; `horizon_decisions`: prediction length;
    /// `q_tolerance`: how far below the policy's best Q a fence-safe action may be chosen.
    #[new]
    #[pyo3(signature = (fence, margin_m=None, horizon_decisions=None, q_tolerance=None))]
    fn new(fence: (f32, f32, f32, f32), margin_m: Option<f32>, horizon_decisions: Option<u32>, q_tolerance: Option<f32>) -> PyResult<Self> {
        let d = GuardConfig::default();
        let cfg = GuardConfig { margin_m: margin_m.unwrap_or(d.margin_m), horizon_decisions: horizon_decisions.unwrap_or(d.horizon_decisions), q_tolerance: q_tolerance.unwrap_or(d.q_tolerance), ..d };
        let fence = Fence { north_min_m: fence.0, north_max_m: fence.1, east_min_m: fence.2, east_max_m: fence.3 };
        fence.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
        cfg.validate().map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(FenceGuard { fence, cfg })
    }

    /// Per action, the clearance from the fence its best continuation keeps, m (see
    /// `clearances_m` in `nav_core::fence`). `kin` as `AvoidEnv.kinematics()`.
    fn clearances_m(&self, kin: (f32, f32, f32, f32, f32, f32)) -> Vec<f32> {
        self.cfg.clearances_m(&self.fence, &kinematics(kin)).to_vec()
    }

    /// The guarded choice for Q values `q` (5 floats): (action, policy's action, any_safe).
    fn choose(&self, q: Vec<f32>, kin: (f32, f32, f32, f32, f32, f32)) -> PyResult<(usize, usize, bool)> {
        let q: [f32; AVOID_ACTIONS_N] = q.try_into().map_err(|v: Vec<f32>| PyValueError::new_err(format!("choose: q has {} values; the avoidance policy has {AVOID_ACTIONS_N} actions", v.len())))?;
        let c = self.cfg.choose(&self.fence, &kinematics(kin), &q);
        Ok((c.action, c.policy_action, c.any_safe))
    }
}

fn kinematics(k: (f32, f32, f32, f32, f32, f32)) -> Kinematics {
    Kinematics { north_m: k.0, east_m: k.1, velocity_north_mps: k.2, velocity_east_mps: k.3, yaw_rad: k.4, yaw_rate_rps: k.5 }
}

/// Rust core of QuadPlan-v0.
#[pyclass(unsendable)]
struct PlanEnv {
    env: RsPlanEnv,
}

#[pymethods]
impl PlanEnv {
    #[new]
    #[pyo3(signature = (max_steps=100, obstacles=4, distance_unit_px=1.0))]
    fn new(max_steps: u32, obstacles: u32, distance_unit_px: f32) -> PyResult<Self> {
        if !(distance_unit_px.is_finite() && distance_unit_px > 0.0) {
            return Err(PyValueError::new_err(format!(
                "distance_unit_px = {distance_unit_px}: eq. 7's distance unit must be a positive number of px (1: pixels, 7: steps)"
            )));
        }
        Ok(PlanEnv { env: RsPlanEnv::new(PlanConfig { max_steps, obstacles, distance_unit_px, ..PlanConfig::default() }) })
    }

    /// Starts the episode of `seed`; returns the observation, float32 (3, 120, 160).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyAny>> {
        self.env.reset(seed);
        self.observation(py)
    }

    /// Takes heading `action`; returns (obs, reward, terminated, truncated, info).
    fn step<'py>(&mut self, py: Python<'py>, action: usize) -> PyResult<(Bound<'py, PyAny>, f32, bool, bool, Bound<'py, PyDict>)> {
        let s = self.env.step(action).ok_or_else(|| PyValueError::new_err(format!("action {action} not in Discrete(12), or the episode is over (call reset)")))?;
        let info = self.info(py)?;
        info.set_item("success", s.success)?;
        info.set_item("steps", s.steps)?;
        Ok((self.observation(py)?, s.reward, s.terminated, s.truncated, info))
    }

    /// Observation, float32 (3, 120, 160).
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyArray1::from_slice(py, self.env.observation()).reshape([MAP_C, MAP_H, MAP_W])?.into_any())
    }

    /// Occupancy, uint8 (120, 160).
    fn occupancy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyArray1::from_slice(py, self.env.map().cells()).reshape([MAP_H, MAP_W])?.into_any())
    }

    /// position_px, goal_px, astar_steps.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let p = self.env.position();
        let g = self.env.goal();
        d.set_item("position_px", PyArray1::from_slice(py, &[p.0, p.1]))?;
        d.set_item("goal_px", PyArray1::from_slice(py, &[g.0, g.1]))?;
        d.set_item("astar_steps", self.env.astar_steps())?;
        Ok(d)
    }
}

fn grid(occ: &PyReadonlyArray2<'_, u8>) -> PyResult<GridMap> {
    if occ.shape() != [MAP_H, MAP_W] {
        return Err(PyValueError::new_err(format!("occupancy has shape {:?}, needs ({MAP_H}, {MAP_W})", occ.shape())));
    }
    let cells: Vec<u8> = occ.as_array().iter().copied().collect();
    GridMap::from_cells(&cells).ok_or_else(|| PyValueError::new_err("occupancy has the wrong size"))
}

/// Optimal heading sequence on the 12-heading lattice, or None if the goal is unreachable.
#[pyfunction]
fn astar(occupancy: PyReadonlyArray2<'_, u8>, start: (f32, f32), goal: (f32, f32)) -> PyResult<Option<Vec<usize>>> {
    let g = grid(&occupancy)?;
    Ok(nav_core::plan::astar(&g, start, goal).ok().map(|p| p.actions))
}

/// Per heading, steps to the goal when it is taken first and A* is followed after it (None:
/// the heading collides or strands the vehicle); see `nav_core::plan::heading_costs`.
#[pyfunction]
fn heading_costs(occupancy: PyReadonlyArray2<'_, u8>, position: (f32, f32), goal: (f32, f32)) -> PyResult<Vec<Option<u32>>> {
    let g = grid(&occupancy)?;
    Ok(nav_core::plan::heading_costs(&g, position, goal).to_vec())
}

/// Per heading, what one step from `position` does on the known map: "reached", "collided" (the
/// 7 px segment hits an obstacle or leaves the map; the vehicle stays) or "moved"; see
/// `nav_core::plan::plan_step`, the step `PlanEnv` takes.
#[pyfunction]
fn heading_outcomes(occupancy: PyReadonlyArray2<'_, u8>, position: (f32, f32), goal: (f32, f32)) -> PyResult<Vec<&'static str>> {
    use nav_core::reward::PlanOutcome;
    let g = grid(&occupancy)?;
    Ok((0..nav_core::plan::HEADINGS)
        .map(|k| match nav_core::plan::plan_step(&g, position, goal, k).outcome {
            PlanOutcome::Reached => "reached",
            PlanOutcome::Collided => "collided",
            PlanOutcome::Moved => "moved",
        })
        .collect())
}

/// The heading flown from network scores `q` (12) under the named planner rules ("all",
/// "mask-goal", "mask" or "none"; see `nav_core::plan::PlanRules`), given the positions already flown
/// (start and current included, px): `(heading, chooser)` with chooser "network", "mask",
/// "goal_step" or "no_revisit", or None if a score is not finite or every heading collides.
/// The one decision `flightd plan` makes; see `nav_core::plan::choose_heading`.
#[pyfunction]
#[pyo3(signature = (occupancy, position, goal, q, visited, rules="all"))]
fn choose_heading(occupancy: PyReadonlyArray2<'_, u8>, position: (f32, f32), goal: (f32, f32), q: Vec<f32>, visited: Vec<(f32, f32)>, rules: &str) -> PyResult<Option<(usize, &'static str)>> {
    use nav_core::plan::{Chooser, PlanRules};
    let g = grid(&occupancy)?;
    let rules = PlanRules::from_name(rules).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let q: [f32; nav_core::plan::HEADINGS] = q.try_into().map_err(|v: Vec<f32>| PyValueError::new_err(format!("q has {} scores; the planner has {} headings", v.len(), nav_core::plan::HEADINGS)))?;
    Ok(nav_core::plan::choose_heading(&g, position, goal, &q, &visited, rules).map(|(k, c)| {
        (k, match c {
            Chooser::Network => "network",
            Chooser::Mask => "mask",
            Chooser::GoalStep => "goal_step",
            Chooser::NoRevisit => "no_revisit",
        })
    }))
}

/// RRT heading sequence on the same lattice, or None if it found no path in its budget.
#[pyfunction]
#[pyo3(signature = (occupancy, start, goal, seed=0, max_iterations=5000, goal_bias=0.1))]
fn rrt(occupancy: PyReadonlyArray2<'_, u8>, start: (f32, f32), goal: (f32, f32), seed: u64, max_iterations: usize, goal_bias: f32) -> PyResult<Option<Vec<usize>>> {
    let g = grid(&occupancy)?;
    Ok(nav_core::plan::rrt(&g, start, goal, &RrtConfig { max_iterations, goal_bias, seed }).ok().map(|p| p.actions))
}

/// The family a seed selects when no family is fixed (`QuadAvoid-v0`'s `reset(seed)`): the rule
/// of `sim_harness::avoid_env::AvoidEnv::family_for_seed`, asked of an env that fixes none.
#[pyfunction]
fn family_of_seed(seed: u64) -> &'static str {
    RsAvoidEnv::new(AvoidConfig { family: None, ..AvoidConfig::default() }).family_for_seed(seed).name()
}

/// Scenario of `family` and `seed` as a JSON string (obstacles, spawn, bounds).
#[pyfunction]
fn scenario_json(family: &str, seed: u64) -> PyResult<String> {
    let f: Family = family.parse().map_err(|e: sim_harness::ScenarioError| PyValueError::new_err(e.to_string()))?;
    serde_json::to_string(&Scenario::generate(f, seed)).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Renders the view from the spawn of `family`/`seed` at `altitude_m`: (rgb uint8 HxWx3, depth float32 HxW m).
#[pyfunction]
#[pyo3(signature = (family, seed, altitude_m=1.5, randomise=false))]
fn render_spawn_view<'py>(py: Python<'py>, family: &str, seed: u64, altitude_m: f32, randomise: bool) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let f: Family = family.parse().map_err(|e: sim_harness::ScenarioError| PyValueError::new_err(e.to_string()))?;
    let sc = Scenario::generate(f, seed);
    let mut cfg = SimConfig::default();
    cfg.camera.randomise = randomise;
    let mut sim = Sim::new(&sc, cfg).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    sim.randomise_camera(seed);
    sim.teleport(sc.spawn.north_m, sc.spawn.east_m, altitude_m, sc.spawn.yaw_rad);
    let (w, h) = (sim.camera_width(), sim.camera_height());
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0f32; w * h];
    sim.render_rgb_depth(&mut rgb, &mut depth);
    Ok((PyArray1::from_vec(py, rgb).reshape([h, w, 3])?.into_any(), PyArray1::from_vec(py, depth).reshape([h, w])?.into_any()))
}

/// The held-out or validation mission of `seed` (`nav_core::mission::generate`, family seed % 3):
/// a dict with `scenario_json` (the whole world, `goal_ned_m` set, its spawn the start),
/// `family`, `start_ned_m`, `goal_ned_m`, `unknown_on_path` (unknown obstacles within 1 m of
/// the known-map A* path) and `astar_known_steps`; None when the world allows no such goal.
#[pyfunction]
fn mission<'py>(py: Python<'py>, seed: u64) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(m) = nav_core::mission::generate(nav_core::mission::family_of_seed(seed), seed) else { return Ok(None) };
    let d = PyDict::new(py);
    let s = &m.scenario;
    d.set_item("scenario_json", serde_json::to_string(s).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)?;
    d.set_item("family", s.family.map(|f| f.name()))?;
    d.set_item("start_ned_m", (s.spawn.north_m, s.spawn.east_m))?;
    d.set_item("goal_ned_m", s.goal_ned_m.map(|g| (g[0], g[1])))?;
    d.set_item("unknown_on_path", m.unknown_on_path)?;
    d.set_item("astar_known_steps", m.astar_known_steps)?;
    Ok(Some(d))
}

/// The mission file (TOML text, `nav_core::mission::MissionFile`) of mission `seed`, its known
/// map read from `scenario_file` (a path relative to the mission file's folder).
#[pyfunction]
fn mission_toml(seed: u64, scenario_file: &str) -> PyResult<String> {
    let m = nav_core::mission::generate(nav_core::mission::family_of_seed(seed), seed).ok_or_else(|| PyValueError::new_err(format!("seed {seed} has no mission")))?;
    m.mission_file(std::path::Path::new(scenario_file)).to_toml().map_err(|e| PyValueError::new_err(format!("scenario_file {scenario_file:?}: {e}")))
}

fn scenario_of(json: &str) -> PyResult<Scenario> {
    let s: Scenario = serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("scenario_json: {e}")))?;
    s.validate(std::path::Path::new("scenario_json")).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(s)
}

/// The two maps of a world (`nav_core::mission::MissionMaps`), in its arena frame: (known uint8
/// (120, 160), full uint8 (120, 160): known and unknown obstacles at flight altitude, frame
/// (north_max_m, east_min_m, m_per_px)); every footprint grown by `margin_m`.
#[pyfunction]
#[pyo3(signature = (scenario_json, margin_m=nav_core::mission::MISSION_MARGIN_M))]
fn mission_maps<'py>(py: Python<'py>, scenario_json: &str, margin_m: f32) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, (f32, f32, f32))> {
    let s = scenario_of(scenario_json)?;
    let frame = nav_core::mission::arena_frame(s.half_extent_m);
    let maps = nav_core::mission::MissionMaps::of(&s, frame, margin_m);
    let arr = |g: &GridMap| -> PyResult<Bound<'py, PyAny>> { Ok(PyArray1::from_slice(py, g.cells()).reshape([MAP_H, MAP_W])?.into_any()) };
    Ok((arr(&maps.known)?, arr(&maps.full)?, (frame.north_max_m, frame.east_min_m, frame.m_per_px)))
}

/// A* on `occupancy` (a grid `mission_maps` returned, in its `frame` = (north_max_m, east_min_m,
/// m_per_px)) from `start` to `goal` (north, east, m): (waypoints (north, east) m, start first and the
/// goal last, length m: the lattice steps plus the last leg), or None when the goal is unreachable
/// (`nav_core::plan::astar`, `nav_core::mission::path_to_metres`, `lattice_length_m`).
#[pyfunction]
fn astar_path_m(occupancy: PyReadonlyArray2<'_, u8>, frame: (f32, f32, f32), start: (f32, f32), goal: (f32, f32)) -> PyResult<Option<(Vec<(f32, f32)>, f32)>> {
    let g = grid(&occupancy)?;
    let f = nav_core::raster::MapFrame { north_max_m: frame.0, east_min_m: frame.1, m_per_px: frame.2 };
    let goal_px = f.to_px(goal.0, goal.1);
    Ok(nav_core::plan::astar(&g, f.to_px(start.0, start.1), goal_px)
        .ok()
        .map(|p| (nav_core::mission::path_to_metres(&p, &f, goal), nav_core::mission::lattice_length_m(&p, &f, goal_px))))
}

/// The arbitration rule between the global path and the avoidance policy
/// (`nav_core::mission::Navigator`, the code `flightd fly --mission` flies). Settings left None
/// take `NavConfig::default()`.
#[pyclass(unsendable)]
struct Navigator {
    nav: nav_core::mission::Navigator,
}

fn nav_event(e: nav_core::mission::NavEvent) -> (&'static str, Option<u16>) {
    use nav_core::mission::NavEvent;
    match e {
        NavEvent::WaypointReached(i) => ("waypoint_reached", Some(i)),
        NavEvent::AvoidTakeover => ("avoid_takeover", None),
        NavEvent::Clear => ("clear", None),
        NavEvent::OffPath => ("off_path", None),
        NavEvent::GoalReached => ("goal_reached", None),
    }
}

#[pymethods]
impl Navigator {
    #[new]
    #[pyo3(signature = (goal, path, q_tolerance=None, lookahead_m=None, track_time_s=None, clear_decisions=None, replan_off_path_m=None, goal_radius_m=None, turn_in_place_rad=None, replan_on_clear=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(goal: (f32, f32), path: Vec<(f32, f32)>, q_tolerance: Option<f32>, lookahead_m: Option<f32>, track_time_s: Option<f32>, clear_decisions: Option<u32>, replan_off_path_m: Option<f32>, goal_radius_m: Option<f32>, turn_in_place_rad: Option<f32>, replan_on_clear: Option<bool>) -> PyResult<Self> {
        let d = nav_core::mission::NavConfig::default();
        let cfg = nav_core::mission::NavConfig {
            q_tolerance: q_tolerance.unwrap_or(d.q_tolerance),
            lookahead_m: lookahead_m.unwrap_or(d.lookahead_m),
            track_time_s: track_time_s.unwrap_or(d.track_time_s),
            clear_decisions: clear_decisions.unwrap_or(d.clear_decisions),
            replan_off_path_m: replan_off_path_m.unwrap_or(d.replan_off_path_m),
            goal_radius_m: goal_radius_m.unwrap_or(d.goal_radius_m),
            turn_in_place_rad: turn_in_place_rad.unwrap_or(d.turn_in_place_rad),
            replan_on_clear: replan_on_clear.unwrap_or(d.replan_on_clear),
            goal_turn_radius_m: d.goal_turn_radius_m,
        };
        if !(cfg.q_tolerance >= 0.0 && cfg.lookahead_m > 0.0 && cfg.track_time_s > 0.0 && cfg.goal_radius_m > 0.0 && cfg.replan_off_path_m > 0.0) {
            return Err(PyValueError::new_err(format!("navigator settings out of range: {cfg:?} (q_tolerance >= 0, the others > 0)")));
        }
        let nav = nav_core::mission::Navigator::new(cfg, goal, &path).map_err(|e| PyValueError::new_err(format!("path: {e}")))?;
        Ok(Navigator { nav })
    }

    /// Replaces the path (a re-plan).
    fn set_path(&mut self, path: Vec<(f32, f32)>) -> PyResult<()> {
        self.nav.set_path(&path).map_err(|e| PyValueError::new_err(format!("path: {e}")))
    }

    /// One decision at `position` (north, east, m), `yaw_rad`, with the policy's 5 Q-values or
    /// None (follow only): a dict with action, path_action, mode ("follow"/"avoid"), event
    /// (None or its name), waypoint (for "waypoint_reached"), replan, goal_distance_m, off_path_m.
    #[pyo3(signature = (position, yaw_rad, q=None))]
    fn decide<'py>(&mut self, py: Python<'py>, position: (f32, f32), yaw_rad: f32, q: Option<Vec<f32>>) -> PyResult<Bound<'py, PyDict>> {
        let q: Option<[f32; AVOID_ACTIONS_N]> = q
            .map(|v| v.try_into().map_err(|v: Vec<f32>| PyValueError::new_err(format!("q has {} values; Table 4 has {AVOID_ACTIONS_N} actions", v.len()))))
            .transpose()?;
        if let Some(q) = &q {
            if q.iter().any(|v| !v.is_finite()) {
                return Err(PyValueError::new_err(format!("q {q:?} is not finite")));
            }
        }
        let dec = self.nav.decide(position, yaw_rad, q.as_ref());
        let d = PyDict::new(py);
        d.set_item("action", dec.action)?;
        d.set_item("turn_in_place", dec.turn_in_place)?;
        d.set_item("forward_mps", decimal(dec.command.forward_mps))?;
        d.set_item("yaw_rate_rps", decimal(dec.command.yaw_rate_rps))?;
        d.set_item("path_action", dec.path_action)?;
        d.set_item("mode", match dec.mode { nav_core::mission::NavMode::Follow => "follow", nav_core::mission::NavMode::Avoid => "avoid" })?;
        let (ev, wp) = dec.event.map(nav_event).map_or((None, None), |(n, w)| (Some(n), w));
        d.set_item("event", ev)?;
        d.set_item("waypoint", wp)?;
        d.set_item("replan", dec.replan)?;
        d.set_item("goal_distance_m", dec.goal_distance_m)?;
        d.set_item("off_path_m", dec.off_path_m)?;
        Ok(d)
    }

    /// The current path's waypoints (north, east), m.
    fn path(&self) -> Vec<(f32, f32)> {
        self.nav.path().to_vec()
    }

    /// (re-plans so far, avoid take-overs so far).
    fn counts(&self) -> (u32, u32) {
        self.nav.counts()
    }

    /// The settings in force, as a dict.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.nav.config();
        let d = PyDict::new(py);
        d.set_item("q_tolerance", decimal(c.q_tolerance))?;
        d.set_item("lookahead_m", decimal(c.lookahead_m))?;
        d.set_item("track_time_s", decimal(c.track_time_s))?;
        d.set_item("clear_decisions", c.clear_decisions)?;
        d.set_item("replan_off_path_m", decimal(c.replan_off_path_m))?;
        d.set_item("goal_radius_m", decimal(c.goal_radius_m))?;
        d.set_item("turn_in_place_rad", decimal(c.turn_in_place_rad))?;
        d.set_item("replan_on_clear", c.replan_on_clear)?;
        d.set_item("goal_turn_radius_m", decimal(c.goal_turn_radius_m))?;
        Ok(d)
    }
}

/// An f32 constant as the Python float of its shortest decimal (0.4, not 0.4000000059604645): the
/// number the Rust source writes, and the same f32 again when the runtime parses it from a card.
fn decimal(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

/// The simulator's Python face: envs, planners, the fence guard and the tables the models are
/// trained with (typed stub: `quadsim.pyi`).
#[pymodule]
fn quadsim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<AvoidEnv>()?;
    m.add_class::<AvoidBatch>()?;
    m.add_class::<PlanEnv>()?;
    m.add_class::<FenceGuard>()?;
    m.add_class::<Navigator>()?;
    m.add_function(wrap_pyfunction!(mission, m)?)?;
    m.add_function(wrap_pyfunction!(mission_toml, m)?)?;
    m.add_function(wrap_pyfunction!(mission_maps, m)?)?;
    m.add_function(wrap_pyfunction!(astar_path_m, m)?)?;
    m.add_function(wrap_pyfunction!(astar, m)?)?;
    m.add_function(wrap_pyfunction!(rrt, m)?)?;
    m.add_function(wrap_pyfunction!(heading_costs, m)?)?;
    m.add_function(wrap_pyfunction!(heading_outcomes, m)?)?;
    m.add_function(wrap_pyfunction!(choose_heading, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_json, m)?)?;
    m.add_function(wrap_pyfunction!(render_spawn_view, m)?)?;
    m.add_function(wrap_pyfunction!(family_of_seed, m)?)?;
    let families: Vec<&'static str> = Family::ALL.iter().map(|f| f.name()).collect();
    m.add("FAMILIES", pyo3::types::PyTuple::new(m.py(), families)?)?;
    m.add("EVAL_SEED_START", EVAL_SEED_START)?;
    m.add("SCAN_BAND_ROWS", sim_harness::avoid_env::SCAN_BAND_ROWS)?;
    m.add("SCAN_CAP_M", decimal(sim_harness::avoid_env::SCAN_CAP_M))?;
    m.add("SCAN_BINS", sim_harness::avoid_env::SCAN_BINS)?;
    m.add("DECISION_INTERVAL_S", decimal(nav_core::avoid::DECISION_INTERVAL_S))?;
    let actions: Vec<(f64, f64)> = nav_core::avoid::AVOID_ACTIONS.iter().map(|a| (decimal(a.forward_mps), decimal(a.yaw_rate_rps))).collect();
    m.add("AVOID_ACTIONS", actions)?;
    let table = pyo3::types::PyList::empty(m.py());
    for a in nav_core::avoid::AVOID_ACTIONS {
        let d = PyDict::new(m.py());
        d.set_item("forward_mps", decimal(a.forward_mps))?;
        d.set_item("yaw_rate_rps", decimal(a.yaw_rate_rps))?;
        table.append(d)?;
    }
    m.add("AVOID_ACTION_TABLE", table)?;
    m.add("SUCCESS_DECISIONS", nav_core::avoid::SUCCESS_DECISIONS)?;
    m.add("WINDOW", nav_core::avoid::WINDOW)?;
    m.add("FEATURES", nav_core::avoid::FEATURES)?;
    m.add("IMAGE_WIDTH", nav_core::avoid::IMAGE_WIDTH)?;
    m.add("IMAGE_HEIGHT", nav_core::avoid::IMAGE_HEIGHT)?;
    m.add("MAP_HEIGHT", MAP_H)?;
    m.add("MAP_WIDTH", MAP_W)?;
    m.add("MAP_CHANNELS", MAP_C)?;
    let headings: Vec<(f64, f64, f64)> = (0..nav_core::plan::HEADINGS)
        .map(|k| {
            let (d_row, d_col) = nav_core::plan::heading_delta(k);
            (decimal(k as f32 * 360.0 / nav_core::plan::HEADINGS as f32), decimal(d_row), decimal(d_col))
        })
        .collect();
    m.add("PLAN_HEADINGS", headings)?;
    m.add("PLAN_STEP_PX", decimal(nav_core::plan::STEP_PX))?;
    m.add("PLAN_GOAL_RADIUS_PX", decimal(nav_core::plan::GOAL_RADIUS_PX))?;
    m.add("MISSION_HELD_OUT_SEED_START", nav_core::mission::MISSION_HELD_OUT_SEED_START)?;
    m.add("MISSION_VALIDATION_SEED_START", nav_core::mission::MISSION_VALIDATION_SEED_START)?;
    m.add("MISSION_MARGIN_M", decimal(nav_core::mission::MISSION_MARGIN_M))?;
    m.add("GOAL_RADIUS_M", decimal(nav_core::mission::GOAL_RADIUS_M))?;
    Ok(())
}
