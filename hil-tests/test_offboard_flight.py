"""The issue's acceptance flight, in real time over UDP, as a companion would fly it:
heartbeat -> stream setpoints -> OFFBOARD -> arm -> take off -> 2 m/s forward for 5 s (about
10 m on LOCAL_POSITION_NED) -> stop streaming -> out of OFFBOARD and holding within
COM_OF_LOSS_T + 0.5 s. Also: OFFBOARD without setpoints is refused with an ACK result, and a
crash into an obstacle disarms with a STATUSTEXT on both links."""
import math
import os
import time

import pytest

from conftest import (FRAME_BODY_NED, FRAME_LOCAL_NED, PX4_HOLD, PX4_OFFBOARD, Client, mav,
                      mavutil)


def test_offboard_forward_flight_then_setpoint_loss_holds(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    assert c.hb.type == mav.MAV_TYPE_QUADROTOR and c.hb.autopilot == mav.MAV_AUTOPILOT_PX4

    c.setpoint = (FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0)
    c.pump(1.5)
    assert c.set_mode(6) == mav.MAV_RESULT_ACCEPTED
    assert c.arm() == mav.MAV_RESULT_ACCEPTED
    c.pump_until(lambda: c.custom_mode == PX4_OFFBOARD and c.armed, 3, "armed in OFFBOARD")
    assert mavutil.mode_string_v10(c.hb) == "OFFBOARD"

    c.setpoint = (FRAME_LOCAL_NED, 0.0, 0.0, -1.5, 0.0)  # climb
    c.pump_until(lambda: c.pos is not None and c.pos.z < -3.0, 10, "climb to 3 m")
    c.setpoint = (FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0)
    c.pump(1.0)

    x0, y0 = c.pos.x, c.pos.y
    c.setpoint = (FRAME_BODY_NED, 2.0, 0.0, 0.0, 0.0)
    c.pump(5.0)
    dist = math.hypot(c.pos.x - x0, c.pos.y - y0)
    print(f"flew {dist:.2f} m in 5 s at 2 m/s (x {c.pos.x - x0:.2f}, y {c.pos.y - y0:.2f})")
    assert 8.0 <= dist <= 11.5, dist
    assert c.custom_mode == PX4_OFFBOARD

    c.setpoint = None
    t_stop = time.monotonic()
    c.pump_until(lambda: c.custom_mode == PX4_HOLD, 3.0, "left OFFBOARD for Hold")
    t_hold = time.monotonic() - t_stop
    print(f"Hold after {t_hold:.2f} s without setpoints (COM_OF_LOSS_T 1.0)")
    assert t_hold <= 1.0 + 0.5
    assert any("Failsafe" in t for t in c.texts), c.texts
    # Holding: slows down and stays put, still armed and airborne.
    c.pump(3.0)
    p = c.pos
    c.pump(2.0)
    assert math.hypot(c.pos.x - p.x, c.pos.y - p.y) < 0.5 and c.pos.z < -2.0
    assert c.armed
    s.stop()
    summary = s.summary()
    print(summary)
    assert summary["collisions"] == 0
    assert summary["time_in_offboard_s"] > 8.0
    assert (s.out / "flight_log.csv").exists()


def test_offboard_without_setpoints_is_denied(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    result = c.set_mode(6)
    assert result in (mav.MAV_RESULT_DENIED, mav.MAV_RESULT_TEMPORARILY_REJECTED), result
    c.pump(0.3)
    assert c.custom_mode != PX4_OFFBOARD
    assert any("OFFBOARD denied" in t for t in c.texts), c.texts


@pytest.mark.skipif(os.environ.get("SITL_PHYSICS") == "kinematic", reason="the kinematic stand-in has no obstacles")
def test_crash_disarms_and_reports_on_both_links(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    gcs = Client.connect(s.gcs_port)

    def both(cond):  # pump the offboard link, keep reading the GCS link
        return lambda: (gcs.drain(), cond())[1]

    c.setpoint = (FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0)
    c.pump_until(both(lambda: False), 1.5, None)
    assert c.set_mode(6) == mav.MAV_RESULT_ACCEPTED
    assert c.arm() == mav.MAV_RESULT_ACCEPTED
    c.setpoint = (FRAME_LOCAL_NED, 0.0, 0.0, -1.5, 0.0)
    c.pump_until(both(lambda: c.pos is not None and c.pos.z < -3.0), 10, "climb")
    c.setpoint = (FRAME_LOCAL_NED, 4.0, 0.0, 0.0, 0.0)  # straight at the pole 25 m north
    c.pump_until(both(lambda: any("Crash" in t for t in c.texts)), 20, "crash STATUSTEXT")
    c.pump_until(both(lambda: not c.armed), 3, "disarmed after the crash")
    gcs.pump_until(lambda: any("Crash" in t for t in gcs.texts), 3, "crash STATUSTEXT on the GCS link")
    assert c.arm() == mav.MAV_RESULT_DENIED
    s.stop()
    assert s.summary()["collisions"] == 1
