"""The companion runtime (`flightd fly`, firmware-runtime) against this SITL over the fixed
interface: UDP offboard link + QCAM camera stream. Handshake, OFFBOARD, arm, take off, avoid,
land. Skipped unless a flightd binary (FLIGHTD_BIN or target/{release,debug}/flightd) and
exported models (FLIGHTD_MODELS or target/test-models; `python -m train export --init random
--seed 0 --out target/test-models`) exist."""
import os
import re
import subprocess
from pathlib import Path

import pytest

from conftest import REPO, TARGET


def _flightd() -> Path | None:
    cands = [Path(os.environ["FLIGHTD_BIN"])] if os.environ.get("FLIGHTD_BIN") else [TARGET / "release/flightd", TARGET / "debug/flightd"]
    return next((c for c in cands if c.exists()), None)


@pytest.mark.parametrize("lockstep", [False, True], ids=["realtime", "lockstep"])
def test_flightd_flies_the_sitl(start_sitl, tmp_path, lockstep):
    flightd = _flightd()
    models = Path(os.environ.get("FLIGHTD_MODELS", REPO / "target/test-models"))
    if flightd is None or not (models / "encoder.onnx").exists():
        pytest.skip("needs a flightd binary and exported models (see the module docstring)")
    args = ["--family", "forest", "--seed", "1", "--duration", "40"]
    s = start_sitl(*(args + (["--lockstep", "--lockstep-timeout-ms", "2000"] if lockstep else [])))
    cfg = tmp_path / "flightd.toml"
    cfg.write_text(f"""
[link]
endpoint = "udpin:127.0.0.1:{s.offboard_port}"
[camera]
address = "127.0.0.1:{s.camera_port}"
[models]
dir = "{models}"
[control]
clock = "{'frame' if lockstep else 'wall'}"
avoid_duration_s = 5.0
end_action = "land"
[telemetry]
latency_json = "{tmp_path / 'latency.json'}"
""")
    try:
        r = subprocess.run([str(flightd), "fly", "--config", str(cfg), "--duration-s", "30"], capture_output=True, text=True, timeout=150)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"flightd hung: {(e.stderr or '')[-2000:]}")
    log = re.sub(r"\x1b\[[0-9;]*m", "", r.stderr)
    (tmp_path / "flightd.log").write_text(log)
    assert r.returncode == 0, log[-3000:]
    # In lockstep flightd's inference paces the sim (slower than real time in a debug build), so
    # its --duration-s can end the run during the landing: require the phases up to Land there.
    phases = ("to=RequestOffboard", "to=Arm", "to=Takeoff", "to=Avoid", "to=Land") + (() if lockstep else ("to=Done",))
    for phase in phases:
        assert phase in log, (phase, log[-3000:])
    s.stop()
    summary = s.summary()
    print({k: summary[k] for k in ("duration_s", "distance_m", "collisions", "time_in_offboard_s", "final_mode")})
    assert summary["time_in_offboard_s"] > 4.0
    assert summary["extra"]["input"]["setpoints_accepted"] > 50
