//! What the control thread exchanges with the I/O shell, as plain data and three small traits.
//!
//! The traits are implemented by [`crate::link`], [`crate::camera`] and [`crate::inference`]
//! for real flights and by in-memory fakes in the tests. Every method is allocation-free in
//! the real implementations, so the control thread allocates nothing per tick.

use std::time::Instant;

use super::setpoint::{QValues, VelocitySetpoint};
use super::window::{Features, WindowTensor};

/// PX4 main mode OFFBOARD in HEARTBEAT.custom_mode (bits 16-23): 6 << 16.
pub const PX4_CUSTOM_MAIN_MODE_OFFBOARD: u32 = 6;
/// MAV_MODE_FLAG_SAFETY_ARMED in HEARTBEAT.base_mode.
pub const MAV_MODE_FLAG_SAFETY_ARMED: u8 = 128;

/// The autopilot's HEARTBEAT, reduced to what the state machine needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AutopilotHeartbeat {
    /// Sender system id (the vehicle), 1..=255.
    pub system_id: u8,
    /// Sender component id (MAV_COMP_ID_AUTOPILOT1 = 1 for PX4).
    pub component_id: u8,
    /// MAV_MODE_FLAG bit set (128 = armed, 1 = custom mode enabled).
    pub base_mode: u8,
    /// PX4 custom mode: main mode in bits 16-23, sub mode in bits 24-31.
    pub custom_mode: u32,
}

impl AutopilotHeartbeat {
    /// True when MAV_MODE_FLAG_SAFETY_ARMED is set.
    pub fn armed(&self) -> bool {
        self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED != 0
    }

    /// True when the PX4 main mode is OFFBOARD (custom_mode bits 16-23 == 6).
    pub fn offboard(&self) -> bool {
        (self.custom_mode >> 16) & 0xff == PX4_CUSTOM_MAIN_MODE_OFFBOARD
    }
}

/// A request from the operator (GCS COMMAND_LONG addressed to us, or Ctrl-C in `flightd`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorCommand {
    /// Land now (MAV_CMD_NAV_LAND to the autopilot).
    Land,
    /// Stop avoiding and hold position with zero-velocity setpoints.
    Hold,
}

/// Something the link received from the autopilot since the last poll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AutopilotEvent {
    /// HEARTBEAT from an autopilot component.
    Heartbeat(AutopilotHeartbeat),
    /// COMMAND_ACK: `command` is the MAV_CMD id, `result` the MAV_RESULT (0 = accepted).
    CommandAck {
        /// MAV_CMD id the ack answers.
        command: u16,
        /// MAV_RESULT (0 accepted, 1 temporarily rejected, 2 denied, 4 failed, ...).
        result: u8,
    },
    /// LOCAL_POSITION_NED: position relative to the autopilot's local origin (PX4: where its
    /// EKF started; the SITL: the world origin), NED, m. The take-off uses `down_m`; a mission
    /// uses `north_m`, `east_m` relative to where the take-off began ([`super::mission`]).
    LocalPosition {
        /// NED x, m (north positive).
        north_m: f32,
        /// NED y, m (east positive).
        east_m: f32,
        /// NED z, m (down positive, so -2.5 is 2.5 m up).
        down_m: f32,
    },
    /// ATTITUDE: heading, rad, NED (0 = north, positive clockwise seen from above).
    Yaw {
        /// Yaw angle, rad.
        yaw_rad: f32,
    },
    /// An operator request addressed to this component.
    Operator(OperatorCommand),
}

/// Fixed-capacity buffer the link fills on each poll; excess messages are counted, not stored.
pub type EventBuf = heapless::Vec<AutopilotEvent, 32>;

/// A command the state machine wants sent to the autopilot (COMMAND_LONG).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutopilotCommand {
    /// MAV_CMD_DO_SET_MODE param1 = 1 (custom), param2 = 6 (OFFBOARD).
    SetOffboard,
    /// MAV_CMD_COMPONENT_ARM_DISARM param1 = 1.
    Arm,
    /// MAV_CMD_NAV_LAND (land at the current position).
    Land,
}

/// Coordinate frame of outgoing SET_POSITION_TARGET_LOCAL_NED messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SetpointFrame {
    /// Body FRD (forward, right, down, rotated by the current yaw: `nav_core::geometry`'s body
    /// frame), sent as MAV_FRAME_BODY_NED (8), MAVLink's wire name for it; PX4 rotates it.
    /// Written `"body_ned"` in the config, as PX4 users know it.
    #[serde(rename = "body_ned")]
    BodyFrd,
    /// MAV_FRAME_LOCAL_NED (1): velocity in north/east/down; the runtime rotates by the last yaw.
    LocalNed,
}

