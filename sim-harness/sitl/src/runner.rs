//! The I/O shell: UDP links, the camera server, pacing (real time or lockstep), and the files
//! written at the end. Decisions live in `tick.rs` and below.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mav_frame::wire::msg_id;
use mav_frame::{FrameScanner, ScanStats, Sender as MavSender};
use mavlink::dialects::common::{MavMessage, SYSTEM_TIME_DATA};
use mavlink::MAVLinkV2MessageRaw;

use crate::autopilot::{Dest, LinkId, COMPONENT_ID, LINKS, SYSTEM_ID};
use crate::camera::{CameraServer, FrameHeader};
use crate::flightlog::{FlightLog, Summary};
use crate::tick::{Core, TICK_HZ};
use crate::vehicle::Vehicle;

/// How the run is paced and where it talks.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Where the offboard link sends until someone talks to it (PX4: 14540).
    pub offboard_remote: SocketAddr,
    /// Where the GCS link sends until someone talks to it (PX4: 14550).
    pub gcs_remote: SocketAddr,
    /// Local UDP ports to bind (0: any free port).
    pub offboard_local_port: u16,
    /// Local UDP port of the GCS link (0: any free port).
    pub gcs_local_port: u16,
    /// Camera TCP port; None: no camera server.
    pub camera_port: Option<u16>,
    /// Ticks per camera frame (TICK_HZ / rate): 4 = 15 Hz.
    pub ticks_per_frame: u32,
    /// Advance one camera frame per received setpoint (or timeout) instead of real time.
    pub lockstep: bool,
    /// Lockstep: advance anyway after this much wall-clock time without a setpoint.
    pub lockstep_timeout: Duration,
    /// Stop after this much simulated time, s.
    pub duration_s: Option<f64>,
    /// Real-time factor when not in lockstep (1 = real time).
    pub speed: f64,
    /// Where flight_log.csv and summary.json go.
    pub out_dir: PathBuf,
}

/// What a finished run hands back (the binary draws the top-down picture from it).
pub struct RunResult {
    /// What `summary.json` holds.
    pub summary: Summary,
    /// North, east of every tick, m.
    pub trajectory_ne: Vec<(f32, f32)>,
}

/// What one link received: datagrams, and the frame scanner's counters over them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxStats {
    /// UDP datagrams received.
    pub datagrams: u64,
    /// Frames decoded and bytes dropped (`mav_frame::ScanStats`).
    #[serde(flatten)]
    pub scan: ScanStats,
}

struct Link {
    socket: UdpSocket,
    remote: SocketAddr,
    sender: MavSender,
    scanner: FrameScanner,
    datagrams: u64,
    send_errors: u64,
}

impl Link {
    fn new(socket: UdpSocket, remote: SocketAddr) -> Self {
        Link { socket, remote, sender: MavSender::new(SYSTEM_ID, COMPONENT_ID), scanner: FrameScanner::new(), datagrams: 0, send_errors: 0 }
    }

    fn rx_stats(&self) -> RxStats {
        RxStats { datagrams: self.datagrams, scan: self.scanner.stats }
    }
}

type Datagram = (LinkId, SocketAddr, Vec<u8>);

