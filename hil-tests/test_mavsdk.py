"""MAVSDK (native binding, `pip install mavsdk` >= 4) can connect, arm, take off and fly
offboard velocity-body-yawspeed against the SITL: what a third-party companion would use."""
import subprocess
import sys
from pathlib import Path

import pytest


def test_mavsdk_connect_arm_takeoff_offboard(start_sitl, open_field):
    pytest.importorskip("mavsdk")
    s = start_sitl("--scenario", str(open_field))
    script = Path(__file__).with_name("mavsdk_flight.py")
    try:
        r = subprocess.run([sys.executable, str(script), str(s.offboard_port)], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"MAVSDK flight hung: {e.stdout!r} {e.stderr!r}")
    print(r.stdout[-3000:])
    assert r.returncode == 0 and "MAVSDK OK" in r.stdout, (r.stdout[-3000:], r.stderr[-3000:])
