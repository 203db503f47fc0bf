//! MAVLink in/out shell: transports (UDP in/out, serial), MAVLink 2 framing on the stack
//! (`mav_frame`'s scanner, shared with the SITL), and optional MAVLink 2 signing. [`MavLink`] implements the control loop's
//! [`AutopilotPort`].

pub mod codec;
pub mod endpoint;

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, SigningConfig, SigningData};

use crate::control::flight::Notice;
use crate::control::ports::{AutopilotCommand, AutopilotPort, EventBuf, FramedSetpoint, LinkError, OperatorCommand};
use codec::{FrameScanner, Sender};
use endpoint::Endpoint;

/// Bytes in or out, without framing. Non-blocking.
pub trait Transport {
    /// Send one buffer (one datagram on UDP).
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Receive what is available into `buf`; `Ok(None)` when nothing is.
    fn recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError>;
    /// True when each `recv` returns whole datagrams (each is scanned on its own).
    fn datagrams(&self) -> bool;
    /// The last datagram carried a valid MAVLink message for us: its sender becomes the peer
    /// (`udpin`). Garbage, bad-CRC or wrongly signed datagrams never move the peer, so a
    /// flood or a stray sender cannot divert the setpoint stream.
    fn confirm_peer(&mut self) {}
}

/// Opening a link failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// Socket or device could not be opened.
    #[error("{endpoint}: {detail} (check link.endpoint; is another program bound to that port?)")]
    Open {
        /// The endpoint text.
        endpoint: String,
        /// OS message.
        detail: String,
    },
    /// The signing key file is unusable.
    #[error("{path}: {detail} (link.signing_key_file must hold 32 raw bytes or 64 hex characters)")]
    SigningKey {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        detail: String,
    },
}

/// UDP: `udpin` binds and answers the last sender of a valid MAVLink message; `udpout` sends
/// to a fixed address.
pub struct UdpTransport {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    last_from: Option<SocketAddr>,
    learn_peer: bool,
}

impl UdpTransport {
    /// Open a UDP endpoint (`UdpIn` / `UdpOut`).
    pub fn open(endpoint: &Endpoint) -> std::io::Result<Self> {
        let (socket, peer, learn_peer) = match endpoint {
            Endpoint::UdpIn(addr) => (UdpSocket::bind(addr)?, None, true),
            Endpoint::UdpOut(addr) => {
                let any: SocketAddr = if addr.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { (std::net::Ipv6Addr::UNSPECIFIED, 0).into() };
                (UdpSocket::bind(any)?, Some(*addr), false)
            }
            Endpoint::Serial { .. } => return Err(std::io::Error::new(ErrorKind::InvalidInput, "not a UDP endpoint")),
        };
        socket.set_nonblocking(true)?;
        Ok(Self { socket, peer, last_from: None, learn_peer })
    }

    /// Local address (useful when bound to port 0).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

impl Transport for UdpTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let peer = self.peer.ok_or(LinkError::NoPeer)?;
        match self.socket.send_to(bytes, peer) {
            Ok(_) => Ok(()),
            Err(e) => Err(LinkError::Io(e.kind())),
        }
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        match self.socket.recv_from(buf) {
            Ok((n, from)) => {
                self.last_from = Some(from);
                Ok(Some(n))
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(None),
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(None),
            Err(e) => Err(LinkError::Io(e.kind())),
        }
    }

    fn datagrams(&self) -> bool {
        true
    }

    fn confirm_peer(&mut self) {
        if self.learn_peer && self.last_from.is_some() {
            self.peer = self.last_from;
        }
    }
}

/// A serial port (byte stream), read with a 1 ms timeout.
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
}

impl SerialTransport {
    /// Open `port` at `baud` bit/s, 8N1.
    pub fn open(port: &str, baud: u32) -> Result<Self, serialport::Error> {
        let port = serialport::new(port, baud).timeout(Duration::from_millis(1)).open()?;
        Ok(Self { port })
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.port.write_all(bytes).map_err(|e| LinkError::Io(e.kind()))
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        match self.port.read(buf) {
            Ok(0) => Ok(None),
            Ok(n) => Ok(Some(n)),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => Ok(None),
            Err(e) => Err(LinkError::Io(e.kind())),
        }
    }

    fn datagrams(&self) -> bool {
        false
    }
}

/// Any of the built-in transports.
pub enum AnyTransport {
    /// UDP in or out.
    Udp(UdpTransport),
    /// Serial.
    Serial(SerialTransport),
}

impl AnyTransport {
    /// Open the transport an endpoint names.
    pub fn open(text: &str) -> Result<Self, OpenError> {
        let open_err = |detail: String| OpenError::Open { endpoint: text.to_string(), detail };
        let endpoint: Endpoint = text.parse().map_err(|e: endpoint::EndpointError| open_err(e.to_string()))?;
        match &endpoint {
            Endpoint::Serial { port, baud } => SerialTransport::open(port, *baud).map(Self::Serial).map_err(|e| open_err(e.to_string())),
            _ => UdpTransport::open(&endpoint).map(Self::Udp).map_err(|e| open_err(e.to_string())),
        }
    }
}

