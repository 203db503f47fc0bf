//! Geofence guard for the avoidance policy: keeps the vehicle inside a known rectangular
//! boundary (the arena's walls, a PX4-style inclusion fence) that the camera often cannot see
//! in time, because the walls stand behind the obstacles the policy is avoiding.
//!
//! Why: the avoidance actions all fly forward at 2 m/s and turn at most 0.5 rad/s, so the
//! vehicle cannot stop and its turning radius is 4 m; a wall met late cannot be escaped. The
//! boundary is *known* (it is on the map), so the runtime need not learn it: the guard predicts,
//! for each Table 4 action, how far inside the fence the best continuation keeps the vehicle,
//! and among the actions the policy rates nearly as high as its best, flies the one that keeps
//! the most (up to `margin_m`). It never sees the camera or the unknown obstacles; those stay
//! the policy's job, which is why it chooses only among actions the policy rates highly.
//!
//! The motion model is the one the training expert uses (`sim_harness::avoid_expert`): velocity
//! tracks the commanded body-frame velocity with a first-order lag, yaw rate likewise. Plain
//! arithmetic on the stack, no allocation: it runs on the control thread every decision.
//!
//! Measured (session 35, `results/avoid/README.md`): it does not raise the success rate, neither
//! of the camera policy (0.972 with it and without on 600 validation flights) nor of the expert
//! (worse with every setting): the guard moves failures from the wall into the trees. So `flightd`
//! does not fly it; `eval-avoid --fence-margin-m` keeps it measurable.

use crate::avoid::{AvoidAction, AVOID_ACTIONS, AVOID_ACTIONS_N, DECISION_INTERVAL_S};

/// An inclusion fence: the rectangle (local NED, m) the vehicle's centre must stay inside.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fence {
    /// Southern edge, north coordinate, m (local NED).
    pub north_min_m: f32,
    /// Northern edge, north coordinate, m (local NED).
    pub north_max_m: f32,
    /// Western edge, east coordinate, m (local NED).
    pub east_min_m: f32,
    /// Eastern edge, east coordinate, m (local NED).
    pub east_max_m: f32,
}

/// Why a fence or guard configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FenceError {
    /// The rectangle is empty, inverted or not finite.
    #[error("fence: {0} (give north_min_m < north_max_m and east_min_m < east_max_m, finite, in local NED metres)")]
    BadFence(String),
    /// A guard setting is out of range.
    #[error("fence guard: {field} = {value}: {why}")]
    BadSetting {
        /// The setting's name.
        field: &'static str,
        /// The value given.
        value: f32,
        /// What is allowed.
        why: &'static str,
    },
}

impl Fence {
    /// A square centred on the origin, `half_extent_m` from it to each edge.
    pub fn square(half_extent_m: f32) -> Fence {
        Fence { north_min_m: -half_extent_m, north_max_m: half_extent_m, east_min_m: -half_extent_m, east_max_m: half_extent_m }
    }

    /// Checks the rectangle is finite and not empty.
    pub fn validate(&self) -> Result<(), FenceError> {
        let v = [self.north_min_m, self.north_max_m, self.east_min_m, self.east_max_m];
        if v.iter().any(|x| !x.is_finite()) {
            return Err(FenceError::BadFence(format!("edges {v:?} are not all finite")));
        }
        if self.north_min_m >= self.north_max_m || self.east_min_m >= self.east_max_m {
            return Err(FenceError::BadFence(format!("edges {v:?} enclose nothing")));
        }
        Ok(())
    }

    /// Distance from (`north_m`, `east_m`) to the nearest edge, m; negative outside.
    pub fn inside_distance_m(&self, north_m: f32, east_m: f32) -> f32 {
        (north_m - self.north_min_m).min(self.north_max_m - north_m).min(east_m - self.east_min_m).min(self.east_max_m - east_m)
    }
}

/// Motion state the guard predicts from: what LOCAL_POSITION_NED and ATTITUDE give.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematics {
    /// Position north, m (local NED).
    pub north_m: f32,
    /// Position east, m (local NED).
    pub east_m: f32,
    /// Velocity north, m/s (local NED).
    pub velocity_north_mps: f32,
    /// Velocity east, m/s (local NED).
    pub velocity_east_mps: f32,
    /// Heading, rad (NED: 0 north, positive clockwise seen from above).
    pub yaw_rad: f32,
    /// Yaw rate, rad/s (positive clockwise seen from above).
    pub yaw_rate_rps: f32,
}

