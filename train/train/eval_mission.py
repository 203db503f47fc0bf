"""``python -m train eval-mission``: semi-known navigation, the paper's title, flown end to end.

Mission ``k`` is ``quadsim.mission(seed_start + k)`` (``nav_core::mission::generate``): the
benchmark world of that seed (family seed % 3), its spawn the start, and a goal 25-50 m away whose
path on the *known* map passes at least one *unknown* obstacle. Held-out missions start at
``quadsim.MISSION_HELD_OUT_SEED_START`` (5,000,000, the default), validation missions at
``MISSION_VALIDATION_SEED_START`` (4,000,000): settings are chosen on validation only.

Three systems fly every mission, from the same start, in the same world:

- ``planner``: the global planner's path on the known map (``flightd plan``, the shipped planner with
  its rules), followed blind: it never sees what the map does not hold;
- ``avoid``: the avoidance policy, steering to the goal bearing (its path is the straight line to
  the goal, re-drawn from where the vehicle is after each take-over);
- ``fused``: the planner's path with the avoidance policy taking over when the camera sees what the
  map lacks, and a re-plan from where the vehicle is once clear.

All three are one arbitration rule, ``quadsim.Navigator`` (``nav_core::mission::Navigator``, the
code ``flightd fly --mission`` flies), given different paths and Q-values; the planner is the
``flightd`` binary itself (``flightd plan --json``), so what is measured here is what flies. The
avoidance pair runs in onnxruntime as ``eval-avoid --onnx`` runs it (the shipped pair by default).

Per system: goal-reached rate, collision rate, time-out rate, time to goal, flown path length
against A* on the full (known + unknown) map, re-plans and take-overs; paired McNemar tests of
fused against each single system. Writes ``table.md``, ``results.json`` (one line per mission and
system) and trajectory PNGs into ``--out`` (default: the repository's ``results/mission``); with
``--json`` the last line is ``{"systems": {"fused": {"goal_rate", "collision_rate", "missions"}, ...}}``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import re
import shutil
from multiprocessing import util as mp_util
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
from tqdm import tqdm

from train import config as cfglib
from train import spec
from train.common import RELEASE_BIN, REPO_ROOT, SHIPPED_MODELS, die_with_parent, write_json
from train.replay import Window
from train.report import paired_outcomes

SYSTEMS = ("fused", "planner", "avoid")
"""the three systems, in table order"""


@dataclass
class EvalMissionConfig:
    """Fly semi-known missions with the planner alone, the avoidance policy alone and the two fused."""

    seed_start: int | None = None
    """first mission seed; default quadsim.MISSION_HELD_OUT_SEED_START (5,000,000); validation: 4,000,000"""
    episodes: int = 300
    """missions (each flown by every system)"""
    systems: str = ",".join(SYSTEMS)
    """comma-separated systems to fly: fused, planner, avoid"""
    onnx: Path | None = None
    """folder with encoder.onnx, avoid_policy.onnx and planner.onnx and their cards; default the shipped onnx-models/"""
    flightd: Path | None = None
    """the flightd binary that plans (flightd plan); default target/release/flightd of this repository"""
    q_tolerance: float | None = None
    """navigator: the policy's actions within this of its best Q are acceptable (None: NavConfig's default)"""
    clear_decisions: int | None = None
    """navigator: decisions in a row with the path action acceptable that end a take-over (None: default)"""
    lookahead_m: float | None = None
    """navigator: pure-pursuit lookahead along the path, m (None: default)"""
    turn_in_place_rad: float | None = None
    """navigator: heading error above which following hovers and turns in place, rad (None: default)"""
    replan_on_clear: Literal["default", "yes", "no"] = "default"
    """navigator: re-plan at every end of a take-over (yes), or only when it left the vehicle off its path (no)"""
    turn_window: Literal["reset", "keep"] = "reset"
    """the policy's feature window while turning in place: reset to the latest frame (as at a flight's start), or keep sliding"""
    max_decisions: int = 500
    """decisions (0.4 s each) before a mission times out"""
    sitl: bool = False
    """fly the fused system with the flightd binary (`flightd fly --mission`) against the SITL (`sitl run --lockstep`)
    instead of in-process; planner and avoid are in-process systems only"""
    keep_flights: bool = False
    """with --sitl: keep each flight's files (the SITL's flight log and summary, flightd's log and summary) in --out/flights/"""
    out: Path | None = None
    """folder for table.md, results.json and the PNGs; default results/mission of this repository"""
    pngs: int = 6
    """trajectory PNGs to draw: the first missions, then every mission the fused system failed, up to this many"""
    workers: int = 1
    """processes flying missions side by side (each with its own models and env)"""
    threads: int = 1
    """onnxruntime threads per worker"""
    json: bool = False
    """print {"systems": {...}} as JSON on the last line"""
    resume: bool = True
    """continue a cut-off run in the same --out from its missions.partial.jsonl"""


