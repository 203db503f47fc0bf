//! The control thread must not allocate in steady state: an allocator call can take
//! milliseconds under memory pressure (tract frees and maps ~50 MB per encoder run on the
//! inference thread), and a 15 Hz loop with a 4 s offboard timeout must not inherit that
//! jitter. This test runs >= 1000 ticks of the avoid phase through the real [`Ticker::tick`],
//! the real frame pool (fed by a camera thread), the real inference thread (with a fake
//! backend) and a fake in-memory link that serialises every message with the real MAVLink
//! codec, and counts allocations made by the control thread only.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use firmware_runtime::alloc_count::CountingAlloc;
use firmware_runtime::camera::pool::{FramePool, PoolReader};
use firmware_runtime::config::Config;
use firmware_runtime::control::flight::{Controller, Phase};
use firmware_runtime::control::ports::{
    AutopilotCommand, AutopilotEvent, AutopilotHeartbeat, AutopilotPort, EventBuf, FramedSetpoint, LinkError,
};
use firmware_runtime::control::setpoint::QValues;
use firmware_runtime::control::tick::{ClockMode, TickIo, Ticker};
use firmware_runtime::control::window::{Features, WindowTensor};
use firmware_runtime::inference::backend::{Backend, EncodeTimes, ModelError};
use firmware_runtime::inference::worker::InferenceWorker;
use firmware_runtime::link::codec::{self, FrameScanner, Sender};
use firmware_runtime::link::{MavLink, UdpTransport};
use firmware_runtime::link::endpoint::Endpoint;
use mavlink::MAVLinkV2MessageRaw;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc::new(note);

/// A PX4-like autopilot in memory; every outgoing message goes through the real codec.
struct FakeLink {
    base_mode: u8,
    custom_mode: u32,
    down_m: f32,
    sender: Sender,
    raw: MAVLinkV2MessageRaw,
    last: [u8; 280],
    bytes_sent: u64,
    setpoints: u64,
}

impl FakeLink {
    fn sent(&mut self, msg: &mavlink::dialects::common::MavMessage) {
        let bytes = self.sender.encode(&mut self.raw, msg, None);
        self.last[..bytes.len()].copy_from_slice(bytes);
        self.bytes_sent += bytes.len() as u64;
    }
}

impl AutopilotPort for FakeLink {
    fn poll(&mut self, events: &mut EventBuf) {
        let hb = AutopilotHeartbeat { system_id: 1, component_id: 1, base_mode: self.base_mode, custom_mode: self.custom_mode };
        let _ = events.push(AutopilotEvent::Heartbeat(hb));
        let _ = events.push(AutopilotEvent::LocalPosition { north_m: 0.0, east_m: 0.0, down_m: self.down_m });
    }
    fn send_setpoint(&mut self, target: (u8, u8), sp: &FramedSetpoint, t: u32) -> Result<(), LinkError> {
        self.setpoints += 1;
        self.down_m += sp.velocity_mps[2] / 15.0;
        self.sent(&codec::setpoint_message(target, sp, t));
        Ok(())
    }
    fn send_command(&mut self, target: (u8, u8), command: AutopilotCommand) -> Result<(), LinkError> {
        match command {
            AutopilotCommand::SetOffboard => self.custom_mode = 6 << 16,
            AutopilotCommand::Arm => self.base_mode |= 128,
            AutopilotCommand::Land => {}
        }
        self.sent(&codec::command_message(target, command));
        Ok(())
    }
    fn send_heartbeat(&mut self, active: bool) -> Result<(), LinkError> {
        self.sent(&codec::heartbeat_message(active));
        Ok(())
    }
}

/// Deterministic stand-in for tract: features from the image, Q-values from the window.
struct FakeBackend;

impl Backend for FakeBackend {
    fn encode(&mut self, rgb: &[u8], out: &mut Features) -> Result<EncodeTimes, ModelError> {
        out.fill(f32::from(rgb[0]) / 255.0);
        Ok(EncodeTimes { preprocess_us: 1, encode_us: 2 })
    }
    fn policy(&mut self, window: &WindowTensor, q: &mut QValues) -> Result<(), ModelError> {
        q.fill(0.0);
        // Far above any Q tolerance of the mission navigator: the others are unacceptable.
        q[(window[4][0] * 255.0) as usize % 5] = 1000.0;
        Ok(())
    }
}

