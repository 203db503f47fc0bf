"""flightd flies a semi-known mission against the SITL in lockstep (issue 46, the flight part).

The map knows the arena walls and a building; only the camera sees a tree standing on the
known-map path. `flightd fly --mission` plans on the known map with the shipped planner
(onnx-models/planner.onnx), follows the path, lets the shipped avoidance policy take over
where its Q-values reject the path action (the tree), re-plans from where the take-over
ended, and lands at the goal. Checked: the goal is reached (flightd's summary and the SITL's
final position), no collision (the SITL's verdict), and a "re-planned" STATUSTEXT from
flightd (component 191) on the SITL's GCS port, where QGroundControl would see it.

The mission is the committed fixture `hil-tests/data/mission_tree/` (a scenario JSON and a
mission TOML), written by `fixture()` below and compared with it here, so the files cannot
drift from the code that makes them (`python hil-tests/test_mission_flight.py --write`
rewrites them). Why a fixture and not a seeded benchmark mission: this test must see a
re-plan, and a tree placed squarely on the straight known-map path (start (-20, 0), goal
(20, 0), tree at (0, 0)) makes one certain without a search over seeds; the seeded missions
(`quadsim.mission(seed)`, nav_core::mission::generate) are for success-rate runs.

Measured (shipped models, 2-core machine): goal reached, 88 decisions, 6 re-plans, 7 take-overs,
no planner fallback, 58.7 m flown for the 40 m straight line, 1.70 m from the goal at the last
decision, no collision (closest obstacle surface 1.66 m), 0 allocations over ~500 steady-state
ticks; the fingerprint is the same run to run (lockstep: the flight is a function of the mission
and the models). About 190 s of wall time.
"""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conftest import REPO, Client, end, spawn
from test_flightd import flightd_bin, write_config

DATA = Path(__file__).resolve().parent / "data" / "mission_tree"
SHIPPED = REPO / "onnx-models"
FLIGHTD = (1, 191)


@dataclass
class MissionGcs(Client):
    """The conftest ground station, also keeping flightd's MISSION_CURRENT sequence numbers."""

    mission_current: list = field(default_factory=list)

    def _record(self, m) -> None:
        super()._record(m)
        if m.get_type() == "MISSION_CURRENT" and (m.get_srcSystem(), m.get_srcComponent()) == FLIGHTD:
            self.mission_current.append(m.seq)


def _box(kind: str, x: float, y: float, hx: float, hy: float, top: float, colour, texture: str) -> dict:
    return {"kind": kind, "known": True, "footprint": {"shape": "rect", "x": x, "y": y, "hx": hx, "hy": hy, "yaw": 0.0},
            "bottom_m": 0.0, "top_m": top, "colour": colour, "texture": texture}


def fixture() -> tuple[dict, str]:
    """(scenario, mission TOML): a 60 m walled arena; known: the four walls and a building east
    of the path; unknown: one tree (trunk + canopy above flight altitude) on the path."""
    walls = [_box("wall", x, y, hx, hy, 6.0, [150, 146, 140], "bricks")
             for x, y, hx, hy in [(30.0, 0.0, 0.5, 30.5), (-30.0, 0.0, 0.5, 30.5), (0.0, 30.0, 30.5, 0.5), (0.0, -30.0, 30.5, 0.5)]]
    building = _box("building", 6.0, 9.0, 4.0, 3.0, 8.0, [170, 120, 90], "bricks")
    trunk = {"kind": "trunk", "known": False, "footprint": {"shape": "circle", "x": 0.0, "y": 0.0, "r": 0.35},
             "bottom_m": 0.0, "top_m": 5.0, "colour": [110, 80, 50], "texture": "bark"}
    canopy = {"kind": "canopy", "known": False, "footprint": {"shape": "circle", "x": 0.0, "y": 0.0, "r": 1.8},
              "bottom_m": 3.0, "top_m": 7.0, "colour": [60, 130, 60], "texture": "leaves"}
    scenario = {"half_extent_m": 30.0, "spawn": {"north_m": -20.0, "east_m": 0.0, "yaw_rad": 0.0},
                "goal_ned_m": [20.0, 0.0], "obstacles": [*walls, building, trunk, canopy]}
    mission = "\n".join([
        "# hil-tests/test_mission_flight.py writes this file (fixture()); do not edit by hand.",
        "start_ned_m = [-20.0, 0.0]",
        "goal_ned_m = [20.0, 0.0]",
        "goal_radius_m = 2.0",
        "max_duration_s = 90.0",
        "[known_map]",
        'scenario = "world.json"',
        "margin_m = 1.0",
        "",
    ])
    return scenario, mission


