//! With the frame clock, tick time must stay at 0 while the lockstep SITL sits at t = 0 (it has
//! sent frame 0 and waits for our first setpoint, heartbeating once per wall-clock second).
//! Found in the SITL: the extrapolation by wall time that keeps a stalled camera visible also
//! ran from frame 0, so the wall-clock moment the first heartbeat landed (0.80 s in one run,
//! 0.93 s in the next) became the sim time the handshake started at, OFFBOARD came one frame
//! later and the same scenario flew two different flights. Once sim time has advanced, a
//! missing frame must still move time on by wall time (the camera-stall failsafe needs it).

mod common;

use std::time::{Duration, Instant};

use firmware_runtime::config::Config;
use firmware_runtime::control::flight::{Controller, Phase};
use firmware_runtime::control::ports::{
    AutopilotCommand, AutopilotEvent, AutopilotHeartbeat, AutopilotPort, EventBuf, FrameMeta, FramePort, FramedSetpoint, LinkError,
};
use common::{IdleInference, PollingLink};
use firmware_runtime::control::tick::{ClockMode, TickIo, Ticker};

/// A PX4-like autopilot that heartbeats only from poll `heartbeat_from_poll` on (the
/// wall-clock delay before the SITL's first heartbeat lands).
fn late_heartbeat(heartbeat_from_poll: u32) -> PollingLink<impl FnMut(u32, &mut EventBuf)> {
    PollingLink {
        polls: 0,
        on_poll: move |poll, events: &mut EventBuf| {
            if poll >= heartbeat_from_poll {
                let hb = AutopilotHeartbeat { system_id: 1, component_id: 1, base_mode: 1, custom_mode: 3 << 16 };
                let _ = events.push(AutopilotEvent::Heartbeat(hb));
            }
        },
    }
}

/// Frames with the given sim times, one per call; `None` (after a short wait) when out of them.
struct Frames {
    sim_times_us: Vec<u64>,
    next: usize,
}

impl FramePort for Frames {
    fn take_newer(&mut self, _deadline: Instant) -> Option<FrameMeta> {
        let t = *self.sim_times_us.get(self.next)?;
        let frame = FrameMeta { slot: 0, frame_id: self.next as u64, sim_time_us: t, received: Instant::now() };
        self.next += 1;
        Some(frame)
    }
}

/// Tick time at which the controller leaves WaitHeartbeat, with the heartbeat landing after
/// `late_polls` ticks spaced `gap` apart in wall time.
fn handshake_start_s(late_polls: u32, gap: Duration) -> f64 {
    let mut ctl = Controller::new(Config::default().flight());
    let mut ticker = Ticker::new(ClockMode::Frame, 15.0);
    let mut link = late_heartbeat(late_polls);
    let mut frames = Frames { sim_times_us: vec![0], next: 0 };
    let mut inference = IdleInference;
    for _ in 0..late_polls + 1 {
        std::thread::sleep(gap);
        let report = ticker.tick(&mut ctl, &mut TickIo { link: &mut link, frames: &mut frames, inference: &mut inference });
        if report.phase != Phase::WaitHeartbeat {
            return report.now_s;
        }
    }
    panic!("the controller never saw the heartbeat");
}

#[test]
fn lockstep_clock_holds_at_zero_until_sim_advances() {
    // The first heartbeat lands after 0.1 s or 0.3 s of wall time: the handshake starts at sim
    // time 0 both times.
    let early = handshake_start_s(3, Duration::from_millis(33));
    let late = handshake_start_s(6, Duration::from_millis(50));
    assert_eq!(early, 0.0, "handshake started at tick time {early} s, before the simulation advanced");
    assert_eq!(late, 0.0, "handshake started at tick time {late} s, before the simulation advanced");
}

#[test]
fn a_missing_frame_after_sim_time_advanced_still_moves_time_on_by_wall_time() {
    let mut ctl = Controller::new(Config::default().flight());
    let mut ticker = Ticker::new(ClockMode::Frame, 15.0);
    let mut link = late_heartbeat(1);
    let mut frames = Frames { sim_times_us: vec![0, 66_667], next: 0 };
    let mut inference = IdleInference;
    let mut io = TickIo { link: &mut link, frames: &mut frames, inference: &mut inference };
    assert_eq!(ticker.tick(&mut ctl, &mut io).now_s, 0.0);
    assert!((ticker.tick(&mut ctl, &mut io).now_s - 0.066_667).abs() < 1e-9);
    std::thread::sleep(Duration::from_millis(100));
    let stalled = ticker.tick(&mut ctl, &mut io).now_s;
    assert!(stalled >= 0.066_667 + 0.09, "no frame for 0.1 s after t > 0 must advance tick time by wall time, got {stalled} s");
}

/// Records the order of what a tick sends.
struct Recorder {
    sent: Vec<&'static str>,
}

impl AutopilotPort for Recorder {
    fn poll(&mut self, events: &mut EventBuf) {
        // Streaming long enough, not yet in OFFBOARD: the controller asks for it every retry.
        let hb = AutopilotHeartbeat { system_id: 1, component_id: 1, base_mode: 1, custom_mode: 3 << 16 };
        let _ = events.push(AutopilotEvent::Heartbeat(hb));
    }
    fn send_setpoint(&mut self, _: (u8, u8), _: &FramedSetpoint, _: u32) -> Result<(), LinkError> {
        self.sent.push("setpoint");
        Ok(())
    }
    fn send_command(&mut self, _: (u8, u8), _: AutopilotCommand) -> Result<(), LinkError> {
        self.sent.push("command");
        Ok(())
    }
    fn send_heartbeat(&mut self, _: bool) -> Result<(), LinkError> {
        self.sent.push("heartbeat");
        Ok(())
    }
}

/// The lockstep SITL advances as soon as a setpoint is in: a command sent after the setpoint
/// of the same tick was applied one frame early or late depending on wall timing (seen: the
/// same urban scenario switched to OFFBOARD at 1.552 s in one run, 1.616 s in the next).
#[test]
fn a_tick_sends_its_command_before_its_setpoint() {
    let mut ctl = Controller::new(Config::default().flight());
    let mut ticker = Ticker::new(ClockMode::Frame, 15.0);
    let mut link = Recorder { sent: Vec::new() };
    let mut frames = Frames { sim_times_us: (0..100).map(|k| k * 66_667).collect(), next: 0 };
    let mut inference = IdleInference;
    let mut commanded = 0;
    for _ in 0..100 {
        link.sent.clear();
        ticker.tick(&mut ctl, &mut TickIo { link: &mut link, frames: &mut frames, inference: &mut inference });
        if let Some(c) = link.sent.iter().position(|s| *s == "command") {
            commanded += 1;
            let sp = link.sent.iter().position(|s| *s == "setpoint").expect("a tick with a command also streams a setpoint");
            assert!(c < sp, "sent {:?}: the setpoint must be the tick's last message", link.sent);
        }
    }
    assert!(commanded > 0, "no tick sent a command (the OFFBOARD request never came)");
}
