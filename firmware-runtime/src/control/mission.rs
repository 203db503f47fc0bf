//! The mission part of the avoid phase (`flightd fly --mission FILE`): where the vehicle is on
//! the map, the [`nav_core::mission::Navigator`] that arbitrates between the global path and the
//! avoidance policy's Q-values, and what the flight did. Pure and allocation-free: the
//! re-plan itself (the planner network) runs in the shell ([`crate::mission`]), which takes
//! [`MissionFlight::take_replan`] and answers with [`MissionFlight::set_path`].
//!
//! # The frame rule
//! The mission's positions are in the map's frame (local NED north, east, m, of the scenario or
//! picture). LOCAL_POSITION_NED is relative to the autopilot's local origin: on PX4 where its
//! EKF started, in the SITL the world origin. Neither is assumed: the vehicle's map position is
//! `start_ned_m + (local (x, y) now - local (x, y) when the take-off began)`, so the mission's
//! `start_ned_m` must be where the vehicle stands when `flightd` arms it. For the SITL (origin =
//! world origin, spawn = `start_ned_m`) both readings agree.

use nav_core::avoid::AVOID_ACTIONS_N;
use nav_core::mission::{Decision, NavConfig, NavEvent, Navigator, PathError};

/// What the flight did in its mission phase (the summary's `mission` object, with the planned
/// paths the shell adds).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct MissionStats {
    /// The navigator reported the goal reached (the vehicle then lands).
    pub goal_reached: bool,
    /// The mission phase ran out of `max_duration_s` (the vehicle then lands).
    pub timed_out: bool,
    /// Paths set after the initial one.
    pub replans: u32,
    /// Re-plans asked for but refused (the planner's start was off the map or inside an
    /// inflated known obstacle, or no path was found): the old path was kept.
    pub replans_refused: u32,
    /// Plans where the learned planner did not reach the goal and the A* path was flown instead
    /// (the initial plan included).
    pub planner_fallbacks: u32,
    /// Avoidance take-overs.
    pub takeovers: u32,
    /// Navigator decisions (one per policy decision).
    pub decisions: u64,
    /// Horizontal distance flown in the mission phase, m (summed over LOCAL_POSITION_NED updates).
    pub flown_path_m: f32,
    /// Distance to the goal at the last decision, m.
    pub final_goal_distance_m: f32,
}

/// A ground-station event of the mission (sent as STATUSTEXT; a waypoint also as MISSION_CURRENT).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum MissionNotice {
    /// The avoidance policy took over from the path.
    Takeover,
    /// The take-over ended; re-planning from here.
    Clear,
    /// Following, the vehicle was too far off its path; re-planning from here.
    OffPath,
    /// A new path of this many waypoints is flown.
    Replanned(u16),
    /// The re-plan was refused; the old path is kept.
    PathKept,
    /// Waypoint `index` of a path of `total` waypoints was passed.
    Waypoint {
        /// Index in the current path (0 = its start).
        index: u16,
        /// Waypoints in the current path.
        total: u16,
    },
    /// Within the goal radius: landing.
    GoalReached,
    /// `max_duration_s` is over: landing.
    Timeout,
}

/// The mission state the controller carries through the avoid phase.
#[derive(Debug, Clone)]
pub struct MissionFlight {
    nav: Navigator,
    start_ned_m: (f32, f32),
    max_duration_s: f64,
    local_now: Option<(f32, f32)>,
    local_origin: Option<(f32, f32)>,
    last_map: Option<(f32, f32)>,
    replan: Option<(f32, f32)>,
    stats: MissionStats,
}

impl MissionFlight {
    /// A mission from `start_ned_m` to `goal_ned_m` (map frame, m) along `path` (its first
    /// waypoint the start), ending after `max_duration_s` of the mission phase; the navigator
    /// runs `cfg`. `planner_fallbacks` counts the initial plan's fallback to A*.
    pub fn new(cfg: NavConfig, start_ned_m: (f32, f32), goal_ned_m: (f32, f32), path: &[(f32, f32)], max_duration_s: f64, planner_fallbacks: u32) -> Result<Self, PathError> {
        let nav = Navigator::new(cfg, goal_ned_m, path)?;
        let dx = (goal_ned_m.0 - start_ned_m.0, goal_ned_m.1 - start_ned_m.1);
        Ok(MissionFlight {
            nav,
            start_ned_m,
            max_duration_s,
            local_now: None,
            local_origin: None,
            last_map: None,
            replan: None,
            stats: MissionStats { planner_fallbacks, final_goal_distance_m: (dx.0 * dx.0 + dx.1 * dx.1).sqrt(), ..MissionStats::default() },
        })
    }

    /// LOCAL_POSITION_NED's (x, y) arrived, m; `flying` adds the step to the flown distance.
    pub fn on_local_position(&mut self, north_m: f32, east_m: f32, flying: bool) {
        if !(north_m.is_finite() && east_m.is_finite()) {
            return;
        }
        self.local_now = Some((north_m, east_m));
        if let Some(now) = self.map_position() {
            if let (true, Some(last)) = (flying, self.last_map) {
                self.stats.flown_path_m += ((now.0 - last.0).powi(2) + (now.1 - last.1).powi(2)).sqrt();
            }
            self.last_map = Some(now);
        }
    }

