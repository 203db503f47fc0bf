"""Lockstep: the simulation advances one frame per setpoint, so the same scenario, seed and
command sequence must write byte-identical flight logs, and run faster than real time."""
import time

from conftest import FRAME_BODY_NED, FRAME_LOCAL_NED, Client, mav

FRAMES = 150  # 10 s of sim time at 15 Hz


def fly_lockstep(start_sitl, out, *scenario):
    s = start_sitl("--lockstep", "--lockstep-timeout-ms", "5000", "--duration", "9", *scenario, out=out)
    c = Client.connect(s.offboard_port)
    last = -1
    t0 = time.monotonic()
    frames = 0
    for i in range(FRAMES):
        if i == 20:
            assert c.set_mode(6) == mav.MAV_RESULT_ACCEPTED
            assert c.arm() == mav.MAV_RESULT_ACCEPTED
        if i < 20:
            sp = (FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0)
        elif i < 50:
            sp = (FRAME_LOCAL_NED, 0.0, 0.0, -1.5, 0.0)
        else:
            sp = (FRAME_BODY_NED, 1.5, 0.0, 0.0, 0.2)
        c.send_setpoint(*sp)
        got = c.pump_until(lambda: "SYSTEM_TIME" in c.msgs and c.msgs["SYSTEM_TIME"].time_boot_ms > last, 5.0, None)
        if not got:
            break  # --duration reached: the sim has stopped
        last = c.msgs["SYSTEM_TIME"].time_boot_ms
        frames += 1
    wall = time.monotonic() - t0
    assert s.proc.wait(timeout=20) == 0, s.stderr()[-2000:]
    return s, frames, wall, last


def test_two_lockstep_runs_write_identical_logs(start_sitl, tmp_path):
    scenario = ("--family", "forest", "--seed", "3")
    a, fa, wa, ta = fly_lockstep(start_sitl, tmp_path / "a", *scenario)
    b, fb, wb, tb = fly_lockstep(start_sitl, tmp_path / "b", *scenario)
    log_a = (a.out / "flight_log.csv").read_bytes()
    log_b = (b.out / "flight_log.csv").read_bytes()
    rows = log_a.count(b"\n")
    print(f"frames {fa}/{fb}, sim {ta / 1000:.2f} s in {wa:.2f}/{wb:.2f} s wall "
          f"(x{ta / 1000 / wa:.1f} real time), log {len(log_a)} bytes, {rows} rows")
    assert fa == fb and ta == tb
    assert rows > 500
    assert log_a == log_b
    sa, sb = a.summary(), b.summary()
    for k in ("duration_s", "distance_m", "collisions", "min_obstacle_distance_m", "time_in_offboard_s"):
        assert sa[k] == sb[k], k
    assert sa["time_in_offboard_s"] > 5.0
    assert (a.out / "trajectory.png").exists()


def land_in_lockstep(start_sitl, out):
    """Hover setpoints, OFFBOARD, arm, climb; then MAV_CMD_NAV_LAND and no more setpoints, as
    flightd does at the end of a flight. Returns (sitl, wall seconds from LAND to the disarm)."""
    s = start_sitl("--lockstep", "--lockstep-timeout-ms", "3000", "--duration", "60",
                   "--family", "forest", "--seed", "3", out=out)
    c = Client.connect(s.offboard_port)
    last = -1
    for i in range(50):
        if i == 20:
            assert c.set_mode(6) == mav.MAV_RESULT_ACCEPTED
            assert c.arm() == mav.MAV_RESULT_ACCEPTED
        c.send_setpoint(FRAME_LOCAL_NED, 0.0, 0.0, 0.0 if i < 20 else -1.5, 0.0)
        c.pump_until(lambda: "SYSTEM_TIME" in c.msgs and c.msgs["SYSTEM_TIME"].time_boot_ms > last, 5.0, "frame marker")
        last = c.msgs["SYSTEM_TIME"].time_boot_ms
    t0 = time.monotonic()
    assert c.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    c.pump_until(lambda: not c.armed, 60.0, "the disarm after LAND")
    return s, time.monotonic() - t0


def test_lockstep_does_not_wait_for_setpoints_while_the_autopilot_lands(start_sitl, tmp_path):
    # In AUTO.LAND nobody streams setpoints. A lockstep that still waited for one would advance one
    # frame per 3 s timeout: a descent of ~3 m and the landed-disarm delay, ~100 frames, would take
    # minutes. The landing must also stay deterministic: the same log twice up to the disarm.
    a, wall_a = land_in_lockstep(start_sitl, tmp_path / "a")
    b, wall_b = land_in_lockstep(start_sitl, tmp_path / "b")
    assert a.stop() == 0 and b.stop() == 0
    print(f"LAND to disarm: {wall_a:.2f} s / {wall_b:.2f} s wall")
    assert wall_a < 2.5 and wall_b < 2.5  # under one 3 s timeout

    def until_disarm(out):
        rows = (out / "flight_log.csv").read_text().splitlines()
        armed = rows[0].split(",").index("armed")
        mode = rows[0].split(",").index("mode")
        landed = [i for i, r in enumerate(rows[1:], 1) if r.split(",")[mode] == "LAND"]
        assert landed, "no row in LAND"
        end = next(i for i in range(landed[0], len(rows)) if rows[i].split(",")[armed] == "0")
        return rows[:end + 1]

    ra, rb = until_disarm(a.out), until_disarm(b.out)
    assert len(ra) > 100
    assert ra == rb
