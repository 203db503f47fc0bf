"""Algorithm 2 on perfect features: the imitation policy fine-tuned by reinforcement learning.

The pieces of the paper's Algorithm 2 (3.3.2):

- the eq. 9 reward, as quadsim's ``AvoidEnv.step`` returns it (nav_core / sim_harness compute it:
  distance to the nearest obstacle when over 0.5 m, else -1, capped at the env's
  ``reward_cap_m``), times ``reward_scale``;
- the double-DQN target (eq. 5) and the dueling head (Table 3's D3RQN, eq. 3): ``train.dqn.DoubleDQN``;
- episodic replay of 5-step windows (``train.replay.EpisodeReplay``, the runtime's padding);
- a hard target update every ``target_update`` gradient steps;
- epsilon-greedy exploration, linear from ``eps_start`` to ``eps_end``.

Stated additions to it: the hard-seed search and branches (``hard_flights``, ``branch_share``):
slots refilled with the seeds the start policy failed, or with failed flights replayed up to one of
their last decisions and branched there with a different action.

Stated deviations: the observation is the frame's true depth scan through the frozen trunk (the
features the camera encoder is distilled to afterwards), not the camera encoder's features, so a
decision costs the horizon band's depth render and no encoder pass; the net starts from the imitation fit, whose
outputs are set cross-entropy scores rather than returns (the TD loss rescales them); with
``margin_weight > 0`` the TD loss is joined by DQfD's large-margin loss (Hester et al. 2018,
``train.dqn.margin_loss``) on the agent's own states, each labelled by the visible-only teacher's
label set, so the policy keeps the teacher's ranking where the returns do not yet separate the
actions. The trunk stays frozen, so the distillation target does not move.

``n_envs`` flights are stepped together in ``quadsim.AvoidBatch`` (Rust threads, no RGB render:
physics plus the band's depth), with one batched forward pass and one batched teacher call per
decision. Every
``val_every`` updates the greedy policy flies the validation seeds: ``curve.csv`` and
``curve.png`` are that success rate against gradient steps (the first row is the imitation start).
With ``calibrate`` the head's output layer is first scaled so its Q values are on the scale of
the returns (the imitation scores are not). The stage passes on the weights of the best validation point (``select``; the imitation start
unless RL beat it), and keeps the last ones in ``head_last.pt``.
"""

from __future__ import annotations

import copy
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from train import spec
from train.avoid_pipeline import flying
from train.avoid_pipeline import scan as scanlib
from train.dqn import DoubleDQN, discounted_returns, epsilon_at, output_layers, scale_q  # noqa: F401 (output_layers: this module's API)
from train.report import write_curve
from train.replay import EpisodeReplay, FeatureCodec


