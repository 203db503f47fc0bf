//! The flight state machine: handshake, offboard, arm, takeoff, avoid, land/hold, and the
//! failsafes (camera stall, bad model output, heartbeat loss). Pure: time comes in as seconds,
//! events as data, and [`Controller::outputs`] says what to send. No I/O, no allocation.

use nav_core::avoid::AVOID_ACTIONS_N;

use super::mission::{MissionFlight, MissionNotice, MissionStats};
use super::ports::{
    AutopilotCommand, AutopilotEvent, AutopilotHeartbeat, FramedSetpoint, OperatorCommand, SetpointFrame,
};
use super::setpoint::{select, QValues, VelocitySetpoint};
use super::window::{FeatureWindow, Features, WindowTensor};

/// Climb speed commanded per metre still to climb during take-off, 1/s (capped at the climb
/// rate). The climb slows into its altitude instead of arriving at full speed: the avoid phase
/// holds the altitude at which it starts (vertical setpoint 0 = altitude lock); a 1 m/s arrival
/// overshot, and in the SITL the policy started between 1.22 and 1.74 m instead of its trained 1.5 m.
pub const TAKEOFF_APPROACH_GAIN_PER_S: f32 = 1.0;

/// The take-off is over once less than this is left to climb, m. Why so tight: the avoid phase
/// locks the altitude it starts at, and with 0.03 m the policy flew the SITL at 1.47 m; the
/// same policy in QuadAvoid-v0 at 1.47 m instead of its trained 1.5 m flew 0.955 against 0.965 on
/// the same 400 held-out worlds (session 36). The proportional approach makes the last 2.5 cm
/// cost ~2 s of climbing.
pub const TAKEOFF_TOLERANCE_M: f32 = 0.005;

/// What to do when the avoidance flight's duration is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndAction {
    /// Command MAV_CMD_NAV_LAND.
    Land,
    /// Stay in OFFBOARD with zero-velocity setpoints.
    Hold,
}

/// Parameters of the state machine. Built from [`crate::config::Config`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightConfig {
    /// Frame of outgoing setpoints.
    pub setpoint_frame: SetpointFrame,
    /// Forward speed of every avoidance action, m/s (Table 4: 2.0).
    pub cruise_speed_mps: f32,
    /// Altitude above ground of the vehicle's reference point (the one LOCAL_POSITION_NED z
    /// reports) at which avoidance starts and is flown, m: the altitude the policy was trained
    /// at (QuadAvoid-v0: 1.5).
    pub takeoff_altitude_m: f32,
    /// Height of that reference point above ground while landed, m. The climb is
    /// `takeoff_altitude_m - rest_height_m` above the take-off point (LOCAL_POSITION_NED z is
    /// relative to the EKF origin, not to the ground).
    pub rest_height_m: f32,
    /// Highest climb speed during take-off, m/s (positive = up).
    pub climb_rate_mps: f32,
    /// Control ticks per policy decision (loop rate x 0.4 s; 6 at 15 Hz).
    pub decision_every_ticks: u32,
    /// Setpoint streaming before OFFBOARD is requested, s (PX4 needs > 1 s at >= 2 Hz).
    pub offboard_stream_s: f64,
    /// Interval between retries of an unanswered command, s.
    pub command_retry_s: f64,
    /// Autopilot heartbeat silence that counts as link loss, s.
    pub heartbeat_timeout_s: f64,
    /// Frame age beyond which the avoid phase hovers, s.
    pub camera_stall_timeout_s: f64,
    /// Period of our own HEARTBEAT, s.
    pub heartbeat_period_s: f64,
    /// Length of the avoid phase before `end_action`, s; 0 = until an operator command.
    pub avoid_duration_s: f64,
    /// What happens when `avoid_duration_s` is over.
    pub end_action: EndAction,
}

