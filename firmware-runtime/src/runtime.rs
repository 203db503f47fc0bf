//! Assembles a flight from a [`Config`]: checks the models, opens the link and the camera,
//! starts the camera and inference threads, then runs [`Ticker::tick`] until the flight is
//! over or the process is told to stop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::camera::pool::{FramePool, PoolReader};
use crate::camera::replay::PngReplay;
use crate::camera::sitl::SitlStream;
use crate::camera::{spawn_camera, CameraError, FrameSource};
use crate::config::{BackendKind, CameraSource, Config};
use crate::control::flight::{Controller, Counters, Phase};
use crate::control::ports::OperatorCommand;
use crate::control::tick::{TickIo, Ticker};
use crate::control::setpoint::QValues;
use crate::control::window::{Features, WindowTensor};
use crate::inference::arena::ArenaBackend;
use crate::inference::backend::{Backend, EncodeTimes, ModelError};
use crate::inference::tract::{TractBackend, TractOptions};
use crate::inference::worker::InferenceWorker;
use crate::link::codec::ParseStats;
use crate::link::{self, AnyTransport, MavLink, OpenError};
use crate::telemetry::LatencyReport;

/// Why a flight could not start.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The configuration is invalid (checked again here for configs built in code).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A model or its card is wrong.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The MAVLink link could not be opened.
    #[error(transparent)]
    Link(#[from] OpenError),
    /// The camera source could not be opened.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The wall-clock limit ended the run before any autopilot heartbeat arrived: nothing was
    /// flown. Why an error and not a summary: a caller that bounded the wait (a test harness, a
    /// launch script) must be able to tell "no autopilot" from "flew and ended".
    #[error("no autopilot heartbeat on {endpoint} in {waited_s:.1} s of wall time{camera}: is the autopilot running, and does it send to this endpoint (link.endpoint)?")]
    NoAutopilot {
        /// The configured MAVLink endpoint.
        endpoint: String,
        /// Wall time waited, s.
        waited_s: f64,
        /// What the camera did meanwhile (empty when frames arrived).
        camera: String,
    },
    /// A thread could not be started.
    #[error("cannot start the {what} thread: {source}")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Process-level requests, set from signal handlers.
#[derive(Debug, Default)]
pub struct Signals {
    /// Land now (first Ctrl-C).
    pub land: AtomicBool,
    /// Leave the loop now (second Ctrl-C).
    pub exit: AtomicBool,
}

/// What a flight did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FlightSummary {
    /// Per-stage latencies and loop counters.
    pub latency: LatencyReport,
    /// State machine counters.
    pub counters: Counters,
    /// Phase at exit.
    pub final_phase: Phase,
    /// Failed sends.
    pub send_errors: u64,
    /// MAVLink receive counters.
    pub link: ParseStats,
    /// Heap allocations of the whole process (every thread) over the avoid phase's steady
    /// state, when `fly` was given an allocation counter (`flightd`'s counting allocator).
    /// With a mission, the ticks are counted and the re-plans between them are not.
    pub steady_state: Option<SteadyAllocations>,
    /// What the mission did (`flightd fly --mission`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mission: Option<crate::mission::MissionSummary>,
}

/// Allocations counted over the avoid phase's steady state: every whole tick of the avoid phase
/// after its first [`STEADY_AFTER_DECISIONS`] decisions (start-up: the window fills, the
/// inference thread's first jobs) up to the tick that leaves the phase (not counted: a phase
/// change logs). The counter is the process's global allocator, so the camera, inference and
/// control threads are all in it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SteadyAllocations {
    /// Ticks counted.
    pub ticks: u64,
    /// Allocations (and reallocations) over those ticks, all threads.
    pub allocations: u64,
}

/// Decisions of the avoid phase before the steady state starts.
pub const STEADY_AFTER_DECISIONS: u64 = 3;

/// Reads a process-wide allocation counter (`flightd`'s counting global allocator).
pub type AllocationCounter = fn() -> u64;

/// The backend `config` chose (`models.backend`, or `$FLIGHTD_BACKEND`), loaded.
pub enum LoadedBackend {
    /// tract's plan.
    Tract(TractBackend),
    /// The arena.
    Arena(ArenaBackend),
}

impl LoadedBackend {
    /// Which one.
    pub fn kind(&self) -> BackendKind {
        match self {
            LoadedBackend::Tract(_) => BackendKind::Tract,
            LoadedBackend::Arena(_) => BackendKind::Arena,
        }
    }
}

