//! GIVEN a vehicle flying the policy in OFFBOARD, WHEN the autopilot's heartbeat stops for
//! more than 3 s, THEN the runtime stops sending setpoints and commands (so it cannot drive a
//! vehicle it no longer hears), returns to waiting, and when heartbeats come back it runs the
//! whole handshake again (stream, OFFBOARD, arm) instead of resuming blind.

mod common;

use common::{flight_config, fly_to_avoid, step, SimAutopilot, DT};
use firmware_runtime::control::flight::{Controller, Phase};
use firmware_runtime::control::ports::AutopilotCommand;

#[test]
fn heartbeat_loss_stops_sending_and_rehandshakes() {
    let mut ctl = Controller::new(flight_config());
    let mut ap = SimAutopilot::default();
    let mut t = fly_to_avoid(&mut ctl, &mut ap);
    for _ in 0..30 {
        assert!(step(&mut ctl, &mut ap, t, true).setpoint.is_some());
        t += DT;
    }

    ap.alive = false;
    let lost_at = t;
    let mut stopped_at = None;
    while t < lost_at + 5.0 {
        let out = step(&mut ctl, &mut ap, t, true);
        if stopped_at.is_none() && out.setpoint.is_none() {
            stopped_at = Some(t);
        }
        if let Some(s) = stopped_at {
            assert!(out.setpoint.is_none() && out.command.is_none(), "sent something at {t} after stopping at {s}");
        }
        t += DT;
    }
    let stopped_at = stopped_at.expect("never stopped sending");
    assert!(stopped_at - lost_at > 2.9 && stopped_at - lost_at <= 3.0 + 2.0 * DT, "stopped after {} s", stopped_at - lost_at);
    assert_eq!(ctl.phase(), Phase::WaitHeartbeat);
    assert_eq!(ctl.counters().heartbeat_losses, 1);

    // The autopilot comes back in its old state (mode dropped to POSCTL, disarmed).
    ap = SimAutopilot::default();
    let mut phases = vec![];
    let mut commands = vec![];
    for _ in 0..200 {
        let out = step(&mut ctl, &mut ap, t, true);
        if phases.last() != Some(&ctl.phase()) {
            phases.push(ctl.phase());
        }
        if let Some(c) = out.command {
            commands.push(c);
        }
        t += DT;
    }
    assert_eq!(&phases[..4], &[Phase::StreamSetpoints, Phase::RequestOffboard, Phase::Arm, Phase::Takeoff], "{phases:?}");
    assert!(commands.contains(&AutopilotCommand::SetOffboard) && commands.contains(&AutopilotCommand::Arm));
}

/// With the frame clock, a lockstep SITL may run faster than real time while its heartbeats
/// come on the wall clock: 3 s of sim time without a heartbeat is not a loss while the wall
/// clock says the autopilot spoke 0.1 s ago, and vice versa.
#[test]
fn frame_clock_needs_silence_on_both_clocks() {
    let mut ctl = Controller::new(flight_config());
    let mut ap = SimAutopilot::default();
    let t = fly_to_avoid(&mut ctl, &mut ap);
    ctl.set_wall_time(100.0);
    step(&mut ctl, &mut ap, t, true);
    ap.alive = false;
    // 10 s of sim time pass in 0.5 s of wall time: still up.
    ctl.set_wall_time(100.5);
    assert!(step(&mut ctl, &mut ap, t + 10.0, true).setpoint.is_some());
    assert_eq!(ctl.phase(), Phase::Avoid);
    // Wall time also passes the timeout: lost.
    ctl.set_wall_time(103.2);
    assert!(step(&mut ctl, &mut ap, t + 10.1, true).setpoint.is_none());
    assert_eq!(ctl.phase(), Phase::WaitHeartbeat);
}
