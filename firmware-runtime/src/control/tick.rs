//! What happens in one control tick, start to finish. The only file to read to know the loop.
//!
//! 1. **Frame wait.** Frame clock: block until the next camera frame (lockstep SITL sends one
//!    per 1/15 s of sim time after each setpoint), at most two periods. Wall clock: sleep to
//!    the next 1/rate deadline, keeping the newest frame that arrived meanwhile.
//! 2. **Time.** Frame clock: the frame's sim time (0 until a frame after t = 0; extrapolated by
//!    wall time while frames are missing); wall clock: seconds since start. Monotonic either way.
//! 3. **Link in.** Drain received MAVLink into [`Controller::observe`] (heartbeats, altitude,
//!    yaw, acks, operator commands): phase transitions and heartbeat-loss failsafe (with the
//!    frame clock a loss needs 3 s of silence in both sim and wall time).
//! 4. **Perception.** On a decision tick (every `decision_every_ticks` = 0.4 s of the avoid
//!    phase) hand the current frame's slot to the inference thread; its features go into the
//!    window; once the window is full the window goes back for the policy; the argmax action
//!    is held until the next decision. Results later than `control.inference_wait_s` (default 0.05 s) are applied on the
//!    tick they arrive.
//! 5. **Link out.** [`Controller::outputs`]: our 1 Hz heartbeat, a retried command, then the
//!    setpoint (re-sent every tick; last, because a lockstep SITL advances on it); serialised
//!    on the stack and sent. Then, for the ground station, a STATUSTEXT per state change
//!    ([`Controller::take_notice`]; a mission's waypoint also as MISSION_CURRENT) and a
//!    COMMAND_ACK per operator command ([`Controller::take_ack`]). A mission's re-plan is not
//!    run here: the shell takes [`Controller::take_replan`] after the tick (`runtime::fly_mission`).
//! 6. **Schedule.** Wall clock: an overrun is counted and the next deadline is the next slot
//!    on the original grid (no catch-up burst).
//!
//! Nothing here allocates; `tests/zero_alloc_control_tick.rs` holds that to account.

use std::time::{Duration, Instant};

use super::flight::{Controller, Outputs, Phase};
use super::ports::{AutopilotPort, EventBuf, FrameMeta, FramePort, InferenceOutput, InferencePort};
use crate::telemetry::StageLatencies;

/// Which clock drives the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Tick at a fixed wall-clock rate (real flight, free-running SITL).
    Wall,
    /// Tick on each new camera frame, time from the frame header (lockstep SITL).
    Frame,
}

/// The I/O ends of the loop, borrowed for one tick.
pub struct TickIo<'a, A, F, I> {
    /// MAVLink to the autopilot.
    pub link: &'a mut A,
    /// Camera frames.
    pub frames: &'a mut F,
    /// The inference thread.
    pub inference: &'a mut I,
}

/// What one tick did (for tests and logs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickReport {
    /// Tick time, s (sim time with the frame clock).
    pub now_s: f64,
    /// Phase after the tick.
    pub phase: Phase,
    /// What was sent.
    pub outputs: Outputs,
    /// A new frame arrived this tick.
    pub new_frame: bool,
    /// This tick ended after the next one was due.
    pub overrun: bool,
}

/// Loop state that lives across ticks: clock, schedule, current frame, latency histograms.
pub struct Ticker {
    mode: ClockMode,
    period: Duration,
    inference_wait: Duration,
    start: Instant,
    next_deadline: Instant,
    last_now_s: f64,
    last_frame_sim_s: Option<f64>,
    last_frame_wall: Instant,
    frame: Option<FrameMeta>,
    events: EventBuf,
    /// Per-stage latencies so far.
    pub latencies: StageLatencies,
    /// Ticks run.
    pub ticks: u64,
    /// Overruns counted.
    pub overruns: u64,
    /// Sends that failed (counted, not retried: the next tick sends again).
    pub send_errors: u64,
}


impl Ticker {
    /// A loop at `rate_hz` ticks per second (wall clock; the frame clock uses it for timeouts).
    /// A rate outside 1..=1000 Hz is clamped into it.
    pub fn new(mode: ClockMode, rate_hz: f64) -> Self {
        let rate_hz = if rate_hz.is_finite() { rate_hz.clamp(1.0, 1000.0) } else { 15.0 };
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let start = Instant::now();
        Self {
            mode,
            period,
            inference_wait: period.mul_f32(0.8),
            start,
            next_deadline: start + period,
            last_now_s: 0.0,
            last_frame_sim_s: None,
            last_frame_wall: start,
            frame: None,
            events: EventBuf::new(),
            latencies: StageLatencies::default(),
            ticks: 0,
            overruns: 0,
            send_errors: 0,
        }
    }

    /// Set the longest a tick waits for inference results (default 80 % of a period).
    pub fn with_inference_wait(mut self, wait: Duration) -> Self {
        self.inference_wait = wait;
        self
    }

    /// Tick time of the last tick, s.
    pub fn now_s(&self) -> f64 {
        self.last_now_s
    }