impl Backend for LoadedBackend {
    fn encode(&mut self, rgb: &[u8], out: &mut Features) -> Result<EncodeTimes, ModelError> {
        match self {
            LoadedBackend::Tract(b) => b.encode(rgb, out),
            LoadedBackend::Arena(b) => b.encode(rgb, out),
        }
    }
    fn policy(&mut self, window: &WindowTensor, q: &mut QValues) -> Result<(), ModelError> {
        match self {
            LoadedBackend::Tract(b) => b.policy(window, q),
            LoadedBackend::Arena(b) => b.policy(window, q),
        }
    }
    fn warm_up(&mut self) -> Result<(), ModelError> {
        match self {
            LoadedBackend::Tract(b) => b.warm_up(),
            LoadedBackend::Arena(b) => b.warm_up(),
        }
    }
}

/// Load the backend `config` chooses (cards and shapes checked; for the arena, every op).
pub fn load_backend(config: &Config) -> Result<LoadedBackend, RuntimeError> {
    let (encoder, policy) = config.model_paths();
    match BackendKind::effective(config.models.backend)? {
        BackendKind::Tract => {
            let options = TractOptions { threads: config.models.inference_threads, ..TractOptions::default() };
            Ok(LoadedBackend::Tract(TractBackend::load_with(&encoder, &policy, &options)?))
        }
        BackendKind::Arena => {
            if config.models.inference_threads != 1 {
                return Err(crate::config::ConfigError::Invalid {
                    field: "models.inference_threads",
                    value: config.models.inference_threads.to_string(),
                    allowed: "1 with the arena backend (FLIGHTD_BACKEND=arena); use tract for a pool".into(),
                }
                .into());
            }
            Ok(LoadedBackend::Arena(ArenaBackend::load(&encoder, &policy)?))
        }
    }
}

/// Open the configured camera source.
pub fn open_camera(config: &Config) -> Result<Box<dyn FrameSource>, CameraError> {
    match config.camera.source {
        CameraSource::Sitl => Ok(Box::new(SitlStream::new(&config.camera.address))),
        CameraSource::Replay => {
            let dir = config.camera.replay_dir.clone().unwrap_or_default();
            Ok(Box::new(PngReplay::open(&dir, config.camera.replay_rate_hz, config.camera.replay_loop)?))
        }
        CameraSource::V4l2 => crate::camera::open_v4l2(&config.camera.device),
    }
}

/// When a run stops by itself (besides the end of the flight and the signals).
#[derive(Debug, Clone, Copy, Default)]
pub struct Limits {
    /// Stop after this much tick time, s (sim time with the frame clock, which stands still
    /// until the SITL's first frame).
    pub tick_s: Option<f64>,
    /// Stop after this much wall time, s, whatever the clock: the bound that also ends a run
    /// whose autopilot or camera never appears (the frame clock's tick time cannot).
    pub wall_s: Option<f64>,
    /// Count the process's allocations over the avoid phase's steady state with this counter
    /// ([`FlightSummary::steady_state`]); `None`: not counted.
    pub allocations: Option<AllocationCounter>,
}

/// Wall time between two "still waiting" warnings, s.
const WAITING_WARN_EVERY_S: f64 = 5.0;

/// Fly: `backend` must already be loaded and checked. Returns when the flight is over
/// (phase Done), on `signals.exit`, or at one of `limits`. While no autopilot heartbeat (or,
/// with the frame clock, no camera frame) has arrived it warns every 5 s, naming the endpoint;
/// [`RuntimeError::NoAutopilot`] if the wall-clock limit comes first.
pub fn fly(config: &Config, backend: Box<dyn Backend>, signals: &Signals, limits: Limits) -> Result<FlightSummary, RuntimeError> {
    fly_mission(config, backend, signals, limits, None)
}

