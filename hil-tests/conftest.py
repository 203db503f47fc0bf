"""Fixtures for hardware-in-the-loop style tests against the `sitl` binary.

Each test starts the release binary (`cargo build -p sitl --release`; override with
SITL_BIN=/path/to/sitl; SITL_PHYSICS=kinematic flies the point-mass stand-in instead of the
simulator) as a subprocess on free ports, talks to it with pymavlink (MAVLink 2,
common dialect) and always kills it afterwards. Nothing here waits without a timeout.

Every process a test starts goes through `spawn` (its own process group) and is ended by `end`
(the whole group), in a `finally` or an ExitStack of the fixture that started it, so a set-up that
fails half-way still kills what it had started. `leakcheck` (its hooks are imported below) fails the
whole run if anything is left alive at its end.
"""
from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from leakcheck import pytest_configure, pytest_sessionfinish  # noqa: F401  (the run's leak check)

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "common")
from pymavlink import mavutil  # noqa: E402  (needs MAVLINK20 set first)

REPO = Path(__file__).resolve().parents[1]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
mav = mavutil.mavlink

# SET_POSITION_TARGET_LOCAL_NED masks (a set bit = ignore the field).
VEL_YAWRATE = 1479  # velocity + yaw rate
FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
PX4_OFFBOARD = 6 << 16
PX4_HOLD = (4 << 16) | (3 << 24)

OPEN_FIELD = {
    "half_extent_m": 60.0,
    "spawn": {"north_m": 0.0, "east_m": 0.0, "yaw_rad": 0.0},
    "obstacles": [
        # One pole 25 m north of the spawn: out of the way of the 10 m acceptance flight,
        # in the way of the crash test.
        {"kind": "pole", "known": False, "footprint": {"shape": "circle", "x": 25.0, "y": 0.0, "r": 0.5},
         "bottom_m": 0.0, "top_m": 12.0, "colour": [200, 60, 60], "texture": "plain"},
    ],
}


def sitl_bin() -> Path:
    env = os.environ.get("SITL_BIN")
    candidates = [Path(env)] if env else [TARGET / "release" / "sitl", Path("/tmp/sitl-target/release/sitl")]
    for c in candidates:
        if c.exists():
            return c
    pytest.skip(f"sitl binary not found ({', '.join(map(str, candidates))}); run `cargo build -p sitl --release`")


_LIBC = ctypes.CDLL(None) if sys.platform.startswith("linux") else None


def _sigterm_when_parent_dies() -> None:
    """Runs in the child before exec: Linux PR_SET_PDEATHSIG, so a harness killed outright (an
    evaluation's pool worker, a pytest run) takes its SITL and flightd with it."""
    _LIBC.prctl(1, signal.SIGTERM, 0, 0, 0)


def spawn(cmd: list[str], **kwargs) -> subprocess.Popen:
    """Popen in a new session (its own process group), so `end` can kill it with its children; on
    Linux it also gets SIGTERM if the process that started it dies first."""
    pre = _sigterm_when_parent_dies if _LIBC is not None else None
    return subprocess.Popen(cmd, start_new_session=True, preexec_fn=pre, **kwargs)