def astar_full_m(m: dict) -> float | None:
    """Length of A* on mission ``m``'s full map (known + unknown obstacles, inflated), m: the path-length
    reference; None when the full map closes the goal off."""
    qs = spec.quadsim
    _, full, frame = qs.mission_maps(m["scenario_json"], qs.MISSION_MARGIN_M)
    ref = qs.astar_path_m(full, frame, tuple(m["start_ned_m"]), tuple(m["goal_ned_m"]))
    return None if ref is None else float(ref[1])


class FlightdPlanner:
    """``flightd plan`` on one mission's known map: the shipped planner with its rules, the product's code."""

    def __init__(self, flightd: Path, model: Path, scenario_file: Path, margin_m: float, scratch: Path) -> None:
        self.flightd, self.model, self.scenario_file, self.margin_m, self.scratch = flightd, model, scenario_file, margin_m, scratch
        self.calls, self.seconds = 0, 0.0

    def plan(self, start: Sequence[float], goal: Sequence[float]) -> tuple[list[tuple[float, float]] | None, str]:
        """Waypoints (north, east) m from ``start`` to ``goal``, or None with the reason (the planner did not
        reach the goal, or flightd refused the start, e.g. inside an inflated known obstacle)."""
        cmd = [str(self.flightd), "plan", "--scenario", str(self.scenario_file), "--model", str(self.model),
               "--start", f"{start[0]:.4f}", f"{start[1]:.4f}", "--goal", f"{goal[0]:.4f}", f"{goal[1]:.4f}",
               "--margin-m", str(self.margin_m)]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        if not lines:
            return None, (r.stderr.strip().splitlines() or ["flightd plan printed nothing"])[-1]
        rep = json.loads(lines[-1])
        if not rep.get("reached"):
            return None, f"planner {rep.get('outcome')} after {rep.get('steps')} steps"
        way = [tuple(map(float, w)) for w in rep["waypoints_ned_m"]]
        if np.hypot(way[-1][0] - goal[0], way[-1][1] - goal[1]) > 1e-3:  # the lattice stops within its goal radius
            way.append((float(goal[0]), float(goal[1])))
        return way, "ok"

    def replan(self, start: Sequence[float], goal: Sequence[float], known, frame) -> tuple[list[tuple[float, float]] | None, bool]:
        """A re-plan as ``flightd fly --mission`` makes it (``MissionPlanner::plan_from``): the learned planner,
        else A* on the same known map (``known``, ``frame``: ``quadsim.mission_maps``). Returns (waypoints, or
        None when neither reaches the goal or the start is refused; whether A* was flown)."""
        way, _ = self.plan(start, goal)
        if way is not None:
            return way, False
        ref = spec.quadsim.astar_path_m(known, frame, tuple(start), tuple(goal))
        return (None, False) if ref is None else (ref[0], True)


_W: dict = {}
"""this process's models, env and settings"""


def _pool_init(cfg: EvalMissionConfig) -> None:
    die_with_parent()
    _init(cfg)


