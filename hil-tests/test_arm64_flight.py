"""The arm64 flightd (cross-built by `bash scripts/arm64.sh`) flies the x86 SITL under qemu.

Issue 47: a Pi 5 or Jetson runs an aarch64 `flightd`; before one is at hand, the same binary
runs here under qemu-user (`-cpu cortex-a76`, the Pi 5's core) and flies one short lockstep
flight against the x86 `sitl`, with the default (arena) backend, whose aarch64 code path no
other check runs (`verify-model` runs tract). The flight must hand-shake, take off to the trained
altitude and fly the shipped policy in OFFBOARD (Table 4 actions at 2 m/s) until the SITL's run
ends.

How the emulation's slowness is absorbed, and how far: the SITL waits for each setpoint before
the next frame, and flightd waits up to `control.inference_wait_s` per tick for an encoder run
that is in flight. That wait is capped at 5 s by the config and must stay under the SITL camera
stream's 5 s read timeout (at 5 s the stream times out, frames go missing, the frame clock
extrapolates by wall time and the heartbeat failsafe fires), so it is 4 s here. One encoder run
under qemu takes ~28 s on this 2-vCPU machine, about 7 ticks: every other 0.4 s decision finds
the previous one still in flight and is skipped, and a decision lands ~7 ticks (~0.5 s of sim
time) after its frame. The flight is 13 s of sim time (~6 decisions) to keep it to a few minutes.

Skips (with the reason) where qemu-aarch64 or the arm64 binary is absent: `bash scripts/arm64.sh`
installs the one and builds the other (ARM64_FLIGHTD=/path overrides the binary,
QEMU_AARCH64_SYSROOT the loader's and libraries' root, default /usr/aarch64-linux-gnu).
"""
from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

from conftest import REPO, TARGET

ARM_BIN = Path(os.environ.get("ARM64_FLIGHTD", TARGET / "aarch64" / "aarch64-unknown-linux-gnu" / "release" / "flightd"))
SYSROOT = Path(os.environ.get("QEMU_AARCH64_SYSROOT", "/usr/aarch64-linux-gnu"))
MODELS = REPO / "onnx-models"
DURATION_S = 13.0
# Under the SITL camera stream's 5 s read timeout (see the module docstring).
INFERENCE_WAIT_S = 4.0
EMPTY_FIELD = {"half_extent_m": 300.0, "spawn": {"north_m": 0.0, "east_m": 0.0, "yaw_rad": 0.0}, "obstacles": []}