/// Where the flight is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Phase {
    /// No autopilot heartbeat (start-up, or lost for longer than the timeout): send nothing but our heartbeat.
    WaitHeartbeat,
    /// Streaming hover setpoints so PX4 will accept OFFBOARD.
    StreamSetpoints,
    /// Asking for OFFBOARD (DO_SET_MODE) until the heartbeat shows it.
    RequestOffboard,
    /// Asking to arm until the heartbeat shows armed.
    Arm,
    /// Climbing to the take-off altitude.
    Takeoff,
    /// Flying the policy.
    Avoid,
    /// Landing commanded; setpoints stop once the autopilot leaves OFFBOARD.
    Land,
    /// Holding position with zero-velocity setpoints.
    Hold,
    /// Finished, or the autopilot left OFFBOARD/disarmed on its own: send nothing but our heartbeat.
    Done,
}

/// Why the avoid phase is hovering instead of flying the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum HoverReason {
    /// No decision yet since the avoid phase started (or since the camera came back).
    WindowFilling,
    /// No camera frame for longer than the stall timeout.
    CameraStall,
    /// The model returned NaN/inf, or inference failed.
    BadModelOutput,
    /// LOCAL_NED setpoints requested (or a mission flown) but no ATTITUDE yaw received yet.
    NoYaw,
    /// A mission is flown but no LOCAL_POSITION_NED has arrived since the take-off began.
    NoPosition,
}

/// A state change the ground station should see (sent as STATUSTEXT by the link). Queued by
/// the [`Controller`] as it happens, taken with [`Controller::take_notice`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Notice {
    /// Armed in OFFBOARD: climbing to the trained altitude.
    Takeoff,
    /// At altitude: the avoidance policy flies.
    Avoid,
    /// No camera frame for longer than the stall timeout: hovering.
    CameraStall,
    /// The model output was NaN/inf or inference failed: hovering (failsafe).
    FailsafeHover,
    /// The autopilot heartbeat was lost: setpoints stop, handshake again.
    HeartbeatLost,
    /// Landing commanded (end of mission, operator, or Ctrl-C / SIGTERM).
    Land,
    /// Holding position with zero-velocity setpoints.
    Hold,
    /// Flight over (landed and disarmed, or the autopilot took over): standing by.
    Done,
    /// A mission event (`flightd fly --mission`).
    Mission(MissionNotice),
}

/// A STATUSTEXT's text: at most 50 bytes, on the stack.
pub type NoticeText = heapless::String<50>;

/// How loud a [`Notice`] is (MAV_SEVERITY).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum NoticeSeverity {
    /// MAV_SEVERITY_INFO.
    Info,
    /// MAV_SEVERITY_WARNING.
    Warning,
    /// MAV_SEVERITY_CRITICAL.
    Critical,
}

impl Notice {
    /// The STATUSTEXT (at most 50 bytes, as MAVLink allows), formatted on the stack.
    pub fn text(self) -> NoticeText {
        use core::fmt::Write;
        let mut out = NoticeText::new();
        // Every text below is shorter than 50 bytes, so the write cannot run out of room.
        let _ = match self {
            Notice::Mission(MissionNotice::Replanned(n)) => write!(out, "flightd: re-planned: {n} waypoints"),
            Notice::Mission(MissionNotice::Waypoint { index, total }) => write!(out, "flightd: waypoint {index}/{total} reached"),
            other => out.write_str(other.static_text()),
        };
        out
    }

    fn static_text(self) -> &'static str {
        match self {
            Notice::Mission(m) => match m {
                MissionNotice::Takeover => "flightd: avoidance take-over",
                MissionNotice::Clear => "flightd: avoidance clear, re-planning",
                MissionNotice::OffPath => "flightd: off path, re-planning",
                MissionNotice::PathKept => "flightd: re-plan refused, old path kept",
                MissionNotice::GoalReached => "flightd: goal reached",
                MissionNotice::Timeout => "flightd: mission timeout, landing",
                MissionNotice::Replanned(_) | MissionNotice::Waypoint { .. } => "flightd: mission",
            },
            Notice::Takeoff => "flightd: take-off",
            Notice::Avoid => "flightd: avoid phase, policy flying",
            Notice::CameraStall => "flightd: camera stall, hovering",
            Notice::FailsafeHover => "flightd: failsafe hover, bad model output",
            Notice::HeartbeatLost => "flightd: autopilot heartbeat lost",
            Notice::Land => "flightd: landing",
            Notice::Hold => "flightd: holding position",
            Notice::Done => "flightd: flight over, standing by",
        }
    }

    /// Its severity.
    pub fn severity(self) -> NoticeSeverity {
        match self {
            Notice::CameraStall | Notice::HeartbeatLost => NoticeSeverity::Warning,
            Notice::Mission(MissionNotice::PathKept | MissionNotice::Timeout) => NoticeSeverity::Warning,
            Notice::FailsafeHover => NoticeSeverity::Critical,
            _ => NoticeSeverity::Info,
        }
    }
}