def _init(cfg: EvalMissionConfig) -> None:
    from train.eval_avoid import OnnxAvoid

    folder = Path(cfg.onnx or SHIPPED_MODELS)
    flightd = Path(cfg.flightd or RELEASE_BIN / "flightd")
    if not flightd.exists():
        raise FileNotFoundError(f"{flightd}: no flightd binary (build it with `bash scripts/setup.sh` or pass --flightd)")
    planner = folder / "planner.onnx"
    if not planner.exists():
        raise FileNotFoundError(f"--onnx {folder}: no planner.onnx there")
    scratch = Path(tempfile.mkdtemp(prefix="eval-mission-"))
    # The planner's scenario files and PNGs, the SITL flights' files: removed when this process ends (a pool
    # worker runs multiprocessing's finalizers, not atexit, when the pool is closed and joined).
    mp_util.Finalize(None, shutil.rmtree, args=(str(scratch), True), exitpriority=0)
    env = spec.quadsim.AvoidEnv(None, spec.quadsim.DECISION_INTERVAL_S, 1.5, 10**9, 10.0, False)
    _W.update(cfg=cfg, policy=OnnxAvoid(folder, cfg.threads), env=env, flightd=flightd, planner=planner, scratch=scratch)


def _yes_no(v: str) -> bool | None:
    return None if v == "default" else v == "yes"


def _close() -> None:
    """Removes this process's scratch folder and forgets its models (the in-process run's end)."""
    if "scratch" in _W:
        shutil.rmtree(_W["scratch"], ignore_errors=True)
    _W.clear()


def _navigator(cfg: EvalMissionConfig, goal, path):
    return spec.quadsim.Navigator(tuple(goal), [tuple(p) for p in path], q_tolerance=cfg.q_tolerance,
                                  lookahead_m=cfg.lookahead_m, clear_decisions=cfg.clear_decisions, turn_in_place_rad=cfg.turn_in_place_rad,
                                  replan_on_clear=_yes_no(cfg.replan_on_clear))


def fly_mission(seed: int) -> dict:
    """Every system of ``_W['cfg']`` on mission ``seed``: a dict with the mission's facts and one record per system."""
    qs, cfg, w = spec.quadsim, _W["cfg"], _W
    m = qs.mission(seed)
    if m is None:
        return {"seed": seed, "skipped": "no mission in this world"}
    scenario_file = w["scratch"] / f"mission-{seed}.json"
    scenario_file.write_text(m["scenario_json"])
    known, _, frame = qs.mission_maps(m["scenario_json"], qs.MISSION_MARGIN_M)
    start, goal = tuple(m["start_ned_m"]), tuple(m["goal_ned_m"])
    planner = FlightdPlanner(w["flightd"], w["planner"], scenario_file, qs.MISSION_MARGIN_M, w["scratch"])
    initial, why = planner.plan(start, goal)
    fallback = initial is None
    if fallback:  # the learned planner did not reach the goal: fly the known-map A* path (flightd does the same)
        ref = qs.astar_path_m(known, frame, start, goal)
        initial = ref[0] if ref is not None else [start, goal]
    astar_full = astar_full_m(m)
    out = {"seed": seed, "family": m["family"], "start_ned_m": list(start), "goal_ned_m": list(goal),
           "unknown_on_path": m["unknown_on_path"], "astar_full_m": astar_full, "planner_fallback": fallback,
           "planner_fallback_reason": None if not fallback else why, "initial_path": [list(p) for p in initial], "systems": {}}
    for system in [s.strip() for s in cfg.systems.split(",") if s.strip()]:
        out["systems"][system] = _fly_system(system, seed, start, goal, initial, planner, (known, frame))
    out["planner_calls"], out["planner_s"] = planner.calls, round(planner.seconds, 3)
    scenario_file.unlink(missing_ok=True)
    return out