fn spawn_camera(pool: Arc<FramePool>, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut id = 0u64;
        while !stop.load(Ordering::Relaxed) {
            if let Some(slot) = pool.begin_write() {
                pool.pixels(slot).fill((id % 251) as u8);
                pool.publish(slot, id, id * 66_667);
                id += 1;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    })
}

/// Run warm-up then `ticks` counted ticks of `ctl`; returns (allocations, decisions in the
/// counted part, phase) and the controller. A mission's re-plan requests are answered with a
/// fixed path between ticks (as `runtime::fly_mission` does; here inside the count, because
/// this path needs no planner: setting it must not allocate either).
fn count_steady_state_of<A: AutopilotPort>(mut ctl: Controller, link: &mut A, pool: &Arc<FramePool>, ticks: u64) -> ((u64, u64, Phase), Controller) {
    let mut inference = InferenceWorker::spawn(Box::new(FakeBackend), pool.clone()).unwrap();
    let mut frames = PoolReader::new(pool.clone());
    let replanned = [(0.0f32, 0.0f32), (5.0, 20.0), (0.0, 200.0)];
    let mut ticker = Ticker::new(ClockMode::Frame, 15.0);
    for _ in 0..3000 {
        ticker.tick(&mut ctl, &mut TickIo { link: &mut *link, frames: &mut frames, inference: &mut inference });
        if ctl.phase() == Phase::Avoid && ctl.counters().decisions >= 5 {
            break;
        }
    }
    assert_eq!(ctl.phase(), Phase::Avoid, "warm-up did not reach the avoid phase");
    let before = ctl.counters().decisions;
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|on| on.set(true));
    for i in 0..ticks {
        ticker.tick(&mut ctl, &mut TickIo { link: &mut *link, frames: &mut frames, inference: &mut inference });
        // The fake policy rarely clears a take-over three decisions in a row, so a path also
        // comes every 6 s, as a re-plan's answer would.
        if ctl.take_replan().is_some() || (ctl.mission().is_some() && i % 90 == 45) {
            ctl.set_mission_path(&replanned, false);
        }
    }
    COUNTING.with(|on| on.set(false));
    ((ALLOCATIONS.with(Cell::get), ctl.counters().decisions - before, ctl.phase()), ctl)
}

/// The same with the real MAVLink link over loopback UDP (stack framing, fixed parser buffer)
/// against a PX4-like responder thread.
#[test]
fn zero_alloc_control_tick_real_udp_link() {
    let mut config = Config::default();
    config.control.avoid_duration_s = 0.0;
    udp_link_steady_state(Controller::new(config.flight()));
}

/// A mission flown over the real UDP link: every decision goes through the navigator (the
/// fake policy's changing Q-values make it take over and clear, so re-plans, waypoint
/// STATUSTEXTs and MISSION_CURRENT are in the count); still nothing allocates per tick.
#[test]
fn zero_alloc_control_tick_mission() {
    use firmware_runtime::control::mission::MissionFlight;
    use nav_core::mission::NavConfig;
    let mut config = Config::default();
    config.control.avoid_duration_s = 0.0;
    let path: Vec<(f32, f32)> = (0..40).map(|i| (0.0, 5.0 * i as f32)).collect();
    let mission = MissionFlight::new(NavConfig::default(), (0.0, 0.0), (0.0, 195.0), &path, 1e6, 0).unwrap();
    let ctl = udp_link_steady_state(Controller::with_mission(config.flight(), mission));
    let stats = ctl.mission_stats().unwrap();
    assert!(stats.decisions > 100 && stats.replans > 0 && stats.takeovers > 0, "{stats:?}");
}