/// Notices queued and not yet sent; when full the oldest is dropped.
pub const NOTICE_QUEUE: usize = 8;

/// Event counters, for the exit report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Policy decisions taken.
    pub decisions: u64,
    /// Decision ticks skipped because the previous inference was still running.
    pub decisions_skipped: u64,
    /// Policy outputs (or features) with NaN/inf, and failed inferences.
    pub bad_model_outputs: u64,
    /// Ticks hovered because the camera stalled.
    pub camera_stall_ticks: u64,
    /// Autopilot heartbeat losses.
    pub heartbeat_losses: u64,
    /// Setpoints emitted.
    pub setpoints: u64,
    /// Commands emitted.
    pub commands: u64,
}

/// What to send this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    /// Target (sysid, compid) of the autopilot, if one is known.
    pub target: Option<(u8, u8)>,
    /// Setpoint to send, if any.
    pub setpoint: Option<FramedSetpoint>,
    /// Command to send, if any.
    pub command: Option<AutopilotCommand>,
    /// Send our HEARTBEAT now; the bool is `active` (MAV_STATE_ACTIVE).
    pub heartbeat: Option<bool>,
}

/// The flight state machine and the avoidance decision state.
pub struct Controller {
    cfg: FlightConfig,
    phase: Phase,
    phase_since_s: f64,
    autopilot: Option<AutopilotHeartbeat>,
    last_heartbeat_s: f64,
    wall_s: Option<f64>,
    last_heartbeat_wall_s: f64,
    last_command_s: f64,
    last_own_heartbeat_s: f64,
    down_m: Option<f32>,
    takeoff_start_down_m: Option<f32>,
    yaw_rad: Option<f32>,
    last_frame_s: Option<f64>,
    window: FeatureWindow,
    policy_input: WindowTensor,
    avoid_ticks: u64,
    held: VelocitySetpoint,
    held_action: Option<usize>,
    hover: Option<HoverReason>,
    counters: Counters,
    notices: heapless::Deque<Notice, NOTICE_QUEUE>,
    acks: heapless::Deque<(OperatorCommand, bool), 4>,
    mission: Option<MissionFlight>,
    /// The mission asked to land (goal reached) in a decision; entered at the next `outputs`.
    mission_land: bool,
    /// The last mission decision turned in place: the next frame restarts the feature window
    /// (nav_core::mission, "Turn in place"; what `eval-mission` flies, `--turn-window reset`).
    turned_in_place: bool,
}

impl Controller {
    /// A controller waiting for the first autopilot heartbeat.
    pub fn new(cfg: FlightConfig) -> Self {
        Self {
            cfg,
            phase: Phase::WaitHeartbeat,
            phase_since_s: 0.0,
            autopilot: None,
            last_heartbeat_s: f64::NEG_INFINITY,
            wall_s: None,
            last_heartbeat_wall_s: f64::NEG_INFINITY,
            last_command_s: f64::NEG_INFINITY,
            last_own_heartbeat_s: f64::NEG_INFINITY,
            down_m: None,
            takeoff_start_down_m: None,
            yaw_rad: None,
            last_frame_s: None,
            window: FeatureWindow::new(),
            policy_input: [[0.0; nav_core::avoid::FEATURES]; nav_core::avoid::WINDOW],
            avoid_ticks: 0,
            held: VelocitySetpoint::HOVER,
            held_action: None,
            hover: Some(HoverReason::WindowFilling),
            counters: Counters::default(),
            notices: heapless::Deque::new(),
            acks: heapless::Deque::new(),
            mission: None,
            mission_land: false,
            turned_in_place: false,
        }
    }