/// A setpoint ready to serialise: velocity in `frame`, m/s, and yaw rate, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramedSetpoint {
    /// Frame of `velocity_mps` (`BodyFrd`: forward/right/down; `LocalNed`: north/east/down).
    pub frame: SetpointFrame,
    /// Velocity (x, y, z) in `frame`, m/s.
    pub velocity_mps: [f32; 3],
    /// Yaw rate about the down axis, rad/s; positive turns right.
    pub yaw_rate_rps: f32,
    /// The body-frame setpoint this was made from (for logs and tests).
    pub body: VelocitySetpoint,
}

/// Why a send failed. `Copy`, so reporting it never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// No peer address yet (a `udpin:` endpoint learns it from the first datagram).
    #[error("no MAVLink peer yet: waiting for the autopilot's first datagram")]
    NoPeer,
    /// The OS refused the write.
    #[error("MAVLink write failed: {0:?}")]
    Io(std::io::ErrorKind),
}

/// The autopilot side of the control loop (MAVLink in and out).
pub trait AutopilotPort {
    /// Drain every message received since the last call into `events` (non-blocking).
    fn poll(&mut self, events: &mut EventBuf);
    /// Send one SET_POSITION_TARGET_LOCAL_NED (type_mask 1479) to `target` (sysid, compid).
    fn send_setpoint(&mut self, target: (u8, u8), setpoint: &FramedSetpoint, time_boot_ms: u32) -> Result<(), LinkError>;
    /// Send one COMMAND_LONG to `target` (sysid, compid).
    fn send_command(&mut self, target: (u8, u8), command: AutopilotCommand) -> Result<(), LinkError>;
    /// Send our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER); `active` = MAV_STATE_ACTIVE else STANDBY.
    fn send_heartbeat(&mut self, active: bool) -> Result<(), LinkError>;
    /// Tell the ground station about a state change (STATUSTEXT, broadcast). The default sends
    /// nothing: for in-memory fakes that do not look at it.
    fn send_notice(&mut self, notice: super::flight::Notice) -> Result<(), LinkError> {
        let _ = notice;
        Ok(())
    }
    /// Answer the MAVLink operator command `command` (COMMAND_ACK, broadcast):
    /// `accepted` = MAV_RESULT_ACCEPTED, else MAV_RESULT_DENIED. The default sends nothing.
    fn send_operator_ack(&mut self, command: OperatorCommand, accepted: bool) -> Result<(), LinkError> {
        let _ = (command, accepted);
        Ok(())
    }
    /// A mission passed waypoint `seq` of `total` (MISSION_CURRENT, broadcast). The default
    /// sends nothing.
    fn send_mission_current(&mut self, seq: u16, total: u16) -> Result<(), LinkError> {
        let _ = (seq, total);
        Ok(())
    }
}

/// A camera frame the control thread holds: where its pixels are and when it was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Index of the frame-pool slot holding the RGB8 pixels (opaque to the control thread).
    pub slot: usize,
    /// Camera frame counter (from the source; increases by one per frame).
    pub frame_id: u64,
    /// Capture time on the simulator clock, µs (0 for sources without one).
    pub sim_time_us: u64,
    /// Wall-clock instant the frame was complete in memory.
    pub received: Instant,
}

/// The camera side: latest-frame hand-off from the camera thread.
pub trait FramePort {
    /// Block until a frame newer than the last one returned arrives, or until `deadline`.
    /// The returned frame stays valid (its slot reserved) until the next call.
    fn take_newer(&mut self, deadline: Instant) -> Option<FrameMeta>;
}

/// Result of one inference job, with the time each stage took on the inference thread.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)] // inline on purpose: boxing would allocate per result
pub enum InferenceOutput {
    /// Encoder output for the frame that was submitted.
    Features {
        /// The feature vector.
        features: Features,
        /// Frame that produced it.
        frame_id: u64,
        /// RGB8 -> normalised NCHW f32, µs.
        preprocess_us: u32,
        /// Encoder forward pass, µs.
        encode_us: u32,
    },
    /// D3RQN output for the submitted window.
    Q {
        /// Q-values, Table 4 order.
        q: QValues,
        /// Policy forward pass, µs.
        policy_us: u32,
    },
    /// The backend returned an error (logged on the inference thread).
    Failed,
}

/// The inference side: one job in flight at a time, pre-allocated slots, no channel.
pub trait InferencePort {
    /// Start encoding `frame`; `false` if a job is already in flight.
    fn submit_encode(&mut self, frame: &FrameMeta) -> bool;
    /// Start the policy on `window` (oldest first); `false` if a job is already in flight.
    fn submit_policy(&mut self, window: &WindowTensor) -> bool;
    /// True while a submitted job has not been collected.
    fn busy(&self) -> bool;
    /// Wait until the job in flight finishes or `deadline`; `None` on timeout or when idle.
    fn wait(&mut self, deadline: Instant) -> Option<InferenceOutput>;
}