fn udp_link_steady_state(ctl: Controller) -> Controller {
    let autopilot = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let endpoint = Endpoint::UdpOut(autopilot.local_addr().unwrap());
    let mut link = MavLink::new(UdpTransport::open(&endpoint).unwrap(), 1, 191, None);
    let stop = Arc::new(AtomicBool::new(false));
    let pool = Arc::new(FramePool::new());
    let camera = spawn_camera(pool.clone(), stop.clone());
    let responder = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            use mavlink::dialects::common::*;
            autopilot.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
            let (mut base, mut custom, mut z, mut peer) = (1u8, 3u32 << 16, 0f32, None);
            let mut parser = FrameScanner::new();
            let mut sender = Sender { system_id: 1, component_id: 1, sequence: 0 };
            let mut buf = [0u8; 2048];
            let mut setpoints = 0u64;
            while !stop.load(Ordering::Relaxed) {
                if let Ok((n, from)) = autopilot.recv_from(&mut buf) {
                    peer = Some(from);
                    parser.push_datagram(&buf[..n], None, &mut |rx| match &rx.msg {
                        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
                            setpoints += 1;
                            z += d.vz / 15.0;
                        }
                        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE && setpoints > 15 => custom = 6 << 16,
                        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => base |= 128,
                        _ => {}
                    });
                }
                let Some(peer) = peer else { continue };
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: custom,
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                    base_mode: MavModeFlag::from_bits_truncate(base),
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                });
                // Moving east at 2 m/s once airborne, so a mission passes its waypoints.
                let y = if setpoints > 200 { (setpoints - 200) as f32 * 2.0 / 15.0 } else { 0.0 };
                let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { y, z, ..Default::default() });
                let att = MavMessage::ATTITUDE(ATTITUDE_DATA { yaw: 0.3, ..Default::default() });
                for msg in [hb, pos, att] {
                    let mut raw = MAVLinkV2MessageRaw::new();
                    let _ = autopilot.send_to(sender.encode(&mut raw, &msg, None), peer);
                }
            }
        })
    };
    const TICKS: u64 = 1000;
    let ((allocations, decisions, phase), ctl) = count_steady_state_of(ctl, &mut link, &pool, TICKS);
    stop.store(true, Ordering::Relaxed);
    camera.join().unwrap();
    responder.join().unwrap();
    assert_eq!(phase, Phase::Avoid);
    assert!(decisions >= TICKS / 6 - 5, "only {decisions} decisions");
    assert!(link.parse_stats().frames > 100, "received {:?}", link.parse_stats());
    assert_eq!(allocations, 0, "{allocations} allocations on the control thread in {TICKS} ticks with the UDP link");
    ctl
}

#[test]
fn zero_alloc_control_tick() {
    let pool = Arc::new(FramePool::new());
    let stop = Arc::new(AtomicBool::new(false));
    let camera = {
        let (pool, stop) = (pool.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut id = 0u64;
            while !stop.load(Ordering::Relaxed) {
                if let Some(slot) = pool.begin_write() {
                    pool.pixels(slot).fill((id % 251) as u8);
                    pool.publish(slot, id, id * 66_667);
                    id += 1;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        })
    };
    let mut inference = InferenceWorker::spawn(Box::new(FakeBackend), pool.clone()).unwrap();
    let mut frames = PoolReader::new(pool.clone());
    let mut link = FakeLink {
        base_mode: 1,
        custom_mode: 3 << 16,
        down_m: 0.0,
        sender: Sender { system_id: 1, component_id: 191, sequence: 0 },
        raw: MAVLinkV2MessageRaw::new(),
        last: [0; 280],
        bytes_sent: 0,
        setpoints: 0,
    };
    let mut config = Config::default();
    config.control.avoid_duration_s = 0.0;
    let mut ctl = Controller::new(config.flight());
    let mut ticker = Ticker::new(ClockMode::Frame, 15.0);

    // Warm up: handshake, take-off, fill the window, a few decisions.
    for _ in 0..3000 {
        ticker.tick(&mut ctl, &mut TickIo { link: &mut link, frames: &mut frames, inference: &mut inference });
        if ctl.phase() == Phase::Avoid && ctl.counters().decisions >= 5 {
            break;
        }
    }
    assert_eq!(ctl.phase(), Phase::Avoid, "warm-up did not reach the avoid phase");
    let decisions_before = ctl.counters().decisions;
    let setpoints_before = link.setpoints;

    const TICKS: u64 = 1200;
    ALLOCATIONS.with(|n| n.set(0));
    COUNTING.with(|on| on.set(true));
    for _ in 0..TICKS {
        ticker.tick(&mut ctl, &mut TickIo { link: &mut link, frames: &mut frames, inference: &mut inference });
    }
    COUNTING.with(|on| on.set(false));
    let allocations = ALLOCATIONS.with(Cell::get);

    stop.store(true, Ordering::Relaxed);
    camera.join().unwrap();
    assert_eq!(ctl.phase(), Phase::Avoid);
    let decisions = ctl.counters().decisions - decisions_before;
    assert!(decisions >= TICKS / 6 - 5, "only {decisions} decisions in {TICKS} ticks");
    assert_eq!(link.setpoints - setpoints_before, TICKS, "a setpoint every tick");
    assert!(link.bytes_sent > 0);
    assert_eq!(allocations, 0, "{allocations} allocations on the control thread in {TICKS} steady-state ticks");
}