impl Kinematics {
    /// One integration step of `dt` s of the lag model shared with the training expert
    /// (`sim_harness::avoid_expert`): the yaw rate moves `kr` of the way to `action`'s, the
    /// velocity `kv` of the way to `action`'s forward speed along the new heading (`kv`, `kr`:
    /// `dt` over the lag time constants, at most 1). One definition, so the guard predicts the
    /// motion exactly as the expert that labelled the policy's training states did.
    #[inline]
    pub fn lag_step(&mut self, action: AvoidAction, dt: f32, kv: f32, kr: f32) {
        self.yaw_rate_rps += (action.yaw_rate_rps - self.yaw_rate_rps) * kr;
        self.yaw_rad += self.yaw_rate_rps * dt;
        let (sy, cy) = self.yaw_rad.sin_cos();
        self.velocity_north_mps += (action.forward_mps * cy - self.velocity_north_mps) * kv;
        self.velocity_east_mps += (action.forward_mps * sy - self.velocity_east_mps) * kv;
        self.north_m += self.velocity_north_mps * dt;
        self.east_m += self.velocity_east_mps * dt;
    }
}

/// The guard's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardConfig {
    /// Clearance from every fence edge above which the guard has no preference, m. Why metres
    /// and not the 0.25 m collision sphere: the unknown obstacles near a wall narrow the way out,
    /// so the guard draws the vehicle off the wall before the camera policy is cornered there.
    pub margin_m: f32,
    /// Decisions the continuation is predicted for (16 x 0.4 s = 6.4 s: more than the half
    /// circle, pi / 0.5 rad/s = 6.3 s, that a hard turn needs to face away from a wall).
    pub horizon_decisions: u32,
    /// Model integration steps per decision.
    pub substeps: u32,
    /// Velocity lag time constant, s (the simulator's controller, as fitted for the expert).
    pub velocity_lag_s: f32,
    /// Yaw-rate lag time constant, s (likewise).
    pub yaw_rate_lag_s: f32,
    /// How far below the policy's best Q value an action may be and still be chosen for the
    /// fence's sake, in the policy's Q units. Why: the guard does not know the unknown
    /// obstacles; an action the policy rates much worse is likely one it is avoiding a tree
    /// with, so the guard only chooses among the actions the policy rates nearly as good.
    /// (A large value, e.g. 1e9, gives a hard guard that overrides the policy whenever it must.)
    pub q_tolerance: f32,
}

impl Default for GuardConfig {
    fn default() -> Self {
        GuardConfig { margin_m: 3.0, horizon_decisions: 16, substeps: 4, velocity_lag_s: 0.45, yaw_rate_lag_s: 0.15, q_tolerance: 1.0 }
    }
}

/// What the guard did with the policy's choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GuardedChoice {
    /// The action to fly (Table 4 index).
    pub action: usize,
    /// The policy's own best action, before the guard.
    pub policy_action: usize,
    /// Whether some action keeps `margin_m` of clearance from the fence over the horizon.
    pub any_safe: bool,
}

impl GuardedChoice {
    /// Whether the guard replaced the policy's choice.
    pub fn overridden(&self) -> bool {
        self.action != self.policy_action
    }
}

