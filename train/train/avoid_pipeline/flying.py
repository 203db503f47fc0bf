"""Flights of scan policies in quadsim, labelled by the lookahead expert, in worker processes.

Moved from the probes ``depth_hindsight.py`` (``fly_chunk``, ``fly_greedy``) and
``depth_policy.py`` (``fly``, ``sr``). One ``quadsim.AvoidEnv`` made without a family flies every
seed, so the seed -> family rule is quadsim's (``AvoidEnv.family_for_seed``).
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch

from train import spec
from train.avoid_pipeline import scan as scanlib


@dataclass(frozen=True)
class Teacher:
    """The expert that labels each decision (``AvoidEnv.expert_values``)."""

    margin_m: float = 0.5
    """clearance margin of its lookahead, m"""
    seen_frames: int | None = 1
    """None: every obstacle (privileged); k: only those shown at eye level in the last k frames (arm B's teacher: 1)"""

    def values(self, env) -> np.ndarray:
        return np.asarray(env.expert_values(margin_m=self.margin_m, seen_frames=self.seen_frames), np.float32)


def make_env():
    """One avoidance env over every family (the seed picks it)."""
    from train import simenv

    return simenv.quadsim().AvoidEnv(None)


def make_batch(n: int, threads: int):
    """``n`` avoidance flights stepped together on depth scans (``quadsim.AvoidBatch``: Rust
    threads, no RGB), over every family (the seed picks it)."""
    from train import simenv

    return simenv.quadsim().AvoidBatch(n, threads=threads)


def split(xs: Sequence[Any], n: int) -> list[list[Any]]:
    """``xs`` dealt round-robin into ``n`` lists."""
    return [list(xs[i::n]) for i in range(n)]


def parallel(fn: Callable, jobs: list, workers: int) -> list:
    """``[fn(j) for j in jobs]``, in ``workers`` forked processes when ``workers > 1``."""
    if workers <= 1 or len(jobs) <= 1:
        return [fn(j) for j in jobs]
    with mp.get_context("fork").Pool(min(workers, len(jobs))) as pool:
        return pool.map(fn, jobs)


@dataclass
class FlyJob:
    """One worker's share of flights."""

    seeds: list[int]
    policy: torch.nn.Module | None
    """windows [B, 5, 32] -> scores; None: the expert flies (with ``noise``)"""
    teacher: Teacher
    noise: float = 0.0
    """with no policy: probability of a random action instead of the expert's (DART)"""
    share: float = 0.0
    """with a policy: probability that the expert takes the decision instead (DAgger)"""
    rng_seed: int = 0
    label: bool = True
    """store each decision's window and the teacher's values"""
    decisions: int = spec.SUCCESS_DECISIONS
    """decisions flown per flight at most (spawn flights fly only their first few)"""


def fly_job(job: FlyJob) -> tuple[list[np.ndarray], list[np.ndarray], list[dict]]:
    """Fly ``job.seeds``: the windows and teacher values of every decision (when labelling), and
    per flight its seed, family, success, actions and which choices the teacher's survival tiers
    call fatal."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(job.rng_seed)
    env = make_env()
    X: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    recs: list[dict] = []
    for s in job.seeds:
        z = env.reset_scan(int(s))  # no RGB: these flights see the depth scan only
        win, succ, acts, fatal = None, False, [], []
        for _ in range(job.decisions):
            win = np.repeat(z[None], scanlib.WINDOW, 0) if win is None else np.concatenate([win[1:], z[None]])
            need_values = job.label or job.policy is None or job.share > 0
            v = job.teacher.values(env) if need_values else None
            if job.label:
                X.append(win.astype(np.float32))
                Y.append(v)
            if job.policy is None or rng.random() < job.share:
                a = int(rng.integers(spec.AVOID_N_ACTIONS)) if (job.policy is None and rng.random() < job.noise) else int(np.argmax(v))
            else:
                with torch.no_grad():
                    a = int(job.policy(torch.from_numpy(win[None].astype(np.float32))).argmax())
            if v is not None:
                fatal.append(int(np.floor(v[a]) < np.floor(v).max()))
            acts.append(a)
            z, _, term, trunc = env.step_scan(a)
            if term or trunc:
                succ = bool(trunc and not term)
                break
        recs.append({"seed": int(s), "family": scanlib.family(env, s), "success": succ, "actions": acts, "fatal": fatal})
    return X, Y, recs


def fly(seeds: Sequence[int], policy, teacher: Teacher, workers: int, noise: float = 0.0, share: float = 0.0,
        rng_seed: int = 0, label: bool = True, decisions: int = spec.SUCCESS_DECISIONS) -> tuple[list, list, list[dict]]:
    """:func:`fly_job` over ``workers`` processes; states in job order, flights sorted by seed."""
    jobs = [FlyJob(c, policy, teacher, noise, share, rng_seed + i, label, decisions) for i, c in enumerate(split(list(seeds), max(workers, 1))) if c]
    X, Y, recs = [], [], []
    for x, y, r in parallel(fly_job, jobs, workers):
        X += x
        Y += y
        recs += r
    return X, Y, sorted(recs, key=lambda q: q["seed"])


def fly_batched(seeds: Sequence[int], policy: torch.nn.Module, threads: int = 2, n_envs: int = 64,
                decisions: int = spec.SUCCESS_DECISIONS) -> list[dict]:
    """Greedy flights of a scan policy (windows [B, 5, 32] -> scores), ``n_envs`` at a time in
    ``quadsim.AvoidBatch`` (Rust threads, depth scans only), with one batched forward pass per
    decision: the records :func:`fly` gives with ``label=False`` (seed, family, success, actions;
    ``fatal`` empty), sorted by seed, 8.4x faster than :func:`fly` on 2 workers in session 47's
    measurement on 2 cores (:func:`fly` pays a forward pass per decision per flight). ``threads``: Rust
    threads stepping the flights and torch threads for the forward pass (the two take turns).

    A slot whose flight ended takes the next seed; once there are none, it re-flies the seed it
    just finished (``AvoidBatch`` steps every slot) and that flight is not recorded."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    before = torch.get_num_threads()
    torch.set_num_threads(max(threads, 1))
    try:
        return _fly_batched(seeds, policy, threads, n_envs, decisions)
    finally:
        torch.set_num_threads(before)


def _fly_batched(seeds: list[int], policy: torch.nn.Module, threads: int, n_envs: int, decisions: int) -> list[dict]:
    n = max(1, min(n_envs, len(seeds)))
    batch = make_batch(n, threads)
    fam_env = make_env()
    z = np.asarray(batch.reset(seeds[:n]), np.float32)
    slot_seed = list(seeds[:n])
    live = [True] * n  # False: the slot re-flies a finished seed, unrecorded
    wins = np.repeat(z[:, None], scanlib.WINDOW, 1)  # [n, 5, 32], padded with the first scan as fly() pads
    acts: list[list[int]] = [[] for _ in range(n)]
    steps = [0] * n
    nxt = n
    recs: list[dict] = []
    while any(live):
        with torch.no_grad():
            a = policy(torch.from_numpy(wins)).argmax(-1).numpy()
        z, _, term, trunc, _ = batch.step([int(x) for x in a])
        z = np.asarray(z, np.float32)
        done = []
        for j in range(n):
            acts[j].append(int(a[j]))
            steps[j] += 1
            if term[j] or trunc[j] or steps[j] >= decisions:
                if live[j]:
                    s = slot_seed[j]
                    recs.append({"seed": s, "family": scanlib.family(fam_env, s), "success": bool(trunc[j] and not term[j]),
                                 "actions": acts[j], "fatal": []})
                done.append(j)
        if done:
            new = []
            for j in done:
                if nxt < len(seeds):
                    slot_seed[j], live[j] = seeds[nxt], True
                    nxt += 1
                else:
                    live[j] = False
                new.append(slot_seed[j])
                acts[j], steps[j] = [], 0
            z = np.asarray(batch.reset(new, done), np.float32)
            wins[done] = np.repeat(z[done][:, None], scanlib.WINDOW, 1)
        keep = np.setdiff1d(np.arange(n), done)
        wins[keep] = np.concatenate([wins[keep, 1:], z[keep, None]], 1)
    return sorted(recs, key=lambda q: q["seed"])


def success_rate(recs: list[dict]) -> tuple[float, dict[str, float]]:
    """Mean of the per-family success rates (the paper's figure) and the rates per family (the
    families the flights' records name, as quadsim drew them)."""
    per = {f: float(np.mean([r["success"] for r in recs if r["family"] == f])) for f in dict.fromkeys(r["family"] for r in recs)}
    return (float(np.mean(list(per.values()))) if per else float("nan")), per


def validate(policy, start: int, n: int, workers: int) -> dict:
    """Greedy flights ``start .. start + n`` of a scan policy (:func:`fly_batched` on ``workers``
    threads; greedy flights need no teacher): success rate, per family, failures."""
    recs = fly_batched(range(start, start + n), policy, threads=workers)
    sr, per = success_rate(recs)
    return {"success_rate": sr, "per_family": per, "flights": n, "failed": sum(not r["success"] for r in recs), "seeds": [start, start + n]}