def qemu() -> list[str]:
    q = shutil.which("qemu-aarch64")
    if q is None:
        pytest.skip("qemu-aarch64 not installed (apt-get install qemu-user; `bash scripts/arm64.sh` does it)")
    if not ARM_BIN.exists():
        pytest.skip(f"no arm64 flightd at {ARM_BIN}: run `bash scripts/arm64.sh --build-only`")
    if not (SYSROOT / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip(f"no aarch64 loader under {SYSROOT} (apt-get install libc6-dev-arm64-cross)")
    # LD_LIBRARY_PATH: the sysroot's own libc with the sysroot's loader. Without it the loader
    # finds the multiarch libc6:arm64 through the host's /etc/ld.so.cache, a different glibc build,
    # and the first pthread_create never returns (scripts/arm64.sh, header).
    # cortex-a76: the Pi 5's core (ARMv8.2, no SVE); qemu's default `max` CPU also emulates 512-bit
    # SVE and ran verify-model of the encoder 1.7x slower (29.1 s against 17.2 s).
    return [q, "-cpu", "cortex-a76", "-L", str(SYSROOT), "-E", f"LD_LIBRARY_PATH={SYSROOT / 'lib'}", str(ARM_BIN)]


def test_arm64_flightd_under_qemu_flies_a_lockstep_sitl_flight(start_sitl, tmp_path):
    cmd = qemu()
    scenario = tmp_path / "empty.json"
    scenario.write_text(json.dumps(EMPTY_FIELD))
    # 13 s of sim time: ~1.5 s streaming + the climb (avoid from ~7.5 s), then the policy until the
    # SITL stops (the avoid phase outlasts it, so that the stream, and with it lockstep, never pauses).
    sitl = start_sitl("--lockstep", "--lockstep-timeout-ms", "30000", "--duration", str(DURATION_S), "--scenario", str(scenario))
    cfg = tmp_path / "flightd.toml"
    cfg.write_text("\n".join([
        "[link]", f'endpoint = "udpin:127.0.0.1:{sitl.offboard_port}"',
        "[camera]", f'address = "127.0.0.1:{sitl.camera_port}"',
        "[models]", f'dir = "{MODELS}"',
        "[control]", 'clock = "frame"', f"inference_wait_s = {INFERENCE_WAIT_S}", "avoid_duration_s = 60.0",
        "[telemetry]", 'latency_json = ""', ""]))
    log_path = tmp_path / "flightd-arm64.log"
    with open(log_path, "w") as log:
        fd = subprocess.Popen([*cmd, "fly", "--config", str(cfg), "--max-wall-s", "500"], stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
        try:
            sitl.proc.wait(timeout=540)
        finally:
            # Two Ctrl-Cs: the first asks for a landing (no autopilot is left to do it), the
            # second leaves the loop, and flightd prints its summary (counters) and exits.
            for _ in range(2):
                if fd.poll() is None:
                    fd.send_signal(signal.SIGINT)
                    try:
                        fd.wait(timeout=2)
                    except subprocess.TimeoutExpired:
                        pass
            try:
                fd.wait(timeout=30)
            except subprocess.TimeoutExpired:
                fd.kill()
                fd.wait(timeout=5)
            sitl.stop()
    out = log_path.read_text(errors="replace")
    counters = re.search(r"counters: Counters \{ decisions: (\d+), decisions_skipped: (\d+)", out)
    encode = re.search(r"^encode +(\d+) +(\d+) ", out, re.M)  # count, mean_us
    s = sitl.summary()
    with (sitl.out / "flight_log.csv").open() as f:
        log_rows = list(csv.DictReader(f))
    # The policy's stretch: from ~1.5 s after the avoid phase began (its first decision has
    # landed by then) to the end. A heartbeat-loss failsafe (no setpoints) or a camera stall
    # (hover at 0 m/s) anywhere in it fails the checks below.
    rows = [r for r in log_rows if r["mode"] == "OFFBOARD" and 9.0 < float(r["t_s"]) < DURATION_S - 0.1]
    actions = [(round(float(r["cmd_a"]), 3), round(float(r["cmd_yaw"]), 3)) for r in rows]
    changes = sum(a != b for a, b in zip(actions, actions[1:]))
    decisions = f"{counters[1]} decisions ({counters[2]} skipped: the previous still running)" if counters else "no counters printed"
    encoder = f", encoder mean {int(encode[2]) / 1e6:.1f} s over {encode[1]} runs" if encode else ""
    print(f"arm64 under qemu: offboard {s['time_in_offboard_s']:.1f} s of {s['duration_s']:.1f} s sim time, wall {s['wall_s']:.1f} s, "
          f"max altitude {s['max_altitude_above_home_m']:.2f} m, setpoints {s['extra']['input']['setpoints_accepted']}, "
          f"{decisions}{encoder}, yaw rates flown from 9 s {sorted({a[1] for a in actions})}, {changes} action changes")
    assert s["duration_s"] >= DURATION_S - 0.1, (s, out[-3000:])
    assert s["collisions"] == 0, s
    assert s["time_in_offboard_s"] >= 10.0, (s, out[-3000:])
    assert s["max_altitude_above_home_m"] > 1.2, s
    assert counters, out[-3000:]
    # ~5.5 s of avoid phase at one decision per 0.8 s (every other 0.4 s decision skipped).
    assert int(counters[1]) >= 3, out[-3000:]
    assert rows and all(r["cmd"] == "vel_body" for r in rows), out[-3000:]
    assert {a[0] for a in actions} == {2.0}, "the policy's Table 4 actions fly at 2 m/s"
    assert {a[1] for a in actions} <= {0.0, 0.25, -0.25, 0.5, -0.5}