fn spawn_receiver(link: LinkId, socket: UdpSocket, tx: Sender<Datagram>, stop: Arc<AtomicBool>) -> std::io::Result<()> {
    socket.set_read_timeout(Some(Duration::from_millis(200)))?;
    std::thread::Builder::new().name(format!("udp-{link:?}")).spawn(move || {
        let mut buf = vec![0u8; 65_536];
        while !stop.load(Ordering::SeqCst) {
            match socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    if tx.send((link, from, buf[..n].to_vec())).is_err() {
                        break;
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(_) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    })?;
    Ok(())
}

struct Shell<V: Vehicle> {
    core: Core<V>,
    links: [Link; 2],
    rx: Receiver<Datagram>,
    camera: Option<CameraServer>,
    rgb: Vec<u8>,
    log: FlightLog,
    trajectory: Vec<(f32, f32)>,
    cfg: RunConfig,
    stop: Arc<AtomicBool>,
}

impl<V: Vehicle> Shell<V> {
    fn on_datagram(&mut self, (link, from, bytes): Datagram) {
        let l = &mut self.links[link as usize];
        l.datagrams += 1;
        let mut msgs = Vec::new();
        l.scanner.push_datagram(&bytes, None, &mut |rx| msgs.push(rx.clone()));
        if !msgs.is_empty() {
            l.remote = from;
        }
        for m in &msgs {
            self.core.handle(link, m);
            if crate::autopilot::forwarded(m) {
                for other in LINKS.into_iter().filter(|&l| l != link) {
                    self.forward(other, m);
                }
            }
        }
    }

    fn send_one(&mut self, link: LinkId, msg: &MavMessage) {
        let l = &mut self.links[link as usize];
        let mut raw = MAVLinkV2MessageRaw::new();
        let bytes = l.sender.encode(&mut raw, msg, None);
        if l.socket.send_to(bytes, l.remote).is_err() {
            l.send_errors += 1;
        }
    }

    /// Re-sends a received message on `link` under its sender's header (MAVLink 2, unsigned).
    fn forward(&mut self, link: LinkId, rx: &mav_frame::Received) {
        let l = &mut self.links[link as usize];
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(rx.header, &rx.msg);
        if l.socket.send_to(raw.raw_bytes(), l.remote).is_err() {
            l.send_errors += 1;
        }
    }

    fn flush(&mut self) {
        for o in self.core.autopilot.drain_outbox() {
            match o.dest {
                Dest::Link(l) => self.send_one(l, &o.msg),
                Dest::All => {
                    for l in LINKS {
                        self.send_one(l, &o.msg);
                    }
                }
            }
        }
    }

    /// Handles whatever has arrived, without waiting.
    fn drain(&mut self) {
        while let Ok(d) = self.rx.try_recv() {
            self.on_datagram(d);
        }
        self.flush();
    }

    /// Waits until `deadline` for datagrams, handling each; returns early if `until` says so.
    fn wait(&mut self, deadline: Instant, until: &mut dyn FnMut(&mut Self) -> bool) {
        loop {
            self.drain();
            if until(self) || self.stop.load(Ordering::SeqCst) {
                return;
            }
            let now = Instant::now();
            if now >= deadline {
                return;
            }
            // Short slices, so Ctrl-C / SIGTERM is noticed promptly during long lockstep waits.
            match self.rx.recv_timeout((deadline - now).min(Duration::from_millis(100))) {
                Ok(d) => self.on_datagram(d),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return,
            }
        }
    }

    fn tick(&mut self) -> anyhow::Result<()> {
        let row = self.core.tick();
        self.log.write(&row)?;
        self.trajectory.push((row.snap.position_ned_m[0], row.snap.position_ned_m[1]));
        self.flush();
        if self.core.ticks.is_multiple_of(u64::from(self.cfg.ticks_per_frame)) {
            self.frame(self.core.ticks / u64::from(self.cfg.ticks_per_frame));
        }
        Ok(())
    }

    fn frame(&mut self, frame_id: u64) {
        // While the autopilot lands by itself, lockstep does not wait for a camera client either.
        let wait = if self.cfg.lockstep && !self.autopilot_lands() { Some(self.cfg.lockstep_timeout) } else { None };
        let Some(cam) = self.camera.as_mut() else { return };
        if !cam.has_clients() {
            return;
        }
        self.core.vehicle.render_rgb(&mut self.rgb);
        let (w, h) = self.core.vehicle.camera_size();
        let header = FrameHeader::rgb8(frame_id, (self.core.now_s() * 1e6).round() as u64, w as u16, h as u16);
        cam.publish(&header, &self.rgb, wait);
    }

    /// Armed in AUTO.LAND or RTL's landing: no setpoint stream is expected.
    fn autopilot_lands(&self) -> bool {
        self.core.autopilot.commander.status().landing
    }

    fn done(&self, stop: &AtomicBool) -> bool {
        stop.load(Ordering::SeqCst) || self.cfg.duration_s.is_some_and(|d| self.core.now_s() >= d - 1e-9)
    }

    fn run_realtime(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        let tick = Duration::from_secs_f64(1.0 / f64::from(TICK_HZ) / self.cfg.speed.max(0.01));
        let mut next = Instant::now() + tick;
        while !self.done(stop) {
            self.wait(next, &mut |_| false);
            self.tick()?;
            next += tick;
            let now = Instant::now();
            if now > next + Duration::from_millis(250) {
                next = now + tick; // fell behind: slip rather than burst
            }
        }
        Ok(())
    }

    fn run_lockstep(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        // Frozen at t = 0 until the first setpoint (so runs start identically); HEARTBEAT on
        // the wall clock meanwhile so clients can find us, frame 0 to new camera clients.
        self.core.autopilot.disable_stream(msg_id::SYSTEM_TIME); // the frame marker here
        let mut next_hb = Instant::now();
        let mut cam_seen = 0;
        loop {
            if stop.load(Ordering::SeqCst) {
                return Ok(());
            }
            if Instant::now() >= next_hb {
                let hb = self.core.autopilot.heartbeat();
                for l in LINKS {
                    self.send_one(l, &hb);
                }
                next_hb += Duration::from_secs(1);
            }
            if let Some(n) = self.camera.as_ref().map(|c| c.connections()) {
                if n > cam_seen {
                    cam_seen = n;
                    self.frame(0);
                }
            }
            let mut started = false;
            self.wait(Instant::now() + Duration::from_millis(50), &mut |s| {
                started = s.core.autopilot.take_setpoint_flag();
                started
            });
            if started {
                break;
            }
        }
        while !self.done(stop) {
            for _ in 0..self.cfg.ticks_per_frame {
                self.tick()?;
                if self.done(stop) {
                    break;
                }
            }
            let marker = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 0, time_boot_ms: (self.core.now_s() * 1000.0).round() as u32 });
            for l in LINKS {
                self.send_one(l, &marker);
            }
            if self.done(stop) {
                break;
            }
            if self.autopilot_lands() {
                // AUTO.LAND (or RTL's landing), armed: the autopilot flies by itself and no
                // client streams setpoints, so waiting for one would only crawl at one frame
                // per timeout. Handle what has arrived and go on at once; the descent does not
                // depend on the client, so the run stays deterministic.
                self.drain();
                self.core.autopilot.take_setpoint_flag();
                continue;
            }
            let deadline = Instant::now() + self.cfg.lockstep_timeout;
            // A LAND command ends the wait too: nothing else is coming for this frame.
            self.wait(deadline, &mut |s| s.core.autopilot.take_setpoint_flag() || s.autopilot_lands() || stop.load(Ordering::SeqCst));
        }
        Ok(())
    }
}