    /// The take-off begins here: this local position is the mission's start.
    pub fn begin_takeoff(&mut self) {
        self.local_origin = self.local_now;
        self.last_map = self.map_position();
    }

    /// The vehicle's map position (north, east), m, once the take-off point and a local
    /// position are known (the frame rule, module docs).
    pub fn map_position(&self) -> Option<(f32, f32)> {
        let (now, origin) = (self.local_now?, self.local_origin?);
        Some((self.start_ned_m.0 + now.0 - origin.0, self.start_ned_m.1 + now.1 - origin.1))
    }

    /// Length of the mission phase before it lands anyway, s.
    pub fn max_duration_s(&self) -> f64 {
        self.max_duration_s
    }

    /// One navigator decision at heading `yaw_rad` with the policy's `q` (finite, checked by the
    /// caller). `None` while the map position is unknown.
    pub fn decide(&mut self, yaw_rad: f32, q: &[f32; AVOID_ACTIONS_N]) -> Option<Decision> {
        let pos = self.map_position()?;
        let d = self.nav.decide(pos, yaw_rad, Some(q));
        self.stats.decisions += 1;
        self.stats.final_goal_distance_m = d.goal_distance_m;
        if d.event == Some(NavEvent::AvoidTakeover) {
            self.stats.takeovers += 1;
        }
        if d.event == Some(NavEvent::GoalReached) {
            self.stats.goal_reached = true;
        }
        if d.replan {
            self.replan = Some(pos);
        }
        Some(d)
    }

    /// The ground-station notice of a navigator event.
    pub fn notice_of(&self, event: NavEvent) -> MissionNotice {
        match event {
            NavEvent::WaypointReached(i) => MissionNotice::Waypoint { index: i, total: self.nav.path().len() as u16 },
            NavEvent::AvoidTakeover => MissionNotice::Takeover,
            NavEvent::Clear => MissionNotice::Clear,
            NavEvent::OffPath => MissionNotice::OffPath,
            NavEvent::GoalReached => MissionNotice::GoalReached,
        }
    }

    /// The position a re-plan was asked from (the decision that asked), once.
    pub fn take_replan(&mut self) -> Option<(f32, f32)> {
        self.replan.take()
    }

    /// A re-planned path (its first waypoint where the vehicle was); `fallback`: the A* path
    /// because the learned planner did not reach the goal.
    pub fn set_path(&mut self, path: &[(f32, f32)], fallback: bool) -> Result<(), PathError> {
        self.nav.set_path(path)?;
        self.stats.replans += 1;
        self.stats.planner_fallbacks += u32::from(fallback);
        Ok(())
    }

    /// A re-plan was refused: the old path is kept.
    pub fn note_replan_refused(&mut self) {
        self.stats.replans_refused += 1;
    }

    /// The mission phase ran out of time.
    pub fn note_timeout(&mut self) {
        self.stats.timed_out = true;
    }

    /// The current path's waypoints, map frame, m.
    pub fn path(&self) -> &[(f32, f32)] {
        self.nav.path()
    }

    /// The goal (north, east), m.
    pub fn goal(&self) -> (f32, f32) {
        self.nav.goal()
    }

    /// What the flight did so far.
    pub fn stats(&self) -> MissionStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_position_is_start_plus_local_displacement_since_takeoff() {
        let mut m = MissionFlight::new(NavConfig::default(), (-10.0, 5.0), (20.0, 5.0), &[(-10.0, 5.0), (20.0, 5.0)], 60.0, 0).unwrap();
        assert_eq!(m.map_position(), None);
        // PX4: the EKF origin is somewhere else entirely.
        m.on_local_position(100.0, -40.0, false);
        m.begin_takeoff();
        assert_eq!(m.map_position(), Some((-10.0, 5.0)));
        m.on_local_position(103.0, -36.0, true);
        assert_eq!(m.map_position(), Some((-7.0, 9.0)));
        assert!((m.stats().flown_path_m - 5.0).abs() < 1e-5);
    }

    #[test]
    fn replan_is_asked_once_from_the_deciding_position() {
        let mut m = MissionFlight::new(NavConfig::default(), (0.0, 0.0), (0.0, 40.0), &[(0.0, 0.0), (0.0, 40.0)], 60.0, 1).unwrap();
        m.on_local_position(0.0, 0.0, false);
        m.begin_takeoff();
        // Far off the path, following: the navigator asks for a re-plan.
        m.on_local_position(10.0, 5.0, true);
        let d = m.decide(std::f32::consts::FRAC_PI_2, &[1.0; 5]).unwrap();
        assert!(d.replan);
        assert_eq!(m.take_replan(), Some((10.0, 5.0)));
        assert_eq!(m.take_replan(), None);
        m.set_path(&[(10.0, 5.0), (0.0, 40.0)], true).unwrap();
        let s = m.stats();
        assert_eq!((s.replans, s.planner_fallbacks, s.decisions), (1, 2, 1));
    }
}
