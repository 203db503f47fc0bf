//! GIVEN an autopilot whose vertical speed lags the setpoint (as a real one, and the SITL's,
//! does), WHEN flightd takes off, THEN the avoid phase starts with the vehicle's reference
//! point at `takeoff_altitude_m` above ground (within the take-off tolerance), nearly at rest,
//! and stays there: the avoid phase locks the altitude at which it starts, and the policy has
//! only seen images from the altitude it was trained at. Before this, the climb arrived at full
//! speed at 0.95 x the altitude above the take-off point, and in the SITL the policy started in
//! the overshoot, between 1.22 and 1.74 m above ground.

mod common;

use common::{flight_config, step, SimAutopilot, DT};
use firmware_runtime::control::flight::{Controller, Phase, TAKEOFF_TOLERANCE_M};

/// First-order vertical-speed response, s.
const LAG_S: f32 = 0.3;

/// Flies start-up to `seconds` in; returns (altitude above ground, up speed) per tick and the
/// tick index at which Avoid began.
fn fly(seconds: f64, altitude_known: bool) -> (Vec<(f32, f32)>, Option<usize>) {
    let cfg = flight_config();
    let rest = cfg.rest_height_m;
    let mut ctl = Controller::new(cfg);
    let mut ap = SimAutopilot::default();
    let (mut down, mut up_mps) = (0.0_f32, 0.0_f32);
    let (mut track, mut avoid_at) = (Vec::new(), None);
    let mut t = 0.0;
    while t < seconds {
        ap.down_m = down;
        let out = if altitude_known {
            step(&mut ctl, &mut ap, t, true)
        } else {
            let events: Vec<_> = ap.events().into_iter().filter(|e| !matches!(e, firmware_runtime::control::ports::AutopilotEvent::LocalPosition { .. })).collect();
            ctl.observe(t, &events);
            ctl.note_frame(t);
            let out = ctl.outputs(t);
            ap.apply(&out, DT);
            out
        };
        // The avoid phase hovers here (no inference): vertical setpoint 0, as every Table 4 action.
        let cmd_up = out.setpoint.map_or(0.0, |s| -s.body.down_mps);
        up_mps += (cmd_up - up_mps) * (1.0 - (-(DT as f32) / LAG_S).exp());
        down -= up_mps * DT as f32;
        track.push((rest - down, up_mps));
        if avoid_at.is_none() && ctl.phase() == Phase::Avoid {
            avoid_at = Some(track.len() - 1);
        }
        t += DT;
    }
    (track, avoid_at)
}

#[test]
fn takeoff_ends_settled_at_the_trained_altitude_above_ground() {
    let want = flight_config().takeoff_altitude_m;
    let (track, avoid_at) = fly(20.0, true);
    let k = avoid_at.expect("reached the avoid phase");
    let (alt, up) = track[k];
    assert!((alt - want).abs() <= TAKEOFF_TOLERANCE_M + 0.01, "avoid began at {alt} m above ground, want {want}");
    assert!(up.abs() < 0.1, "avoid began climbing at {up} m/s");
    // Holding (vertical setpoint 0) from there, the lagging climb coasts less than 5 cm.
    let peak = track[k..].iter().map(|p| p.0).fold(f32::MIN, f32::max);
    assert!(peak - want < 0.05, "overshoot to {peak} m above ground");
    assert!(k as f64 * DT < 10.0, "take-off took {} s", k as f64 * DT);
}

#[test]
fn takeoff_without_altitude_telemetry_climbs_for_the_expected_time_then_avoids() {
    let cfg = flight_config();
    let climb_s = f64::from((cfg.takeoff_altitude_m - cfg.rest_height_m) / cfg.climb_rate_mps);
    let (track, avoid_at) = fly(20.0, false);
    let k = avoid_at.expect("the time-out still ends the take-off");
    let takeoff_ticks = track.iter().position(|p| p.1 > 0.0).expect("it climbed");
    let took = (k - takeoff_ticks) as f64 * DT;
    assert!((took - (climb_s + 1.0)).abs() <= 2.0 * DT, "take-off phase lasted {took} s, want {} s", climb_s + 1.0);
}