impl GuardConfig {
    /// Checks the settings are usable (finite, positive, a horizon of 1..=100 decisions).
    pub fn validate(&self) -> Result<(), FenceError> {
        let bad = |field, value, why| Err(FenceError::BadSetting { field, value, why });
        if !(self.margin_m.is_finite() && self.margin_m >= 0.0) {
            return bad("margin_m", self.margin_m, "must be a finite number of metres >= 0");
        }
        if !(1..=100).contains(&self.horizon_decisions) {
            return bad("horizon_decisions", self.horizon_decisions as f32, "must be 1..=100");
        }
        if !(1..=32).contains(&self.substeps) {
            return bad("substeps", self.substeps as f32, "must be 1..=32");
        }
        if !(self.q_tolerance.is_finite() && self.q_tolerance >= 0.0) {
            return bad("q_tolerance", self.q_tolerance, "must be a finite number >= 0 in the policy's Q units");
        }
        for (field, v) in [("velocity_lag_s", self.velocity_lag_s), ("yaw_rate_lag_s", self.yaw_rate_lag_s)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "must be a finite number of seconds > 0");
            }
        }
        Ok(())
    }

    /// Flies `action` for `decisions` from `k`, lowering `clear_m` to the smallest distance
    /// inside `fence` the path reaches.
    fn fly(&self, fence: &Fence, k: &mut Kinematics, action: usize, decisions: u32, clear_m: &mut f32) {
        let act = AVOID_ACTIONS[action];
        let dt = DECISION_INTERVAL_S / self.substeps as f32;
        let kv = (dt / self.velocity_lag_s).min(1.0);
        let kr = (dt / self.yaw_rate_lag_s).min(1.0);
        for _ in 0..decisions * self.substeps {
            k.lag_step(act, dt, kv, kr);
            *clear_m = clear_m.min(fence.inside_distance_m(k.north_m, k.east_m));
        }
    }

    /// For each Table 4 action: the clearance it keeps from the fence, m: the vehicle flies the
    /// action for one decision and then holds the best single action for the rest of the
    /// horizon; the clearance is the smallest distance inside the fence along that path
    /// (negative: it leaves). An action is safe when this is at least `margin_m`.
    pub fn clearances_m(&self, fence: &Fence, k: &Kinematics) -> [f32; AVOID_ACTIONS_N] {
        let mut out = [f32::NEG_INFINITY; AVOID_ACTIONS_N];
        let rest = self.horizon_decisions.saturating_sub(1);
        for (a0, best) in out.iter_mut().enumerate() {
            let mut first = *k;
            let mut clear0 = fence.inside_distance_m(k.north_m, k.east_m);
            self.fly(fence, &mut first, a0, 1, &mut clear0);
            if rest == 0 {
                *best = clear0;
                continue;
            }
            for a1 in 0..AVOID_ACTIONS_N {
                let (mut p, mut clear) = (first, clear0);
                self.fly(fence, &mut p, a1, rest, &mut clear);
                *best = best.max(clear);
            }
        }
        out
    }

    /// The guarded choice. Candidates: the actions whose Q value is within `q_tolerance` of
    /// the policy's best. Among them the one with the most fence clearance, counted up to
    /// `margin_m` (so every safe candidate ties), then the best Q. So the policy's choice stands
    /// when it is safe, and the guard turns towards the interior only as far as the policy's
    /// own ratings allow. Non-finite Q values rank below every finite one and are never
    /// candidates beside a finite one, so a broken output cannot select an action.
    pub fn choose(&self, fence: &Fence, k: &Kinematics, q: &[f32; AVOID_ACTIONS_N]) -> GuardedChoice {
        let rank = |v: f32| if v.is_nan() { f32::NEG_INFINITY } else { v };
        let mut policy_action = 0;
        for i in 1..AVOID_ACTIONS_N {
            if rank(q[i]) > rank(q[policy_action]) {
                policy_action = i;
            }
        }
        let floor = rank(q[policy_action]) - self.q_tolerance;
        let clear = self.clearances_m(fence, k).map(|c| c.min(self.margin_m));
        let any_safe = clear.iter().any(|&c| c >= self.margin_m);
        let mut best = policy_action;
        for i in 0..AVOID_ACTIONS_N {
            if i == best || !(rank(q[i]) >= floor) {
                continue;
            }
            if clear[i] > clear[best] || (clear[i] == clear[best] && rank(q[i]) > rank(q[best])) {
                best = i;
            }
        }
        GuardedChoice { action: best, policy_action, any_safe }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn heading(north_m: f32, east_m: f32, yaw_rad: f32) -> Kinematics {
        let (sy, cy) = yaw_rad.sin_cos();
        Kinematics { north_m, east_m, velocity_north_mps: 2.0 * cy, velocity_east_mps: 2.0 * sy, yaw_rad, yaw_rate_rps: 0.0 }
    }

    #[test]
    fn far_from_the_fence_the_policy_choice_stands() {
        let g = GuardConfig::default();
        let f = Fence::square(40.0);
        for a in 0..AVOID_ACTIONS_N {
            let mut q = [0.0; AVOID_ACTIONS_N];
            q[a] = 1.0;
            let c = g.choose(&f, &heading(0.0, 0.0, 0.3), &q);
            assert_eq!((c.action, c.policy_action, c.any_safe), (a, a, true));
        }
    }

    #[test]
    fn heading_at_a_near_wall_the_guard_turns_away_and_straight_is_unsafe() {
        let g = GuardConfig { q_tolerance: 1e9, ..Default::default() };
        let f = Fence::square(40.0);
        // 7.5 m from the eastern edge, flying east, a little north of due east (yaw 80 deg):
        // the margin leaves 4.5 m, and a hard turn needs its 4 m radius plus the lag, so one
        // more decision straight on (0.8 m) is too late.
        let k = heading(0.0, 32.5, 1.4);
        let clear = g.clearances_m(&f, &k);
        assert!(clear[0] < g.margin_m, "straight on should come within the margin: {clear:?}");
        // The policy wants straight; the guard must pick a safe turn instead.
        let c = g.choose(&f, &k, &[1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(c.overridden() && c.any_safe, "{c:?}");
        assert!(clear[c.action] >= g.margin_m);
        // Turning left (negative yaw rate, towards north, the shorter way round) is safe;
        // turning right (towards south, the long way round) is not.
        assert!(clear[2] >= g.margin_m && clear[4] >= g.margin_m, "{clear:?}");
        assert!(clear[1] < g.margin_m && clear[3] < g.margin_m, "{clear:?}");
    }

    #[test]
    fn with_no_safe_action_the_guard_flies_the_one_with_the_most_clearance() {
        let g = GuardConfig { q_tolerance: 1e9, ..Default::default() };
        let f = Fence::square(40.0);
        let k = heading(0.0, 36.0, std::f32::consts::FRAC_PI_2);
        let clear = g.clearances_m(&f, &k);
        assert!(clear.iter().all(|&c| c < g.margin_m), "{clear:?}");
        let c = g.choose(&f, &k, &[1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(!c.any_safe);
        assert_eq!(clear[c.action], clear.iter().cloned().fold(f32::NEG_INFINITY, f32::max));
        // Straight at the wall: a hard turn (either way) keeps the most.
        assert!(c.action == 3 || c.action == 4, "{clear:?}");
    }

    #[test]
    fn the_guard_chooses_only_among_actions_within_the_q_tolerance() {
        let f = Fence::square(40.0);
        let k = heading(0.0, 32.5, 1.4);
        // Straight (0) is unsafe here, left turns (2, 4) are safe, right turns (1, 3) are not.
        let q = [1.0, 0.9, 0.7, 0.8, 0.2];
        // Tolerance 0.35: candidates 0, 1, 3 (unsafe) and 2 (safe, 0.3 below): the safe one.
        let c = GuardConfig { q_tolerance: 0.35, ..Default::default() }.choose(&f, &k, &q);
        assert_eq!((c.action, c.policy_action), (2, 0));
        // Tolerance 0.25: no safe candidate; the one with the most clearance of 0, 1, 3.
        let g = GuardConfig { q_tolerance: 0.25, ..Default::default() };
        let clear = g.clearances_m(&f, &k);
        let c = g.choose(&f, &k, &q);
        assert!([0, 1, 3].iter().all(|&i| clear[c.action] >= clear[i]), "{clear:?}");
        assert!(c.action != 2 && c.action != 4);
        // Tolerance 0: the policy's choice stands.
        let c = GuardConfig { q_tolerance: 0.0, ..Default::default() }.choose(&f, &k, &q);
        assert!(!c.overridden());
    }

    #[test]
    fn a_nan_q_value_cannot_select_an_action_over_a_finite_one() {
        let g = GuardConfig::default();
        let f = Fence::square(40.0);
        let c = g.choose(&f, &heading(0.0, 0.0, 0.0), &[f32::NAN, 0.5, f32::NAN, 0.1, 0.2]);
        assert_eq!((c.policy_action, c.action), (1, 1));
        // Even a hard guard heading at the wall never picks a NaN action.
        let hard = GuardConfig { q_tolerance: 1e9, ..Default::default() };
        let c = hard.choose(&f, &heading(0.0, 32.5, 1.4), &[0.1, 0.5, f32::NAN, 0.3, f32::NAN]);
        assert!(c.action != 2 && c.action != 4, "{c:?}");
    }

    #[test]
    fn the_guard_is_symmetric_under_a_mirror_of_the_fence() {
        // Mirroring east <-> west and the yaw swaps the left and right turns.
        let g = GuardConfig::default();
        let f = Fence::square(40.0);
        let a = g.clearances_m(&f, &heading(5.0, 30.0, 1.2));
        let b = g.clearances_m(&f, &heading(5.0, -30.0, -1.2));
        assert_eq!([a[0], a[1], a[2], a[3], a[4]], [b[0], b[2], b[1], b[4], b[3]]);
    }

    #[test]
    fn bad_fences_and_settings_are_refused_with_the_field_named() {
        let empty = Fence { north_min_m: 5.0, north_max_m: 5.0, east_min_m: -1.0, east_max_m: 1.0 };
        assert!(empty.validate().unwrap_err().to_string().contains("enclose nothing"));
        let nan = Fence { north_min_m: f32::NAN, ..Fence::square(10.0) };
        assert!(nan.validate().unwrap_err().to_string().contains("not all finite"));
        assert!(Fence::square(10.0).validate().is_ok());
        let e = GuardConfig { margin_m: -1.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("margin_m"), "{e}");
        let e = GuardConfig { horizon_decisions: 0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("horizon_decisions"), "{e}");
        assert!(GuardConfig::default().validate().is_ok());
    }
}
