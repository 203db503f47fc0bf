"""Greedy planner flights (eq. 6), many maps per forward pass: the one loop that ``eval-plan``
(torch policy) and ``plan-imitate`` (validation, DAgger rounds) share.

Why batched: one Table 1 forward pass on a 5-map window costs about as much for 1 map as for
64 on this CPU, and a masked 1000-map evaluation flown map by map took 25-60 min. The window
rule is the runtime's (the first map repeated until 5 have been seen), and the known-map rules
(mask, goal step, no revisit) are ``quadsim.choose_heading``, the same Rust function
``flightd plan`` calls.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from train import networks, simenv, spec


def occupancy_of(env, obs: np.ndarray) -> np.ndarray:
    """The env's known-obstacle grid [120, 160] uint8, or the observation's obstacle channel
    where the env (a test fake) has no ``occupancy()``."""
    grid = getattr(env.unwrapped, "occupancy", None)
    occ = grid() if callable(grid) else (np.asarray(obs)[0] > 0.5)
    return np.ascontiguousarray(occ, dtype=np.uint8)


def _px(p) -> tuple[float, float]:
    return float(p[0]), float(p[1])


RULES = ("all", "mask-goal", "mask", "none")
"""known-map rule sets (``nav_core::plan::PlanRules::NAMED``): all = mask + goal step + no
revisit (what ``flightd plan`` flies by default), mask-goal = mask + goal step, mask = the
obstacle mask alone, none = raw argmax"""
CHOOSERS = ("mask", "goal_step", "no_revisit")
"""the rules that can override the network's argmax, as ``quadsim.choose_heading`` names them"""
_RULES_FILE = {"all": "evaluation", "mask-goal": "evaluation_mask_goal", "mask": "evaluation_mask", "none": "evaluation_no_mask"}


def evaluation_file(rules: str, mirror: bool) -> str:
    """Where a planner run keeps eval-plan's held-out result for one rule set and view (export
    puts them on the model card): ``evaluation.json`` is what `flightd plan` flies by default
    (all rules, mirror-averaged); single-view results carry ``_single_view``."""
    return _RULES_FILE[rules] + ("" if mirror else "_single_view") + ".json"


@torch.no_grad()
def fly(net: networks.PlannerQNet, seeds: Sequence[int], max_steps: int, rules: str, env_id: str = "QuadPlan-v0",
        batch: int = 64, window: int = spec.WINDOW) -> list[dict]:
    """Fly ``net`` greedily on each map seed under the known-map ``rules`` (``RULES``; with every
    heading colliding, the raw argmax). Per map: ``seed``, ``actions``, ``success``, ``steps``,
    ``astar_steps``, ``return`` (eq. 7), ``path_px`` (row, col floats, start included),
    ``goal_px``, ``overrides`` (per rule of ``CHOOSERS``: steps it replaced the argmax) and
    ``net_s`` (this map's share of the forward passes, s)."""
    if rules not in RULES:
        raise ValueError(f"rules {rules!r}: use one of {', '.join(RULES)}")
    qs = simenv.quadsim()
    was_training = net.training
    net.eval()
    out: list[dict] = []
    try:
        for i0 in range(0, len(seeds), batch):
            chunk = [int(s) for s in seeds[i0 : i0 + batch]]
            envs = [simenv.make(env_id) for _ in chunk]
            wins = np.zeros((len(chunk), window, spec.MAP_CHANNELS, spec.MAP_HEIGHT, spec.MAP_WIDTH), np.float32)
            recs, occs, infos = [], [], []
            for k, (env, s) in enumerate(zip(envs, chunk)):
                obs, info = env.reset(seed=s)
                wins[k] = np.asarray(obs, np.float32)[None]
                occs.append(occupancy_of(env, obs))
                infos.append(info)
                astar = info.get("astar_steps")
                recs.append({"seed": s, "actions": [], "success": False, "steps": 0, "astar_steps": None if astar is None else int(astar),
                             "return": 0.0, "path_px": [_px(info["position_px"])], "goal_px": _px(info["goal_px"]), "overrides": dict.fromkeys(CHOOSERS, 0), "net_s": 0.0})
            live = list(range(len(chunk)))
            for _ in range(max_steps):
                if not live:
                    break
                t0 = time.perf_counter()
                q = net(torch.from_numpy(wins[live])).numpy().astype(np.float32)
                acts = []
                for row, k in zip(q, live):
                    pick = qs.choose_heading(occs[k], _px(infos[k]["position_px"]), recs[k]["goal_px"], row.tolist(), recs[k]["path_px"], rules)
                    if pick is None:  # every heading collides (or a score is not finite): the raw argmax
                        acts.append(int(np.argmax(row)))
                    else:
                        acts.append(int(pick[0]))
                        if pick[1] != "network":
                            recs[k]["overrides"][pick[1]] += 1
                share = (time.perf_counter() - t0) / len(live)
                still = []
                for k, a in zip(live, acts):
                    obs, r, term, trunc, info = envs[k].step(a)
                    rec = recs[k]
                    infos[k] = info
                    rec["actions"].append(a)
                    rec["steps"] += 1
                    rec["return"] += float(r)
                    rec["net_s"] += share
                    rec["path_px"].append(_px(info["position_px"]))
                    wins[k, :-1] = wins[k, 1:]
                    wins[k, -1] = np.asarray(obs, np.float32)
                    if info.get("success", False):
                        rec["success"] = True
                    elif not (term or trunc):
                        still.append(k)
                live = still
            for env in envs:
                env.close()
            out += recs
    finally:
        net.train(was_training)
    return out
