"""DAgger rounds flown by the head itself (session 49): the imitation head flies fresh training
seeds on perfect perception, the teacher labels every decision it visits, and the head's fit goes
on over the DAgger stage's states and every round's new ones.

The DAgger stage's rounds are flown by a small :class:`scan.ConvStudent`, not by the head that
ships, so the head is fitted on states another policy visits. Its own mistakes lead it to states
nobody labelled: the compounding error DAgger (Ross et al., 2011) corrects by labelling the
learner's own state distribution. Session 48 measured the cost of that gap: the visible-only
teacher flies 0.991 on the validation flights 900,100..901,099, its imitation heads 0.972 there.

Each round: ``flights_per_round`` flights of seeds ``seed_start + round * flights_per_round ..``
(a range of their own, disjoint from every other stage's), the teacher taking a decision with
probability ``share``; every decision's window and the teacher's values are kept; then
``fit.updates`` more steps of the head's imitation fit (a fresh Adam) on all states so far, and a
greedy validation. The last round's head is passed on; every round's validation is in
``rounds.csv``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from train import spec
from train.avoid_pipeline import fits, flying
from train.avoid_pipeline import scan as scanlib
from train.avoid_pipeline.stages import StageOutput


@dataclass
class HeadDaggerConfig:
    """DAgger rounds of the imitation head (0 rounds: the head passes through unchanged)."""

    rounds: int = 0
    """rounds (0: none)"""
    flights_per_round: int = 1000
    """flights a round; round k flies seeds seed_start + k * flights_per_round .."""
    seed_start: int = 700_000
    """first seed (its own training range: DAgger 0.., spawn 100,000.., distillation 300,000.., RL 500,000..,
    hard-seed search 600,000..; validation 900,000.., held-out 1,000,000.. and above)"""
    share: float = 0.0
    """probability that the teacher takes a decision instead of the head (0: the head flies every one)"""
    fit: fits.FitConfig = field(default_factory=lambda: fits.FitConfig(updates=2000, lr=3e-4, all_steps=True, survival_weight=10.0))
    """the head's fit after each round (continued from the head, on every state so far)"""
    val_flights: int = 1000
    """greedy validation flights after each round, and of the head before the first (0: none; none either with 0 rounds)"""
    val_seed_start: int = 900_100
    """first validation seed"""
    workers: int = 2
    """processes flying side by side (and threads of the batched validation)"""
    seed: int = 1
    """the rounds' random streams"""


def run(cfg: HeadDaggerConfig, head: scanlib.FrameD3rqn, X: np.ndarray, Y: np.ndarray, teacher: flying.Teacher, folder: Path,
        writer=None) -> tuple[scanlib.FrameD3rqn, StageOutput]:
    """The rounds (see the module doc) from ``head`` and the DAgger stage's states ``X`` [N, 5, 32],
    ``Y`` [N, 5]; writes ``head.pt``, ``states.npz`` (the rounds' new states only) and ``rounds.csv``."""
    if cfg.rounds < 0 or (cfg.rounds and cfg.flights_per_round < 1):
        raise ValueError(f"head_dagger: rounds = {cfg.rounds}, flights_per_round = {cfg.flights_per_round}: give rounds >= 0 "
                         "and, with rounds, flights_per_round >= 1")

    def validate() -> float:
        if not cfg.val_flights or not cfg.rounds:  # with no rounds the head passes through: nothing to compare
            return float("nan")
        return flying.validate(head.eval(), cfg.val_seed_start, cfg.val_flights, cfg.workers)["success_rate"]

    rows = [{"round": -1, "states": int(len(X)), "new_states": 0, "flight_sr": float("nan"), "agree_ema": float("nan"), "val_sr": validate()}]
    new_x: list[np.ndarray] = []
    new_y: list[np.ndarray] = []
    for rd in range(cfg.rounds):
        s0 = cfg.seed_start + rd * cfg.flights_per_round
        x, y, recs = flying.fly(range(s0, s0 + cfg.flights_per_round), head.eval(), teacher, cfg.workers, share=cfg.share,
                                rng_seed=1000 * rd + 10 * cfg.seed + 5)
        new_x += x
        new_y += y
        Xa = np.concatenate([X, np.stack(new_x)]) if new_x else X
        Ya = np.concatenate([Y, np.stack(new_y)]) if new_y else Y
        got = fits.fit(head, Xa, Ya, fits.FitConfig(**{**cfg.fit.__dict__, "seed": cfg.fit.seed + rd}), writer, tag=f"head_dagger/round{rd}")
        row = {"round": rd, "states": int(len(Xa)), "new_states": len(x), "flight_sr": flying.success_rate(recs)[0],
               "agree_ema": got["agree_ema"], "val_sr": validate()}
        rows.append(row)
        if writer is not None:
            writer.add_scalar("head_dagger/val_success_rate", row["val_sr"], rd)
            writer.add_scalar("head_dagger/flight_success_rate", row["flight_sr"], rd)
    head.eval()
    torch.save(head.state_dict(), folder / "head.pt")
    empty_x, empty_y = np.zeros((0, scanlib.WINDOW, scanlib.BINS), np.float32), np.zeros((0, spec.AVOID_N_ACTIONS), np.float32)
    np.savez(folder / "states.npz", X=np.stack(new_x).astype(np.float32) if new_x else empty_x,
             Y=np.stack(new_y).astype(np.float32) if new_y else empty_y)
    with open(folder / "rounds.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return head, StageOutput({"head": "head.pt", "states": "states.npz", "rounds": "rounds.csv"},
                             {"rounds": rows, "new_states": len(new_x)})
