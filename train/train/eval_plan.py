"""``python -m train eval-plan``: a planner on held-out maps (4.1.2, Table 6, Figs. 9 and 10).

Map ``k`` uses seed ``seed_start + k`` (the env's evaluation range by default). The policy steps
greedily (eq. 6) for up to 100 steps; SR(n) is the fraction of maps whose goal was reached within
n steps, AS the mean step count of the successful ones (within 100), and the A* ratio the mean of
steps / A*-optimal steps (``info["astar_steps"]``) over successes. Baselines: ``random``, and
``astar`` / ``rrt`` from ``quadsim`` (their action lists are replayed in the env, so every
policy is scored by the same transition function). Writes ``table.md`` (Table 6 with the paper's
rows), ``results.json``, ``paths.png`` (Fig. 10 style) and, for a trained run,
``learning_curve.png``; ``--json`` prints ``{"sr30","sr50","sr100","avg_steps","astar_ratio"}`` last.
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
from tqdm import tqdm

from train import config as cfglib
from train import networks, plan_fly, simenv, spec
from train.common import RELEASE_BIN, SHIPPED_MODELS, load_checkpoint, seed_everything, write_json
from train.report import learning_curve_png, table_6

MAX_STEPS = 100
SR_AT = (30, 50, 100)
RULE_LABELS = {"all": " + rules", "mask-goal": " + mask + goal step", "mask": " + mask", "none": ""}
"""what a network row's policy name says about its known-map rules (train.plan_fly.RULES)"""
MIRROR_LABEL = ", mirror average"
"""what a network row's policy name says when its scores are averaged over the map's mirror images"""


def flightd_backend() -> str:
    """The inference backend `flightd plan` runs on: `$FLIGHTD_BACKEND`, else flightd's default, the arena."""
    return os.environ.get("FLIGHTD_BACKEND") or "arena"


def flightd_plan_label(threads: int) -> str:
    """How `plan_ms_backend` names a `--policy flightd` row's plan times: backend and `flightd plan --threads`."""
    return f"{flightd_backend()}, {threads} thread(s) (flightd plan)"


@dataclass
class EvalPlanConfig:
    """Evaluate a planner (or the random/A*/RRT baselines) on held-out maps."""

    checkpoint: Path | None = None
    """planner checkpoint (runs/<run>/checkpoint.pt or the run folder); needed for --policy checkpoint"""
    policy: Literal["checkpoint", "flightd", "random", "astar", "rrt"] = "checkpoint"
    """what plans: the trained network (torch), the exported one in Rust (`flightd plan`, tract,
    on each map written as a PNG; its headings are replayed in the env), or a Table 6 baseline"""
    model: Path = SHIPPED_MODELS / "planner_stream.onnx"
    """planner ONNX (card beside it) for --policy flightd: the streaming form (flightd's default) or
    the window graph planner.onnx, the same Q"""
    flightd: Path = RELEASE_BIN / "flightd"
    """flightd binary for --policy flightd (`cargo build --release -p firmware-runtime`)"""
    episodes: int = 1000
    """held-out maps"""
    seed_start: int | None = None
    """first map seed; default the env's evaluation range (train.envs.EVAL_SEED_START)"""
    env_id: str = "QuadPlan-v0"
    """Gymnasium env id (tests substitute a fake with the same API)"""
    out: Path | None = None
    """folder for table.md, results.json and PNGs; default <run>/eval or runs/eval-plan__<policy>"""
    plots: int = 6
    """paths to draw into paths.png (Fig. 10 has 6)"""
    compare: str = ""
    """comma-separated other run folders whose curve.csv join the learning-curve plot (Fig. 9)"""
    seed: int = 0
    """seed for the random baseline and RRT"""
    json: bool = False
    """print {"sr30","sr50","sr100","avg_steps","astar_ratio"} as JSON on the last line"""
    threads: int = 1
    """torch CPU threads; with `--policy flightd`, `flightd plan --threads` (the planner network's threads)"""
    rules: Literal["all", "mask-goal", "mask", "none"] = "all"
    """network policies' known-map rules, as `flightd plan --rules`: all (default) = never step
    into a known obstacle, take a step that reaches the goal, leave a loop for a position not
    yet flown; mask-goal = the first two; mask = the obstacle mask alone; none = the raw argmax
    (the paper's policy)"""
    mirror: bool = True
    """score a checkpoint's network on the map window and its three mirror images and average
    (``networks.MirrorAveraged``, what export ships by default); --no-mirror scores the window
    alone. --policy flightd takes this from the model's card"""
    vs: Path | None = None
    """another eval-plan run's results.json (same --seed-start, e.g. RRT's): draw both policies'
    paths on the same maps into vs.png (Fig. 11 style), and pair the two map by map (SR30,
    McNemar's exact p: ``paired_vs`` in results.json)"""
    batch: int = 64
    """maps flown per forward pass by a checkpoint policy (train.plan_fly)"""
    merge: str = ""
    """comma-separated results.json files of other eval-plan runs whose rows join table.md
    (one Table 6 with every policy)"""


