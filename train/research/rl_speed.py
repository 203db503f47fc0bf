"""Where an RL decision's time goes, printed as one JSON line.

Per decision of a flight on perfect features, one process, one thread: ``AvoidEnv.step`` (physics
for 0.4 s plus the RGB render of the new frame), the scan (``scan.scan``: the band's depth, in Rust),
the visible-only teacher's values (only with the DQfD margin loss), the physics alone
(``AvoidEnv.replay_blind``: steps without rendering) and ``AvoidEnv.step_scan`` (physics + the
band's depth, what the DAgger and validation flights now fly). Then what the RL stage flies:
``quadsim.AvoidBatch`` with ``--batch-envs`` slots over 1 and ``--batch-threads`` threads, random
actions, ended slots reset with fresh seeds (decisions/s with and without the batched teacher).
Then the double-DQN update of Table 3's D3RQN on the frozen trunk at the RL stage's batch size.
Numbers depend on what else the machine runs: say so next to them.

    PYTHONPATH=train .venv/bin/python train/research/rl_speed.py --flights 6 --updates 20
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

import numpy as np
import torch

from train import config as cfglib
from train.avoid_pipeline import flying
from train.avoid_pipeline import scan as scanlib
from train.dqn import DoubleDQN
from train.replay import EpisodeReplay, FeatureCodec


@dataclass
class RlSpeedConfig:
    """Time the pieces of an RL decision and update."""

    flights: int = 6
    """flights timed (seeds 500,000 ..; random actions)"""
    updates: int = 20
    """double-DQN updates timed"""
    batch_size: int = 64
    """windows per update"""
    threads: int = 1
    """torch threads for the updates"""
    batch_envs: int = 64
    """AvoidBatch slots"""
    batch_threads: int = 2
    """AvoidBatch threads (compared with 1)"""
    batch_decisions: int = 6400
    """decisions timed per AvoidBatch setting"""


def time_batch(n: int, threads: int, decisions: int, rng: np.random.Generator) -> dict:
    """AvoidBatch of ``n`` slots on ``threads`` threads, random actions: ms per decision of the
    steps, the resets and the teacher's batched values."""
    from train import simenv

    b = simenv.quadsim().AvoidBatch(n, threads=threads)
    nxt = 600_000 + n
    b.reset(list(range(600_000, nxt)))
    t_step = t_reset = 0.0
    dec = 0
    while dec < decisions:
        t0 = time.perf_counter()
        _, _, term, trunc, _ = b.step(rng.integers(0, 5, n).tolist())
        t1 = time.perf_counter()
        done = np.flatnonzero(term | trunc).tolist()
        if done:
            b.reset(list(range(nxt, nxt + len(done))), done)
            nxt += len(done)
        t_reset += time.perf_counter() - t1
        t_step += t1 - t0
        dec += n
    t0 = time.perf_counter()
    calls = 20
    for _ in range(calls):
        b.expert_values(margin_m=0.5, seen_frames=1)
    ms_teacher = 1e3 * (time.perf_counter() - t0) / (calls * n)
    ms = 1e3 * (t_step + t_reset) / dec
    return {"slots": n, "threads": threads, "ms_step": round(1e3 * t_step / dec, 3), "ms_reset": round(1e3 * t_reset / dec, 3),
            "ms_teacher": round(ms_teacher, 3), "decisions_per_s": round(1e3 / ms, 1), "decisions_per_s_with_teacher": round(1e3 / (ms + ms_teacher), 1)}


def main() -> None:
    cfg = cfglib.parse(RlSpeedConfig, None, prog="rl_speed.py")
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(0)
    env = flying.make_env()
    teacher = flying.Teacher()
    t = {"step": 0.0, "scan": 0.0, "teacher": 0.0}
    n = 0
    episodes = []
    for k in range(cfg.flights):
        seed = 500_000 + k
        env.reset(seed)
        obs, acts, rews, terms = [scanlib.scan(env)], [], [], []
        for _ in range(50):
            a = int(rng.integers(5))
            t0 = time.perf_counter()
            teacher.values(env)
            t1 = time.perf_counter()
            _, r, term, trunc, _ = env.step(a)
            t2 = time.perf_counter()
            obs.append(scanlib.scan(env))
            t3 = time.perf_counter()
            t["teacher"] += t1 - t0
            t["step"] += t2 - t1
            t["scan"] += t3 - t2
            n += 1
            acts.append(a)
            rews.append(r)
            terms.append(term)
            if term or trunc:
                break
        episodes.append((seed, acts, obs, rews, terms))
    t0 = time.perf_counter()
    scanned = 0
    for seed, acts, *_ in episodes:
        env.reset_scan(seed)
        for a in acts:
            _, _, term, trunc = env.step_scan(a)
            scanned += 1
            if term or trunc:
                break
    t_step_scan = time.perf_counter() - t0
    t0 = time.perf_counter()
    blind = 0
    for seed, acts, *_ in episodes:
        env.replay_blind(seed, acts)
        blind += len(acts)
    t_blind = time.perf_counter() - t0
    replay = EpisodeReplay(10_000, scanlib.WINDOW, FeatureCodec())
    for _, acts, obs, rews, terms in episodes:
        replay.push(np.stack(obs), acts, rews, terms)
    agent = DoubleDQN(scanlib.FrameD3rqn(), 2.5e-5, 0.9, 1000, 10.0, "huber")
    agent.update(replay.sample(cfg.batch_size, rng))  # warm-up
    t0 = time.perf_counter()
    for _ in range(cfg.updates):
        agent.update(replay.sample(cfg.batch_size, rng))
    t_upd = time.perf_counter() - t0
    ms = {k: 1e3 * v / n for k, v in t.items()}
    print(json.dumps({
        "decisions": n, "cpu_count": os.cpu_count(), "torch_threads": cfg.threads,
        "ms_per_decision": {**{k: round(v, 3) for k, v in ms.items()}, "physics_only_replay_blind": round(1e3 * t_blind / blind, 3)},
        "decisions_per_s_with_teacher": round(1e3 / sum(ms.values()), 1),
        "decisions_per_s_without_teacher": round(1e3 / (ms["step"] + ms["scan"]), 1),
        "decisions_per_s_physics_only": round(blind / t_blind, 1),
        "ms_step_scan": round(1e3 * t_step_scan / scanned, 3),
        "avoid_batch": [time_batch(cfg.batch_envs, th, cfg.batch_decisions, rng) for th in sorted({1, cfg.batch_threads})],
        "updates_per_s": round(cfg.updates / t_upd, 2), "batch_size": cfg.batch_size,
    }))


if __name__ == "__main__":
    main()