    /// A controller that flies `mission` in its avoid phase (`flightd fly --mission`): each
    /// policy decision goes through the mission's navigator, the goal lands, and the mission's
    /// `max_duration_s` replaces `avoid_duration_s` (then it lands).
    pub fn with_mission(cfg: FlightConfig, mission: MissionFlight) -> Self {
        let mut c = Self::new(cfg);
        c.mission = Some(mission);
        c
    }

    /// The mission, if one is flown.
    pub fn mission(&self) -> Option<&MissionFlight> {
        self.mission.as_ref()
    }

    /// What the mission did so far, if one is flown.
    pub fn mission_stats(&self) -> Option<MissionStats> {
        self.mission.as_ref().map(MissionFlight::stats)
    }

    /// The map position a re-plan was asked from (once per request), if one is pending.
    pub fn take_replan(&mut self) -> Option<(f32, f32)> {
        self.mission.as_mut()?.take_replan()
    }

    /// Fly a re-planned path (`fallback`: the A* path instead of the learned planner's); tells
    /// the ground station. A path the navigator refuses keeps the old one (returns false).
    pub fn set_mission_path(&mut self, path: &[(f32, f32)], fallback: bool) -> bool {
        let Some(m) = self.mission.as_mut() else { return false };
        match m.set_path(path, fallback) {
            Ok(()) => {
                self.notify(Notice::Mission(MissionNotice::Replanned(path.len() as u16)));
                true
            }
            Err(_) => {
                m.note_replan_refused();
                self.notify(Notice::Mission(MissionNotice::PathKept));
                false
            }
        }
    }

    /// A re-plan was refused (start inside an inflated obstacle, no path): the old path is kept.
    pub fn mission_replan_refused(&mut self) {
        if let Some(m) = self.mission.as_mut() {
            m.note_replan_refused();
            self.notify(Notice::Mission(MissionNotice::PathKept));
        }
    }

    /// The oldest state change not yet taken (for the ground station), if any.
    pub fn take_notice(&mut self) -> Option<Notice> {
        self.notices.pop_front()
    }

    /// The oldest MAVLink operator command not yet answered, and whether it was accepted (for
    /// COMMAND_ACK), if any.
    pub fn take_ack(&mut self) -> Option<(OperatorCommand, bool)> {
        self.acks.pop_front()
    }