def _fly_system(system: str, seed: int, start, goal, initial, planner: FlightdPlanner, known_map) -> dict:
    cfg, env, pol = _W["cfg"], _W["env"], _W["policy"]
    path = [start, goal] if system == "avoid" else list(initial)
    nav = _navigator(cfg, goal, path)
    frame = env.reset(seed)
    window = Window(spec.WINDOW)
    use_camera = system != "planner"
    reset_after_turn = cfg.turn_window == "reset"
    if use_camera:
        window.reset(pol.encode(frame))
    track = [list(start)]
    modes: list[str] = []
    gaps: list[float] = []
    events: dict[str, int] = {}
    replans_refused, replan_fallbacks, t0 = 0, 0, time.perf_counter()
    reached = collided = False
    decisions = 0
    info = env.info()
    while decisions < cfg.max_decisions:
        pos = (float(info["position_ned"][0]), float(info["position_ned"][1]))
        q = pol.q(window.array()).astype(np.float32).tolist() if use_camera else None
        d = nav.decide(pos, float(info["yaw_rad"]), q)
        modes.append("T" if d["turn_in_place"] else ("A" if d["mode"] == "avoid" else "F"))
        if q is not None:
            gaps.append(round(max(q) - q[d["path_action"]], 3))
        if d["event"]:
            events[d["event"]] = events.get(d["event"], 0) + 1
        if d["event"] == "goal_reached":
            reached = True
            break
        if d["replan"]:
            if system == "avoid":
                nav.set_path([pos, goal])
            else:
                new, fell_back = planner.replan(pos, goal, *known_map)
                replan_fallbacks += fell_back
                if new is None:
                    replans_refused += 1
                else:
                    nav.set_path([pos] + new[1:])
        if d["turn_in_place"]:
            frame, _, terminated, _, info = env.step_command(float(d["forward_mps"]), float(d["yaw_rate_rps"]))
        else:
            frame, _, terminated, _, info = env.step(int(d["action"]))
        decisions += 1
        track.append([round(float(info["position_ned"][0]), 3), round(float(info["position_ned"][1]), 3)])
        if use_camera:
            # Turning in place, the window holds the latest frame only (padded, as at a flight's start):
            # the policy never saw a window of hover-turn frames in training.
            if d["turn_in_place"] and reset_after_turn:
                window.reset(pol.encode(frame))
            else:
                window.push(pol.encode(frame))
        if terminated or info.get("collision"):
            collided = True
            break
    flown = float(np.sum(np.hypot(*np.diff(np.array(track), axis=0).T))) if len(track) > 1 else 0.0
    replans, takeovers = nav.counts()
    return {"goal_reached": reached, "collision": collided, "timeout": not (reached or collided), "decisions": decisions,
            "time_s": round(decisions * spec.quadsim.DECISION_INTERVAL_S, 2), "path_m": round(flown, 2),
            "replans": replans, "replans_refused": replans_refused, "replan_fallbacks": replan_fallbacks, "takeovers": takeovers,
            "events": events, "wall_s": round(time.perf_counter() - t0, 2), "track": track,
            "modes": "".join(modes), "q_gaps": gaps}


