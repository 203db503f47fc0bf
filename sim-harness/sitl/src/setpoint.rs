//! SET_POSITION_TARGET_LOCAL_NED: which `type_mask` / `coordinate_frame` combinations this
//! autopilot flies, and how bad numbers are dropped or clamped.
//!
//! A set bit in `type_mask` means "ignore that field" (POSITION_TARGET_TYPEMASK):
//! PX 1, PY 2, PZ 4, VX 8, VY 16, VZ 32, AX 64, AY 128, AZ 256, FORCE 512, YAW 1024,
//! YAW_RATE 2048. Supported:
//!
//! | what                   | frames      | example mask                          |
//! |------------------------|-------------|---------------------------------------|
//! | velocity + yaw rate    | 1, 8, 9     | 1479 (0x05C7), what MAVSDK and flightd send |
//! | velocity + yaw         | 1, 8, 9     | 2503 (0x09C7)                         |
//! | velocity only          | 1, 8, 9     | 3527 (0x0DC7), yaw held               |
//! | position (+ yaw / rate)| 1           | 3576 (0x0DF8), 2552, 1528             |
//! | position + velocity    | 1           | position flown, velocity feed-forward ignored |
//!
//! Frames: MAV_FRAME_LOCAL_NED (1) is north-east-down; MAV_FRAME_BODY_NED (8) and
//! MAV_FRAME_BODY_OFFSET_NED (9) are forward-right-down rotated by the current yaw (PX4
//! treats both so for velocity). Anything else (acceleration or force, partial position or
//! velocity, other frames, nothing at all) is rejected: the message is ignored, counted and
//! answered with a STATUSTEXT, and the previous setpoint stays in force.

pub mod mask {
    pub const PX: u16 = 1;
    pub const PY: u16 = 2;
    pub const PZ: u16 = 4;
    pub const VX: u16 = 8;
    pub const VY: u16 = 16;
    pub const VZ: u16 = 32;
    pub const AX: u16 = 64;
    pub const AY: u16 = 128;
    pub const AZ: u16 = 256;
    pub const FORCE: u16 = 512;
    pub const YAW: u16 = 1024;
    pub const YAW_RATE: u16 = 2048;
    pub const POS: u16 = PX | PY | PZ;
    pub const VEL: u16 = VX | VY | VZ;
    pub const ACC: u16 = AX | AY | AZ;
    /// Velocity + yaw rate: 1479.
    pub const VELOCITY_YAW_RATE: u16 = POS | ACC | YAW;
    /// Velocity only: 3527.
    pub const VELOCITY: u16 = POS | ACC | YAW | YAW_RATE;
}

pub const MAV_FRAME_LOCAL_NED: u8 = 1;
pub const MAV_FRAME_BODY_NED: u8 = 8;
pub const MAV_FRAME_BODY_OFFSET_NED: u8 = 9;

/// Positions farther than this from the origin are treated as garbage, m.
pub const ABSURD_POSITION_M: f32 = 10_000.0;
/// Speeds above this are treated as garbage rather than clamped, m/s.
pub const ABSURD_SPEED_MPS: f32 = 100.0;
/// Yaw rates above this are treated as garbage rather than clamped, rad/s.
pub const ABSURD_YAW_RATE_RPS: f32 = 100.0;

/// The fields of SET_POSITION_TARGET_LOCAL_NED that matter here.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawSetpoint {
    pub coordinate_frame: u8,
    pub type_mask: u16,
    pub position_m: [f32; 3],
    pub velocity_mps: [f32; 3],
    pub accel_mps2: [f32; 3],
    pub yaw_rad: f32,
    pub yaw_rate_rps: f32,
}