def write_fixture(folder: Path) -> None:
    scenario, mission = fixture()
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "world.json").write_text(json.dumps(scenario, indent=2) + "\n")
    (folder / "mission.toml").write_text(mission)


def test_committed_fixture_is_what_the_code_writes(tmp_path):
    write_fixture(tmp_path)
    for name in ("world.json", "mission.toml"):
        assert (DATA / name).read_text() == (tmp_path / name).read_text(), f"{DATA / name} drifted: run `python hil-tests/test_mission_flight.py --write`"


def test_mission_flight_reaches_goal_without_collision_and_gcs_sees_replan(start_sitl, tmp_path):
    if not (SHIPPED / "planner.onnx").exists():
        pytest.fail(f"no shipped planner in {SHIPPED}")
    sitl = start_sitl("--lockstep", "--lockstep-timeout-ms", "3000", "--duration", "150", "--scenario", str(DATA / "world.json"))
    cfg = write_config(tmp_path / "flightd.toml", sitl, SHIPPED, avoid_duration_s=0.0, end_action="land")
    out_path, log_path = tmp_path / "flightd.out", tmp_path / "flightd.log"
    with open(out_path, "w") as out, open(log_path, "w") as log:
        fd = spawn([str(flightd_bin()), "fly", "--config", str(cfg), "--mission", str(DATA / "mission.toml"), "--max-wall-s", "900"],
                   stdout=out, stderr=log)
    try:
        gcs = MissionGcs.connect(sitl.gcs_port, timeout=60)
        gcs.pump_until(lambda: fd.poll() is not None, 900, "flightd to finish the mission")
        gcs.pump(1.0)
        code = fd.wait(timeout=10)
    finally:
        end(fd, timeout=10)
        sitl.stop()
    log = log_path.read_text(errors="replace")
    lines = out_path.read_text().strip().splitlines()
    assert code == 0 and lines, f"flightd exit {code}: {log[-4000:]}"
    m = json.loads(lines[-1])["mission"]
    s = sitl.summary()
    texts = [t for t in gcs.texts if t.startswith("flightd:")]
    print(f"mission: goal_reached {m['goal_reached']}, decisions {m['decisions']}, replans {m['replans']}, "
          f"takeovers {m['takeovers']}, fallbacks {m['planner_fallbacks']}, flown {m['flown_path_m']:.1f} m, "
          f"goal distance {m['final_goal_distance_m']:.2f} m, planning_ms {m['planning_ms']}; "
          f"SITL: collisions {s['collisions']}, final {s['final_position_ned_m']}, min clearance {s['min_obstacle_distance_m']}")
    print("GCS saw from flightd:", texts)
    assert m["goal_reached"], (m, log[-4000:])
    assert m["final_goal_distance_m"] <= 2.0, m
    assert s["collisions"] == 0, s
    fn, fe = s["final_position_ned_m"][:2]
    assert ((fn - 20.0) ** 2 + fe ** 2) ** 0.5 <= 3.0, f"landed at {s['final_position_ned_m']}, goal (20, 0)"
    assert m["replans"] >= 1 and len(m["planned_paths_m"]) == m["replans"] + 1, m
    assert any(t.startswith("flightd: re-planned:") for t in texts), texts
    assert any("goal reached" in t for t in texts), texts
    # Each "waypoint I/N reached" came with MISSION_CURRENT seq = I from flightd.
    waypoints = [int(re.match(r"flightd: waypoint (\d+)/\d+ reached", t).group(1)) for t in texts if t.startswith("flightd: waypoint ")]
    assert waypoints and gcs.mission_current == waypoints, (gcs.mission_current, waypoints)
    # Every planned path ends at the goal.
    for p in m["planned_paths_m"]:
        assert p[-1] == [20.0, 0.0], p
    # The avoid phase's ticks allocate nothing between re-plans (re-plans are not counted).
    plain = re.sub(r"\x1b\[[0-9;]*m", "", log)
    steady = re.findall(r"avoid phase steady state.*?ticks=(\d+) allocations=(\d+)", plain)
    assert steady, f"flightd logged no steady-state allocation count: {plain[-3000:]}"
    ticks, allocations = map(int, steady[0])
    assert ticks >= 300 and allocations == 0, f"{allocations} allocations over {ticks} steady-state ticks"
    # Lockstep makes the flight a function of the mission: its fingerprint (everything but wall
    # times) is printed so two runs can be compared.
    fingerprint = hashlib.sha256(json.dumps({k: v for k, v in m.items() if k != "planning_ms"}, sort_keys=True).encode()).hexdigest()[:16]
    print(f"mission fingerprint {fingerprint}; SITL final position {s['final_position_ned_m']}; steady ticks {ticks}")


if __name__ == "__main__":
    if "--write" in sys.argv:
        write_fixture(DATA)
        print(f"wrote {DATA}")