def fly_sitl(seed: int, models: Path, work: Path, max_decisions: int, timeout_s: float = 1200.0) -> dict:
    """Mission ``seed`` flown by ``flightd fly --mission`` against ``sitl run --lockstep --scenario`` (the
    binaries of target/release): the mission's facts and a ``systems["fused"]`` record like the in-process
    one, from flightd's summary (its ``mission`` object) and the SITL's verdict (collisions, flight log).
    Processes run in their own process groups (hil-tests/conftest.py's ``spawn``/``end``) and are gone on return."""
    import csv
    import sys

    sys.path.insert(0, str(REPO_ROOT / "hil-tests"))
    from conftest import Sitl, end, free_tcp_port, free_udp_port, spawn  # the hil-tests' process helpers
    from test_flightd import write_config

    qs = spec.quadsim
    m = qs.mission(seed)
    if m is None:
        return {"seed": seed, "skipped": "no mission in this world"}
    sitl_bin, flightd_bin = RELEASE_BIN / "sitl", RELEASE_BIN / "flightd"
    for b in (sitl_bin, flightd_bin):
        if not b.exists():
            raise FileNotFoundError(f"{b}: missing (build it with `bash scripts/setup.sh`)")
    work.mkdir(parents=True, exist_ok=True)
    world, mission = work / "world.json", work / "mission.toml"
    world.write_text(m["scenario_json"])
    # flightd's mission phase ends (lands) after max_decisions' worth of time, as the in-process
    # harness stops; the SITL's run is 40 s longer, for the take-off and the landing.
    toml, n = re.subn(r"(?m)^max_duration_s = .*$", f"max_duration_s = {max_decisions * float(qs.DECISION_INTERVAL_S):.1f}", qs.mission_toml(seed, world.name))
    if n != 1:
        raise RuntimeError(f"quadsim.mission_toml({seed}) wrote {n} max_duration_s lines, expected 1")
    mission.write_text(toml)
    off, gcs, cam = free_udp_port(), free_udp_port(), free_tcp_port()
    duration = max_decisions * float(qs.DECISION_INTERVAL_S) + 40.0
    cmd = [str(sitl_bin), "run", "--lockstep", "--lockstep-timeout-ms", "3000", "--duration", str(duration), "--scenario", str(world),
           "--offboard-port", str(off), "--gcs-port", str(gcs), "--offboard-local-port", "0", "--gcs-local-port", "0",
           "--camera-port", str(cam), "--out", str(work / "sitl")]
    t0 = time.perf_counter()
    rc, mrec = None, None
    with open(work / "sitl.stderr", "w") as se, open(work / "flightd.out", "w") as fo, open(work / "flightd.log", "w") as fl:
        sitl = Sitl(spawn(cmd, stdout=subprocess.DEVNULL, stderr=se), work / "sitl", off, gcs, cam, work / "sitl.stderr")
        fd = None
        try:
            cfg = write_config(work / "flightd.toml", sitl, models, avoid_duration_s=0.0, end_action="land")
            fd = spawn([str(flightd_bin), "fly", "--config", str(cfg), "--mission", str(mission), "--max-wall-s", str(timeout_s - 15.0)],
                       stdout=fo, stderr=fl)
            # Until flightd exits; if the SITL's run ends first (flightd would wait for its lost
            # autopilot until --max-wall-s), flightd gets 10 s more.
            deadline = time.monotonic() + timeout_s
            while rc is None and time.monotonic() < deadline:
                try:
                    rc = fd.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    if sitl.proc.poll() is not None:
                        deadline = min(deadline, time.monotonic() + 10.0)
        finally:
            end(fd, timeout=5)
            sitl.stop()
    lines = [ln for ln in (work / "flightd.out").read_text().splitlines() if ln.startswith("{")]
    if lines:
        mrec = json.loads(lines[-1]).get("mission")
    summary = json.loads((work / "sitl" / "summary.json").read_text()) if (work / "sitl" / "summary.json").exists() else {}
    rows = list(csv.DictReader((work / "sitl" / "flight_log.csv").open())) if (work / "sitl" / "flight_log.csv").exists() else []
    track = [[round(float(r["x_m"]), 3), round(float(r["y_m"]), 3)] for r in rows[::24]]  # every 0.4 s of the 60 Hz log
    collided = bool(summary.get("collisions"))
    reached = bool(mrec and mrec.get("goal_reached")) and not collided
    path = mrec.get("planned_paths_m", [[m["start_ned_m"], m["goal_ned_m"]]])[0] if mrec else [m["start_ned_m"], m["goal_ned_m"]]
    rec = {"goal_reached": reached, "collision": collided, "timeout": not (reached or collided),
           "decisions": (mrec or {}).get("decisions", 0), "time_s": round((mrec or {}).get("decisions", 0) * float(qs.DECISION_INTERVAL_S), 2),
           "path_m": round(float((mrec or {}).get("flown_path_m", 0.0)), 2), "replans": (mrec or {}).get("replans", 0),
           "takeovers": (mrec or {}).get("takeovers", 0), "planner_fallbacks": (mrec or {}).get("planner_fallbacks", 0),
           "final_goal_distance_m": (mrec or {}).get("final_goal_distance_m"), "flightd_rc": rc, "wall_s": round(time.perf_counter() - t0, 1),
           "track": track, "sitl_min_obstacle_m": summary.get("min_obstacle_distance_m")}
    if not reached and not collided:
        rec["flightd_log_tail"] = (work / "flightd.log").read_text(errors="replace")[-3000:]
    return {"seed": seed, "family": m["family"], "start_ned_m": list(m["start_ned_m"]), "goal_ned_m": list(m["goal_ned_m"]),
            "unknown_on_path": m["unknown_on_path"], "astar_full_m": astar_full_m(m), "planner_fallback": bool(rec["planner_fallbacks"]),
            "initial_path": path, "systems": {"fused": rec}}


