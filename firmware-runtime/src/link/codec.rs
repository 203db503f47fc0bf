//! MAVLink 2 serialisation into stack buffers ([`MAVLinkV2MessageRaw`]) and a fixed-buffer
//! frame parser for byte streams and datagrams. No allocation in either direction.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag, MavState, MavType, PositionTargetTypemask,
    COMMAND_LONG_DATA, HEARTBEAT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningData};

use crate::control::ports::{AutopilotCommand, AutopilotEvent, AutopilotHeartbeat, FramedSetpoint, OperatorCommand, SetpointFrame};

/// type_mask for velocity + yaw rate (ignore position, acceleration, yaw): 1479 = 0x05C7.
pub const TYPE_MASK_VELOCITY_YAW_RATE: u16 = 1479;

/// MAV_FRAME value of a setpoint frame (BODY_NED = 8, LOCAL_NED = 1).
///
/// MAV_FRAME_BODY_NED is deprecated in the MAVLink spec in favour of BODY_FRD (12), but PX4's
/// offboard SET_POSITION_TARGET_LOCAL_NED handler accepts 1 and 8 only (px4-facts.md).
#[allow(deprecated)]
pub fn mav_frame(frame: SetpointFrame) -> MavFrame {
    match frame {
        SetpointFrame::BodyNed => MavFrame::MAV_FRAME_BODY_NED,
        SetpointFrame::LocalNed => MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

/// Our identity and the outgoing sequence counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sender {
    /// Our system id.
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// Next sequence number.
    pub sequence: u8,
}

impl Sender {
    fn header(&mut self) -> MavHeader {
        let header = MavHeader { system_id: u32::from(self.system_id), component_id: self.component_id, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        header
    }

    /// Serialise `msg` into `raw` (signed when `signing` is given). Returns the frame bytes.
    pub fn encode<'a>(&mut self, raw: &'a mut MAVLinkV2MessageRaw, msg: &MavMessage, signing: Option<&SigningData>) -> &'a [u8] {
        let header = self.header();
        match signing {
            Some(signing) => {
                raw.serialize_message_for_signing(header, msg);
                signing.sign_message(raw);
            }
            None => raw.serialize_message(header, msg),
        }
        raw.raw_bytes()
    }
}

/// SET_POSITION_TARGET_LOCAL_NED with type_mask 1479 (velocity + yaw rate).
pub fn setpoint_message(target: (u8, u8), setpoint: &FramedSetpoint, time_boot_ms: u32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: 0.0,
        y: 0.0,
        z: 0.0,
        vx: setpoint.velocity_mps[0],
        vy: setpoint.velocity_mps[1],
        vz: setpoint.velocity_mps[2],
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: setpoint.yaw_rate_rps,
        type_mask: PositionTargetTypemask::from_bits_truncate(TYPE_MASK_VELOCITY_YAW_RATE),
        target_system: target.0,
        target_component: target.1,
        coordinate_frame: mav_frame(setpoint.frame),
    })
}

/// HEARTBEAT of an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID).
pub fn heartbeat_message(active: bool) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: if active { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
        mavlink_version: 3,
    })
}

/// COMMAND_LONG for `command` (PX4 parameters: DO_SET_MODE 1/6 = OFFBOARD, ARM param1 = 1).
pub fn command_message(target: (u8, u8), command: AutopilotCommand) -> MavMessage {
    let (cmd, p1, p2) = match command {
        AutopilotCommand::SetOffboard => (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0),
        AutopilotCommand::Arm => (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
        AutopilotCommand::Land => (MavCmd::MAV_CMD_NAV_LAND, 0.0, 0.0),
    };
    // NAV_LAND: NaN latitude/longitude/altitude = land where you are.
    let here = if command == AutopilotCommand::Land { f32::NAN } else { 0.0 };
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: cmd,
        param1: p1,
        param2: p2,
        param5: here,
        param6: here,
        param7: here,
        target_system: target.0,
        target_component: target.1,
        ..Default::default()
    })
}

