//! A privileged avoidance expert for `QuadAvoid-v0`: it scores each Table 4 action by looking
//! ahead over the scenario's true obstacles (which the camera policy never sees), so a camera
//! policy can be trained by imitation (DAgger) instead of by eq. 9 alone, a stated deviation
//! from Algorithm 2 made because this project trains on a 2-core CPU.
//!
//! Lookahead: a point-mass model of the flown vehicle (velocity tracks the commanded body-frame
//! velocity with a first-order lag, yaw turns at the commanded rate) flies motion primitives of
//! three segments: the first action for one decision, a second one for `middle_decisions` (or,
//! with `shift_closed`, for each length 1..=`middle_decisions`), a third to the end of the horizon. A primitive's score is the time it stays clear of every
//! obstacle by `margin_m` (collision sphere included), then its mean clearance (capped), so the
//! expert prefers surviving first and open space second. An action's value is the best score
//! over the primitives that start with it.

use crate::sim::{nearest_obstacle_distance, VehicleState};
use crate::world::Scenario;
use nav_core::avoid::{AVOID_ACTIONS, AVOID_ACTIONS_N};
use nav_core::fence::Kinematics;

/// Lookahead settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Decision interval, s (the env's; Table 8: 0.4).
    pub decision_interval_s: f32,
    /// Lookahead, decisions (12 x 0.4 s = 4.8 s, 9.6 m at 2 m/s: more than a 90 deg turn at
    /// 0.5 rad/s). Flying the expert on seeds 500,000..500,099 of each family: horizon 10 with a
    /// 0.6 m margin succeeded on 30/30, 29/30, 28/30 of the first 30; horizon 12 with 0.5 m on
    /// 100/100 forest, 99/100 dense, 99/100 urban.
    pub horizon_decisions: u32,
    /// Decisions the second segment of a primitive lasts.
    pub middle_decisions: u32,
    /// Model integration steps per decision.
    pub substeps: u32,
    /// Velocity lag time constant of the flown vehicle, s (fitted to the simulator's controller:
    /// mean one-decision position error 0.09 m over 60 random actions).
    pub velocity_lag_s: f32,
    /// Yaw-rate lag time constant, s (fitted likewise).
    pub yaw_rate_lag_s: f32,
    /// Clearance from the vehicle's centre to an obstacle surface counted as a hit, m
    /// (collision sphere 0.25 m plus a safety margin for the model's error).
    pub margin_m: f32,
    /// Clearance above which open space scores no better, m.
    pub clearance_cap_m: f32,
    /// Share (0..1) of the sub-step bonus given to openness instead of clearance: the fraction
    /// of an action's 25 continuations that survive the whole horizon. Why: an action that keeps
    /// more escapes open should be less likely to lead into a dead end. A diagnostic: on 600
    /// validation flights 0.5 flew level with 0 and 1.0 worse (session 26). 0 (default):
    /// clearance alone, the labels every shipped model was trained on.
    pub openness_weight: f32,
    /// Second-stage lookahead (0: off, the default every shipped label used; at most
    /// [`MAX_SECOND_STAGE`]): for each action, the `second_stage` best primitives that survive
    /// the whole horizon are followed by a second search from their end states, and the action
    /// is valued by the best stage-one score plus the steps the second stage survives (up to
    /// twice the horizon). Why: the expert's failures begin about one horizon before the
    /// crash, when no escape is left; a second horizon sees a dead end a horizon earlier without
    /// the cost of a deeper primitive tree. A diagnostic: on 600 validation flights 1 and 2 flew
    /// level with 0 (session 26), so the failures are not only dead ends beyond the horizon.
    pub second_stage: u32,
    /// Try every second-segment length from 1 to `middle_decisions` (the third segment filling
    /// the rest), not `middle_decisions` alone (false, the default every shipped label used).
    /// Why: with one length the primitives are not closed under a shift by one decision: the tail
    /// of the best primitive is not a primitive one decision later, so a way out found now can be
    /// missing from the next search (session 35: the teacher's values fall from the full horizon
    /// to 10 decisions in one step beside the boundary wall). With every length, each primitive's
    /// tail, extended by its last action, is again a primitive. Costs ~`middle_decisions` x.
    pub shift_closed: bool,
}

