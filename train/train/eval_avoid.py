"""``python -m train eval-avoid``: success rate of an avoidance policy on held-out flights (4.2.2,
Table 9).

Flight ``k`` uses scenario seed ``seed_start + k`` (the env's evaluation range by default, never
trained on) and family ``families[k % 3]``; a flight succeeds when it makes 50 decisions without
a collision. The success rate is the mean of the per-family rates, as in the paper. Writes
``table.md`` (Table 9 with the paper's rows), ``results.json`` (with one line per flight, for
paired comparisons such as eval-avoid vs the SITL on the same seeds) and ``learning_curve.png`` (Fig. 13)
into ``--out``; ``--json`` prints ``{"success_rate": ..., "episodes": ...}`` as the last line.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
from tqdm import tqdm

from train import config as cfglib
from train import networks, simenv, spec
from train.common import load_checkpoint, seed_everything, write_json
from train.dqn import greedy_action
from train.replay import Window
from train.report import learning_curve_png, table_9
from train.vision import FrozenEncoder


@dataclass
class EvalAvoidConfig:
    """Evaluate an avoidance policy (or the straight/random baselines) on held-out flights."""

    checkpoint: Path | None = None
    """avoidance checkpoint (runs/<run>/checkpoint.pt or the run folder); needed for --policy checkpoint"""
    policy: Literal["checkpoint", "straight", "random"] = "checkpoint"
    """what flies: the trained network, or a Table 9 baseline"""
    episodes: int = 2000
    """held-out flights (the paper: 2000)"""
    seed_start: int | None = None
    """first scenario seed; default the env's evaluation range (train.envs.EVAL_SEED_START)"""
    families: str = "forest,dense,urban"
    """comma-separated scenario families, cycled per flight"""
    env_id: str = "QuadAvoid-v0"
    """Gymnasium env id (tests substitute a fake with the same API)"""
    out: Path | None = None
    """folder for table.md, results.json and learning_curve.png; default <run>/eval or runs/eval-avoid__<policy>"""
    compare: str = ""
    """comma-separated other run folders whose curve.csv join the learning-curve plot (Fig. 13)"""
    merge: str = ""
    """comma-separated results.json of other policies whose rows join table.md (Table 9)"""
    seed: int = 0
    """seed for the random baseline"""
    json: bool = False
    """print {"success_rate", "episodes"} as JSON on the last line"""
    threads: int = 1
    """torch CPU threads"""


def _policy(cfg: EvalAvoidConfig):
    """(act(window, rng) -> action, encoder or None, checkpoint or None, label)."""
    if cfg.policy == "straight":
        return (lambda window, rng: 0), None, None, "Straight"
    if cfg.policy == "random":
        return (lambda window, rng: int(rng.integers(spec.AVOID_N_ACTIONS))), None, None, "Random"
    if cfg.checkpoint is None:
        raise ValueError("--policy checkpoint needs --checkpoint runs/<run>/checkpoint.pt (from `python -m train avoid`)")
    ckpt = load_checkpoint(cfg.checkpoint)
    if ckpt.get("kind") != "avoid_policy":
        raise ValueError(f"{cfg.checkpoint}: a {ckpt.get('kind')!r} checkpoint, not an avoidance policy")
    net = networks.make_avoid_net(ckpt["algo"])
    net.load_state_dict(ckpt["model"])
    net.eval()
    enc = networks.Encoder()
    enc.load_state_dict(ckpt["encoder"])
    return (lambda window, rng: greedy_action(net, window)), FrozenEncoder(enc, ckpt.get("encoder_source", "")), ckpt, ckpt["algo"].upper()


