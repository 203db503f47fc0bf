//! GIVEN the policy flying, WHEN the D3RQN returns a NaN or infinite Q-value (or the encoder
//! returns non-finite features), THEN the runtime hovers and counts an error, because argmax
//! over NaN silently picks an arbitrary action.

mod common;

use common::{flight_config, fly_to_avoid, SimAutopilot, DT};
use firmware_runtime::control::flight::{Controller, HoverReason};
use firmware_runtime::control::setpoint::{argmax, PolicyOutputError, VelocitySetpoint};

fn decide(ctl: &mut Controller, ap: &mut SimAutopilot, t: f64, q: [f32; 5]) -> VelocitySetpoint {
    ctl.observe(t, &ap.events());
    ctl.note_frame(t);
    for _ in 0..5 {
        if ctl.on_features(&[0.5; 256]).is_some() {
            break;
        }
    }
    ctl.on_q(&q);
    let out = ctl.outputs(t);
    ap.apply(&out, DT);
    out.setpoint.unwrap().body
}

#[test]
fn nan_policy_output_hovers() {
    let mut ctl = Controller::new(flight_config());
    let mut ap = SimAutopilot::default();
    let t = fly_to_avoid(&mut ctl, &mut ap);
    let flying = decide(&mut ctl, &mut ap, t, [0.0, 0.0, 0.0, 3.0, 0.0]);
    assert_eq!(flying.yaw_rate_rps, 0.5, "Table 4 action 4 (index 3) = +0.5 rad/s");
    let hover = decide(&mut ctl, &mut ap, t + DT, [0.0, f32::NAN, 0.0, 3.0, 0.0]);
    assert_eq!(hover, VelocitySetpoint::HOVER);
    assert_eq!(ctl.hover_reason(), Some(HoverReason::BadModelOutput));
    assert_eq!(ctl.counters().bad_model_outputs, 1);
    let hover = decide(&mut ctl, &mut ap, t + 2.0 * DT, [f32::INFINITY, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(hover, VelocitySetpoint::HOVER);
    // A good decision flies again.
    assert_eq!(decide(&mut ctl, &mut ap, t + 3.0 * DT, [0.0, 0.0, 1.0, 0.0, 0.0]).yaw_rate_rps, -0.25);
    // Non-finite features also hover.
    let mut bad = [0.5f32; 256];
    bad[7] = f32::NAN;
    assert!(ctl.on_features(&bad).is_none());
    assert_eq!(ctl.outputs(t + 4.0 * DT).setpoint.unwrap().body, VelocitySetpoint::HOVER);
}

#[test]
fn argmax_refuses_non_finite_values() {
    assert_eq!(argmax(&[0.0, 1.0, 2.0, 2.0, -1.0]), Ok(2));
    assert!(matches!(argmax(&[0.0, f32::NAN, 2.0, 0.0, 0.0]), Err(PolicyOutputError::NotFinite { index: 1, .. })));
    assert!(matches!(argmax(&[0.0, 0.0, 0.0, 0.0, f32::NEG_INFINITY]), Err(PolicyOutputError::NotFinite { index: 4, .. })));
}
