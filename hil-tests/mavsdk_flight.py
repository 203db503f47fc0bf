"""MAVSDK (the native `mavsdk` >= 4 Python binding) flying the SITL: connect, arm, take off,
offboard velocity-body-yawspeed, land. Run by test_mavsdk.py in a child process (so a hang
in the native library cannot hang the test run); usable by hand too:

    python hil-tests/mavsdk_flight.py 14540
"""
import sys
import time

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed
from mavsdk.plugins.telemetry import FlightMode, Telemetry


def wait(cond, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise SystemExit(f"timed out: {what}")


def main(port: int) -> None:
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    r = sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
    assert r == ConnectionResult.SUCCESS, r
    system = sdk.first_autopilot(30.0)
    assert system is not None, "no autopilot found"
    print("connected, mavsdk", sdk.version())
    action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)

    def ned():
        return telemetry.position_velocity_ned().position

    action.arm()
    action.takeoff()
    wait(lambda: ned().down_m < -2.0, 20, "takeoff to 2 m")
    wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 10, "Hold after takeoff")
    print("took off, mode", telemetry.flight_mode().name, "down", round(ned().down_m, 2))

    offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    time.sleep(1.2)  # this SITL wants ~1 s of setpoints before OFFBOARD (MAVSDK streams at 20 Hz)
    offboard.start()
    p0 = ned()
    offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 20.0))
    time.sleep(4.0)
    p1 = ned()
    moved = ((p1.north_m - p0.north_m) ** 2 + (p1.east_m - p0.east_m) ** 2) ** 0.5
    print("offboard mode", telemetry.flight_mode().name, f"moved {moved:.2f} m in 4 s")
    assert telemetry.flight_mode() == FlightMode.OFFBOARD, telemetry.flight_mode()
    assert moved > 5.0, moved
    offboard.stop()
    action.land()
    wait(lambda: not telemetry.armed(), 30, "landed and disarmed")
    print("MAVSDK OK")


if __name__ == "__main__":
    main(int(sys.argv[1]))