@dataclass
class RlConfig:
    """Double-DQN fine-tuning of the frame D3RQN on eq. 9 (Algorithm 2)."""

    decisions: int = 100_000
    """environment decisions in all (0: no RL, the imitation policy is passed on unchanged)"""
    n_envs: int = 16
    """flights stepped together (``quadsim.AvoidBatch``), one batched forward pass per decision"""
    seed_start: int = 500_000
    """first training seed (flight k of the stage: seed_start + k; disjoint from the other ranges)"""
    learning_starts: int = 2_000
    """decisions before the first update"""
    train_every: int = 10
    """decisions per gradient step"""
    batch_size: int = 64
    """windows per gradient step"""
    replay_capacity: int = 100_000
    """transitions kept (whole episodes, FIFO)"""
    gamma: float = 0.9
    """discount (0.9: a 10-decision horizon, ~4 s at 0.4 s, the expert's lookahead scale)"""
    lr: float = 2.5e-5
    """Adam learning rate"""
    target_update: int = 1000
    """gradient steps between target-network copies"""
    loss: Literal["huber", "mse"] = "huber"
    """TD loss: huber or mse"""
    max_grad_norm: float = 10.0
    """gradient norm clip"""
    reward_scale: float = 0.1
    """eq. 9 reward times this (so a step's reward is in [-0.1, 1] at the default cap of 10 m)"""
    eps_start: float = 0.1
    """exploration at the start (the policy starts good, so low)"""
    eps_end: float = 0.02
    """exploration after eps_decay decisions"""
    eps_decay: int = 50_000
    """decisions over which epsilon falls linearly"""
    margin_weight: float = 1.0
    """weight of DQfD's margin loss on the teacher's label sets (0: TD alone; then no teacher calls)"""
    margin: float = 0.8
    """DQfD margin l(a) for actions outside the label set"""
    label_tolerance: float = 0.02
    """label set: actions within this of the teacher's best value"""
    teacher_margin_m: float = 0.5
    """teacher's lookahead clearance margin, m"""
    teacher_seen_frames: int = 1
    """the visible-only teacher (0: every obstacle)"""
    calibrate: bool = True
    """before the first update, scale the head's output layer so that its Q of the actions flown
    matches their discounted returns (least squares through 0 over the steps whose return is known:
    those of flights that collided, or at least ``calibrate_horizon`` decisions before a
    truncation). The imitation fit's scores are no returns (session 40: Q ~85 against returns
    under 10, and 1,000 updates moved them ~10 %), so TD learning would spend its budget shrinking
    them. Scaling keeps every greedy choice. A stated addition to Algorithm 2."""
    calibrate_horizon: int = 30
    """decisions before a truncation from which the unbootstrapped return counts as known (0.9^30 = 4 %)"""
    select: Literal["best_validation", "last"] = "best_validation"
    """which weights the stage passes on: those of the curve point with the highest validation
    success rate (the earliest on a tie, so the imitation start when RL never beat it), or the last"""
    hard_flights: int = 0
    """before RL, the imitation policy flies seeds ``hard_seed_start ..`` greedily, this many; the
    seeds it fails on are the hard seeds (0: none). A stated addition to Algorithm 2: collisions
    are rare under a good start policy (session 41: ~37 in 40,000 decisions), so eq. 9's -1 is
    rarely seen; re-flying the failures (with exploration) shows it where the policy goes wrong"""
    hard_seed_start: int = 600_000
    """first seed of the hard-seed search (a training range, disjoint from the others)"""
    hard_share: float = 0.5
    """probability that a finished flight's slot is refilled by a hard seed (drawn at random,
    with replacement) rather than the next fresh one"""
    branch_share: float = 0.0
    """probability that a finished flight's slot is refilled by a branch of a failed flight
    instead (0: none; checked before ``hard_share``): a collision drawn at random from the pool (the hard-seed search's failures,
    then this stage's own collisions) is re-flown with its recorded actions up to a decision drawn
    uniformly from its last ``branch_back``, where a different action, drawn at random, is taken,
    and the flight goes on epsilon-greedily. A stated addition to Algorithm 2 (exploration from
    the states before a failure, as in reverse-curriculum and Go-Explore resets; the sim is
    deterministic, so the replay reaches the same state): re-flying a hard seed from its start
    diverges early under exploration and rarely meets the decisions that failed"""
    branch_back: int = 16
    """the branch decision is one of the failed flight's last this many (1: the one that collided)"""
    branch_pool: int = 2_000
    """failed flights kept for branching (the newest)"""
    val_every: int = 2_000
    """gradient steps between validation flights (and once at the start and at the end)"""
    val_flights: int = 300
    """greedy validation flights per point of the learning curve"""
    val_seed_start: int = 900_100
    """first validation seed"""
    workers: int = 2
    """cores for the validation and hard-seed flights (``flying.fly_batched``: Rust threads, torch threads)"""
    threads: int = 2
    """torch threads for the updates, and Rust threads stepping the flights (the two take turns)"""
    seed: int = 1
    """exploration, sampling and init seed"""


