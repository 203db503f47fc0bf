"""``python -m train plan``: train the global planner D3RQN (Algorithm 1, Table 5) or a baseline
(DQN, D3QN; 4.1.2) in QuadPlan-v0.

Observations are the 3x120x160 maps (obstacles, goal, position); the replay stores each episode
as its first map plus sparse per-step changes. The loop itself is :mod:`train.qlearn`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from train import config as cfglib
from train import networks, qlearn, simenv
from train.replay import DeltaCodec


@dataclass
class PlanConfig(qlearn.QLearnConfig):
    """Train a global-planning Q-network on obstacle maps (Algorithm 1, Table 5)."""

    algo: Literal["dqn", "d3qn", "d3rqn"] = "d3rqn"
    """network and method: D3RQN (Table 1) or a baseline with the same layer count (4.1.2)"""
    env_id: str = "QuadPlan-v0"
    """Gymnasium env id (tests substitute a fake with the same API)"""
    target_update: int = 1000
    """gradient steps between target-network syncs (Table 5)"""
    buffer_size: int = 200_000
    """replay capacity in transitions"""
    expert: Literal["none", "astar"] = "none"
    """astar: label every visited state with its optimal headings (A* cost to go after each
    heading, quadsim.heading_costs on the known map), for --expert-weight (DQfD margin loss)
    and --expert-act-start; none: Algorithm 1 only"""


class _MapObserver:
    def __init__(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        x = np.asarray(obs, dtype=np.float32)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return x

    def mean_ms(self) -> float:
        return 1000.0 * self.seconds / max(self.calls, 1)


def astar_expert(env, info) -> np.ndarray:
    """Per heading, the steps to the goal when it is taken first and A* is followed after it
    (quadsim's ``heading_costs`` on the known map; inf where the heading collides or strands
    the vehicle). The minimisers are the optimal actions on the lattice the env steps on;
    several headings often tie, so the expert is a set, not one action."""
    qs = simenv.quadsim()
    occ = np.ascontiguousarray(env.unwrapped.occupancy(), dtype=np.uint8)
    pos = (float(info["position_px"][0]), float(info["position_px"][1]))
    goal = (float(info["goal_px"][0]), float(info["goal_px"][1]))
    return np.array([np.inf if c is None else float(c) for c in qs.heading_costs(occ, pos, goal)])


def train(cfg: PlanConfig) -> dict:
    qlearn.seed_run(cfg)
    observer = _MapObserver()
    task = qlearn.Task(
        kind="planner",
        algo=cfg.algo,
        net=networks.make_planner_net(cfg.algo),
        codec=DeltaCodec(),
        observe=observer,
        env_kwargs={},
        run_name=cfg.run_name or f"plan__{cfg.algo}__s{cfg.seed}",
        extra_checkpoint=dict,
        episode_info=lambda info: {"astar_steps": info.get("astar_steps", "")},
        observe_ms=observer.mean_ms,
        expert=astar_expert if cfg.expert == "astar" else None,
    )
    return qlearn.run(cfg, task)


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(PlanConfig, argv, prog="python -m train plan")
    print(json.dumps(train(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
