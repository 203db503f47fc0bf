//! Obstacle-avoidance action space (paper, Table 4) and the decision constants the policy was
//! trained with. The runtime and the simulator both read these, so they cannot drift apart.

/// One avoidance action: constant forward speed plus a yaw rate, held for one decision interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AvoidAction {
    /// Forward speed along body x (FRD), m/s. Table 4 flies every action at 2.0.
    pub forward_mps: f32,
    /// Yaw rate about body z (FRD, z down), rad/s; positive turns right (clockwise seen from above).
    pub yaw_rate_rps: f32,
}

/// Number of avoidance actions (Table 4).
pub const AVOID_ACTIONS_N: usize = 5;

/// Table 4 in order. The paper's Gazebo frame is FLU; we state yaw rates in FRD. The set is
/// symmetric, so the policy learns the same thing; only the index order is fixed here.
pub const AVOID_ACTIONS: [AvoidAction; AVOID_ACTIONS_N] = [
    AvoidAction { forward_mps: 2.0, yaw_rate_rps: 0.0 },
    AvoidAction { forward_mps: 2.0, yaw_rate_rps: 0.25 },
    AvoidAction { forward_mps: 2.0, yaw_rate_rps: -0.25 },
    AvoidAction { forward_mps: 2.0, yaw_rate_rps: 0.5 },
    AvoidAction { forward_mps: 2.0, yaw_rate_rps: -0.5 },
];

/// Seconds between two policy decisions (Table 8). An action is held for this long.
pub const DECISION_INTERVAL_S: f32 = 0.4;

/// Feature vectors the D3RQN sees per decision, oldest first (Table 8, "input sequence length").
pub const WINDOW: usize = 5;

/// Length of one encoder feature vector (Table 2, FC output).
pub const FEATURES: usize = 256;

/// Decisions without a collision that make a flight a success (paper, 4.2.2).
pub const SUCCESS_DECISIONS: u32 = 50;

/// Camera image width the encoder takes, px.
pub const IMAGE_WIDTH: usize = 320;
/// Camera image height the encoder takes, px.
pub const IMAGE_HEIGHT: usize = 240;

/// Action index -> action, `None` for an index outside Table 4 (a model with the wrong head).
pub fn avoid_action(index: usize) -> Option<AvoidAction> {
    AVOID_ACTIONS.get(index).copied()
}