def _rc(p) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def occupancy(obs: np.ndarray) -> np.ndarray:
    """The obstacle channel of a planner observation as a uint8 0/1 grid [120, 160]."""
    return (np.asarray(obs)[0] > 0.5).astype(np.uint8)


def _classical(policy: str, env, obs, info, seed: int) -> list[int] | None:
    """quadsim's A* or RRT action list on the env's known-obstacle map, from (row, col) px floats."""
    qs = simenv.quadsim()
    occ = plan_fly.occupancy_of(env, obs)
    start = (float(info["position_px"][0]), float(info["position_px"][1]))
    goal = (float(info["goal_px"][0]), float(info["goal_px"][1]))
    if policy == "astar":
        path = qs.astar(occ, start, goal)
    else:
        path = qs.rrt(occ, start, goal, seed)
    return None if path is None else [int(a) for a in path]


def _flightd_plan(cfg: EvalPlanConfig, env, obs, info, scratch: Path) -> tuple[list[int], float, dict[str, int]]:
    """``flightd plan`` on this map (a PNG of the env's occupancy at 1 m per px, the map's
    north-west corner at the NED origin, so NED (north, east) = (-row, col) m, exact in f32,
    and nine significant digits carry the env's f32 positions bit for bit): the headings it
    chose, the planner network's tract time, s (model load excluded), and its overrides by rule."""
    from PIL import Image

    occ = plan_fly.occupancy_of(env, obs)
    png = scratch / "map.png"
    Image.fromarray(np.where(occ > 0, 0, 255).astype(np.uint8), mode="L").save(png)
    ned = lambda p: [format(-float(np.float32(p[0])), ".9g"), format(float(np.float32(p[1])), ".9g")]  # noqa: E731
    cmd = [str(cfg.flightd), "plan", "--map", str(png), "--m-per-px", "1", "--centre", "-60", "80", "--start", *ned(info["position_px"]),
           "--goal", *ned(info["goal_px"]), "--model", str(cfg.model), "--max-steps", str(MAX_STEPS), "--png", str(scratch / "path.png"), "--rules", cfg.rules,
           "--threads", str(cfg.threads)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"flightd plan printed no JSON (exit {run.returncode}): {' '.join(cmd)}\n{run.stderr[-2000:]}")
    report = json.loads(lines[-1])
    return [int(h) for h in report["headings"]], float(report["planning_ms"]) / 1000.0, {c: int(report[f"{c}_overrides"]) for c in plan_fly.CHOOSERS}