def branch_plan(actions: list[int], back: int, rng: np.random.Generator) -> tuple[list[int], int]:
    """How to branch a failed flight that flew ``actions``: the actions to replay, ``actions[:b]``
    with ``b`` uniform over the last ``back`` decisions, and the different action taken at ``b``
    (uniform over the others)."""
    if not actions:
        raise ValueError("a branch needs a flight with at least one decision")
    b = int(rng.integers(max(0, len(actions) - max(back, 1)), len(actions)))
    other = int(rng.integers(spec.AVOID_N_ACTIONS - 1))
    return list(actions[:b]) + [other + int(other >= actions[b])], b


class _Flight:
    """One slot's running flight: its scans, actions, rewards and the teacher's label sets, and
    for a branch the actions it must fly first (``forced``) and where it branched."""

    def __init__(self, seed: int, first_scan: np.ndarray, forced: list[int] | None = None, branch_at: int = -1) -> None:
        self.seed = seed
        self.forced = forced or []
        self.branch_at = branch_at
        self.obs = [np.asarray(first_scan, np.float32)]
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self.terminated: list[bool] = []
        self.expert: list[np.ndarray] = []

    def window(self) -> np.ndarray:
        obs = self.obs[-scanlib.WINDOW:]
        return np.stack([obs[0]] * (scanlib.WINDOW - len(obs)) + obs)


@torch.no_grad()
def calibrate(policy: scanlib.FrameD3rqn, flights: list["_Flight"], gamma: float, horizon: int) -> dict[str, Any]:
    """Scale ``policy``'s output layers so that Q(window_t, a_t) fits the flights' discounted returns
    (see ``RlConfig.calibrate``); returns what was fitted. No known return, or a non-positive fit:
    nothing is scaled."""
    wins, acts, rets = [], [], []
    for f in flights:
        g = discounted_returns(f.rewards, gamma)
        end = len(f.actions) if (f.terminated and f.terminated[-1]) else len(f.actions) - horizon
        for t in range(max(end, 0)):
            obs = f.obs[max(0, t + 1 - scanlib.WINDOW):t + 1]
            wins.append(np.stack([obs[0]] * (scanlib.WINDOW - len(obs)) + obs))
            acts.append(f.actions[t])
            rets.append(g[t])
    if not rets:
        return {"scale": 1.0, "steps": 0, "applied": False}
    q = policy(torch.from_numpy(np.stack(wins))).gather(1, torch.tensor(acts)[:, None]).squeeze(1).double().numpy()
    g = np.asarray(rets)
    scale = float((q * g).sum() / max((q * q).sum(), 1e-12))
    applied = bool(np.isfinite(scale) and scale > 0)
    if applied:
        scale_q(policy.q, scale)
    return {"scale": scale, "steps": len(g), "applied": applied, "q_mean_before": float(q.mean()), "return_mean": float(g.mean()),
            "q_mean_after": float(q.mean() * scale) if applied else float(q.mean())}