def end(proc: subprocess.Popen | None, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int | None:
    """Sends `sig` to the process (its group's other members get SIGKILL once it is gone), waits up
    to `timeout` s, then SIGKILLs the group. Returns the exit status (None: `proc` is None)."""
    if proc is None:
        return None
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the process if still there, and anything it started
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        pass
    return proc.returncode


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Sitl:
    proc: subprocess.Popen
    out: Path
    offboard_port: int
    gcs_port: int
    camera_port: int
    stderr_path: Path

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM (the binary writes its outputs), then SIGKILL (its process group) if it hangs."""
        return end(self.proc, signal.SIGTERM, timeout)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""


@pytest.fixture
def open_field(tmp_path) -> Path:
    p = tmp_path / "open_field.json"
    p.write_text(json.dumps(OPEN_FIELD))
    return p


@pytest.fixture
def start_sitl(tmp_path):
    """Factory: start_sitl(*extra_args, out=None) -> Sitl. All started processes are killed."""
    started: list[Sitl] = []

    def _start(*args: str, out: Path | None = None) -> Sitl:
        off, gcs, cam = free_udp_port(), free_udp_port(), free_tcp_port()
        out = out or tmp_path / f"run{len(started)}"
        err = tmp_path / f"sitl{len(started)}.stderr"
        cmd = [str(sitl_bin()), "run", "--offboard-port", str(off), "--gcs-port", str(gcs),
               "--offboard-local-port", "0", "--gcs-local-port", "0", "--camera-port", str(cam),
               "--out", str(out), *args]
        if os.environ.get("SITL_PHYSICS"):
            cmd += ["--physics", os.environ["SITL_PHYSICS"]]
        with open(err, "w") as stderr:
            proc = spawn(cmd, stdout=subprocess.DEVNULL, stderr=stderr)
        s = Sitl(proc, out, off, gcs, cam, err)
        started.append(s)
        return s

    try:
        yield _start
    finally:
        for s in started:
            s.stop(timeout=5)


@dataclass
class Client:
    """A pymavlink client that keeps the latest telemetry and can stream a setpoint."""

    conn: object
    setpoint: tuple | None = None  # (frame, vx, vy, vz, yaw_rate)
    rate_hz: float = 20.0
    hb: object = None
    pos: object = None
    acks: list = field(default_factory=list)
    texts: list = field(default_factory=list)
    msgs: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    heartbeats: dict = field(default_factory=dict)  # (system, component) -> latest HEARTBEAT
    _next_sp: float = 0.0

    @classmethod
    def connect(cls, port: int, timeout: float = 30.0) -> "Client":
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                          source_component=190, dialect="common")
        c = cls(conn)
        c.pump_until(lambda: c.hb is not None, timeout, "no HEARTBEAT")
        return c

    def send_setpoint(self, frame: int, vx: float, vy: float, vz: float, yaw_rate: float = 0.0,
                      mask: int = VEL_YAWRATE) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, 0, 0, 0, vx, vy, vz,
                                                         0, 0, 0, 0, yaw_rate)

    def _record(self, m) -> None:
        t = m.get_type()
        self.msgs[t] = m
        self.counts[t] = self.counts.get(t, 0) + 1
        if t == "PARAM_VALUE":
            self.params[m.param_id] = m
        if t == "HEARTBEAT":
            self.heartbeats[(m.get_srcSystem(), m.get_srcComponent())] = m
        if t == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
            # the autopilot's own; the SITL forwards other components' heartbeats (flightd: 1, 191)
            self.hb = m
        elif t == "LOCAL_POSITION_NED":
            self.pos = m
        elif t == "COMMAND_ACK":
            self.acks.append(m)
        elif t == "STATUSTEXT":
            self.texts.append(m.text)

    def drain(self) -> None:
        """Reads whatever is queued, without waiting (keeps a second link's socket from overflowing)."""
        m = self.conn.recv_match(blocking=False)
        while m is not None:
            self._record(m)
            m = self.conn.recv_match(blocking=False)

    def pump(self, seconds: float) -> None:
        self.pump_until(lambda: False, seconds, None)

    def pump_until(self, cond, timeout: float, what: str | None):
        end = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if self.setpoint is not None and now >= self._next_sp:
                self.send_setpoint(*self.setpoint)
                self._next_sp = now + 1.0 / self.rate_hz
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            while m is not None:
                self._record(m)
                m = self.conn.recv_match(blocking=False)
            if cond():
                return True
            if now >= end:
                if what:
                    raise AssertionError(f"timed out after {timeout} s: {what}; texts={self.texts[-5:]}")
                return False

    def command(self, cmd: int, *params: float, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.acks)
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        self.pump_until(lambda: any(a.command == cmd for a in self.acks[n:]), timeout, f"COMMAND_ACK {cmd}")
        return next(a for a in self.acks[n:] if a.command == cmd).result

    def set_mode(self, main: int, sub: int = 0):
        return self.command(mav.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def arm(self, arm: bool = True):
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    @property
    def custom_mode(self) -> int:
        return self.hb.custom_mode

    @property
    def armed(self) -> bool:
        return bool(self.hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
