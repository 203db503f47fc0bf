//! Shared test helpers: the exported test models, a simulated PX4-like autopilot for the pure
//! state machine, and fakes for the three ports.
#![allow(dead_code)]

use std::path::PathBuf;

use firmware_runtime::config::Config;
use firmware_runtime::control::flight::{Controller, FlightConfig, Outputs, Phase};
use firmware_runtime::control::ports::{AutopilotCommand, AutopilotEvent, AutopilotHeartbeat};

/// Folder of models exported by `train/` for tests: `$FLIGHTD_TEST_MODELS`, default
/// `<workspace>/target/test-models`. Panics with the export command when missing.
pub fn test_models() -> PathBuf {
    let dir = std::env::var_os("FLIGHTD_TEST_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| firmware_runtime::config::workspace_root().join("target/test-models"));
    let needed = ["encoder.onnx", "encoder.card.json", "avoid_policy.onnx", "avoid_policy.card.json"];
    if let Some(missing) = needed.iter().find(|f| !dir.join(f).exists()) {
        panic!(
            "test models missing: {} not found.\nExport them first (scripts/test.sh does this):\n  \
             .venv/bin/python -m train export --init random --seed 0 --out {}\nor point FLIGHTD_TEST_MODELS at such a folder.",
            dir.join(missing).display(),
            dir.display()
        );
    }
    dir
}

/// The default flight parameters (15 Hz, body NED, 6 ticks per decision).
pub fn flight_config() -> FlightConfig {
    let mut cfg = Config::default();
    cfg.control.avoid_duration_s = 0.0;
    cfg.flight()
}

/// Tick period at 15 Hz, s.
pub const DT: f64 = 1.0 / 15.0;

/// A PX4-like autopilot reduced to its mode flags and altitude, driven by our outputs.
#[derive(Debug, Clone)]
pub struct SimAutopilot {
    /// HEARTBEAT base_mode.
    pub base_mode: u8,
    /// HEARTBEAT custom_mode.
    pub custom_mode: u32,
    /// NED z, m.
    pub down_m: f32,
    /// Send heartbeats (false simulates link loss).
    pub alive: bool,
    /// Setpoints received.
    pub setpoints: u64,
}

impl Default for SimAutopilot {
    fn default() -> Self {
        Self { base_mode: 1, custom_mode: 3 << 16, down_m: 0.0, alive: true, setpoints: 0 }
    }
}

impl SimAutopilot {
    /// Messages the autopilot sends this tick.
    pub fn events(&self) -> Vec<AutopilotEvent> {
        if !self.alive {
            return vec![];
        }
        vec![
            AutopilotEvent::Heartbeat(AutopilotHeartbeat { system_id: 1, component_id: 1, base_mode: self.base_mode, custom_mode: self.custom_mode }),
            AutopilotEvent::LocalPosition { north_m: 0.0, east_m: 0.0, down_m: self.down_m },
        ]
    }

    /// React to what we sent.
    pub fn apply(&mut self, out: &Outputs, dt: f64) {
        if !self.alive {
            return;
        }
        if let Some(sp) = &out.setpoint {
            self.setpoints += 1;
            self.down_m += sp.velocity_mps[2] * dt as f32;
        }
        match out.command {
            Some(AutopilotCommand::SetOffboard) if self.setpoints >= 15 => self.custom_mode = 6 << 16,
            Some(AutopilotCommand::Arm) => self.base_mode |= 128,
            Some(AutopilotCommand::Land) => self.custom_mode = (4 << 16) | (6 << 24),
            _ => {}
        }
    }
}

/// Drive `ctl` with `ap` for one tick at `now_s`.
pub fn step(ctl: &mut Controller, ap: &mut SimAutopilot, now_s: f64, frame: bool) -> Outputs {
    ctl.observe(now_s, &ap.events());
    if frame {
        ctl.note_frame(now_s);
    }
    let out = ctl.outputs(now_s);
    ap.apply(&out, DT);
    out
}

/// Fly from start-up to the avoid phase with frames every tick; returns the time reached.
pub fn fly_to_avoid(ctl: &mut Controller, ap: &mut SimAutopilot) -> f64 {
    let mut t = 0.0;
    for _ in 0..2000 {
        step(ctl, ap, t, true);
        t += DT;
        if ctl.phase() == Phase::Avoid {
            return t;
        }
    }
    panic!("never reached Avoid; phase {:?}", ctl.phase());
}

/// Inference that never runs a job: for loop tests that stop before the avoid phase, or that
/// only exercise the clock and the link.
pub struct IdleInference;

impl firmware_runtime::control::ports::InferencePort for IdleInference {
    fn submit_encode(&mut self, _: &firmware_runtime::control::ports::FrameMeta) -> bool {
        false
    }
    fn submit_policy(&mut self, _: &firmware_runtime::control::window::WindowTensor) -> bool {
        false
    }
    fn busy(&self) -> bool {
        false
    }
    fn wait(&mut self, _: std::time::Instant) -> Option<firmware_runtime::control::ports::InferenceOutput> {
        None
    }
}

/// An autopilot link that accepts every send and runs `on_poll(poll_number, events)` on each
/// poll (1-based): for loop tests that only script what the autopilot says, and when.
pub struct PollingLink<F: FnMut(u32, &mut firmware_runtime::control::ports::EventBuf)> {
    /// Polls so far.
    pub polls: u32,
    /// What the autopilot does on each poll.
    pub on_poll: F,
}

impl<F: FnMut(u32, &mut firmware_runtime::control::ports::EventBuf)> firmware_runtime::control::ports::AutopilotPort for PollingLink<F> {
    fn poll(&mut self, events: &mut firmware_runtime::control::ports::EventBuf) {
        self.polls += 1;
        (self.on_poll)(self.polls, events);
    }
    fn send_setpoint(&mut self, _: (u8, u8), _: &firmware_runtime::control::ports::FramedSetpoint, _: u32) -> Result<(), firmware_runtime::control::ports::LinkError> {
        Ok(())
    }
    fn send_command(&mut self, _: (u8, u8), _: AutopilotCommand) -> Result<(), firmware_runtime::control::ports::LinkError> {
        Ok(())
    }
    fn send_heartbeat(&mut self, _: bool) -> Result<(), firmware_runtime::control::ports::LinkError> {
        Ok(())
    }
}