/// Most primitives per action that the second stage follows.
pub const MAX_SECOND_STAGE: usize = 4;

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig { decision_interval_s: 0.4, horizon_decisions: 12, middle_decisions: 3, substeps: 4, velocity_lag_s: 0.45, yaw_rate_lag_s: 0.15, margin_m: 0.5, clearance_cap_m: 3.0, openness_weight: 0.0, second_stage: 0, shift_closed: false }
    }
}

/// Point-mass state of the lookahead: the shared lag model's state (local NED, m, m/s, rad,
/// rad/s) and the altitude, m (held: the env flies level; clearance is measured at that height).
#[derive(Debug, Clone, Copy)]
struct Point {
    k: Kinematics,
    alt: f32,
}

/// Running score of a primitive: decisions-worth of time survived, sum of capped clearances.
#[derive(Debug, Clone, Copy)]
struct Score {
    alive: bool,
    survived: u32,
    clearance_sum: f32,
}

impl ExpertConfig {
    /// Flies `action` for `decisions` from `p`, updating `s`; stops accumulating once hit.
    fn fly(&self, scenario: &Scenario, mut p: Point, action: usize, decisions: u32, s: &mut Score) -> Point {
        let act = AVOID_ACTIONS[action];
        let dt = self.decision_interval_s / self.substeps as f32;
        let k = (dt / self.velocity_lag_s.max(1e-3)).min(1.0);
        let kr = (dt / self.yaw_rate_lag_s.max(1e-3)).min(1.0);
        for _ in 0..decisions {
            for _ in 0..self.substeps {
                p.k.lag_step(act, dt, k, kr);
                if s.alive {
                    let d = nearest_obstacle_distance(scenario, p.k.north_m, p.k.east_m, p.alt);
                    if d < self.margin_m {
                        s.alive = false;
                    } else {
                        s.survived += 1;
                        s.clearance_sum += d.min(self.clearance_cap_m);
                    }
                }
            }
            if !s.alive {
                break;
            }
        }
        p
    }

    fn point(state: &VehicleState) -> Point {
        let k = Kinematics {
            north_m: state.position_ned_m[0],
            east_m: state.position_ned_m[1],
            velocity_north_mps: state.velocity_ned_mps[0],
            velocity_east_mps: state.velocity_ned_mps[1],
            yaw_rad: state.euler_rad[2],
            yaw_rate_rps: state.body_rates_rps[2],
        };
        Point { k, alt: -state.position_ned_m[2] }
    }

    /// Model steps a primitive survives when it clears every obstacle for the whole horizon.
    pub fn full_horizon_steps(&self) -> u32 {
        self.horizon_decisions * self.substeps
    }

    /// The best action value from hovering (at rest) at `north_m`, `east_m` (local NED, m),
    /// `altitude_m` (up, m), heading `yaw_rad`: whether, and for how long, some primitive
    /// escapes from a standing start. The scenario generator asks this of its spawn.
    pub fn best_value_from_hover(&self, scenario: &Scenario, north_m: f32, east_m: f32, altitude_m: f32, yaw_rad: f32) -> f32 {
        let state = VehicleState {
            position_ned_m: [north_m, east_m, -altitude_m],
            velocity_ned_mps: [0.0; 3],
            attitude_wxyz: [(0.5 * yaw_rad).cos(), 0.0, 0.0, (0.5 * yaw_rad).sin()],
            euler_rad: [0.0, 0.0, yaw_rad],
            body_rates_rps: [0.0; 3],
            landed: false,
        };
        self.action_values(scenario, &state).into_iter().fold(f32::NEG_INFINITY, f32::max)
    }