impl Transport for AnyTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        match self {
            Self::Udp(t) => t.send(bytes),
            Self::Serial(t) => t.send(bytes),
        }
    }
    fn recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        match self {
            Self::Udp(t) => t.recv(buf),
            Self::Serial(t) => t.recv(buf),
        }
    }
    fn datagrams(&self) -> bool {
        matches!(self, Self::Udp(_))
    }
    fn confirm_peer(&mut self) {
        if let Self::Udp(t) = self {
            t.confirm_peer();
        }
    }
}

/// Read a signing key: 32 raw bytes, or 64 hex characters (whitespace ignored).
pub fn read_signing_key(path: &Path) -> Result<[u8; 32], OpenError> {
    let err = |detail: String| OpenError::SigningKey { path: path.to_path_buf(), detail };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    if bytes.len() == 32 {
        let mut key = [0u8; 32];
        key.copy_from_slice(&bytes);
        return Ok(key);
    }
    let text: String = String::from_utf8_lossy(&bytes).chars().filter(|c| !c.is_whitespace()).collect();
    if text.len() != 64 {
        return Err(err(format!("{} bytes", bytes.len())));
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| err("not hex".into()))?;
    }
    Ok(key)
}

/// Signing state: signs every outgoing frame, accepts only correctly signed incoming frames.
pub fn signing(key: [u8; 32]) -> SigningData {
    SigningData::from_config(SigningConfig::new(key, 0, true, false))
}

/// The MAVLink side of the loop over any [`Transport`].
pub struct MavLink<T: Transport> {
    transport: T,
    sender: Sender,
    signing: Option<SigningData>,
    parser: FrameScanner,
    rx: [u8; 2048],
    raw: MAVLinkV2MessageRaw,
    /// Events dropped because the per-tick buffer was full.
    pub dropped_events: u64,
}

impl<T: Transport> MavLink<T> {
    /// Speak MAVLink 2 as (`system_id`, `component_id`) over `transport`.
    pub fn new(transport: T, system_id: u8, component_id: u8, signing: Option<SigningData>) -> Self {
        Self {
            transport,
            sender: Sender::new(system_id, component_id),
            signing,
            parser: FrameScanner::new(),
            rx: [0; 2048],
            raw: MAVLinkV2MessageRaw::new(),
            dropped_events: 0,
        }
    }

    /// Parser counters.
    pub fn parse_stats(&self) -> codec::ParseStats {
        self.parser.stats
    }

    /// The transport.
    pub fn transport(&self) -> &T {
        &self.transport
    }

    fn send_message(&mut self, msg: &MavMessage) -> Result<(), LinkError> {
        let bytes = self.sender.encode(&mut self.raw, msg, self.signing.as_ref());
        self.transport.send(bytes)
    }
}

impl<T: Transport> AutopilotPort for MavLink<T> {
    fn poll(&mut self, events: &mut EventBuf) {
        let me = (self.sender.system_id, self.sender.component_id);
        // Drain the socket each tick (bounded): a flood of junk must not crowd the autopilot's
        // datagrams out of the kernel buffer. ~1 µs per datagram, so 4096 is ~4 ms at worst.
        for _ in 0..4096 {
            let n = match self.transport.recv(&mut self.rx) {
                Ok(Some(n)) => n,
                Ok(None) => break,
                Err(error) => {
                    tracing::warn!(%error, "MAVLink receive");
                    break;
                }
            };
            let dropped = &mut self.dropped_events;
            let mut valid = false;
            let mut on_frame = |rx: &codec::Received| {
                if let Some(event) = codec::event_of(rx.header.system_id as u8, rx.header.component_id, &rx.msg, me) {
                    valid = true;
                    if events.push(event).is_err() {
                        *dropped += 1;
                    }
                }
            };
            if self.transport.datagrams() {
                // One datagram is whole: a candidate cut off at its end is a false start.
                self.parser.push_datagram(&self.rx[..n], self.signing.as_ref(), &mut on_frame);
            } else {
                self.parser.push(&self.rx[..n], self.signing.as_ref(), &mut on_frame);
            }
            if valid {
                self.transport.confirm_peer();
            }
        }
    }

    fn send_setpoint(&mut self, target: (u8, u8), setpoint: &FramedSetpoint, time_boot_ms: u32) -> Result<(), LinkError> {
        self.send_message(&codec::setpoint_message(target, setpoint, time_boot_ms))
    }

    fn send_command(&mut self, target: (u8, u8), command: AutopilotCommand) -> Result<(), LinkError> {
        self.send_message(&codec::command_message(target, command))
    }

    fn send_heartbeat(&mut self, active: bool) -> Result<(), LinkError> {
        self.send_message(&codec::heartbeat_message(active))
    }

    fn send_notice(&mut self, notice: Notice) -> Result<(), LinkError> {
        self.send_message(&codec::notice_message(notice))
    }

    fn send_operator_ack(&mut self, command: OperatorCommand, accepted: bool) -> Result<(), LinkError> {
        self.send_message(&codec::operator_ack_message(command, accepted))
    }

    fn send_mission_current(&mut self, seq: u16, total: u16) -> Result<(), LinkError> {
        let _ = total;
        self.send_message(&codec::mission_current_message(seq))
    }
}
