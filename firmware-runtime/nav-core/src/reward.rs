//! The paper's reward functions, eq. 7 (planning) and eq. 9 (avoidance).

/// Safe distance of eq. 9, m: closer than this to any obstacle earns -1.
pub const SAFE_DISTANCE_M: f32 = 0.5;

/// Gain K of eq. 7.
pub const PLAN_K: f32 = 3.0;
/// Reward for reaching the goal (eq. 7).
pub const PLAN_REACH_REWARD: f32 = 10.0;
/// Reward for colliding or leaving the map (eq. 7).
pub const PLAN_COLLIDE_REWARD: f32 = -10.0;

/// Eq. 9: `d_nst` (distance to the nearest obstacle surface, m) if it exceeds the safe
/// distance, else -1. `cap_m` bounds the reward in open space (the paper leaves it unbounded;
/// pass `f32::INFINITY` for the paper's form).
pub fn avoid_reward(d_nst_m: f32, cap_m: f32) -> f32 {
    if d_nst_m > SAFE_DISTANCE_M {
        d_nst_m.min(cap_m)
    } else {
        -1.0
    }
}

/// How one planning step ended, for eq. 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanOutcome {
    /// The new position is within the goal radius.
    Reached,
    /// The step crossed an occupied cell or left the map.
    Collided,
    /// Neither: an ordinary step.
    Moved,
}

/// Eq. 7 with K = 3: +10 on reaching, -10 on collision, else `K * (d_curr - d_next - d_step)`
/// (distances in px); generally negative, which discourages wandering.
pub fn plan_reward(outcome: PlanOutcome, d_curr_px: f32, d_next_px: f32, d_step_px: f32) -> f32 {
    match outcome {
        PlanOutcome::Reached => PLAN_REACH_REWARD,
        PlanOutcome::Collided => PLAN_COLLIDE_REWARD,
        PlanOutcome::Moved => PLAN_K * (d_curr_px - d_next_px - d_step_px),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avoid_reward_is_distance_beyond_safe_distance_and_minus_one_inside() {
        assert_eq!(avoid_reward(2.0, f32::INFINITY), 2.0);
        assert_eq!(avoid_reward(0.5, f32::INFINITY), -1.0);
        assert_eq!(avoid_reward(0.2, 10.0), -1.0);
        assert_eq!(avoid_reward(30.0, 10.0), 10.0);
    }

    #[test]
    fn plan_reward_straight_at_goal_is_zero_and_sideways_is_negative() {
        assert_eq!(plan_reward(PlanOutcome::Moved, 50.0, 43.0, 7.0), 0.0);
        assert!(plan_reward(PlanOutcome::Moved, 50.0, 50.0, 7.0) < 0.0);
        assert_eq!(plan_reward(PlanOutcome::Reached, 5.0, 0.0, 7.0), 10.0);
        assert_eq!(plan_reward(PlanOutcome::Collided, 5.0, 0.0, 7.0), -10.0);
    }
}