def _fly_many(seeds: Sequence[int]) -> list[dict]:
    cfg = _W["cfg"]
    if cfg.sitl:
        keep = Path(cfg.out or REPO_ROOT / "results" / "mission") / "flights"
        return [fly_sitl(int(s), Path(cfg.onnx or SHIPPED_MODELS).resolve(), (keep if cfg.keep_flights else _W["scratch"]) / f"sitl-{s}",
                         cfg.max_decisions) for s in seeds]
    return [fly_mission(int(s)) for s in seeds]


def summarise(missions: Sequence[dict], systems: Sequence[str]) -> dict:
    """Per system: missions, goal/collision/timeout rates, mean time to goal and path ratio to A* (full map)
    over the missions it reached; fused vs each other system paired (McNemar on goal reached)."""
    flown = [m for m in missions if "systems" in m]
    res: dict = {}
    for s in systems:
        recs = [(m, m["systems"][s]) for m in flown if s in m["systems"]]
        n = len(recs)
        reached = [(m, r) for m, r in recs if r["goal_reached"]]
        ratios = [r["path_m"] / m["astar_full_m"] for m, r in reached if m.get("astar_full_m")]
        res[s] = {"missions": n,
                  "goal_rate": sum(r["goal_reached"] for _, r in recs) / n if n else None,
                  "collision_rate": sum(r["collision"] for _, r in recs) / n if n else None,
                  "timeout_rate": sum(r["timeout"] for _, r in recs) / n if n else None,
                  "time_to_goal_s": float(np.mean([r["time_s"] for _, r in reached])) if reached else None,
                  "path_ratio_astar_full": float(np.mean(ratios)) if ratios else None,
                  "path_ratio_astar_full_p90": float(np.percentile(ratios, 90)) if ratios else None,
                  "replans_per_mission": float(np.mean([r["replans"] for _, r in recs])) if n else None,
                  "takeovers_per_mission": float(np.mean([r["takeovers"] for _, r in recs])) if n else None}
    paired = {}
    if "fused" in systems:
        for s in systems:
            if s == "fused":
                continue
            a = [{"seed": m["seed"], "success": m["systems"]["fused"]["goal_reached"]} for m in flown if {"fused", s} <= set(m["systems"])]
            b = [{"seed": m["seed"], "success": m["systems"][s]["goal_reached"]} for m in flown if {"fused", s} <= set(m["systems"])]
            if a:
                paired[f"fused_vs_{s}"] = paired_outcomes(a, b)
    return {"systems": res, "paired": paired}


