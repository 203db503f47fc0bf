//! The Rust core of `QuadAvoid-v0`: one episode = one scenario chosen by the seed, the
//! vehicle hovering at flight altitude at the spawn; each decision holds a Table 4 action for
//! the decision interval with the full physics and controller underneath, then renders the
//! camera. Reward eq. 9; terminated on collision; success after 50 decisions.

use crate::control::{Command, VelFrame};
use crate::sim::{Sim, SimConfig, SimError};
use crate::world::{Family, Scenario};
use nav_core::avoid::{avoid_action, DECISION_INTERVAL_S, SUCCESS_DECISIONS};
use nav_core::reward::avoid_reward;

/// First seed of the evaluation range; training uses seeds below it.
pub const EVAL_SEED_START: u64 = 1_000_000;

/// Image rows `[start, end)` whose nearest depth per column makes the depth scan
/// ([`AvoidEnv::depth_scan`]): the horizon band at the camera's height in the 240-row image.
pub const SCAN_BAND_ROWS: (usize, usize) = (96, 125);
/// Depth beyond this is one value in the depth scan, m; the scan is depth / this, in [0, 1].
pub const SCAN_CAP_M: f32 = 15.0;
/// Bearing bins of the depth scan across the view, left to right.
pub const SCAN_BINS: usize = 32;
/// Image height the scan band is defined on, px.
pub const SCAN_IMAGE_HEIGHT: usize = 240;

/// Episode settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AvoidConfig {
    /// Scenario family; `None` lets the seed pick (seed % 3 over forest, dense, urban).
    pub family: Option<Family>,
    /// Seconds each action is held (Table 8: 0.4).
    pub decision_interval_s: f32,
    /// Flight altitude above ground, m.
    pub altitude_m: f32,
    /// Decisions without collision that end the episode as a success.
    pub success_decisions: u32,
    /// Upper bound on the eq. 9 reward in open space, m (the paper leaves it unbounded).
    pub reward_cap_m: f32,
    /// Simulator settings (camera randomisation included).
    pub sim: SimConfig,
}

impl Default for AvoidConfig {
    fn default() -> Self {
        AvoidConfig { family: None, decision_interval_s: DECISION_INTERVAL_S, altitude_m: crate::world::FLIGHT_ALTITUDE_M, success_decisions: SUCCESS_DECISIONS, reward_cap_m: 10.0, sim: SimConfig::default() }
    }
}

/// What one decision produced.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AvoidStep {
    /// Eq. 9 reward.
    pub reward: f32,
    /// Collided (episode over, failure).
    pub terminated: bool,
    /// Reached the success count (episode over, success).
    pub truncated: bool,
    /// Distance to the nearest obstacle surface after the step, m.
    pub nearest_obstacle_m: f32,
    /// Closest approach to an obstacle surface during the step, over every physics step, m:
    /// the clearance the SITL flight log reports per tick, so the two can be compared flight by
    /// flight (the decision-time distance above misses a corner cut between two decisions).
    pub min_obstacle_m: f32,
    /// Decisions taken so far.
    pub decisions: u32,
}

/// Errors stepping the environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// `step` before `reset`.
    #[error("step() called before reset()")]
    NotReset,
    /// Action outside the action space.
    #[error("action {0} is outside Discrete({1})")]
    BadAction(usize, usize),
    /// A command beyond Table 4's speeds (forward m/s, yaw rate rad/s), or not finite.
    #[error("command forward {0} m/s, yaw rate {1} rad/s: must be finite and within Table 4's fastest action")]
    BadCommand(f32, f32),
    /// Range-scan bin count that does not divide the image width.
    #[error("range scan of {0} bins: the bin count must divide the image width {1} (e.g. 32 for 320 px)")]
    ScanBins(usize, usize),
    /// Depth scan asked of a camera whose image the scan band is not defined on.
    #[error("the depth scan is defined on a {SCAN_IMAGE_HEIGHT}-row image (band rows {r0}..{r1}); this camera has {0} rows", r0 = SCAN_BAND_ROWS.0, r1 = SCAN_BAND_ROWS.1)]
    ScanImage(usize),
    /// Depth buffer of the wrong size for the camera.
    #[error("depth buffer holds {0} floats; the camera needs width * height = {1}")]
    DepthBuffer(usize, usize),
    /// An expert rollout asked of an episode that has already ended.
    #[error("the episode has ended (collision or success); call reset() first")]
    Finished,
    /// Simulator could not be built.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// The environment.