/// Turn a received message into an event for the state machine (autopilot messages, and
/// operator commands addressed to `me` = (sysid, compid)).
pub fn event_of(header_sysid: u8, header_compid: u8, msg: &MavMessage, me: (u8, u8)) -> Option<AutopilotEvent> {
    match msg {
        MavMessage::HEARTBEAT(hb) => {
            let is_autopilot = hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                && !matches!(hb.mavtype, MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER);
            is_autopilot.then_some(AutopilotEvent::Heartbeat(AutopilotHeartbeat {
                system_id: header_sysid,
                component_id: header_compid,
                base_mode: hb.base_mode.bits(),
                custom_mode: hb.custom_mode,
            }))
        }
        MavMessage::COMMAND_ACK(ack) => Some(AutopilotEvent::CommandAck { command: ack.command as u16, result: ack.result as u8 }),
        MavMessage::LOCAL_POSITION_NED(p) => Some(AutopilotEvent::LocalPositionZ { down_m: p.z }),
        MavMessage::ATTITUDE(a) => Some(AutopilotEvent::Yaw { yaw_rad: a.yaw }),
        MavMessage::COMMAND_LONG(c) if c.target_system == me.0 && (c.target_component == me.1 || c.target_component == 0) => {
            match c.command {
                MavCmd::MAV_CMD_NAV_LAND => Some(AutopilotEvent::Operator(OperatorCommand::Land)),
                MavCmd::MAV_CMD_NAV_LOITER_UNLIM => Some(AutopilotEvent::Operator(OperatorCommand::Hold)),
                _ => None,
            }
        }
        _ => None,
    }
}

/// Parser counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ParseStats {
    /// Frames decoded.
    pub frames: u64,
    /// Frames with a bad CRC (or unknown message id).
    pub bad_crc: u64,
    /// Signed frames rejected, or unsigned frames when signing is required.
    pub bad_signature: u64,
    /// Bytes skipped while looking for a frame start (MAVLink 1 frames included).
    pub skipped_bytes: u64,
}

const BUF: usize = 4 * 280;

/// Incremental MAVLink 2 frame parser over a fixed buffer.
pub struct FrameParser {
    buf: [u8; BUF],
    len: usize,
    /// Counters.
    pub stats: ParseStats,
}

impl Default for FrameParser {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameParser {
    /// An empty parser.
    pub const fn new() -> Self {
        Self { buf: [0; BUF], len: 0, stats: ParseStats { frames: 0, bad_crc: 0, bad_signature: 0, skipped_bytes: 0 } }
    }

    /// Forget buffered bytes (start of a new datagram on a datagram transport).
    pub fn reset(&mut self) {
        self.len = 0;
    }

    /// Append received bytes, calling `on_frame(sysid, compid, message)` for every valid
    /// frame. When `signing` is given, frames must pass its check.
    pub fn push(&mut self, mut bytes: &[u8], signing: Option<&SigningData>, on_frame: &mut dyn FnMut(u8, u8, &MavMessage)) {
        while !bytes.is_empty() {
            let n = bytes.len().min(BUF - self.len);
            self.buf[self.len..self.len + n].copy_from_slice(&bytes[..n]);
            self.len += n;
            bytes = &bytes[n..];
            self.drain(signing, on_frame);
            if self.len == BUF {
                // Cannot happen with frames <= 280 bytes, but never wedge.
                self.stats.skipped_bytes += 1;
                self.consume(1);
            }
        }
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    fn drain(&mut self, signing: Option<&SigningData>, on_frame: &mut dyn FnMut(u8, u8, &MavMessage)) {
        loop {
            let Some(start) = self.buf[..self.len].iter().position(|&b| b == mavlink::MAV_STX_V2) else {
                self.stats.skipped_bytes += self.len as u64;
                self.len = 0;
                return;
            };
            if start > 0 {
                self.stats.skipped_bytes += start as u64;
                self.consume(start);
            }
            if self.len < 10 {
                return;
            }
            let payload_len = usize::from(self.buf[1]);
            let iflags = self.buf[2];
            if iflags & !0x01 != 0 {
                self.stats.skipped_bytes += 1;
                self.consume(1);
                continue;
            }
            let total = 10 + payload_len + 2 + if iflags & 0x01 != 0 { 13 } else { 0 };
            if self.len < total {
                return;
            }
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.as_mut_slice()[..total].copy_from_slice(&self.buf[..total]);
            if !raw.has_valid_crc::<MavMessage>() {
                self.stats.bad_crc += 1;
                self.consume(1);
                continue;
            }
            if let Some(signing) = signing {
                if !signing.verify_signature(&raw) {
                    self.stats.bad_signature += 1;
                    self.consume(total);
                    continue;
                }
            }
            self.consume(total);
            match MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()) {
                Ok(msg) => {
                    self.stats.frames += 1;
                    on_frame(raw.system_id() as u8, raw.component_id(), &msg);
                }
                Err(_) => self.stats.bad_crc += 1,
            }
        }
    }
}