    fn notify(&mut self, notice: Notice) {
        if self.notices.is_full() {
            self.notices.pop_front();
        }
        let _ = self.notices.push_back(notice);
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Event counters so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Why the avoid phase is hovering, if it is.
    pub fn hover_reason(&self) -> Option<HoverReason> {
        self.hover
    }

    /// Table 4 index of the action being held, if the policy is flying.
    pub fn held_action(&self) -> Option<usize> {
        self.held_action
    }

    /// Feature vectors in the window.
    pub fn window_len(&self) -> usize {
        self.window.len()
    }

    /// After a finished flight: forget the autopilot and the window and wait for a heartbeat
    /// as at start-up (`after_flight = "restart"`, SITL soaks).
    pub fn restart(&mut self, now_s: f64) {
        self.autopilot = None;
        self.window.clear();
        self.takeoff_start_down_m = None;
        self.enter(now_s, Phase::WaitHeartbeat);
    }

    fn enter(&mut self, now_s: f64, phase: Phase) {
        if phase != self.phase {
            tracing::info!(from = ?self.phase, to = ?phase, t_s = now_s, "phase");
            self.phase = phase;
            self.phase_since_s = now_s;
            self.last_command_s = f64::NEG_INFINITY;
            if phase == Phase::Takeoff {
                self.takeoff_start_down_m = self.down_m;
                if let Some(m) = self.mission.as_mut() {
                    m.begin_takeoff();
                }
            }
            let notice = match phase {
                Phase::Takeoff => Some(Notice::Takeoff),
                Phase::Avoid => Some(Notice::Avoid),
                Phase::Land => Some(Notice::Land),
                Phase::Hold => Some(Notice::Hold),
                Phase::Done => Some(Notice::Done),
                _ => None,
            };
            if let Some(notice) = notice {
                self.notify(notice);
            }
            if phase == Phase::Avoid {
                self.avoid_ticks = 0;
                self.window.clear();
                self.held = VelocitySetpoint::HOVER;
                self.held_action = None;
                self.hover = Some(HoverReason::WindowFilling);
            }
        }
    }

    /// With the frame clock, also give the wall-clock time (s since start): the link then
    /// counts as lost only when the heartbeat has been silent for the timeout on *both* clocks,
    /// so a SITL running faster or slower than real time cannot fake a loss. Without this
    /// call only tick time is used (the wall clock case, where both are the same).
    pub fn set_wall_time(&mut self, wall_s: f64) {
        self.wall_s = Some(wall_s);
    }

    fn link_up(&self, now_s: f64) -> bool {
        let timeout = self.cfg.heartbeat_timeout_s;
        let silent_tick = now_s - self.last_heartbeat_s > timeout;
        let silent_wall = self.wall_s.is_none_or(|w| w - self.last_heartbeat_wall_s > timeout);
        self.autopilot.is_some() && !(silent_tick && silent_wall)
    }

    /// An operator request (from MAVLink or the process). Land before arming simply ends.
    /// Returns whether it was acted on (false: Hold while landing, which goes on landing).
    pub fn command(&mut self, now_s: f64, command: OperatorCommand) -> bool {
        let airborne = matches!(self.phase, Phase::Takeoff | Phase::Avoid | Phase::Hold);
        match (command, airborne) {
            (OperatorCommand::Land, true) => self.enter(now_s, Phase::Land),
            (OperatorCommand::Hold, true) => self.enter(now_s, Phase::Hold),
            (_, false) if self.phase != Phase::Land => self.enter(now_s, Phase::Done),
            (OperatorCommand::Land, false) => {}
            (OperatorCommand::Hold, false) => return false,
        }
        true
    }

    /// Take in this tick's link events and advance the phase.
    pub fn observe(&mut self, now_s: f64, events: &[AutopilotEvent]) {
        for event in events {
            match *event {
                AutopilotEvent::Heartbeat(hb) => {
                    self.autopilot = Some(hb);
                    self.last_heartbeat_s = now_s;
                    if let Some(wall_s) = self.wall_s {
                        self.last_heartbeat_wall_s = wall_s;
                    }
                }
                AutopilotEvent::LocalPosition { north_m, east_m, down_m } => {
                    if down_m.is_finite() {
                        self.down_m = Some(down_m);
                    }
                    let flying = self.phase == Phase::Avoid;
                    if let Some(m) = self.mission.as_mut() {
                        m.on_local_position(north_m, east_m, flying);
                    }
                }
                AutopilotEvent::Yaw { yaw_rad } if yaw_rad.is_finite() => self.yaw_rad = Some(yaw_rad),
                AutopilotEvent::Operator(command) => {
                    let accepted = self.command(now_s, command);
                    if self.acks.is_full() {
                        self.acks.pop_front();
                    }
                    let _ = self.acks.push_back((command, accepted));
                }
                AutopilotEvent::CommandAck { command, result } if result != 0 => {
                    tracing::warn!(command, result, "autopilot rejected a command; retrying");
                }
                _ => {}
            }
        }
        if self.autopilot.is_some() && !self.link_up(now_s) && self.phase != Phase::WaitHeartbeat {
            match self.phase {
                Phase::Land | Phase::Done => {}
                _ => {
                    tracing::error!(timeout_s = self.cfg.heartbeat_timeout_s, "autopilot heartbeat lost: stop sending, re-handshake");
                    self.counters.heartbeat_losses += 1;
                    self.notify(Notice::HeartbeatLost);
                    self.window.clear();
                    self.enter(now_s, Phase::WaitHeartbeat);
                }
            }
        }
        let Some(hb) = self.autopilot else { return };
        if !self.link_up(now_s) {
            return;
        }
        let in_phase_s = now_s - self.phase_since_s;
        match self.phase {
            Phase::WaitHeartbeat => self.enter(now_s, Phase::StreamSetpoints),
            Phase::StreamSetpoints if in_phase_s >= self.cfg.offboard_stream_s => {
                self.enter(now_s, if hb.offboard() { Phase::Arm } else { Phase::RequestOffboard })
            }
            Phase::RequestOffboard if hb.offboard() => self.enter(now_s, Phase::Arm),
            Phase::Arm if !hb.offboard() => self.enter(now_s, Phase::RequestOffboard),
            Phase::Arm if hb.armed() => self.enter(now_s, Phase::Takeoff),
            Phase::Takeoff | Phase::Avoid | Phase::Hold if !hb.offboard() || !hb.armed() => {
                tracing::warn!(offboard = hb.offboard(), armed = hb.armed(), "autopilot left OFFBOARD or disarmed: standing by");
                self.enter(now_s, Phase::Done)
            }
            Phase::Takeoff => {
                // Height above where the climb started (LOCAL_POSITION_NED z is relative to the
                // EKF/world origin, not to the ground under the vehicle).
                if self.takeoff_start_down_m.is_none() {
                    self.takeoff_start_down_m = self.down_m;
                }
                let reached = match self.takeoff_left_m() {
                    // One-sided: an overshoot (or a stale altitude) ends the climb, never loops it.
                    Some(left) => left <= TAKEOFF_TOLERANCE_M,
                    None => in_phase_s >= f64::from(self.takeoff_climb_m() / self.cfg.climb_rate_mps) + 1.0,
                };
                if reached {
                    self.enter(now_s, Phase::Avoid);
                }
            }
            Phase::Avoid if self.mission.as_ref().is_some_and(|m| in_phase_s >= m.max_duration_s()) => {
                if let Some(m) = self.mission.as_mut() {
                    m.note_timeout();
                }
                self.notify(Notice::Mission(MissionNotice::Timeout));
                self.enter(now_s, Phase::Land);
            }
            Phase::Avoid if self.mission.is_none() && self.cfg.avoid_duration_s > 0.0 && in_phase_s >= self.cfg.avoid_duration_s => {
                let next = match self.cfg.end_action {
                    EndAction::Land => Phase::Land,
                    EndAction::Hold => Phase::Hold,
                };
                self.enter(now_s, next);
            }
            Phase::Land if !hb.armed() => self.enter(now_s, Phase::Done),
            _ => {}
        }
    }

    /// Metres to climb from the take-off point: to `takeoff_altitude_m` above ground.
    fn takeoff_climb_m(&self) -> f32 {
        self.cfg.takeoff_altitude_m - self.cfg.rest_height_m
    }

    /// Metres still to climb (negative above the target), once the altitude is known.
    fn takeoff_left_m(&self) -> Option<f32> {
        let (down, start) = (self.down_m?, self.takeoff_start_down_m?);
        Some(self.takeoff_climb_m() - (start - down))
    }

    /// Take-off climb speed, m/s up: proportional to the height left, in [0, climb rate] (a
    /// take-off never descends); the full rate while the altitude is unknown.
    fn takeoff_climb_mps(&self) -> f32 {
        let rate = self.cfg.climb_rate_mps;
        self.takeoff_left_m().map_or(rate, |left| (TAKEOFF_APPROACH_GAIN_PER_S * left).clamp(0.0, rate))
    }

    /// A new camera frame arrived at tick time `now_s`.
    pub fn note_frame(&mut self, now_s: f64) {
        self.last_frame_s = Some(now_s);
    }

    fn camera_stalled(&self, now_s: f64) -> bool {
        match self.last_frame_s {
            Some(t) => now_s - t > self.cfg.camera_stall_timeout_s,
            None => true,
        }
    }

    /// True when this tick is a decision tick (every `decision_every_ticks` ticks of the avoid
    /// phase) and the camera is live: the shell should encode the current frame now.
    pub fn decision_due(&self, now_s: f64) -> bool {
        self.phase == Phase::Avoid
            && self.avoid_ticks.is_multiple_of(u64::from(self.cfg.decision_every_ticks.max(1)))
            && !self.camera_stalled(now_s)
    }

    /// A decision tick came while the previous inference was still in flight.
    pub fn note_decision_skipped(&mut self) {
        self.counters.decisions_skipped += 1;
    }

    /// Encoder output arrived: push it into the window. Returns the policy input (oldest first)
    /// once the window is full, i.e. when the shell should run the policy.
    pub fn on_features(&mut self, features: &Features) -> Option<&WindowTensor> {
        if features.iter().any(|v| !v.is_finite()) {
            tracing::error!("encoder output is not finite: hovering");
            self.bad_output();
            return None;
        }
        if self.phase != Phase::Avoid {
            return None;
        }
        if self.turned_in_place {
            // Hovering and turning, the window holds the latest frame only, padded as at a
            // flight's start: the policy never saw a window of hover-turn frames in training.
            self.window.clear();
            self.turned_in_place = false;
        }
        self.window.push_padded(features);
        if self.window.copy_oldest_first(&mut self.policy_input) {
            Some(&self.policy_input)
        } else {
            None
        }
    }

    /// Policy output arrived: argmax -> Table 4 action, held until the next decision.
    /// NaN/inf -> hover and an error.
    pub fn on_q(&mut self, q: &QValues) {
        if self.phase != Phase::Avoid {
            return;
        }
        match select(q, self.cfg.cruise_speed_mps) {
            Ok((index, setpoint)) if self.mission.is_none() => {
                self.counters.decisions += 1;
                self.held = setpoint;
                self.held_action = Some(index);
                self.hover = None;
            }
            Ok(_) => self.mission_decision(q),
            Err(error) => {
                tracing::error!(%error, "policy output rejected");
                self.bad_output();
            }
        }
    }

    /// A policy decision of a mission: the navigator picks the Table 4 action from the path
    /// and the (finite) Q-values; it is flown exactly as the policy's own choice would be
    /// (or, when the navigator turns in place, its yaw rate with zero forward speed).
    fn mission_decision(&mut self, q: &QValues) {
        let Some(yaw) = self.yaw_rad else {
            self.held = VelocitySetpoint::HOVER;
            self.held_action = None;
            self.hover = Some(HoverReason::NoYaw);
            return;
        };
        let Some(m) = self.mission.as_mut() else { return };
        let Some(d) = m.decide(yaw, q) else {
            self.held = VelocitySetpoint::HOVER;
            self.held_action = None;
            self.hover = Some(HoverReason::NoPosition);
            return;
        };
        let notice = d.event.map(|e| m.notice_of(e));
        self.counters.decisions += 1;
        // The navigator's command: Table 4's action at the cruise speed, or, turning in place,
        // its yaw rate at zero forward speed.
        let forward = if d.turn_in_place { 0.0 } else { self.cfg.cruise_speed_mps };
        self.turned_in_place = d.turn_in_place;
        self.held = VelocitySetpoint::from_action(d.command, forward);
        self.held_action = Some(d.action);
        self.hover = None;
        if let Some(n) = notice {
            self.notify(Notice::Mission(n));
            if n == MissionNotice::GoalReached {
                self.mission_land = true;
            }
        }
    }

    /// Inference failed (backend error): hover until the next good decision.
    pub fn on_inference_failed(&mut self) {
        self.bad_output();
    }

    fn bad_output(&mut self) {
        if self.hover != Some(HoverReason::BadModelOutput) {
            self.notify(Notice::FailsafeHover);
        }
        self.counters.bad_model_outputs += 1;
        self.held = VelocitySetpoint::HOVER;
        self.held_action = None;
        self.hover = Some(HoverReason::BadModelOutput);
    }

    /// The setpoint the avoid phase flies this tick (hover on stall).
    fn avoid_setpoint(&mut self, now_s: f64) -> VelocitySetpoint {
        if self.camera_stalled(now_s) {
            self.counters.camera_stall_ticks += 1;
            if self.hover != Some(HoverReason::CameraStall) {
                tracing::warn!(timeout_s = self.cfg.camera_stall_timeout_s, "camera stalled: hovering");
                self.notify(Notice::CameraStall);
            }
            self.held = VelocitySetpoint::HOVER;
            self.held_action = None;
            self.hover = Some(HoverReason::CameraStall);
        } else if self.hover == Some(HoverReason::CameraStall) {
            // Frames are back; hover until the next decision (window is kept).
            self.hover = Some(HoverReason::WindowFilling);
        }
        self.held
    }

    fn framed(&mut self, body: VelocitySetpoint) -> FramedSetpoint {
        match self.cfg.setpoint_frame {
            SetpointFrame::BodyFrd => FramedSetpoint {
                frame: SetpointFrame::BodyFrd,
                velocity_mps: [body.forward_mps, body.right_mps, body.down_mps],
                yaw_rate_rps: body.yaw_rate_rps,
                body,
            },
            SetpointFrame::LocalNed => {
                let horizontal = body.forward_mps != 0.0 || body.right_mps != 0.0;
                let yaw = match self.yaw_rad {
                    Some(yaw) => yaw,
                    // Vertical-only setpoints (hover, climb) need no heading.
                    None if !horizontal => 0.0,
                    None => {
                        self.hover = Some(HoverReason::NoYaw);
                        let hover = VelocitySetpoint::HOVER;
                        return FramedSetpoint { frame: SetpointFrame::LocalNed, velocity_mps: [0.0; 3], yaw_rate_rps: 0.0, body: hover };
                    }
                };
                let rotation = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw);
                let ned = rotation * nalgebra::Vector3::new(body.forward_mps, body.right_mps, body.down_mps);
                FramedSetpoint {
                    frame: SetpointFrame::LocalNed,
                    velocity_mps: [ned.x, ned.y, ned.z],
                    yaw_rate_rps: body.yaw_rate_rps,
                    body,
                }
            }
        }
    }