    /// Where the lookahead model puts the vehicle after holding `action` for `decisions` from
    /// `state`: (north m, east m, yaw rad). Public so tests can hold it against the simulator.
    pub fn predict(&self, state: &VehicleState, action: usize, decisions: u32) -> (f32, f32, f32) {
        let empty = Scenario { family: None, seed: None, half_extent_m: 1e6, spawn: crate::world::Spawn { north_m: 0.0, east_m: 0.0, yaw_rad: 0.0 }, goal_ned_m: None, obstacles: Vec::new() };
        let mut s = Score { alive: false, survived: 0, clearance_sum: 0.0 };
        let p = self.fly(&empty, Self::point(state), action, decisions, &mut s);
        (p.k.north_m, p.k.east_m, p.k.yaw_rad)
    }

    /// Value of each Table 4 action from `state` in `scenario`: the best primitive's score,
    /// survived model steps plus a bonus below 1 (so survival dominates): (1 - w) x mean capped
    /// clearance / (cap + 1) + w x cap / (cap + 1) x the share of the action's continuations
    /// that survive the whole horizon, w = `openness_weight`. With `second_stage` k > 0, an
    /// action whose primitives survive the horizon is valued instead by the best of its k best
    /// such primitives' score plus the steps a second search from that primitive's end state
    /// survives (at most one more horizon).
    pub fn action_values(&self, scenario: &Scenario, state: &VehicleState) -> [f32; AVOID_ACTIONS_N] {
        let start = Self::point(state);
        let keep = (self.second_stage as usize).min(MAX_SECOND_STAGE);
        let full = self.full_horizon_steps();
        // Stage-one candidates per action: (score, end state), best first, no heap.
        let mut tops = [[(f32::NEG_INFINITY, start); MAX_SECOND_STAGE]; AVOID_ACTIONS_N];
        let mut values = self.stage_one(scenario, start, |a0, score, end| {
            if keep > 0 {
                let top = &mut tops[a0][..keep];
                if let Some(i) = top.iter().position(|(s, _)| score > *s) {
                    top.copy_within(i..keep - 1, i + 1);
                    top[i] = (score, end);
                }
            }
        });
        if keep > 0 {
            for (v, top) in values.iter_mut().zip(&tops) {
                for &(score, end) in top[..keep].iter().filter(|(s, _)| s.is_finite()) {
                    *v = v.max(score + self.survival_from(scenario, end, full) as f32);
                }
            }
        }
        values
    }

    /// Most model steps any primitive from `start` survives, stopping at `full`.
    fn survival_from(&self, scenario: &Scenario, start: Point, full: u32) -> u32 {
        let mut best = 0;
        self.stage_one_until(scenario, start, &mut |_, _, _| {}, &mut best, full);
        best
    }

    /// The primitive search from `start`: each action's value as documented on
    /// [`Self::action_values`] (without the second stage); `on_full(a0, score, end)` sees every
    /// primitive that survives the whole horizon.
    fn stage_one(&self, scenario: &Scenario, start: Point, mut on_full: impl FnMut(usize, f32, Point)) -> [f32; AVOID_ACTIONS_N] {
        let mut best = 0;
        self.stage_one_until(scenario, start, &mut on_full, &mut best, u32::MAX)
    }