def evaluate(cfg: EvalAvoidConfig) -> dict:
    seed_everything(cfg.seed, cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    families = [f.strip() for f in cfg.families.split(",") if f.strip()]
    if cfg.episodes <= 0 or not families:
        raise ValueError("--episodes must be positive and --families non-empty")
    seed_start = cfg.seed_start if cfg.seed_start is not None else simenv.eval_seed_start()
    if cfg.env_id.startswith("Quad") and seed_start < simenv.eval_seed_start():
        print(f"warning: seed_start {seed_start} is inside the training range (< {simenv.eval_seed_start()})")
    act, encoder, ckpt, label = _policy(cfg)
    envs = {fam: simenv.make(cfg.env_id, family=fam) for fam in families}
    window = Window(spec.WINDOW)
    per_family = {f: {"episodes": 0, "successes": 0, "collisions": 0, "decisions": 0} for f in families}
    decide_s, decisions, flights = 0.0, 0, []
    for k in tqdm(range(cfg.episodes), desc=f"eval-avoid {label}", unit="flight", mininterval=2.0):
        fam = families[k % len(families)]
        obs, info = envs[fam].reset(seed=seed_start + k)
        done, steps = False, 0
        while not done:
            t0 = time.perf_counter()
            if encoder is not None:
                f = encoder(obs)
                if steps == 0:
                    window.reset(f)
                else:
                    window.push(f)
            a = act(window.array() if encoder is not None else None, rng)
            decide_s += time.perf_counter() - t0
            decisions += 1
            obs, _, terminated, truncated, info = envs[fam].step(a)
            steps += 1
            done = bool(terminated or truncated)
        s = per_family[fam]
        ok = bool(info.get("success", truncated and not terminated))
        s["episodes"] += 1
        s["successes"] += int(ok)
        s["collisions"] += int(bool(info.get("collision", terminated)))
        s["decisions"] += steps
        flights.append({"seed": seed_start + k, "family": fam, "success": ok, "decisions": steps})
    for env in envs.values():
        env.close()
    for s in per_family.values():
        s["success_rate"] = s["successes"] / max(s["episodes"], 1)
    rates = [per_family[f]["success_rate"] for f in families if per_family[f]["episodes"]]
    result = {
        "policy": label,
        "success_rate": float(np.mean(rates)),
        "success_rate_pooled": sum(s["successes"] for s in per_family.values()) / cfg.episodes,
        "episodes": cfg.episodes,
        "seed_start": seed_start,
        "per_family": per_family,
        "execution_hz": (decisions / decide_s) if encoder is not None and decide_s > 0 else None,
        "decision_ms": 1000.0 * decide_s / max(decisions, 1) if encoder is not None else None,
        "training_h": (ckpt.get("wall_s", 0.0) / 3600.0) if ckpt else None,
        "checkpoint": str(cfg.checkpoint) if ckpt else None,
        "training_steps": ckpt.get("step") if ckpt else None,
        "flights": flights,
    }
    run = Path(ckpt["run_dir"]) if ckpt and ckpt.get("run_dir") else None
    out = Path(cfg.out) if cfg.out else (run / "eval" if run else Path("runs") / f"eval-avoid__{cfg.policy}")
    out.mkdir(parents=True, exist_ok=True)
    others = [json.loads(Path(p.strip()).read_text()) for p in cfg.merge.split(",") if p.strip()]
    (out / "table.md").write_text(table_9(others + [result], families))
    if run is not None:
        curves = {label: run / "curve.csv", **{Path(r).name: Path(r) / "curve.csv" for r in cfg.compare.split(",") if r.strip()}}
        png = learning_curve_png(curves, out / "learning_curve.png", f"obstacle avoidance, {label}")
        result["learning_curve_png"] = str(png) if png else None
        if seed_start >= simenv.eval_seed_start():  # only held-out flights speak for the model (its card)
            write_json(run / "evaluation.json", {k: v for k, v in result.items() if k not in ("learning_curve_png", "flights")})
    write_json(out / "results.json", result)
    result["out"] = str(out)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EvalAvoidConfig, argv, prog="python -m train eval-avoid")
    result = evaluate(cfg)
    print((Path(result["out"]) / "table.md").read_text())
    if cfg.json:
        print(json.dumps({"success_rate": result["success_rate"], "episodes": result["episodes"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