pub struct AvoidEnv {
    cfg: AvoidConfig,
    sim: Option<Sim>,
    decisions: u32,
    rgb: Vec<u8>,
    done: bool,
    /// Per obstacle of the scenario: frames since the camera last showed it at eye level
    /// (0: the current frame; `u32::MAX`: never), for the visible-only expert.
    seen_age: Vec<u32>,
    seen_now: Vec<bool>,
    /// Depth of the scan's band rows, allocated once.
    band: Vec<f32>,
}

impl AvoidEnv {
    /// A new environment; call `reset` before stepping.
    pub fn new(cfg: AvoidConfig) -> Self {
        let n = cfg.sim.camera.width as usize * cfg.sim.camera.height as usize * 3;
        AvoidEnv { cfg, sim: None, decisions: 0, rgb: vec![0; n], done: true, seen_age: Vec::new(), seen_now: Vec::new(), band: vec![0.0; (SCAN_BAND_ROWS.1 - SCAN_BAND_ROWS.0) * cfg.sim.camera.width as usize] }
    }

    /// Family the seed selects.
    pub fn family_for_seed(&self, seed: u64) -> Family {
        self.cfg.family.unwrap_or(Family::ALL[(seed % 3) as usize])
    }

    /// Starts an episode in the scenario of `seed`, hovering at the spawn; renders the first frame.
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        self.start(seed, true)
    }

    /// [`Self::reset`] without rendering the first RGB frame (the frame is stale until a
    /// rendering step): for perfect-perception flights that only read [`Self::depth_scan`].
    pub fn reset_blind(&mut self, seed: u64) -> Result<(), EnvError> {
        self.start(seed, false)
    }

    fn start(&mut self, seed: u64, render: bool) -> Result<(), EnvError> {
        let scenario = Scenario::generate(self.family_for_seed(seed), seed);
        let mut sim = Sim::new(&scenario, self.cfg.sim)?;
        sim.randomise_camera(seed);
        let sp = scenario.spawn;
        sim.teleport(sp.north_m, sp.east_m, self.cfg.altitude_m, sp.yaw_rad);
        sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [0.0; 3], yaw_rate_rps: 0.0 });
        if render {
            sim.render_rgb(&mut self.rgb);
        }
        self.seen_age = vec![u32::MAX; scenario.obstacles.len()];
        self.seen_now = vec![false; scenario.obstacles.len()];
        self.sim = Some(sim);
        self.mark_seen();
        self.decisions = 0;
        self.done = false;
        Ok(())
    }

    /// Ages every obstacle's last sighting by one frame and resets those the frame shows.
    fn mark_seen(&mut self) {
        let Some(sim) = self.sim.as_mut() else { return };
        self.seen_now.iter_mut().for_each(|f| *f = false);
        sim.mark_visible(&mut self.seen_now);
        for (age, now) in self.seen_age.iter_mut().zip(&self.seen_now) {
            *age = if *now { 0 } else { age.saturating_add(1) };
        }
    }

    /// The running scenario cut down to the obstacles the camera showed at eye level in one of
    /// the last `frames` frames (the current one included): what a policy with a window of
    /// `frames` images could know. None before `reset`.
    pub fn visible_scenario(&self, frames: u32) -> Option<Scenario> {
        self.seen_scenario(frames, false)
    }

    /// [`Self::visible_scenario`] plus every *known* obstacle (the boundary walls and what else
    /// is on the map), seen or not: what a vehicle with the map and this camera could know.
    pub fn visible_or_known_scenario(&self, frames: u32) -> Option<Scenario> {
        self.seen_scenario(frames, true)
    }

    fn seen_scenario(&self, frames: u32, with_known: bool) -> Option<Scenario> {
        let sim = self.sim.as_ref()?;
        let mut sc = sim.scenario().clone();
        let ages = &self.seen_age;
        let mut k = 0;
        sc.obstacles.retain(|o| {
            let keep = ages[k] < frames || (with_known && o.known);
            k += 1;
            keep
        });
        Some(sc)
    }

    /// Holds action `a` for one decision interval, then renders the next frame.
    pub fn step(&mut self, a: usize) -> Result<AvoidStep, EnvError> {
        self.advance(a, true)
    }

    /// [`Self::step`] without rendering the frame: the same physics, for replays and lookahead
    /// rollouts that never look at the camera (a render is most of a step's cost). The frame
    /// stays that of the last rendered step; the camera's sighting record still advances.
    pub fn step_blind(&mut self, a: usize) -> Result<AvoidStep, EnvError> {
        self.advance(a, false)
    }

    /// Lets the privileged expert `cfg` fly blind from the current state until the episode
    /// ends: whether the flight can still be saved from here, as outcome labels need (branch a
    /// recorded flight at a decision, try an action, see if anyone could finish). Returns the
    /// last step (its `truncated` is the success); an already finished episode is
    /// [`EnvError::Finished`].
    pub fn expert_rollout(&mut self, cfg: &crate::avoid_expert::ExpertConfig) -> Result<AvoidStep, EnvError> {
        if self.done {
            return Err(EnvError::Finished);
        }
        loop {
            let sim = self.sim.as_ref().ok_or(EnvError::NotReset)?;
            let a = crate::avoid_expert::best_action(&cfg.action_values(sim.scenario(), &sim.state()));
            let s = self.advance(a, false)?;
            if s.terminated || s.truncated {
                return Ok(s);
            }
        }
    }

    /// Holds an explicit body-FRD command (forward speed m/s, yaw rate rad/s) for one decision
    /// interval and renders the next frame: what a mission's navigator flies when it turns in
    /// place (`nav_core::mission::Decision::command`). Counts as a decision like [`Self::step`].
    pub fn step_command(&mut self, command: nav_core::avoid::AvoidAction) -> Result<AvoidStep, EnvError> {
        let fastest = nav_core::avoid::AVOID_ACTIONS.iter().fold((0f32, 0f32), |m, a| (m.0.max(a.forward_mps.abs()), m.1.max(a.yaw_rate_rps.abs())));
        let ok = command.forward_mps.is_finite() && command.yaw_rate_rps.is_finite() && command.forward_mps.abs() <= fastest.0 && command.yaw_rate_rps.abs() <= fastest.1;
        if !ok {
            return Err(EnvError::BadCommand(command.forward_mps, command.yaw_rate_rps));
        }
        self.advance_command(command, true)
    }

    fn advance(&mut self, a: usize, render: bool) -> Result<AvoidStep, EnvError> {
        let act = avoid_action(a).ok_or(EnvError::BadAction(a, nav_core::avoid::AVOID_ACTIONS_N))?;
        self.advance_command(act, render)
    }

    fn advance_command(&mut self, act: nav_core::avoid::AvoidAction, render: bool) -> Result<AvoidStep, EnvError> {
        let sim = self.sim.as_mut().ok_or(EnvError::NotReset)?;
        sim.set_command(Command::Velocity { frame: VelFrame::BodyFrd, v_mps: [act.forward_mps, 0.0, 0.0], yaw_rate_rps: act.yaw_rate_rps });
        let n = (self.cfg.decision_interval_s as f64 * sim.config().physics_hz as f64).round() as u64;
        let mut closest = f32::INFINITY;
        for _ in 0..n {
            sim.step();
            closest = closest.min(sim.nearest_obstacle_m());
            if sim.collision().is_some() {
                break;
            }
        }
        self.decisions += 1;
        if render {
            sim.render_rgb(&mut self.rgb);
        }
        self.mark_seen();
        let sim = self.sim.as_mut().ok_or(EnvError::NotReset)?;
        let d = sim.nearest_obstacle_m();
        let collided = sim.collision().is_some();
        let terminated = collided;
        let truncated = !collided && self.decisions >= self.cfg.success_decisions;
        self.done = terminated || truncated;
        let reward = if collided { -1.0 } else { avoid_reward(d, self.cfg.reward_cap_m) };
        Ok(AvoidStep { reward, terminated, truncated, nearest_obstacle_m: d, min_obstacle_m: closest.min(d), decisions: self.decisions })
    }

    /// The latest camera frame, RGB8, row-major.
    pub fn frame(&self) -> &[u8] {
        &self.rgb
    }

    /// Renders the current view's depth into `depth` (width * height floats, m along each
    /// pixel's ray, sky = the camera's max range), re-rendering the RGB frame alongside (same
    /// pose, same image). Privileged: for perception probes and depth baselines, never an input
    /// of the camera policy, which sees `frame` only.
    pub fn render_depth(&mut self, depth: &mut [f32]) -> Result<(), EnvError> {
        let sim = self.sim.as_mut().ok_or(EnvError::NotReset)?;
        let n = sim.camera_width() * sim.camera_height();
        if depth.len() != n {
            return Err(EnvError::DepthBuffer(depth.len(), n));
        }
        sim.render_rgb_depth(&mut self.rgb, depth);
        Ok(())
    }

    /// Eye-level range scan of the current view: the image columns split into `out.len()`
    /// equal bins, left to right, each the nearest obstacle range over its columns, m (the
    /// camera's max range where nothing is hit). Privileged (from the true scene): a target for
    /// perception (the encoder's auxiliary loss) and probes, never a policy input.
    pub fn range_scan(&mut self, out: &mut [f32]) -> Result<(), EnvError> {
        let sim = self.sim.as_mut().ok_or(EnvError::NotReset)?;
        let w = sim.camera_width();
        if out.is_empty() || w % out.len() != 0 {
            return Err(EnvError::ScanBins(out.len(), w));
        }
        let mut cols = vec![0f32; w];
        sim.eye_level_ranges(&mut cols);
        let per_bin = w / out.len();
        for (o, chunk) in out.iter_mut().zip(cols.chunks(per_bin)) {
            *o = chunk.iter().copied().fold(f32::INFINITY, f32::min);
        }
        Ok(())
    }

    /// The depth scan of the current view, the perfect-perception observation of the avoidance
    /// pipeline (`train/train/avoid_pipeline/scan.py`): the image columns split into
    /// `out.len()` equal bins, left to right; per bin the nearest depth over the band rows
    /// [`SCAN_BAND_ROWS`] (m along each pixel's ray, as [`Self::render_depth`] gives it), capped at
    /// [`SCAN_CAP_M`] and divided by it, so in [0, 1]. Renders the band's depth only (~1/8 of a
    /// frame) and no RGB. Privileged: never an input of the camera policy.
    pub fn depth_scan(&mut self, out: &mut [f32]) -> Result<(), EnvError> {
        let sim = self.sim.as_mut().ok_or(EnvError::NotReset)?;
        let (w, h) = (sim.camera_width(), sim.camera_height());
        if h != SCAN_IMAGE_HEIGHT {
            return Err(EnvError::ScanImage(h));
        }
        if out.is_empty() || w % out.len() != 0 {
            return Err(EnvError::ScanBins(out.len(), w));
        }
        sim.render_depth_rows(SCAN_BAND_ROWS.0..SCAN_BAND_ROWS.1, &mut self.band);
        let per_bin = w / out.len();
        for (b, o) in out.iter_mut().enumerate() {
            let mut m = f32::INFINITY;
            for row in self.band.chunks_exact(w) {
                for &d in &row[b * per_bin..(b + 1) * per_bin] {
                    m = m.min(d);
                }
            }
            *o = m.min(SCAN_CAP_M) / SCAN_CAP_M;
        }
        Ok(())
    }

    /// [`Self::step`] without the RGB frame, then the new view's [`Self::depth_scan`] into
    /// `scan`: one decision of a perfect-perception flight (physics plus the band's depth).
    pub fn step_scan(&mut self, a: usize, scan: &mut [f32]) -> Result<AvoidStep, EnvError> {
        let s = self.advance(a, false)?;
        self.depth_scan(scan)?;
        Ok(s)
    }

    /// The simulator of the running episode.
    pub fn sim(&self) -> Option<&Sim> {
        self.sim.as_ref()
    }

    /// Settings in force.
    pub fn config(&self) -> &AvoidConfig {
        &self.cfg
    }
}
