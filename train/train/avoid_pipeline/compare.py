"""``python -m train avoid-compare``: two scan heads of a pipeline run flown on the same flights, paired.

The policy half of the pipeline makes heads on perfect perception (the frozen trunk over the
frame's true depth scan): ``imitation/head.pt``, ``rl/head.pt`` (the weights the RL stage passes on)
and ``rl/head_last.pt``. Whether the RL stage beat its imitation start is a paired question: both
heads fly the same seeds (family by quadsim's seed rule) greedily, and McNemar's exact test on the
flights only one of them survives says whether the difference is more than chance
(``train.report.paired_outcomes``). A success is 50 decisions without a collision.

    python -m train avoid-compare --run DIR --a imitation/head.pt --b rl/head.pt \\
        --seed-start 1100000 --flights 1000 --out DIR/compare-heldout

Writes ``<out>/a.json`` and ``<out>/b.json`` (every flight: seed, family, success, actions) and
``<out>/paired.json``, and prints the paired result as one JSON line.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from train import config as cfglib
from train.avoid_pipeline import flying
from train.avoid_pipeline import scan as scanlib
from train.report import paired_outcomes


@dataclass
class CompareConfig:
    """Fly two scan heads of one pipeline run on the same seeds and pair their outcomes."""

    run: Path
    """the pipeline's --out folder (the heads' paths are relative to it)"""
    out: Path
    """folder for a.json, b.json and paired.json"""
    a: str = "imitation/head.pt"
    """first head (a FrameD3rqn state dict), relative to --run"""
    b: str = "rl/head.pt"
    """second head, relative to --run"""
    algo: str = "d3rqn"
    """the heads' Table 3 architecture (the pipeline's imitation.algo)"""
    seed_start: int = 900_100
    """first seed (validation 900,100..; the fresh held-out range only for final claims)"""
    flights: int = 300
    """flights per head"""
    workers: int = 2
    """cores: Rust threads stepping the flights (64 at a time, ``flying.fly_batched``) and torch threads"""


def load_head(path: Path, algo: str) -> scanlib.FrameD3rqn:
    """A saved scan head (trunk and Q-net), in eval mode; a missing file is an error naming it."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such head; run the pipeline's policy half first (python -m train avoid-pipeline)")
    head = scanlib.FrameD3rqn(algo)
    head.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return head.eval()


def compare(cfg: CompareConfig) -> dict:
    """Both heads over seeds ``seed_start ..``; the paired outcome (a = ``cfg.a``, b = ``cfg.b``)."""
    run = Path(cfg.run)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    got = {}
    for tag, rel in (("a", cfg.a), ("b", cfg.b)):
        head = load_head(run / rel, cfg.algo)
        t0 = time.perf_counter()
        recs = flying.fly_batched(range(cfg.seed_start, cfg.seed_start + cfg.flights), head, threads=cfg.workers)
        sr, per = flying.success_rate(recs)
        got[tag] = {"head": rel, "success_rate": sr, "per_family": per, "wall_s": round(time.perf_counter() - t0, 1), "flights": recs}
        (out / f"{tag}.json").write_text(json.dumps(got[tag]) + "\n")
    paired = {"a": cfg.a, "b": cfg.b, "seeds": [cfg.seed_start, cfg.seed_start + cfg.flights],
              "a_success_rate": got["a"]["success_rate"], "b_success_rate": got["b"]["success_rate"],
              "a_per_family": got["a"]["per_family"], "b_per_family": got["b"]["per_family"],
              **paired_outcomes(got["a"]["flights"], got["b"]["flights"])}
    (out / "paired.json").write_text(json.dumps(paired, indent=2) + "\n")
    return paired


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(CompareConfig, argv, prog="python -m train avoid-compare")
    print(json.dumps(compare(cfg)))
    return 0