/// Frame of a velocity setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum SetpointFrame {
    LocalNed,
    /// Forward-right-down rotated by the current yaw.
    Body,
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Motion {
    /// Velocity, m/s.
    Velocity { frame: SetpointFrame, v_mps: [f32; 3] },
    /// Position, local NED, m.
    Position { ned_m: [f32; 3] },
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Yaw {
    /// Yaw angle, rad.
    Angle(f32),
    /// Yaw rate, rad/s, positive turns right.
    Rate(f32),
    /// Keep the current heading.
    Hold,
}

/// A setpoint the commander can fly.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Setpoint {
    pub motion: Motion,
    pub yaw: Yaw,
}

/// Why a setpoint was ignored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetpointError {
    #[error("frame {0} unsupported (1 or 8)")]
    Frame(u8),
    #[error("mask {0} unsupported (try 1479)")]
    Mask(u16),
    #[error("NaN/inf in a used field")]
    NotFinite,
    #[error("absurd value (|v|>100, |p|>1e4)")]
    Absurd,
}

/// Velocity and yaw-rate limits (MPC_* parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub xy_mps: f32,
    pub up_mps: f32,
    pub down_mps: f32,
    pub yaw_rate_rps: f32,
}

/// A setpoint and whether some of it was clamped to the limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    pub setpoint: Setpoint,
    pub clamped: bool,
}