def table(summary: dict, header: dict) -> str:
    fmt = lambda x, d=3: "-" if x is None else f"{x:.{d}f}"  # noqa: E731
    lines = [f"# Semi-known missions: {header['missions']} missions, seeds {header['seed_start']}..{header['seed_start'] + header['episodes'] - 1}, {header['harness']}", "",
             "| system | missions | goal reached | collisions | time-outs | time to goal (s) | path / A* full map | p90 | re-plans | take-overs |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s, r in summary["systems"].items():
        lines.append(f"| {s} | {r['missions']} | {fmt(r['goal_rate'])} | {fmt(r['collision_rate'])} | {fmt(r['timeout_rate'])} | "
                     f"{fmt(r['time_to_goal_s'], 1)} | {fmt(r['path_ratio_astar_full'])} | {fmt(r['path_ratio_astar_full_p90'])} | "
                     f"{fmt(r['replans_per_mission'], 2)} | {fmt(r['takeovers_per_mission'], 2)} |")
    if summary["paired"]:
        lines += ["", "Paired on the same missions (goal reached; McNemar exact two-sided):", ""]
        for k, p in summary["paired"].items():
            lines.append(f"- {k}: only fused {p['only_a']}, only the other {p['only_b']}, both {p['both']}, neither {p['neither']}, p = {p['mcnemar_p']:.3g}")
    lines += ["", f"Path length: flown (sampled every decision, 0.4 s) over A* on the full map's 12-heading lattice (every obstacle "
              f"inflated by {header['margin_m']} m), over the missions each system reached. Models: {header['models']}. "
              f"Planner fallbacks to the known-map A* (the learned planner did not reach the goal at the start): {header['planner_fallbacks']}."]
    return "\n".join(lines) + "\n"


def draw(mission: dict, out: Path) -> Path:
    """The mission's world from above: known obstacles grey, unknown green, the initial planned path dashed,
    each system's flown track, start and goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    sc = json.loads(spec.quadsim.mission(int(mission["seed"]))["scenario_json"])
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    for o in sc["obstacles"]:
        fp, known = o["footprint"], o["known"]
        if o["kind"] == "canopy":
            continue
        colour = "0.45" if known else "tab:green"
        if fp["shape"] == "circle":
            ax.add_patch(Circle((fp["y"], fp["x"]), fp["r"], color=colour, alpha=0.8))
        else:
            c, s = np.cos(fp["yaw"]), np.sin(fp["yaw"])
            pts = [(fp["x"] + c * dx - s * dy, fp["y"] + s * dx + c * dy) for dx, dy in
                   [(-fp["hx"], -fp["hy"]), (fp["hx"], -fp["hy"]), (fp["hx"], fp["hy"]), (-fp["hx"], fp["hy"])]]
            ax.add_patch(Polygon([(e, n) for n, e in pts], color=colour, alpha=0.8))
    p = np.array(mission["initial_path"])
    ax.plot(p[:, 1], p[:, 0], "k--", lw=1, label="planned (known map)")
    colours = {"fused": "tab:blue", "planner": "tab:orange", "avoid": "tab:purple"}
    for s, r in mission["systems"].items():
        t = np.array(r["track"])
        end = "goal" if r["goal_reached"] else ("collision" if r["collision"] else "time-out")
        ax.plot(t[:, 1], t[:, 0], color=colours.get(s, "k"), lw=1.5, label=f"{s}: {end}")
        if r["collision"]:
            ax.plot(t[-1, 1], t[-1, 0], "x", color=colours.get(s, "k"), ms=10, mew=2)
    ax.plot(mission["start_ned_m"][1], mission["start_ned_m"][0], "ko", ms=7)
    ax.plot(mission["goal_ned_m"][1], mission["goal_ned_m"][0], "r*", ms=14)
    h = sc["half_extent_m"]
    ax.set_xlim(-h - 1, h + 1)
    ax.set_ylim(-h - 1, h + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"mission {mission['seed']} ({mission['family']})")
    ax.legend(loc="upper right", fontsize=7)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def evaluate(cfg: EvalMissionConfig) -> dict:
    qs = spec.quadsim
    systems = [s.strip() for s in cfg.systems.split(",") if s.strip()]
    bad = [s for s in systems if s not in SYSTEMS]
    if bad or not systems:
        raise ValueError(f"--systems {cfg.systems!r}: use a comma-separated subset of {', '.join(SYSTEMS)}")
    if cfg.episodes < 1:
        raise ValueError(f"--episodes {cfg.episodes}: fly at least one mission")
    seed_start = int(qs.MISSION_HELD_OUT_SEED_START if cfg.seed_start is None else cfg.seed_start)
    if cfg.sitl:
        systems = ["fused"]  # the SITL flies what flightd flies: the fused system
        tuned = {k: v for k, v in {"q_tolerance": cfg.q_tolerance, "clear_decisions": cfg.clear_decisions, "lookahead_m": cfg.lookahead_m,
                                  "turn_in_place_rad": cfg.turn_in_place_rad}.items() if v is not None}
        if tuned or cfg.replan_on_clear != "default" or cfg.turn_window != "reset":
            raise ValueError(f"--sitl flies flightd, which flies nav_core's NavConfig defaults: drop {sorted(tuned) or 'the navigator flags'}")
    out = Path(cfg.out or REPO_ROOT / "results" / "mission")
    out.mkdir(parents=True, exist_ok=True)
    header = {"seed_start": seed_start, "episodes": cfg.episodes, "systems": systems, "harness": "sitl" if cfg.sitl else "in-process", "q_tolerance": cfg.q_tolerance,
              "clear_decisions": cfg.clear_decisions, "lookahead_m": cfg.lookahead_m, "turn_in_place_rad": cfg.turn_in_place_rad, "replan_on_clear": cfg.replan_on_clear, "turn_window": cfg.turn_window, "max_decisions": cfg.max_decisions,
              "models": str(Path(cfg.onnx or SHIPPED_MODELS).name)}
    from train.common import git_commit

    started = git_commit()  # the code this run flies: recorded at its start (a long run outlives commits)
    partial = out / "missions.partial.jsonl"
    done: dict[int, dict] = {}
    if cfg.resume and partial.exists():
        lines = partial.read_text().splitlines()
        if lines and json.loads(lines[0]) == header:
            for ln in lines[1:]:
                try:
                    rec = json.loads(ln)
                except json.JSONDecodeError:
                    break  # a line cut off mid-write: fly that mission again
                done[int(rec["seed"])] = rec
    if not done:
        partial.write_text(json.dumps(header) + "\n")
    todo = [s for s in range(seed_start, seed_start + cfg.episodes) if s not in done]
    chunks = [todo[i:i + 2] for i in range(0, len(todo), 2)]
    t0 = time.perf_counter()
    with tqdm(total=cfg.episodes, initial=len(done), desc="missions", unit="mission") as bar:
        def landed(recs: list[dict]) -> None:
            with partial.open("a") as f:
                for r in recs:
                    done[int(r["seed"])] = r
                    f.write(json.dumps(r) + "\n")
            bar.update(len(recs))
        if cfg.workers <= 1:
            _init(cfg)
            try:
                for c in chunks:
                    landed(_fly_many(c))
            finally:
                _close()
        else:
            with mp.get_context("spawn").Pool(cfg.workers, initializer=_pool_init, initargs=(cfg,)) as pool:
                for recs in pool.imap(_fly_many, chunks):
                    landed(recs)
                pool.close()
                pool.join()
    missions = [done[s] for s in sorted(done) if seed_start <= s < seed_start + cfg.episodes]
    summary = summarise(missions, systems)
    import sys

    header.update(command=["python", "-m", "train", *sys.argv[1:]] if sys.argv and sys.argv[0].endswith("__main__.py") else None,
                  git=started, missions=sum("systems" in m for m in missions), margin_m=float(qs.MISSION_MARGIN_M),
                  planner_fallbacks=sum(bool(m.get("planner_fallback")) for m in missions), wall_s=round(time.perf_counter() - t0, 1),
                  navigator=_navigator(cfg, (0.0, 1.0), [(0.0, 0.0), (0.0, 1.0)]).config())
    (out / "table.md").write_text(table(summary, header))
    flown = [m for m in missions if "systems" in m]
    picks = flown[: max(cfg.pngs // 2, 1)] + [m for m in flown if "fused" in m["systems"] and not m["systems"]["fused"]["goal_reached"]]
    pngs = []
    for m in picks[: cfg.pngs]:
        if m["seed"] not in [p[0] for p in pngs]:
            pngs.append((m["seed"], draw(m, out / f"mission_{m['seed']}.png").name))
    write_json(out / "results.json", {**header, **summary, "pngs": [p[1] for p in pngs], "missions": missions})
    partial.unlink(missing_ok=True)
    return {"out": str(out), **summary}


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EvalMissionConfig, argv, prog="python -m train eval-mission")
    result = evaluate(cfg)
    print((Path(result["out"]) / "table.md").read_text())
    if cfg.json:
        print(json.dumps({"systems": {s: {"goal_rate": r["goal_rate"], "collision_rate": r["collision_rate"], "missions": r["missions"],
                                          "path_ratio_astar_full": r["path_ratio_astar_full"]} for s, r in result["systems"].items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
