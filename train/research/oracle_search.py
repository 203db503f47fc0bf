"""How many avoidance flights can be flown at all: a search over action sequences on the deterministic sim.

The benchmark's success is 50 decisions without a collision, with Table 4's actions only (2 m/s forward, yaw rate
at most 0.5 rad/s: a 4 m turning radius). Some spawns may leave no sequence of actions that survives. This measures
a lower bound on the best any policy could fly on the given seeds: first the lookahead expert flies every seed
(privileged by default: it sees every obstacle); then, for each seed it fails, a search re-flies the failure with
its recorded actions up to one of its last ``back`` decisions, takes a different action there, and lets the expert
fly on; each new failure is branched the same way, breadth first, up to ``budget`` re-flights per seed. A seed is
*feasible* when some re-flight reaches 50 decisions, *exhausted* when the search ran out of branches within the
budget (no sequence found that differs from the expert's in the last ``back`` decisions of a failure), and
*open* when the budget ran out first.

Run from the repository root:

    PYTHONPATH=train .venv/bin/python train/research/oracle_search.py --seed-start 900100 --flights 1000 --json OUT.json

The replay is exact because a flight is a function of its seed and actions (``quadsim.AvoidBatch``; checked in
session 48 on 16 failures, each re-flown to the same collision).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from train import spec
from train.avoid_pipeline import flying


@dataclass
class OracleConfig:
    """The search's seeds and budget."""

    seed_start: int = 900_100
    """first seed (validation range by default)"""
    flights: int = 1_000
    """seeds seed_start .. seed_start + flights"""
    back: int = 16
    """a failure is branched at each of its last this many decisions"""
    budget: int = 400
    """re-flights per failed seed at most"""
    privileged: bool = True
    """the expert that flies between branches sees every obstacle (False: only those shown in the last frame)"""
    margin_m: float = 0.5
    """the expert's lookahead clearance margin, m"""
    slots: int = 64
    """flights stepped together"""
    threads: int = 2
    """Rust threads"""


def fly(batch_slots: int, threads: int, jobs: list[tuple[int, list[int]]], teacher: flying.Teacher) -> list[tuple[bool, list[int]]]:
    """Each job (seed, forced actions): the forced actions, then the expert's best action each decision, to the end
    of the flight. Returns per job (success, the actions flown)."""
    out: list[tuple[bool, list[int]] | None] = [None] * len(jobs)
    n = max(1, min(batch_slots, len(jobs)))
    batch = flying.make_batch(n, threads)
    slot_job = list(range(n))
    batch.reset([jobs[j][0] for j in slot_job])
    acts: list[list[int]] = [[] for _ in range(n)]
    live = [True] * n
    nxt = n
    while any(live):
        v = np.asarray(batch.expert_values(margin_m=teacher.margin_m, seen_frames=teacher.seen_frames))
        a = []
        for j in range(n):
            forced = jobs[slot_job[j]][1]
            t = len(acts[j])
            a.append(int(forced[t]) if t < len(forced) else int(np.argmax(v[j])))
        _, _, term, trunc, _ = batch.step(a)
        done = []
        for j in range(n):
            acts[j].append(a[j])
            if term[j] or trunc[j] or len(acts[j]) >= spec.SUCCESS_DECISIONS:
                if live[j]:
                    out[slot_job[j]] = (bool(trunc[j] and not term[j]), acts[j])
                done.append(j)
        if done:
            seeds = []
            for j in done:
                if nxt < len(jobs):
                    slot_job[j], live[j] = nxt, True
                    nxt += 1
                else:
                    live[j] = False
                seeds.append(jobs[slot_job[j]][0])
                acts[j] = []
            batch.reset(seeds, done)
    return out  # type: ignore[return-value]  (every job is flown once)


def branches(actions: list[int], start: int, back: int) -> list[list[int]]:
    """The re-flights of a failure that flew ``actions``: its prefix to each of its last ``back`` decisions (not
    before ``start``, where the parent's own forced part ends), then each other action."""
    T = len(actions)
    return [actions[:b] + [alt] for b in range(max(start, T - back), T) for alt in range(spec.AVOID_N_ACTIONS) if alt != actions[b]]


def search(cfg: OracleConfig) -> dict:
    teacher = flying.Teacher(cfg.margin_m, None if cfg.privileged else 1)
    fam_env = flying.make_env()
    seeds = list(range(cfg.seed_start, cfg.seed_start + cfg.flights))
    t0 = time.perf_counter()
    first = fly(cfg.slots, cfg.threads, [(s, []) for s in seeds], teacher)
    t_first = time.perf_counter() - t0
    status = {s: ("expert" if ok else "open") for s, (ok, _) in zip(seeds, first)}
    queues = {s: deque((b, len(b)) for b in branches(acts, 0, cfg.back)) for s, (ok, acts) in zip(seeds, first) if not ok}
    used = {s: 0 for s in queues}
    fail_at = {s: len(acts) for s, (ok, acts) in zip(seeds, first) if not ok}
    while True:
        jobs, owners = [], []
        for s, q in queues.items():
            if status[s] != "open":
                continue
            take = min(len(q), cfg.budget - used[s], max(1, cfg.slots // max(1, len(queues))))
            for _ in range(take):
                prefix, start = q.popleft()
                jobs.append((s, prefix))
                owners.append((s, start))
                used[s] += 1
        if not jobs:
            break
        for (s, start), (ok, acts) in zip(owners, fly(cfg.slots, cfg.threads, jobs, teacher)):
            if status[s] != "open":
                continue
            if ok:
                status[s] = "feasible"
            else:
                queues[s].extend((b, len(b)) for b in branches(acts, start, cfg.back))
        for s in queues:
            if status[s] == "open" and not queues[s]:
                status[s] = "exhausted"
            elif status[s] == "open" and used[s] >= cfg.budget:
                status[s] = "budget"
    fams = {s: flying.scanlib.family(fam_env, s) for s in seeds}
    per = {}
    for f in dict.fromkeys(fams.values()):
        ss = [s for s in seeds if fams[s] == f]
        per[f] = {"flights": len(ss), "expert": sum(status[s] == "expert" for s in ss) / len(ss),
                  "expert_or_found": sum(status[s] in ("expert", "feasible") for s in ss) / len(ss)}
    return {
        "config": asdict(cfg),
        "expert_success_rate": float(np.mean([p["expert"] for p in per.values()])),
        "found_success_rate": float(np.mean([p["expert_or_found"] for p in per.values()])),
        "per_family": per,
        "counts": {k: sum(v == k for v in status.values()) for k in ("expert", "feasible", "exhausted", "budget")},
        "failed_seeds": {str(s): {"status": status[s], "expert_collided_at": fail_at[s], "reflights": used[s], "family": fams[s]} for s in queues},
        "expert_s": round(t_first, 1), "wall_s": round(time.perf_counter() - t0, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    d = OracleConfig()
    for k, v in asdict(d).items():
        if isinstance(v, bool):
            p.add_argument(f"--{k.replace('_', '-')}", type=lambda x: x.lower() in ("1", "true", "yes"), default=v)
        else:
            p.add_argument(f"--{k.replace('_', '-')}", type=type(v), default=v)
    p.add_argument("--json", default=None, help="write the result here")
    a = vars(p.parse_args())
    out = a.pop("json")
    r = search(OracleConfig(**a))
    print(json.dumps({k: v for k, v in r.items() if k != "failed_seeds"}))
    if out:
        with open(out, "w") as fh:
            json.dump(r, fh, indent=1)


if __name__ == "__main__":
    main()
