//! flightd's MAVLink messages: what it sends (setpoints, commands, heartbeats) and what a
//! received message means to the state machine. Framing (the frame scanner, serialisation
//! into stack buffers, the named type masks) is `mav_frame`'s, shared with the SITL. No
//! allocation in either direction.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag, MavResult, MavSeverity, MavState, MavType,
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MISSION_CURRENT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA, STATUSTEXT_DATA,
};
pub use mav_frame::wire::type_mask;
pub use mav_frame::{FrameScanner, Received, ScanStats as ParseStats, Sender};

use crate::control::flight::{Notice, NoticeSeverity};
use crate::control::ports::{AutopilotCommand, AutopilotEvent, AutopilotHeartbeat, FramedSetpoint, OperatorCommand, SetpointFrame};

/// MAV_FRAME value of a setpoint frame (BODY_NED = 8, LOCAL_NED = 1).
///
/// MAV_FRAME_BODY_NED is deprecated in the MAVLink spec in favour of BODY_FRD (12), but PX4's
/// offboard SET_POSITION_TARGET_LOCAL_NED handler accepts 1 and 8 only (px4-facts.md).
#[allow(deprecated)]
pub fn mav_frame(frame: SetpointFrame) -> MavFrame {
    match frame {
        SetpointFrame::BodyFrd => MavFrame::MAV_FRAME_BODY_NED,
        SetpointFrame::LocalNed => MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

/// SET_POSITION_TARGET_LOCAL_NED with [`type_mask::VELOCITY_YAW_RATE`] (1479: velocity, m/s,
/// and yaw rate, rad/s, in `setpoint.frame`).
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
        type_mask: type_mask::VELOCITY_YAW_RATE_TYPED,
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

/// STATUSTEXT of a state change, for the ground station.
pub fn notice_message(notice: Notice) -> MavMessage {
    let severity = match notice.severity() {
        NoticeSeverity::Info => MavSeverity::MAV_SEVERITY_INFO,
        NoticeSeverity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
        NoticeSeverity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
    };
    let mut text = [0u8; 50];
    let notice_text = notice.text();
    let bytes = notice_text.as_bytes();
    let n = bytes.len().min(text.len());
    text[..n].copy_from_slice(&bytes[..n]);
    #[allow(clippy::needless_update)]
    let data = STATUSTEXT_DATA { severity, text: text.into(), ..Default::default() };
    MavMessage::STATUSTEXT(data)
}

/// MISSION_CURRENT of a mission flown by `flightd` (`seq` = the waypoint index in the current
/// path). This build's common dialect has no MAVLink 2 extensions, so `total` is not on the
/// wire; the STATUSTEXT sent with it carries `index/total`.
pub fn mission_current_message(seq: u16) -> MavMessage {
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA { seq })
}

/// The MAV_CMD an operator command arrives as.
pub fn operator_mav_cmd(command: OperatorCommand) -> MavCmd {
    match command {
        OperatorCommand::Land => MavCmd::MAV_CMD_NAV_LAND,
        OperatorCommand::Hold => MavCmd::MAV_CMD_NAV_LOITER_UNLIM,
    }
}

/// COMMAND_ACK for an operator command (the common dialect's COMMAND_ACK carries no target
/// without MAVLink 2 extensions: the ground station matches it by command id).
pub fn operator_ack_message(command: OperatorCommand, accepted: bool) -> MavMessage {
    #[allow(clippy::needless_update)]
    let data = COMMAND_ACK_DATA {
        command: operator_mav_cmd(command),
        result: if accepted { MavResult::MAV_RESULT_ACCEPTED } else { MavResult::MAV_RESULT_DENIED },
        ..Default::default()
    };
    MavMessage::COMMAND_ACK(data)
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
        MavMessage::LOCAL_POSITION_NED(p) => Some(AutopilotEvent::LocalPosition { north_m: p.x, east_m: p.y, down_m: p.z }),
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