impl RawSetpoint {
    /// Decodes the mask and frame, drops garbage and clamps to `limits`.
    pub fn decode(&self, limits: &Limits) -> Result<Accepted, SetpointError> {
        let m = self.type_mask;
        let pos_ignored = m & mask::POS;
        let vel_ignored = m & mask::VEL;
        let use_pos = match pos_ignored {
            0 => true,
            mask::POS => false,
            _ => return Err(SetpointError::Mask(m)),
        };
        let use_vel = match vel_ignored {
            0 => true,
            mask::VEL => false,
            _ => return Err(SetpointError::Mask(m)),
        };
        if m & mask::ACC != mask::ACC || (!use_pos && !use_vel) || m & !0x0FFF != 0 {
            return Err(SetpointError::Mask(m));
        }
        let frame = match self.coordinate_frame {
            MAV_FRAME_LOCAL_NED => SetpointFrame::LocalNed,
            MAV_FRAME_BODY_NED | MAV_FRAME_BODY_OFFSET_NED if !use_pos => SetpointFrame::Body,
            f => return Err(SetpointError::Frame(f)),
        };
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        let mut clamped = false;
        let motion = if use_pos {
            if !finite(&self.position_m) {
                return Err(SetpointError::NotFinite);
            }
            if self.position_m.iter().any(|x| x.abs() > ABSURD_POSITION_M) {
                return Err(SetpointError::Absurd);
            }
            Motion::Position { ned_m: self.position_m }
        } else {
            let v = self.velocity_mps;
            if !finite(&v) {
                return Err(SetpointError::NotFinite);
            }
            if v.iter().any(|x| x.abs() > ABSURD_SPEED_MPS) {
                return Err(SetpointError::Absurd);
            }
            let mut out = v;
            let h = (v[0] * v[0] + v[1] * v[1]).sqrt();
            if h > limits.xy_mps {
                let k = limits.xy_mps / h;
                out[0] *= k;
                out[1] *= k;
                clamped = true;
            }
            let vz = v[2].clamp(-limits.up_mps, limits.down_mps);
            clamped |= vz != v[2];
            out[2] = vz;
            Motion::Velocity { frame, v_mps: out }
        };
        let yaw = if m & mask::YAW == 0 {
            if !self.yaw_rad.is_finite() {
                return Err(SetpointError::NotFinite);
            }
            if self.yaw_rad.abs() > 100.0 {
                return Err(SetpointError::Absurd);
            }
            Yaw::Angle(self.yaw_rad)
        } else if m & mask::YAW_RATE == 0 {
            let r = self.yaw_rate_rps;
            if !r.is_finite() {
                return Err(SetpointError::NotFinite);
            }
            if r.abs() > ABSURD_YAW_RATE_RPS {
                return Err(SetpointError::Absurd);
            }
            let c = r.clamp(-limits.yaw_rate_rps, limits.yaw_rate_rps);
            clamped |= c != r;
            Yaw::Rate(c)
        } else {
            Yaw::Hold
        };
        Ok(Accepted { setpoint: Setpoint { motion, yaw }, clamped })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: Limits = Limits { xy_mps: 12.0, up_mps: 3.0, down_mps: 1.5, yaw_rate_rps: 0.785 };

    fn vel(frame: u8, mask: u16, v: [f32; 3], yaw_rate: f32) -> RawSetpoint {
        RawSetpoint { coordinate_frame: frame, type_mask: mask, velocity_mps: v, yaw_rate_rps: yaw_rate,
                      position_m: [f32::NAN; 3], accel_mps2: [f32::NAN; 3], yaw_rad: f32::NAN }
    }

    #[test]
    fn velocity_yaw_rate_1479_in_both_frames() {
        assert_eq!(mask::VELOCITY_YAW_RATE, 1479);
        assert_eq!(mask::VELOCITY, 3527);
        let a = vel(8, 1479, [2.0, 0.0, 0.0], 0.3).decode(&LIM).unwrap();
        assert_eq!(a.setpoint, Setpoint { motion: Motion::Velocity { frame: SetpointFrame::Body, v_mps: [2.0, 0.0, 0.0] }, yaw: Yaw::Rate(0.3) });
        assert!(!a.clamped);
        let a = vel(1, 1479, [1.0, -1.0, -0.5], 0.0).decode(&LIM).unwrap();
        assert!(matches!(a.setpoint.motion, Motion::Velocity { frame: SetpointFrame::LocalNed, .. }));
        let a = vel(1, 3527, [1.0, 0.0, 0.0], f32::NAN).decode(&LIM).unwrap();
        assert_eq!(a.setpoint.yaw, Yaw::Hold);
    }

    #[test]
    fn position_setpoints_in_local_ned() {
        let raw = RawSetpoint { coordinate_frame: 1, type_mask: 3576, position_m: [1.0, 2.0, -3.0], ..Default::default() };
        assert_eq!(raw.decode(&LIM).unwrap().setpoint.motion, Motion::Position { ned_m: [1.0, 2.0, -3.0] });
        let body = RawSetpoint { coordinate_frame: 8, ..raw };
        assert_eq!(body.decode(&LIM), Err(SetpointError::Frame(8)));
    }

    #[test]
    fn unsupported_masks_and_frames_are_errors_not_panics() {
        for m in [0u16, 0xFFFF, 0x0FFF, 1479 & !64, 1479 & !1, 1479 | 8, 0xF000 | 1479] {
            assert!(vel(1, m, [0.0; 3], 0.0).decode(&LIM).is_err(), "mask {m}");
        }
        assert_eq!(vel(3, 1479, [0.0; 3], 0.0).decode(&LIM), Err(SetpointError::Frame(3)));
        assert_eq!(vel(200, 1479, [0.0; 3], 0.0).decode(&LIM), Err(SetpointError::Frame(200)));
    }

    #[test]
    fn nan_and_absurd_are_dropped_large_is_clamped() {
        assert_eq!(vel(8, 1479, [f32::NAN, 0.0, 0.0], 0.0).decode(&LIM), Err(SetpointError::NotFinite));
        assert_eq!(vel(8, 1479, [0.0, 0.0, 0.0], f32::INFINITY).decode(&LIM), Err(SetpointError::NotFinite));
        assert_eq!(vel(8, 1479, [1e6, 0.0, 0.0], 0.0).decode(&LIM), Err(SetpointError::Absurd));
        let a = vel(8, 1479, [30.0, 0.0, -9.0], 5.0).decode(&LIM).unwrap();
        assert!(a.clamped);
        match a.setpoint.motion {
            Motion::Velocity { v_mps, .. } => assert_eq!(v_mps, [12.0, 0.0, -3.0]),
            _ => unreachable!(),
        }
        assert_eq!(a.setpoint.yaw, Yaw::Rate(0.785));
    }
}