/// [`fly`], flying `mission` in the avoid phase when given (`flightd fly --mission`).
///
/// Re-plans run on the planner thread ([`crate::mission::ReplanWorker`]), started after the
/// tick whose decision asked for one (the re-plan is a pure function of the map position at
/// that decision). Either way the new path is flown from the next decision on:
/// - Wall clock (a real flight): the loop keeps flying (the held action, 15 Hz setpoints) and
///   takes the new path in right before the tick `decision_every_ticks - 1` ticks later, the one
///   that takes the next decision, waiting there only if the plan is not done (it stalls only
///   when a plan takes longer than 0.33 s at 15 Hz; a plan is up to 100 planner decisions,
///   0.06-0.4 s measured on the 2-core machine).
/// - Frame clock (lockstep SITL): the loop waits for the plan before its next tick. The SITL
///   waits for that tick's setpoint, so this costs no sim time, and nothing the plan does can
///   race the SITL's rendering for the CPU: a frame later than two tick periods of wall time
///   would make the tick extrapolate sim time by the wall clock and the flight depend on machine
///   speed. Deterministic; the SITL's `--lockstep-timeout-ms` must exceed a plan's wall time.
///
/// The re-plan allocates; ticks with a re-plan in flight are left out of the steady-state
/// allocation count (the count is process-wide), the others are in it.
pub fn fly_mission(config: &Config, backend: Box<dyn Backend>, signals: &Signals, limits: Limits, mut mission: Option<crate::mission::MissionRun>) -> Result<FlightSummary, RuntimeError> {
    config.validate()?;
    let signing = match &config.link.signing_key_file {
        Some(path) => Some(link::signing(link::read_signing_key(path)?)),
        None => None,
    };
    let transport = AnyTransport::open(&config.link.endpoint)?;
    let mut mavlink = MavLink::new(transport, config.link.system_id, config.link.component_id, signing);
    let source = open_camera(config)?;

    let pool = Arc::new(FramePool::new());
    let stop = Arc::new(AtomicBool::new(false));
    let camera = spawn_camera(source, pool.clone(), stop.clone()).map_err(|source| RuntimeError::Thread { what: "camera", source })?;
    let mut inference = InferenceWorker::spawn(backend, pool.clone()).map_err(|source| RuntimeError::Thread { what: "inference", source })?;
    let mut frames = PoolReader::new(pool.clone());

    // systemd (Type=notify, WatchdogSec=): ready once models, link and camera are open;
    // WATCHDOG=1 from this loop; nothing outside systemd.
    let notifier = crate::watchdog::Notifier::from_env().unwrap_or_else(|error| {
        tracing::warn!(%error, "systemd notifications off");
        None
    });
    let mut watchdog = crate::watchdog::Pinger::from_env().unwrap_or(None);
    if let Some(n) = &notifier {
        let _ = n.ready();
    }

    let mut controller = match &mission {
        Some(run) => Controller::with_mission(config.flight(), run.flight.clone()),
        None => Controller::new(config.flight()),
    };
    let mut ticker = Ticker::new(config.control.clock, config.control.loop_rate_hz)
        .with_inference_wait(std::time::Duration::from_secs_f64(config.control.inference_wait_s));
    tracing::info!(
        endpoint = %config.link.endpoint,
        clock = ?config.control.clock,
        rate_hz = config.control.loop_rate_hz,
        decision_every_ticks = config.decision_every_ticks(),
        "flightd running"
    );
    let mut land_sent = false;
    let started = std::time::Instant::now();
    let (mut linked, mut framed, mut warned_s) = (false, false, 0.0_f64);
    let frame_clock = config.control.clock == crate::control::tick::ClockMode::Frame;
    let mut outcome = Ok(());
    let steady_from_tick = STEADY_AFTER_DECISIONS * u64::from(config.decision_every_ticks());
    let mut replanner = match mission.as_mut().and_then(|run| run.planner.take()) {
        Some(planner) => Some(crate::mission::ReplanWorker::spawn(planner).map_err(|source| RuntimeError::Thread { what: "re-plan", source })?),
        None => None,
    };
    // Tick count (`ticker.ticks`) before which the re-plan in flight is taken in.
    let mut replan_due: Option<u64> = None;
    let (mut avoid_ticks, mut steady) = (0u64, limits.allocations.map(|_| SteadyAllocations::default()));
    loop {
        if signals.exit.load(Ordering::Relaxed) {
            tracing::warn!("exit requested");
            break;
        }
        if !land_sent && signals.land.load(Ordering::Relaxed) {
            land_sent = true;
            controller.command(ticker.now_s(), OperatorCommand::Land);
        }
        if let (Some(due), Some(worker), Some(run)) = (replan_due, replanner.as_mut(), mission.as_mut()) {
            if ticker.ticks >= due {
                replan_due = None;
                if let Some(result) = worker.wait() {
                    take_replan(run, &mut controller, result);
                }
            }
        }
        // Counted only with no re-plan in flight (the planner thread allocates meanwhile).
        let allocs_before = if replan_due.is_some() { None } else { limits.allocations.map(|count| count()) };
        let report = ticker.tick(&mut controller, &mut TickIo { link: &mut mavlink, frames: &mut frames, inference: &mut inference });
        if let Some(w) = watchdog.as_mut() {
            w.tick(std::time::Instant::now());
        }
        if report.phase == Phase::Avoid {
            avoid_ticks += 1;
            if let (Some(s), Some(count), Some(before)) = (steady.as_mut(), limits.allocations, allocs_before) {
                if avoid_ticks > steady_from_tick {
                    s.ticks += 1;
                    s.allocations += count() - before;
                }
            }
        } else if avoid_ticks > 0 {
            if let Some(stats) = controller.mission_stats() {
                tracing::info!(
                    goal_reached = stats.goal_reached,
                    timed_out = stats.timed_out,
                    replans = stats.replans,
                    takeovers = stats.takeovers,
                    decisions = stats.decisions,
                    goal_distance_m = stats.final_goal_distance_m,
                    "mission phase over"
                );
            }
            if let Some(s) = steady {
                tracing::info!(ticks = s.ticks, allocations = s.allocations, "avoid phase steady state: allocations of the whole process");
            }
            avoid_ticks = 0;
        }
        if let (Some(worker), Some(pos)) = (replanner.as_mut(), controller.take_replan()) {
            if worker.submit(pos) {
                // Frame clock: taken in before the very next tick (the lockstep SITL waits).
                // Wall clock: before the tick of the next decision, flying on meanwhile.
                let ahead = if frame_clock { 0 } else { u64::from(config.decision_every_ticks().max(1)) - 1 };
                replan_due = Some(ticker.ticks + ahead);
            }
        }
        if report.phase == Phase::Done {
            if config.control.after_flight == crate::config::AfterFlight::Restart && !signals.exit.load(Ordering::Relaxed) {
                tracing::info!("flight over: waiting for the next autopilot (after_flight = restart)");
                controller.restart(report.now_s);
                continue;
            }
            tracing::info!("flight over");
            break;
        }
        linked |= report.phase != Phase::WaitHeartbeat;
        framed |= report.new_frame;
        let wall_s = started.elapsed().as_secs_f64();
        if (!linked || (frame_clock && !framed)) && wall_s - warned_s >= WAITING_WARN_EVERY_S {
            warned_s = wall_s;
            if !linked {
                tracing::warn!(endpoint = %config.link.endpoint, waited_s = wall_s.round(), "no autopilot heartbeat yet");
            }
            if frame_clock && !framed {
                tracing::warn!(camera = %config.camera.address, waited_s = wall_s.round(), "no camera frame yet (frame clock: tick time stands at 0 until one arrives)");
            }
        }
        if limits.tick_s.is_some_and(|d| report.now_s >= d) {
            tracing::info!("duration reached");
            break;
        }
        if limits.wall_s.is_some_and(|d| wall_s >= d) {
            if linked {
                tracing::warn!(wall_s, "wall-clock limit reached");
            } else {
                let camera = if !frame_clock || framed { String::new() } else { format!(" (and no camera frame from {})", config.camera.address) };
                outcome = Err(RuntimeError::NoAutopilot { endpoint: config.link.endpoint.clone(), waited_s: wall_s, camera });
            }
            break;
        }
    }
    if let Some(n) = &notifier {
        let _ = n.stopping();
    }
    stop.store(true, Ordering::Relaxed);
    pool.close();
    drop(inference);
    // The camera thread may be blocked in a read; it ends on its next frame or error.
    drop(camera);
    outcome?;
    Ok(FlightSummary {
        latency: ticker.latencies.report(ticker.ticks, ticker.overruns),
        counters: controller.counters(),
        final_phase: controller.phase(),
        send_errors: ticker.send_errors,
        link: mavlink.parse_stats(),
        steady_state: steady,
        mission: match (&mission, controller.mission_stats()) {
            (Some(run), Some(stats)) => Some(run.summary(stats)),
            _ => None,
        },
    })
}

/// Takes in a re-plan's result between two ticks (see [`fly_mission`]).
fn take_replan(run: &mut crate::mission::MissionRun, controller: &mut Controller, result: Result<crate::mission::PlannedPath, crate::mission::ReplanError>) {
    if controller.phase() != Phase::Avoid {
        // The mission phase ended (goal, timeout, operator) while the plan ran.
        return;
    }
    match result {
        Ok(planned) => {
            if planned.fallback {
                tracing::warn!(outcome = %planned.outcome, "re-plan: the learned planner did not reach the goal: flying the A* path");
            }
            if controller.set_mission_path(&planned.waypoints_m, planned.fallback) {
                let (north_m, east_m) = planned.waypoints_m[0];
                tracing::info!(north_m, east_m, waypoints = planned.waypoints_m.len(), fallback = planned.fallback, planning_ms = planned.planning_ms, "re-planned");
                run.planned.push(planned);
            }
        }
        Err(error) => {
            tracing::warn!(%error, "re-plan refused: keeping the old path");
            controller.mission_replan_refused();
        }
    }
}
