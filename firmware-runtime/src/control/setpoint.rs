//! Policy output -> velocity setpoint: argmax over Q-values, Table 4 lookup, hover fallback.

use nav_core::avoid::{AvoidAction, AVOID_ACTIONS, AVOID_ACTIONS_N};

/// Q-values of the avoidance D3RQN, one per Table 4 action, dimensionless (expected return).
pub type QValues = [f32; AVOID_ACTIONS_N];

/// A velocity + yaw-rate setpoint in the body frame (FRD: x forward, y right, z down).
///
/// Sent as SET_POSITION_TARGET_LOCAL_NED with type_mask 1479 (velocity + yaw rate). In
/// MAV_FRAME_BODY_NED PX4 rotates it by the current heading; for MAV_FRAME_LOCAL_NED the link
/// rotates it by the last reported yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocitySetpoint {
    /// Forward speed along body x (FRD), m/s. The paper's policy flies at 2.0.
    pub forward_mps: f32,
    /// Speed along body y (FRD, right positive), m/s.
    pub right_mps: f32,
    /// Speed along body z (FRD, down positive), m/s; negative climbs.
    pub down_mps: f32,
    /// Yaw rate about body z (down), rad/s; positive turns right.
    pub yaw_rate_rps: f32,
}

impl VelocitySetpoint {
    /// Zero velocity, zero yaw rate: hold position (the failsafe setpoint).
    pub const HOVER: Self = Self { forward_mps: 0.0, right_mps: 0.0, down_mps: 0.0, yaw_rate_rps: 0.0 };

    /// Straight climb at `climb_mps` (m/s, positive = up), no yaw.
    pub fn climb(climb_mps: f32) -> Self {
        Self { down_mps: -climb_mps, ..Self::HOVER }
    }

    /// A Table 4 action flown at `forward_mps` (m/s) instead of the table's 2.0.
    pub fn from_action(action: AvoidAction, forward_mps: f32) -> Self {
        Self { forward_mps, yaw_rate_rps: action.yaw_rate_rps, ..Self::HOVER }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.forward_mps.is_finite()
            && self.right_mps.is_finite()
            && self.down_mps.is_finite()
            && self.yaw_rate_rps.is_finite()
    }
}

/// Why a policy output could not be turned into an action.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PolicyOutputError {
    /// A Q-value was NaN or infinite: the model or its input is broken; the runtime hovers.
    #[error("Q-value {index} is {value} (not finite): hovering; check the encoder input and verify the model with `flightd verify-model`")]
    NotFinite {
        /// Index of the first bad Q-value (Table 4 action index).
        index: usize,
        /// The value itself (NaN or +-inf).
        value: f32,
    },
}

/// Index of the largest Q-value (first one on ties), or an error if any value is not finite.
pub fn argmax(q: &QValues) -> Result<usize, PolicyOutputError> {
    let mut best = 0;
    for (index, &value) in q.iter().enumerate() {
        if !value.is_finite() {
            return Err(PolicyOutputError::NotFinite { index, value });
        }
        if value > q[best] {
            best = index;
        }
    }
    Ok(best)
}

/// Greedy action for `q` (Table 4 via `nav_core`), flown at `forward_mps`.
pub fn select(q: &QValues, forward_mps: f32) -> Result<(usize, VelocitySetpoint), PolicyOutputError> {
    let index = argmax(q)?;
    Ok((index, VelocitySetpoint::from_action(AVOID_ACTIONS[index], forward_mps)))
}