/// Runs until `stop`, `duration_s` or an error; writes `flight_log.csv` and `summary.json`
/// into `out_dir` and returns the summary for the caller's own outputs.
pub fn run<V: Vehicle>(core: Core<V>, cfg: RunConfig, stop: Arc<AtomicBool>, extra: serde_json::Value) -> anyhow::Result<RunResult> {
    use anyhow::Context;
    std::fs::create_dir_all(&cfg.out_dir).with_context(|| format!("creating --out {}", cfg.out_dir.display()))?;
    let bind = |port: u16, what: &str| {
        UdpSocket::bind(("127.0.0.1", port)).with_context(|| format!("binding the {what} link to UDP 127.0.0.1:{port} (pass another local port, or 0)"))
    };
    let off = bind(cfg.offboard_local_port, "offboard")?;
    let gcs = bind(cfg.gcs_local_port, "GCS")?;
    let (tx, rx) = channel();
    spawn_receiver(LinkId::Offboard, off.try_clone()?, tx.clone(), stop.clone())?;
    spawn_receiver(LinkId::Gcs, gcs.try_clone()?, tx, stop.clone())?;
    let camera = match cfg.camera_port {
        Some(p) => Some(CameraServer::bind("127.0.0.1", p).with_context(|| format!("binding the camera server to TCP 127.0.0.1:{p} (--camera-port)"))?),
        None => None,
    };
    tracing::info!(
        "sitl: offboard link udp 127.0.0.1:{} -> {}, gcs link udp 127.0.0.1:{} -> {}, camera {}, {}",
        off.local_addr()?.port(),
        cfg.offboard_remote,
        gcs.local_addr()?.port(),
        cfg.gcs_remote,
        camera.as_ref().map_or("off".to_string(), |c| format!("tcp 127.0.0.1:{}", c.local_port)),
        if cfg.lockstep { "lockstep" } else { "real time" },
    );
    let (w, h) = core.vehicle.camera_size();
    let log_path = cfg.out_dir.join("flight_log.csv");
    let log = FlightLog::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut shell = Shell {
        core,
        links: [
            Link::new(off, cfg.offboard_remote),
            Link::new(gcs, cfg.gcs_remote),
        ],
        rx,
        camera,
        rgb: vec![0; w * h * 3],
        log,
        trajectory: Vec::new(),
        cfg: cfg.clone(),
        stop: stop.clone(),
    };
    let wall = Instant::now();
    let r = if cfg.lockstep { shell.run_lockstep(&stop) } else { shell.run_realtime(&stop) };
    stop.store(true, Ordering::SeqCst);
    let Shell { core, links, camera, log, trajectory, .. } = shell;
    log.finish()?;
    let mut summary = core.summary.clone();
    summary.wall_s = wall.elapsed().as_secs_f64();
    summary.extra = serde_json::json!({
        "run": extra,
        "input": core.autopilot.counters,
        "rx_offboard": links[0].rx_stats(),
        "rx_gcs": links[1].rx_stats(),
        "send_errors": links[0].send_errors + links[1].send_errors,
        "camera_frames_sent": camera.as_ref().map_or(0, |c| c.frames_sent),
        "camera_frames_dropped": camera.as_ref().map_or(0, |c| c.frames_dropped),
        "ticks": core.ticks,
    });
    let sp = cfg.out_dir.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&summary)? + "\n").with_context(|| format!("writing {}", sp.display()))?;
    r?;
    Ok(RunResult { summary, trajectory_ne: trajectory })
}