def run(cfg: RlConfig, policy: scanlib.FrameD3rqn, folder: Path, writer=None) -> tuple[scanlib.FrameD3rqn, dict[str, Any]]:
    """Fine-tune ``policy`` (its ``q``; the trunk stays frozen); writes curve.csv and curve.png into
    ``folder``; returns the policy after the last update and what was measured."""
    if cfg.loss not in ("huber", "mse"):
        raise ValueError(f"rl.loss = {cfg.loss!r}: choose huber or mse")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    teacher = flying.Teacher(cfg.teacher_margin_m, cfg.teacher_seen_frames or None)
    agent = DoubleDQN(policy, cfg.lr, cfg.gamma, cfg.target_update, cfg.max_grad_norm, cfg.loss, margin_weight=cfg.margin_weight, margin=cfg.margin)
    replay = EpisodeReplay(cfg.replay_capacity, scanlib.WINDOW, FeatureCodec())
    rows: list[dict] = []
    best: dict[str, Any] = {}

    def validate_point(decisions: int) -> None:
        policy.eval()
        v = flying.validate(policy, cfg.val_seed_start, cfg.val_flights, cfg.workers)
        rows.append({"updates": agent.updates, "decisions": decisions, "val_success_rate": v["success_rate"], "val_flights": cfg.val_flights,
                     **{f"val_{k}": r for k, r in v["per_family"].items()}})
        if not best or v["success_rate"] > best["val_success_rate"]:
            best.update(updates=agent.updates, val_success_rate=v["success_rate"], state=copy.deepcopy(policy.state_dict()))
        if writer is not None:
            writer.add_scalar("rl/val_success_rate", v["success_rate"], agent.updates)
        write_curve(rows, folder, "RL fine-tuning")  # after every point, so a run in progress (or cut off) shows its curve

    validate_point(0)
    hard: list[int] = []
    pool: deque[tuple[int, list[int]]] = deque(maxlen=max(cfg.branch_pool, 1))  # failed flights: seed, actions
    t_hard = 0.0
    if cfg.hard_flights > 0:
        th = time.perf_counter()
        policy.eval()
        recs = flying.fly_batched(range(cfg.hard_seed_start, cfg.hard_seed_start + cfg.hard_flights), policy, threads=cfg.workers)
        hard = [r["seed"] for r in recs if not r["success"]]
        pool.extend((r["seed"], r["actions"]) for r in recs if not r["success"] and r["actions"])
        t_hard = time.perf_counter() - th
    hard_resets = 0
    branches = branch_successes = 0
    n = max(1, min(cfg.n_envs, cfg.decisions or 1))
    batch = flying.make_batch(n, cfg.threads)  # the flights, stepped in Rust threads, no RGB
    next_seed = cfg.seed_start + n
    first = batch.reset(list(range(cfg.seed_start, next_seed)))
    flights = [_Flight(cfg.seed_start + j, first[j]) for j in range(n)]
    t_env = t_upd = t_teacher = 0.0
    episodes = successes = 0
    finished: list[_Flight] = []  # flights flown before the first update (for the calibration)
    calibration: dict[str, Any] = {"applied": False, "skipped": "calibrate = false"}
    decisions = 0
    last_val = 0
    torch.set_num_threads(cfg.threads)
    from tqdm import tqdm

    bar = tqdm(total=cfg.decisions, desc="rl", unit="dec", mininterval=2.0)
    while decisions < cfg.decisions:
        t0 = time.perf_counter()
        eps = epsilon_at(decisions, cfg.eps_start, cfg.eps_end, cfg.eps_decay)
        wins = np.stack([f.window() for f in flights])
        with torch.no_grad():
            greedy = policy(torch.from_numpy(wins)).argmax(-1).numpy()
        if cfg.margin_weight > 0:
            tt = time.perf_counter()
            v = np.asarray(batch.expert_values(margin_m=teacher.margin_m, seen_frames=teacher.seen_frames))
            for f, vj in zip(flights, v):
                f.expert.append(vj >= vj.max() - cfg.label_tolerance)
            t_teacher += time.perf_counter() - tt
        explore = rng.random(n) < eps
        actions = np.where(explore, rng.integers(spec.AVOID_N_ACTIONS, size=n), greedy).astype(np.int64)
        for j, f in enumerate(flights):
            if len(f.actions) < len(f.forced):  # a branch: the failed flight's actions, then the different one
                actions[j] = f.forced[len(f.actions)]
        scans, r, term, trunc, _ = batch.step(actions.tolist())
        done = []
        for j, f in enumerate(flights):
            f.actions.append(int(actions[j]))
            f.rewards.append(float(r[j]) * cfg.reward_scale)
            f.terminated.append(bool(term[j]))
            f.obs.append(scans[j])
            if term[j] or trunc[j]:
                replay.push(np.stack(f.obs), f.actions, f.rewards, f.terminated, np.stack(f.expert) if f.expert else None)
                if agent.updates == 0:
                    finished.append(f)
                episodes += 1
                successes += int(trunc[j] and not term[j])
                if f.branch_at >= 0:
                    branches += 1
                    branch_successes += int(trunc[j] and not term[j])
                if term[j]:
                    pool.append((f.seed, list(f.actions)))
                done.append(j)
        if done:
            seeds, plans = [], []
            for _ in done:
                plan: tuple[list[int], int] = ([], -1)
                if pool and rng.random() < cfg.branch_share:
                    seed, acts = pool[int(rng.integers(len(pool)))]
                    plan = branch_plan(acts, cfg.branch_back, rng)
                    seeds.append(int(seed))
                elif hard and rng.random() < cfg.hard_share:
                    seeds.append(int(hard[rng.integers(len(hard))]))
                    hard_resets += 1
                else:
                    seeds.append(next_seed)
                    next_seed += 1
                plans.append(plan)
            fresh = batch.reset(seeds, done)
            for j, s, (forced, at) in zip(done, seeds, plans):
                flights[j] = _Flight(s, fresh[j], forced, at)
        decisions += n
        bar.update(n)
        t1 = time.perf_counter()
        t_env += t1 - t0
        due = max(0, (decisions - cfg.learning_starts) // cfg.train_every)  # one update per train_every decisions after the start
        if agent.updates < due and len(replay) >= cfg.batch_size:
            if agent.updates == 0 and cfg.calibrate:
                calibration = calibrate(policy, finished, cfg.gamma, cfg.calibrate_horizon)
                agent.sync_target()
                finished.clear()
            while agent.updates < due:
                st = agent.update(replay.sample(cfg.batch_size, rng))
                if writer is not None and agent.updates % 100 == 0:
                    writer.add_scalar("rl/loss", st.loss, agent.updates)
                    writer.add_scalar("rl/q_mean", st.q_mean, agent.updates)
                    writer.add_scalar("rl/margin_loss", st.margin_loss, agent.updates)
                    writer.add_scalar("rl/expert_agreement", st.expert_agreement, agent.updates)
                    writer.add_scalar("rl/epsilon", eps, agent.updates)
            t_upd += time.perf_counter() - t1
            if agent.updates - last_val >= cfg.val_every:
                last_val = agent.updates
                validate_point(decisions)
    bar.close()
    if not rows or rows[-1]["updates"] != agent.updates:
        validate_point(decisions)
    torch.save(policy.state_dict(), folder / "head_last.pt")
    if cfg.select == "best_validation":
        policy.load_state_dict(best["state"])
    elif cfg.select != "last":
        raise ValueError(f"rl.select = {cfg.select!r}: choose best_validation or last")
    policy.eval()
    return policy, {
        "calibration": calibration,
        "select": cfg.select, "selected_updates": best["updates"] if cfg.select == "best_validation" else agent.updates,
        "val_selected": best["val_success_rate"] if cfg.select == "best_validation" else rows[-1]["val_success_rate"],
        "decisions": decisions, "updates": agent.updates, "episodes": episodes,
        "training_flight_success_rate": successes / max(episodes, 1),
        "env_decisions_per_s": decisions / t_env if t_env else None,
        "updates_per_s": agent.updates / t_upd if t_upd and agent.updates else None,
        "env_decisions_per_s_without_teacher": decisions / (t_env - t_teacher) if t_env > t_teacher else None,
        "env_s": round(t_env, 2), "teacher_s": round(t_teacher, 2), "update_s": round(t_upd, 2),
        "teacher_labels": cfg.margin_weight > 0,
        "hard_seeds": len(hard), "hard_search_flights": cfg.hard_flights, "hard_search_s": round(t_hard, 2), "hard_resets": hard_resets,
        "branches": branches, "branch_success_rate": branch_successes / branches if branches else None, "branch_pool": len(pool),
        "val_start": rows[0]["val_success_rate"], "val_end": rows[-1]["val_success_rate"],
        "curve": rows,
    }
