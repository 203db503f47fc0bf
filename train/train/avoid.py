"""``python -m train avoid``: train the obstacle-avoidance D3RQN (Algorithm 2, Table 8) or a
baseline (DQN, D3QN, DRQN; 4.2.2) on frozen encoder features in QuadAvoid-v0.

Each camera image is encoded once, when the env produces it (the encoder forward is the
largest per-step cost); the replay stores features (float16), never images. The checkpoint
embeds the encoder so that evaluation and export use exactly the features it was trained on.
The loop itself is :mod:`train.qlearn`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

from train import config as cfglib
from train import networks, qlearn
from train.replay import FeatureCodec
from train.vision import load_frozen_encoder


@dataclass
class AvoidConfig(qlearn.QLearnConfig):
    """Train an obstacle-avoidance Q-network on frozen encoder features (Algorithm 2, Table 8)."""

    algo: Literal["dqn", "d3qn", "drqn", "d3rqn"] = "d3rqn"
    """network and method: D3RQN (Table 3) or a baseline with the same layer count (4.2.2)"""
    encoder_checkpoint: Path | None = None
    """encoder checkpoint from `python -m train encoder`; none: a random encoder (smoke tests only)"""
    family: Literal["mixed", "forest", "dense", "urban"] = "mixed"
    """scenario family; mixed lets the env draw one per episode"""
    env_id: str = "QuadAvoid-v0"
    """Gymnasium env id (tests substitute a fake with the same API)"""
    target_update: int = 400
    """gradient steps between target-network syncs (Table 8)"""


def train(cfg: AvoidConfig) -> dict:
    qlearn.seed_run(cfg)
    encoder = load_frozen_encoder(cfg.encoder_checkpoint, cfg.seed, cfg.device)
    task = qlearn.Task(
        kind="avoid_policy",
        algo=cfg.algo,
        net=networks.make_avoid_net(cfg.algo),
        codec=FeatureCodec(),
        observe=encoder,
        env_kwargs={"family": None if cfg.family == "mixed" else cfg.family},
        run_name=cfg.run_name or f"avoid__{cfg.algo}__{cfg.family}__s{cfg.seed}",
        extra_checkpoint=lambda: {"encoder": {k: v.cpu() for k, v in encoder.encoder.state_dict().items()}, "encoder_source": encoder.source},
        episode_info=lambda info: {"family": info.get("family", ""), "collision": int(bool(info.get("collision", False)))},
        observe_ms=encoder.mean_ms,
    )
    return qlearn.run(cfg, task)


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(AvoidConfig, argv, prog="python -m train avoid")
    print(json.dumps(train(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