def evaluate(cfg: EvalPlanConfig) -> dict:
    seed_everything(cfg.seed, cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    if cfg.episodes <= 0:
        raise ValueError("--episodes must be positive")
    seed_start = cfg.seed_start if cfg.seed_start is not None else simenv.eval_seed_start()
    net, ckpt = None, None
    if cfg.policy == "checkpoint":
        if cfg.checkpoint is None:
            raise ValueError("--policy checkpoint needs --checkpoint runs/<run>/checkpoint.pt (from `python -m train plan`)")
        ckpt = load_checkpoint(cfg.checkpoint)
        if ckpt.get("kind") != "planner":
            raise ValueError(f"{cfg.checkpoint}: a {ckpt.get('kind')!r} checkpoint, not a planner")
        net = networks.make_planner_net(ckpt["algo"])
        net.load_state_dict(ckpt["model"])
        net = (networks.MirrorAveraged(net) if cfg.mirror else net).eval()
    mirror = cfg.mirror if cfg.policy == "checkpoint" else None
    if cfg.policy == "flightd":
        for f, fix in ((cfg.flightd, "build it: cargo build --release -p firmware-runtime"), (cfg.model, "export one: python -m train export")):
            if not Path(f).exists():
                raise FileNotFoundError(f"{f}: not found ({fix})")
        card = json.loads(Path(cfg.model).with_suffix(".card.json").read_text())
        mirror = bool(card.get("mirror_average", False))
        label = f"{str(card.get('algo', 'planner')).upper()} (flightd plan, {flightd_backend()}{', streaming' if card.get('kind') == 'planner_stream' else ''})"
    else:
        label = ckpt["algo"].upper() if ckpt else {"random": "Random", "astar": "A*", "rrt": "RRT"}[cfg.policy]
    if mirror:
        label += MIRROR_LABEL
    if cfg.policy in ("checkpoint", "flightd") and cfg.rules != "none":
        label += RULE_LABELS[cfg.rules]
    scratch = Path(tempfile.mkdtemp(prefix="eval-plan-flightd-")) if cfg.policy == "flightd" else None
    env = simenv.make(cfg.env_id)
    plan_s: list[float] = []
    steps_to_goal: list[int | None] = []
    final_px: list[list[float]] = []
    ratios: list[float] = []
    drawn = []
    overrides: Counter[str] = Counter()
    flown = plan_fly.fly(net, range(seed_start, seed_start + cfg.episodes), MAX_STEPS, cfg.rules, cfg.env_id, cfg.batch) if net is not None else None
    for k in tqdm(range(cfg.episodes), desc=f"eval-plan {label}", unit="map", mininterval=2.0, disable=flown is not None):
        obs, info = env.reset(seed=seed_start + k)
        first_obs, astar_steps = obs, info.get("astar_steps")
        path = [_rc(info["position_px"])]
        t0 = time.perf_counter()
        plan = _classical(cfg.policy, env, obs, info, cfg.seed + k) if cfg.policy in ("astar", "rrt") else None
        plan_s.append(time.perf_counter() - t0)
        if cfg.policy == "flightd":
            plan, plan_s[-1], n = _flightd_plan(cfg, env, obs, info, scratch)
            overrides.update(n)
        reached, steps = None, 0
        if flown is not None:  # the network flew every map already (plan_fly, batched)
            rec = flown[k]
            plan_s[-1] = rec["net_s"]
            overrides.update(rec["overrides"])
            steps, reached = rec["steps"], (rec["steps"] if rec["success"] else None)
            path = [_rc(p) for p in rec["path_px"]]
            info = {"position_px": rec["path_px"][-1], "goal_px": info["goal_px"]}
        while flown is None and steps < MAX_STEPS:
            if cfg.policy == "random":
                a = int(rng.integers(spec.PLAN_N_ACTIONS))
            else:
                if plan is None or steps >= len(plan):
                    break
                a = plan[steps]
            obs, _, terminated, truncated, info = env.step(a)
            steps += 1
            path.append(_rc(info["position_px"]))
            if info.get("success", False):
                reached = steps
                break
            if terminated or truncated:
                break
        steps_to_goal.append(reached)
        final_px.append([round(float(info["position_px"][0]), 3), round(float(info["position_px"][1]), 3)])
        if reached is not None and astar_steps:
            ratios.append(reached / float(astar_steps))
        if len(drawn) < cfg.plots:
            drawn.append((occupancy(first_obs), path, _rc(info["goal_px"]), reached))
    env.close()
    if scratch is not None:
        shutil.rmtree(scratch, ignore_errors=True)
    ok = [s for s in steps_to_goal if s is not None]
    result = {
        "policy": label,
        "episodes": cfg.episodes,
        "seed_start": seed_start,
        **{f"sr{n}": sum(1 for s in ok if s <= n) / cfg.episodes for n in SR_AT},
        "avg_steps": float(np.mean(ok)) if ok else None,
        "astar_ratio": float(np.mean(ratios)) if ratios else None,
        "plan_ms_median": float(1000.0 * np.median(plan_s)) if cfg.policy != "random" else None,
        "plan_ms_backend": {"checkpoint": f"torch ({cfg.threads} thread(s), {cfg.batch} maps per forward pass, per-map share)", "flightd": flightd_plan_label(cfg.threads), "astar": "Rust", "rrt": "Rust", "random": None}[cfg.policy],
        "checkpoint": str(cfg.checkpoint) if ckpt else None,
        "training_steps": ckpt.get("step") if ckpt else None,
        "rules": cfg.rules if cfg.policy in ("checkpoint", "flightd") else None,
        "mirror_average": mirror,
        "masked": cfg.rules != "none" if cfg.policy in ("checkpoint", "flightd") else None,
        **{f"{c}_overrides": (overrides[c] if cfg.policy in ("checkpoint", "flightd") else None) for c in plan_fly.CHOOSERS},
        "steps_per_map": steps_to_goal,
        "final_px_per_map": final_px,
        "training_method": ckpt.get("method", "Q-learning (Algorithm 1)") if ckpt else None,
        "training_wall_s": ckpt.get("wall_s") if ckpt else None,
    }
    run = Path(ckpt["run_dir"]) if ckpt and ckpt.get("run_dir") else None
    out = Path(cfg.out) if cfg.out else (run / "eval" if run else Path("runs") / f"eval-plan__{cfg.policy}")
    out.mkdir(parents=True, exist_ok=True)
    others = [json.loads(Path(p.strip()).read_text()) for p in cfg.merge.split(",") if p.strip()]
    (out / "table.md").write_text(table_6(others + [result]))
    result["paths_png"] = str(paths_png(drawn, out / "paths.png", label)) if drawn else None
    result["drawn"] = [{"map_seed": seed_start + i, "path_px": p, "goal_px": list(g), "reached": r} for i, (_, p, g, r) in enumerate(drawn)]
    if cfg.vs is not None:
        other = json.loads(Path(cfg.vs).read_text())
        result["vs_png"] = str(vs_png(drawn, seed_start, other, out / "vs.png", label))
        result["paired_vs"] = {"vs": str(cfg.vs), **paired_sr30(result, other)}
    if run is not None:
        curves = {label: run / "curve.csv", **{Path(r).name: Path(r) / "curve.csv" for r in cfg.compare.split(",") if r.strip()}}
        png = learning_curve_png(curves, out / "learning_curve.png", f"global planning, {label}")
        result["learning_curve_png"] = str(png) if png else None
        if seed_start >= simenv.eval_seed_start():  # only held-out maps speak for the model (its card)
            write_json(run / plan_fly.evaluation_file(cfg.rules, bool(mirror)), result)
    write_json(out / "results.json", result)
    result["out"] = str(out)
    return result


def map_successes(result: dict, within: int = 30) -> list[dict]:
    """Per map of an eval-plan result: ``seed`` and ``success`` (the goal within ``within`` steps)."""
    start = int(result["seed_start"])
    return [{"seed": start + i, "success": s is not None and s <= within} for i, s in enumerate(result["steps_per_map"])]


def paired_sr30(a: dict, b: dict) -> dict:
    """Two eval-plan results compared map by map on the seeds both flew (SR30): how many maps both,
    neither, only ``a`` and only ``b`` reach within 30 steps, and McNemar's exact p
    (``train.report.paired_outcomes``)."""
    from train.report import paired_outcomes

    return paired_outcomes(map_successes(a), map_successes(b))


def paths_png(drawn, out: Path, label: str) -> Path:
    """Fig. 10 style: obstacle map, start (green), goal (red), visited positions (blue)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(3, len(drawn))
    rows = (len(drawn) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.flat[len(drawn):]:
        ax.axis("off")
    for ax, (occ, path, goal, reached) in zip(axes.flat, drawn):
        ax.imshow(occ, cmap="Greys", vmin=0, vmax=1, origin="upper")
        ax.set_xticks([])
        ax.set_yticks([])
        p = np.asarray(path)
        ax.plot(p[:, 1], p[:, 0], "-o", color="tab:blue", markersize=2, linewidth=1)
        ax.plot(p[0, 1], p[0, 0], "o", color="tab:green", markersize=6, label="start")
        ax.plot(p[-1, 1], p[-1, 0], "s", color="tab:blue", markersize=4, label="end")
        ax.plot(goal[1], goal[0], "*", color="tab:red", markersize=10, label="goal")
        ax.set_title(f"{label}: {'reached in %d' % reached if reached else 'not reached'}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def vs_png(drawn, seed_start: int, other: dict, out: Path, label: str) -> Path:
    """Fig. 11 style: this policy's path (blue) and another run's (orange) on the same maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    theirs = {d["map_seed"]: d for d in other.get("drawn", [])}
    pairs = [(d, theirs[seed_start + i]) for i, d in enumerate(drawn) if seed_start + i in theirs]
    if not pairs:
        raise ValueError(f"--vs: its results.json draws no map of this run (its seed_start {other.get('seed_start')}); use the same --seed-start")
    cols = min(3, len(pairs))
    rows = (len(pairs) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.flat[len(pairs):]:
        ax.axis("off")
    for ax, ((occ, path, goal, reached), o) in zip(axes.flat, pairs):
        ax.imshow(occ, cmap="Greys", vmin=0, vmax=1, origin="upper")
        ax.set_xticks([])
        ax.set_yticks([])
        for pts, colour, name, n in ((path, "tab:blue", label, reached), (o["path_px"], "tab:orange", other["policy"], o["reached"])):
            p = np.asarray(pts)
            ax.plot(p[:, 1], p[:, 0], "-o", color=colour, markersize=2, linewidth=1, label=f"{name}: {n if n else 'not reached'}")
        ax.plot(path[0][1], path[0][0], "o", color="tab:green", markersize=6)
        ax.plot(goal[1], goal[0], "*", color="tab:red", markersize=10)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EvalPlanConfig, argv, prog="python -m train eval-plan")
    result = evaluate(cfg)
    print((Path(result["out"]) / "table.md").read_text())
    if cfg.json:
        print(json.dumps({k: result[k] for k in ("sr30", "sr50", "sr100", "avg_steps", "astar_ratio")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