    /// [`Self::stage_one`], tracking the most steps survived in `best` and returning as soon as
    /// it reaches `stop` (the returned values are then incomplete; callers that stop early use
    /// only `best`).
    fn stage_one_until(&self, scenario: &Scenario, start: Point, on_full: &mut impl FnMut(usize, f32, Point), best: &mut u32, stop: u32) -> [f32; AVOID_ACTIONS_N] {
        let mid = self.middle_decisions.min(self.horizon_decisions.saturating_sub(1));
        let last = self.horizon_decisions.saturating_sub(1 + mid);
        let mut values = [f32::NEG_INFINITY; AVOID_ACTIONS_N];
        let w = self.openness_weight.clamp(0.0, 1.0);
        let full = self.full_horizon_steps();
        let open_scale = w * self.clearance_cap_m / (self.clearance_cap_m + 1.0) / (AVOID_ACTIONS_N * AVOID_ACTIONS_N) as f32;
        for (a0, v) in values.iter_mut().enumerate() {
            let mut open = 0u32;
            let mut s0 = Score { alive: true, survived: 0, clearance_sum: 0.0 };
            let p0 = self.fly(scenario, start, a0, 1, &mut s0);
            for a1 in 0..AVOID_ACTIONS_N {
                // The second segment's lengths: `mid` alone, or 1..=mid when shift-closed (flown
                // one decision at a time, branching into the third segment after each length).
                let first_len = if self.shift_closed { 1.min(mid) } else { mid };
                let mut s1 = s0;
                let mut p1 = if s1.alive && first_len > 0 { self.fly(scenario, p0, a1, first_len, &mut s1) } else { p0 };
                for len in first_len..=mid {
                    if len > first_len && s1.alive {
                        p1 = self.fly(scenario, p1, a1, 1, &mut s1);
                    }
                    let rest = last + (mid - len);
                    for a2 in 0..AVOID_ACTIONS_N {
                        let mut s2 = s1;
                        let p2 = if s2.alive { self.fly(scenario, p1, a2, rest, &mut s2) } else { p1 };
                        let mean = if s2.survived > 0 { s2.clearance_sum / s2.survived as f32 } else { 0.0 };
                        let score = s2.survived as f32 + (1.0 - w) * mean / (self.clearance_cap_m + 1.0);
                        *v = v.max(score);
                        *best = (*best).max(s2.survived);
                        if *best >= stop {
                            return values;
                        }
                        let survives = s2.alive && s2.survived >= full;
                        open += u32::from(survives && len == mid);
                        if survives {
                            on_full(a0, score, p2);
                        }
                        if !s1.alive {
                            break;
                        }
                    }
                    if !s1.alive {
                        break;
                    }
                }
                if !s0.alive {
                    break;
                }
            }
            *v += open as f32 * open_scale;
        }
        values
    }
}

