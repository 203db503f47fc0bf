//! GIVEN the avoid phase, WHEN its duration is over (or the operator commands land/hold),
//! THEN the runtime lands (MAV_CMD_NAV_LAND, retried until the autopilot leaves OFFBOARD,
//! setpoints stop once it has, Done on disarm) or holds (zero-velocity setpoints in OFFBOARD).

mod common;

use common::{flight_config, fly_to_avoid, step, SimAutopilot, DT};
use firmware_runtime::control::flight::{Controller, EndAction, Phase};
use firmware_runtime::control::ports::{AutopilotCommand, OperatorCommand};
use firmware_runtime::control::setpoint::VelocitySetpoint;

#[test]
fn mission_end_lands() {
    let mut cfg = flight_config();
    cfg.avoid_duration_s = 2.0;
    let mut ctl = Controller::new(cfg);
    let mut ap = SimAutopilot::default();
    let mut t = fly_to_avoid(&mut ctl, &mut ap);
    let avoid_start = t;
    let mut land_cmd_at = None;
    for _ in 0..100 {
        let left_offboard = ap.custom_mode >> 16 != 6; // as the heartbeat of this tick says
        let out = step(&mut ctl, &mut ap, t, true);
        if out.command == Some(AutopilotCommand::Land) && land_cmd_at.is_none() {
            land_cmd_at = Some(t);
        }
        if left_offboard {
            assert!(matches!(ctl.phase(), Phase::Land | Phase::Done), "{:?}", ctl.phase());
            assert!(out.setpoint.is_none(), "no setpoints once the autopilot left OFFBOARD for LAND");
            ap.base_mode &= !128; // touched down, disarmed
        }
        t += DT;
        if ctl.phase() == Phase::Done {
            break;
        }
    }
    let land_cmd_at = land_cmd_at.expect("land commanded");
    assert!((land_cmd_at - avoid_start - 2.0).abs() < 2.0 * DT, "land after the 2 s avoid phase");
    assert_eq!(ctl.phase(), Phase::Done);
}

#[test]
fn mission_end_holds() {
    let mut cfg = flight_config();
    cfg.avoid_duration_s = 1.0;
    cfg.end_action = EndAction::Hold;
    let mut ctl = Controller::new(cfg);
    let mut ap = SimAutopilot::default();
    let mut t = fly_to_avoid(&mut ctl, &mut ap);
    for _ in 0..40 {
        step(&mut ctl, &mut ap, t, true);
        t += DT;
    }
    assert_eq!(ctl.phase(), Phase::Hold);
    let out = step(&mut ctl, &mut ap, t, true);
    assert_eq!(out.setpoint.unwrap().body, VelocitySetpoint::HOVER);
    assert_eq!(out.command, None);
}

#[test]
fn operator_commands_land_and_hold() {
    let mut ctl = Controller::new(flight_config());
    let mut ap = SimAutopilot::default();
    let t = fly_to_avoid(&mut ctl, &mut ap);
    ctl.command(t, OperatorCommand::Hold);
    assert_eq!(ctl.phase(), Phase::Hold);
    ctl.command(t, OperatorCommand::Land);
    assert_eq!(ctl.phase(), Phase::Land);
    assert_eq!(step(&mut ctl, &mut ap, t + DT, true).command, Some(AutopilotCommand::Land));

    // Before take-off a land request just ends the run: nothing to land, nothing armed.
    let mut ctl = Controller::new(flight_config());
    ctl.command(0.0, OperatorCommand::Land);
    assert_eq!(ctl.phase(), Phase::Done);
}
