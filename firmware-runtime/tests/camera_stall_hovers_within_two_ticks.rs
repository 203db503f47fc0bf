//! GIVEN the policy flying forward, WHEN camera frames stop arriving for longer than the stall
//! timeout, THEN within 2 ticks the setpoint is zero velocity (hover) and stays so, because
//! actions chosen on stale images are flown into obstacles the camera no longer sees.

mod common;

use common::{flight_config, fly_to_avoid, step, SimAutopilot, DT};
use firmware_runtime::control::flight::{Controller, HoverReason};
use firmware_runtime::control::setpoint::VelocitySetpoint;

#[test]
fn camera_stall_hovers_within_two_ticks() {
    let cfg = flight_config();
    let mut ctl = Controller::new(cfg);
    let mut ap = SimAutopilot::default();
    let mut t = fly_to_avoid(&mut ctl, &mut ap);
    // Fill the window and take a decision: forward flight.
    for _ in 0..5 {
        ctl.observe(t, &ap.events());
        ctl.note_frame(t);
        if let Some(_w) = ctl.on_features(&[0.5; 256]) {
            ctl.on_q(&[1.0, 0.0, 0.0, 0.0, 0.0]);
        }
        let out = ctl.outputs(t);
        ap.apply(&out, DT);
        t += DT;
    }
    let out = step(&mut ctl, &mut ap, t, true);
    assert_eq!(out.setpoint.unwrap().body.forward_mps, 2.0, "flying before the stall");
    t += DT;

    let last_frame = t - DT;
    let mut hover_tick = None;
    for tick in 0..30 {
        let out = step(&mut ctl, &mut ap, t, false);
        let stalled = t - last_frame > cfg.camera_stall_timeout_s;
        let sp = out.setpoint.unwrap();
        if sp.body == VelocitySetpoint::HOVER && hover_tick.is_none() {
            hover_tick = Some(tick);
            assert!(stalled, "hovered before the timeout");
        }
        if hover_tick.is_some() {
            assert_eq!(sp.body, VelocitySetpoint::HOVER);
            assert_eq!(sp.velocity_mps, [0.0; 3]);
        }
        t += DT;
    }
    let first_stalled_tick = ((cfg.camera_stall_timeout_s / DT).floor()) as usize;
    let hover_tick = hover_tick.expect("never hovered");
    assert!(hover_tick <= first_stalled_tick + 2, "hover at tick {hover_tick}, stall at {first_stalled_tick}");
    assert_eq!(ctl.hover_reason(), Some(HoverReason::CameraStall));
    assert!(!ctl.decision_due(t), "no decisions on a stalled camera");
}