    /// What to send at tick time `now_s`. Call once per tick, after [`Self::observe`] and the
    /// inference results; advances the decision counter.
    pub fn outputs(&mut self, now_s: f64) -> Outputs {
        if std::mem::take(&mut self.mission_land) && self.phase == Phase::Avoid {
            self.enter(now_s, Phase::Land);
        }
        let link_up = self.link_up(now_s);
        let target = self.autopilot.map(|hb| (hb.system_id, hb.component_id));
        let heartbeat = if now_s - self.last_own_heartbeat_s >= self.cfg.heartbeat_period_s {
            self.last_own_heartbeat_s = now_s;
            Some(!matches!(self.phase, Phase::WaitHeartbeat | Phase::Done))
        } else {
            None
        };
        let offboard = self.autopilot.is_some_and(|hb| hb.offboard());
        let body = match self.phase {
            Phase::WaitHeartbeat | Phase::Done => None,
            Phase::StreamSetpoints | Phase::RequestOffboard | Phase::Arm | Phase::Hold => Some(VelocitySetpoint::HOVER),
            Phase::Takeoff => Some(VelocitySetpoint::climb(self.takeoff_climb_mps())),
            Phase::Avoid => {
                let setpoint = self.avoid_setpoint(now_s);
                self.avoid_ticks += 1;
                Some(setpoint)
            }
            Phase::Land => offboard.then_some(VelocitySetpoint::HOVER),
        };
        let wanted = match self.phase {
            Phase::RequestOffboard => Some(AutopilotCommand::SetOffboard),
            Phase::Arm => Some(AutopilotCommand::Arm),
            Phase::Land if self.autopilot.is_some_and(|hb| hb.armed() && hb.offboard()) => Some(AutopilotCommand::Land),
            _ => None,
        };
        let command = match wanted {
            Some(c) if link_up && now_s - self.last_command_s >= self.cfg.command_retry_s => {
                self.last_command_s = now_s;
                self.counters.commands += 1;
                tracing::info!(command = ?c, "command");
                Some(c)
            }
            _ => None,
        };
        let setpoint = match body {
            Some(body) if link_up => {
                self.counters.setpoints += 1;
                let framed = self.framed(body);
                Some(framed)
            }
            _ => None,
        };
        Outputs { target, setpoint, command: if link_up { command } else { None }, heartbeat }
    }
}

/// Check at compile time that the action table and the Q head agree.
const _: () = assert!(AVOID_ACTIONS_N == 5);
