"""The MAVLink surface a GCS and a companion rely on: parameters, message intervals and
requests, takeoff/land commands, mode names and positions."""
import math

from conftest import PX4_HOLD, Client, mav, mavutil


def test_params_list_and_set(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.gcs_port)
    got = c.params
    c.conn.mav.param_request_list_send(1, 1)
    c.pump_until(lambda: got and len(got) == next(iter(got.values())).param_count, 5, "all PARAM_VALUEs")
    assert got["COM_OF_LOSS_T"].param_value == 1.0
    assert got["COM_OBL_RC_ACT"].param_type == mav.MAV_PARAM_TYPE_INT32
    c.conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 2.5, mav.MAV_PARAM_TYPE_REAL32)
    c.pump_until(lambda: got["COM_OF_LOSS_T"].param_value == 2.5, 3, "PARAM_VALUE 2.5")
    c.conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 99.0, mav.MAV_PARAM_TYPE_REAL32)
    c.pump_until(lambda: any("COM_OF_LOSS_T" in t for t in c.texts), 3, "STATUSTEXT for an out-of-range PARAM_SET")
    assert got["COM_OF_LOSS_T"].param_value == 2.5


def test_message_interval_and_request(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    assert c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == mav.MAV_RESULT_ACCEPTED
    c.pump_until(lambda: "HOME_POSITION" in c.msgs, 2, "HOME_POSITION")
    home = c.msgs["HOME_POSITION"]
    assert abs(home.latitude / 1e7 - 47.397742) < 1e-4 and abs(home.longitude / 1e7 - 8.545594) < 1e-4
    assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 200_000) == mav.MAV_RESULT_ACCEPTED
    c.pump(0.3)
    n0 = c.counts.get("ATTITUDE", 0)
    c.pump(2.0)
    n = c.counts.get("ATTITUDE", 0) - n0
    assert 6 <= n <= 14, n  # 5 Hz for 2 s
    assert c.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_UNSUPPORTED


def test_takeoff_hold_land_with_commands(start_sitl, open_field):
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.offboard_port)
    assert c.arm() == mav.MAV_RESULT_ACCEPTED
    assert c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == mav.MAV_RESULT_ACCEPTED
    c.pump_until(lambda: c.custom_mode == PX4_HOLD and c.pos is not None and c.pos.z < -2.0, 15, "takeoff then Hold")
    assert mavutil.mode_string_v10(c.hb) == "LOITER"
    c.pump_until(lambda: "EXTENDED_SYS_STATE" in c.msgs and c.msgs["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_IN_AIR, 3, "IN_AIR")
    g = c.msgs.get("GLOBAL_POSITION_INT")
    c.pump_until(lambda: "GLOBAL_POSITION_INT" in c.msgs, 2, "GLOBAL_POSITION_INT")
    g = c.msgs["GLOBAL_POSITION_INT"]
    assert 1800 < g.relative_alt < 3300, g.relative_alt
    assert c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    c.pump_until(lambda: not c.armed, 25, "landed and disarmed")
    assert c.msgs["EXTENDED_SYS_STATE"].landed_state in (mav.MAV_LANDED_STATE_ON_GROUND, mav.MAV_LANDED_STATE_LANDING)


def test_pymavlink_mode_helpers_speak_px4_modes(start_sitl, open_field):
    """MAVProxy-style tooling: pymavlink's PX4 mode table and set_mode() work."""
    s = start_sitl("--scenario", str(open_field))
    c = Client.connect(s.gcs_port)
    assert mavutil.mode_string_v10(c.hb) == "LOITER"
    c.conn.set_mode_px4("LAND", None, None)
    c.pump_until(lambda: mavutil.mode_string_v10(c.hb) == "LAND", 3, "LAND via pymavlink set_mode_px4")
    c.conn.set_mode_px4("MANUAL", None, None)  # no RC in SITL: refused
    c.pump_until(lambda: any("MANUAL denied" in t for t in c.texts), 3, "MANUAL refused")
    assert mavutil.mode_string_v10(c.hb) == "LAND"