    /// Run one tick: wait, observe, decide, send.
    pub fn tick<A, F, I>(&mut self, ctl: &mut Controller, io: &mut TickIo<'_, A, F, I>) -> TickReport
    where
        A: AutopilotPort,
        F: FramePort,
        I: InferencePort,
    {
        // 1. Frame wait.
        let wait_start = Instant::now();
        let mut new_frame = None;
        match self.mode {
            ClockMode::Frame => new_frame = io.frames.take_newer(wait_start + 2 * self.period),
            ClockMode::Wall => {
                while let Some(frame) = io.frames.take_newer(self.next_deadline) {
                    new_frame = Some(frame);
                }
            }
        }
        let tick_start = Instant::now();
        self.latencies.frame_wait.record(tick_start - wait_start);
        let deadline = tick_start + self.inference_wait;

        // 2. Time.
        let raw_now_s = match (self.mode, new_frame, self.last_frame_sim_s) {
            (ClockMode::Wall, _, _) => (tick_start - self.start).as_secs_f64(),
            (ClockMode::Frame, Some(frame), _) => frame.sim_time_us as f64 * 1e-6,
            (ClockMode::Frame, None, Some(sim_s)) if sim_s > 0.0 => sim_s + (tick_start - self.last_frame_wall).as_secs_f64(),
            // No frame yet, or only frame 0: sim time has not started (a lockstep SITL sits at
            // t = 0, heartbeating once per wall-clock second, until our first setpoint). Holding
            // it at 0 rather than letting wall time stand in keeps lockstep runs deterministic:
            // the wall-clock moment the first heartbeat lands would otherwise become the sim
            // time the handshake starts at, and every later phase change would move with it.
            (ClockMode::Frame, None, _) => 0.0,
        };
        let now_s = raw_now_s.max(self.last_now_s);
        self.last_now_s = now_s;
        if let Some(frame) = new_frame {
            self.frame = Some(frame);
            self.last_frame_sim_s = Some(now_s);
            self.last_frame_wall = frame.received;
        }

        // 3. Link in.
        self.events.clear();
        io.link.poll(&mut self.events);
        if self.mode == ClockMode::Frame {
            ctl.set_wall_time((tick_start - self.start).as_secs_f64());
        }
        ctl.observe(now_s, &self.events);
        if new_frame.is_some() {
            ctl.note_frame(now_s);
        }

        // 4. Perception: late results first, then this tick's decision.
        if io.inference.busy() {
            if let Some(out) = io.inference.wait(tick_start) {
                self.apply(ctl, io.inference, out);
            }
        }
        if ctl.decision_due(now_s) {
            match self.frame {
                Some(frame) if !io.inference.busy() => {
                    io.inference.submit_encode(&frame);
                }
                _ => ctl.note_decision_skipped(),
            }
        }
        while io.inference.busy() {
            match io.inference.wait(deadline) {
                Some(out) => self.apply(ctl, io.inference, out),
                None => break,
            }
        }

        // 5. Link out.
        let outputs = ctl.outputs(now_s);
        let send_start = Instant::now();
        let time_boot_ms = (now_s * 1000.0) as u32;
        if let Some(active) = outputs.heartbeat {
            self.count(io.link.send_heartbeat(active));
        }
        // The setpoint goes last: a lockstep SITL advances as soon as it has one, so a command
        // sent after it would land before or after that advance depending on wall timing.
        if let Some(target) = outputs.target {
            if let Some(command) = outputs.command {
                self.count(io.link.send_command(target, command));
            }
            if let Some(setpoint) = &outputs.setpoint {
                self.count(io.link.send_setpoint(target, setpoint, time_boot_ms));
            }
        }
        // What the ground station should see: state changes and answers to its commands.
        while let Some(notice) = ctl.take_notice() {
            self.count(io.link.send_notice(notice));
            if let super::flight::Notice::Mission(super::mission::MissionNotice::Waypoint { index, total }) = notice {
                self.count(io.link.send_mission_current(index, total));
            }
        }
        while let Some((command, accepted)) = ctl.take_ack() {
            self.count(io.link.send_operator_ack(command, accepted));
        }
        let end = Instant::now();
        self.latencies.send.record(end - send_start);
        self.latencies.tick.record(end - tick_start);

        // 6. Schedule.
        let overrun = match self.mode {
            ClockMode::Wall => {
                self.next_deadline += self.period;
                let late = end > self.next_deadline;
                while self.next_deadline <= end {
                    self.next_deadline += self.period;
                }
                late
            }
            ClockMode::Frame => end - tick_start > self.period,
        };
        self.overruns += u64::from(overrun);
        self.ticks += 1;
        TickReport { now_s, phase: ctl.phase(), outputs, new_frame: new_frame.is_some(), overrun }
    }

    fn count(&mut self, result: Result<(), super::ports::LinkError>) {
        if result.is_err() {
            self.send_errors += 1;
        }
    }

    fn apply<I: InferencePort>(&mut self, ctl: &mut Controller, inference: &mut I, out: InferenceOutput) {
        match out {
            InferenceOutput::Features { features, preprocess_us, encode_us, .. } => {
                self.latencies.preprocess.record_us(u64::from(preprocess_us));
                self.latencies.encode.record_us(u64::from(encode_us));
                if let Some(window) = ctl.on_features(&features) {
                    inference.submit_policy(window);
                }
            }
            InferenceOutput::Q { q, policy_us } => {
                self.latencies.policy.record_us(u64::from(policy_us));
                ctl.on_q(&q);
            }
            InferenceOutput::Failed => ctl.on_inference_failed(),
        }
    }
}