/// The expert's choice: the highest value (ties: the lowest index, i.e. straight first).
pub fn best_action(values: &[f32; AVOID_ACTIONS_N]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Obstacle, ObstacleKind, Spawn, Texture};
    use nav_core::geometry::Footprint;

    fn hover_at_origin_facing_north() -> VehicleState {
        VehicleState { position_ned_m: [0.0, 0.0, -1.5], velocity_ned_mps: [2.0, 0.0, 0.0], attitude_wxyz: [1.0, 0.0, 0.0, 0.0], euler_rad: [0.0; 3], body_rates_rps: [0.0; 3], landed: false }
    }

    fn one_pole(north_m: f32, east_m: f32) -> Scenario {
        Scenario {
            family: None,
            seed: None,
            half_extent_m: 40.0,
            spawn: Spawn { north_m: 0.0, east_m: 0.0, yaw_rad: 0.0 },
            goal_ned_m: None,
            obstacles: vec![Obstacle { kind: ObstacleKind::Pole, known: false, footprint: Footprint::Circle { x: north_m, y: east_m, r: 0.5 }, bottom_m: 0.0, top_m: 5.0, colour: [0, 0, 0], texture: Texture::Plain }],
        }
    }

    #[test]
    fn open_space_prefers_straight_and_every_action_survives() {
        let v = ExpertConfig::default().action_values(&one_pole(100.0, 100.0), &hover_at_origin_facing_north());
        assert_eq!(best_action(&v), 0, "{v:?}");
        assert!(v.iter().all(|x| *x >= 48.0), "all 48 model steps survived: {v:?}");
    }

    /// The scenario reflected in the north axis (east -> -east, rectangle yaw -> -yaw).
    fn mirrored(s: &Scenario) -> Scenario {
        let mut m = s.clone();
        for o in &mut m.obstacles {
            o.footprint = match o.footprint {
                Footprint::Circle { x, y, r } => Footprint::Circle { x, y: -y, r },
                Footprint::Rect { x, y, hx, hy, yaw } => Footprint::Rect { x, y: -y, hx, hy, yaw: -yaw },
            };
        }
        m
    }

    #[test]
    fn mirroring_the_world_left_right_swaps_the_values_of_opposite_yaw_rates() {
        // What `avoid-imitate --mirror` relies on: the expert's labels of a mirrored flight are
        // its labels with +r and -r exchanged. Checked on generated scenarios of every family
        // at states near their obstacles, heading and turning either way.
        let cfg = ExpertConfig::default();
        let swap = [0usize, 2, 1, 4, 3];
        for (i, a) in AVOID_ACTIONS.iter().enumerate() {
            assert_eq!(AVOID_ACTIONS[swap[i]].yaw_rate_rps, -a.yaw_rate_rps);
        }
        let mut checked = 0;
        for family in [crate::world::Family::Forest, crate::world::Family::Dense, crate::world::Family::Urban] {
            for seed in 0..4u64 {
                let s = Scenario::generate(family, seed);
                let m = mirrored(&s);
                for k in 0..6 {
                    let (n, e) = (-12.0 + 4.0 * k as f32, 1.5 * (k as f32 - 2.5));
                    let (yaw, r) = (0.3 * (k as f32 - 2.0), 0.25 * ((k % 3) as f32 - 1.0));
                    let state = |e: f32, yaw: f32, r: f32| VehicleState {
                        position_ned_m: [n, e, -1.5],
                        velocity_ned_mps: [2.0 * yaw.cos(), 2.0 * yaw.sin(), 0.0],
                        attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
                        euler_rad: [0.0, 0.0, yaw],
                        body_rates_rps: [0.0, 0.0, r],
                        landed: false,
                    };
                    let v = cfg.action_values(&s, &state(e, yaw, r));
                    let vm = cfg.action_values(&m, &state(-e, -yaw, -r));
                    for a in 0..AVOID_ACTIONS_N {
                        assert!((vm[swap[a]] - v[a]).abs() < 0.02, "{family:?} seed {seed} state {k}: {v:?} mirrored gives {vm:?}");
                    }
                    checked += usize::from(v.iter().any(|x| *x < v[best_action(&v)] - 0.02));
                }
            }
        }
        assert!(checked >= 5, "only {checked} states where some action is worse: the check saw no obstacles");
    }

    #[test]
    fn a_pole_dead_ahead_and_slightly_right_makes_the_expert_turn_left() {
        // Pole 5 m north, 0.3 m east: straight on hits it; turning left (negative FRD yaw rate) is clear.
        let v = ExpertConfig::default().action_values(&one_pole(5.0, 0.3), &hover_at_origin_facing_north());
        let a = best_action(&v);
        assert!(AVOID_ACTIONS[a].yaw_rate_rps < 0.0, "chose {a} ({:?}) from {v:?}", AVOID_ACTIONS[a]);
        assert!(v[a] > v[0], "straight must score lower: {v:?}");
    }

    /// `n` states a row in each of the first three worlds of each family, flying level at 2 m/s:
    /// state k at north `n0 + 4k` m, east `1.5 (k - e0)` m, heading `y (k - y0)` rad, from
    /// `[n0, e0, y, y0]`. Returns (label, world, state).
    fn flying_states(n: usize, [n0, e0, y, y0]: [f32; 4]) -> Vec<(String, Scenario, VehicleState)> {
        let mut out = Vec::new();
        for family in [crate::world::Family::Forest, crate::world::Family::Dense, crate::world::Family::Urban] {
            for seed in 0..3u64 {
                for k in 0..n {
                    let (north, east, yaw) = (n0 + 4.0 * k as f32, 1.5 * (k as f32 - e0), y * (k as f32 - y0));
                    let state = VehicleState {
                        position_ned_m: [north, east, -1.5],
                        velocity_ned_mps: [2.0 * yaw.cos(), 2.0 * yaw.sin(), 0.0],
                        attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
                        euler_rad: [0.0, 0.0, yaw],
                        body_rates_rps: [0.0; 3],
                        landed: false,
                    };
                    out.push((format!("{family:?} seed {seed} state {k}"), Scenario::generate(family, seed), state));
                }
            }
        }
        out
    }

    #[test]
    fn the_openness_bonus_keeps_every_survival_tier_and_stays_below_one_step() {
        // `openness_weight` only re-weights the sub-step bonus, so floor(value), the steps
        // survived that labels and the survival loss read, must not move; and with weight 0 the
        // values are exactly the defaults the shipped models were trained on.
        let base = ExpertConfig::default();
        assert_eq!(base.openness_weight, 0.0);
        let open = ExpertConfig { openness_weight: 0.5, ..base };
        let mut differ = 0;
        for (what, s, state) in flying_states(6, [-12.0, 2.5, 0.3, 2.0]) {
            let (v0, v1) = (base.action_values(&s, &state), open.action_values(&s, &state));
            for a in 0..AVOID_ACTIONS_N {
                assert_eq!(v0[a].floor(), v1[a].floor(), "{what} action {a}: {v0:?} vs {v1:?}");
                assert!(v1[a] - v1[a].floor() < 1.0);
            }
            differ += usize::from(v0 != v1);
        }
        assert!(differ > 0, "the openness bonus changed no value: it is not wired in");
    }

    #[test]
    fn the_shift_closed_search_contains_the_default_one_and_is_off_by_default() {
        // Every default primitive is among the shift-closed ones, so no action can score lower;
        // in generated worlds some action must score higher, or the extra lengths are not flown.
        let base = ExpertConfig::default();
        assert!(!base.shift_closed);
        let closed = ExpertConfig { shift_closed: true, ..base };
        let mut higher = 0;
        for (what, s, state) in flying_states(8, [-14.0, 3.5, 0.4, 3.0]) {
            let (v0, v1) = (base.action_values(&s, &state), closed.action_values(&s, &state));
            for a in 0..AVOID_ACTIONS_N {
                assert!(v1[a] >= v0[a], "{what} action {a}: {v0:?} vs {v1:?}");
            }
            higher += usize::from(v0 != v1);
        }
        assert!(higher > 0, "shift_closed changed no value: the extra segment lengths are not flown");
    }

    #[test]
    fn the_second_stage_sees_a_dead_end_that_one_horizon_misses() {
        // A corridor 6 m wide (wall faces at east +-3 m) ending in a wall 11 m ahead. Flying
        // straight on stays clear for the first horizon (9.6 m at 2 m/s), so stage one values
        // it as surviving; but at 2 m/s and at most 0.5 rad/s (radius 4 m) the vehicle cannot
        // turn round in 6 m, so no second horizon survives. The second stage must see that;
        // in open space it must find both horizons clear.
        let wall = |x: f32, y: f32, hx: f32, hy: f32| Obstacle {
            kind: ObstacleKind::Wall,
            known: false,
            footprint: Footprint::Rect { x, y, hx, hy, yaw: 0.0 },
            bottom_m: 0.0,
            top_m: 5.0,
            colour: [0, 0, 0],
            texture: Texture::Plain,
        };
        let mut dead_end = one_pole(100.0, 100.0);
        dead_end.obstacles = vec![wall(0.0, 3.2, 12.0, 0.2), wall(0.0, -3.2, 12.0, 0.2), wall(11.2, 0.0, 0.2, 3.4)];
        let state = hover_at_origin_facing_north();
        let one = ExpertConfig::default();
        let two = ExpertConfig { second_stage: 2, ..one };
        let (v1, v2) = (one.action_values(&dead_end, &state), two.action_values(&dead_end, &state));
        assert!(v1[0] >= 48.0, "stage one sees straight on survive its horizon: {v1:?}");
        assert!(v2.iter().all(|v| *v < 96.0), "no action survives two horizons in the dead end: {v2:?}");
        for k in 0..AVOID_ACTIONS_N {
            assert!(v2[k] >= v1[k], "the second stage only adds steps: {v1:?} -> {v2:?}");
        }
        let open = two.action_values(&one_pole(100.0, 100.0), &state);
        assert!(open.iter().all(|v| *v >= 96.0), "open space survives both horizons: {open:?}");
    }
}
