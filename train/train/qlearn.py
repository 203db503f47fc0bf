"""The episodic double-DQN training loop shared by ``avoid`` (Algorithm 2) and ``plan``
(Algorithm 1).

Per episode: reset with the next training seed, act epsilon-greedily on the window of the last
``window`` observations (filled with the first at reset), store the episode in the replay at its
end ("push local memory into M"). Deviation from both algorithms, stated: they update once per
episode; we update every ``--train-frequency`` env steps once ``--learning-starts`` steps are in
the replay.

Outputs under ``runs/<run>/``: tensorboard scalars (``charts/`` per episode, ``losses/`` per
update, ``perf/`` env steps/s, updates/s, observation ms), ``curve.csv`` (the learning curve),
``checkpoint.pt`` + ``replay.pt`` (resumable: networks, optimiser, replay, RNG, counters) and
``summary.json``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import torch
from tqdm import tqdm

from train import config as cfglib
from train import simenv
from train.common import RateMeter, append_csv, load_checkpoint, rng_state, run_dir, save_checkpoint, seed_everything, set_rng_state, write_json
from train.dqn import DoubleDQN, epsilon_at, epsilon_greedy
from train.networks import QNet
from train.replay import DeltaCodec, EpisodeReplay, FeatureCodec, Window


@dataclass
class QLearnConfig:
    """Fields shared by the avoidance and planning trainers."""

    seed: int = 1
    """seed for the scenarios, exploration, replay sampling and network init"""
    env_id: str = ""
    """Gymnasium env id (tests substitute a fake with the same API)"""
    total_steps: int = 200_000
    """env steps (decisions) to train for"""
    buffer_size: int = 100_000
    """replay capacity in transitions"""
    batch_size: int = 32
    """windows per gradient step (Tables 5 and 8)"""
    gamma: float = 0.99
    """discount factor (Tables 5 and 8)"""
    lr: float = 5e-5
    """Adam learning rate (Tables 5 and 8)"""
    window: int = 5
    """input sequence length (Tables 5 and 8)"""
    target_update: int = 400
    """gradient steps between target-network syncs"""
    eps_start: float = 1.0
    """initial random-action rate beta"""
    eps_end: float = 0.05
    """final random-action rate beta"""
    eps_decay_steps: int = 100_000
    """env steps over which beta decays linearly"""
    learning_starts: int = 2_000
    """env steps in the replay before the first update"""
    train_frequency: int = 4
    """env steps per gradient step"""
    max_grad_norm: float = 10.0
    """gradient-norm clip"""
    loss: Literal["mse", "huber"] = "mse"
    """TD loss: mse is eq. 4"""
    run_root: Path = Path("runs")
    """folder holding one subfolder per run"""
    run_name: str | None = None
    """run folder name; default <command>__<algo>__...__s<seed>"""
    checkpoint_every: int = 10_000
    """env steps between resumable checkpoints (and one at the end)"""
    resume: bool = True
    """continue from runs/<run>/checkpoint.pt when it exists"""
    log_every: int = 1_000
    """env steps between perf/ scalars and progress-bar updates"""
    threads: int = 1
    """torch CPU threads"""
    device: str = "cpu"
    """torch device for the networks (cpu, cuda)"""
    expert_weight: float = 0.0
    """weight lambda of the DQfD large-margin loss on expert actions (0: plain Algorithms 1/2);
    needs a task with an expert (the planner's A*)"""
    expert_margin: float = 0.8
    """margin l of the demonstration loss (DQfD's value)"""
    expert_act_start: float = 0.0
    """probability of executing the expert's action instead of the epsilon-greedy one at step 0;
    decays linearly to 0 over eps_decay_steps (0: the agent always acts itself)"""


@dataclass
class Task:
    """What differs between the two trainers."""

    kind: str
    """checkpoint kind: avoid_policy or planner"""
    algo: str
    net: QNet
    codec: FeatureCodec | DeltaCodec
    observe: Callable[[np.ndarray], np.ndarray]
    """env observation -> network input for one step (encoder features, or the map itself)"""
    env_kwargs: dict[str, Any]
    run_name: str
    extra_checkpoint: Callable[[], dict[str, Any]]
    episode_info: Callable[[dict[str, Any]], dict[str, Any]]
    """extra learning-curve columns from the final info of an episode"""
    observe_ms: Callable[[], float] = lambda: 0.0
    expert: Callable[[Any, dict[str, Any]], np.ndarray] | None = None
    """(env, info) -> per action, the expert's cost to go (steps) after taking it at the current
    state, inf where hopeless: the minimisers are the expert actions (DAgger-style labels on
    the states the agent itself visits)"""


def run(cfg: QLearnConfig, task: Task) -> dict[str, Any]:
    from torch.utils.tensorboard import SummaryWriter

    rng = np.random.default_rng(cfg.seed)
    out = run_dir(cfg.run_root, task.run_name)
    if cfg.expert_weight > 0.0 and task.expert is None:
        raise ValueError(f"--expert-weight {cfg.expert_weight}: the {task.kind} task has no expert; use 0")
    use_expert = task.expert is not None and (cfg.expert_weight > 0.0 or cfg.expert_act_start > 0.0)
    learner = DoubleDQN(
        task.net, cfg.lr, cfg.gamma, cfg.target_update, cfg.max_grad_norm, cfg.loss, cfg.device, cfg.expert_weight, cfg.expert_margin
    )
    replay = EpisodeReplay(cfg.buffer_size, cfg.window, task.codec)
    step, episode, wall = 0, 0, 0.0
    ckpt_path, replay_path = out / "checkpoint.pt", out / "replay.pt"
    if cfg.resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        if ckpt.get("kind") != task.kind or ckpt.get("algo") != task.algo:
            raise ValueError(f"{ckpt_path}: holds {ckpt.get('kind')}/{ckpt.get('algo')}, not {task.kind}/{task.algo}; pick another --run-name")
        learner.load_state(ckpt["learner"])
        step, episode, wall = ckpt["step"], ckpt["episode"], ckpt["wall_s"]
        set_rng_state(ckpt["rng"], rng)
        if replay_path.exists():
            replay.load_state(torch.load(replay_path, weights_only=False))
        print(f"resumed {ckpt_path} at step {step}, episode {episode}, replay {len(replay)} transitions")

    def save() -> None:
        tmp = replay_path.with_suffix(".tmp")
        torch.save(replay.state(), tmp)
        tmp.replace(replay_path)
        save_checkpoint(
            ckpt_path,
            {
                "kind": task.kind,
                "algo": task.algo,
                "model": {k: v.cpu() for k, v in learner.online.state_dict().items()},
                "learner": learner.state(),
                "config": cfglib.to_dict(cfg),
                "seed": cfg.seed,
                "step": step,
                "episode": episode,
                "wall_s": wall,
                "run_name": task.run_name,
                "run_dir": str(out),
                "rng": rng_state(rng),
                **task.extra_checkpoint(),
            },
        )

    env = simenv.make(cfg.env_id, **task.env_kwargs)
    writer = SummaryWriter(str(out))
    env_rate, upd_rate = RateMeter(), RateMeter()
    window = Window(cfg.window)
    bar = tqdm(total=cfg.total_steps, initial=step, desc=task.run_name, unit="step", mininterval=2.0)
    t_start = time.perf_counter() - wall
    t_session, step0, updates0 = time.perf_counter(), step, learner.updates
    update_s = 0.0
    last = None
    while step < cfg.total_steps:
        obs, info = env.reset(seed=simenv.train_seed(cfg.seed, episode))
        x = task.observe(obs)
        window.reset(x)
        seq, actions, rewards, terms, experts = [x], [], [], [], []
        ep_return, done, terminated, truncated = 0.0, False, False, False
        while not done and step < cfg.total_steps:
            eps = epsilon_at(step, cfg.eps_start, cfg.eps_end, cfg.eps_decay_steps)
            optimal = np.zeros(task.net.n_actions, bool)
            if use_expert:
                costs = np.asarray(task.expert(env, info), np.float64)
                if np.isfinite(costs).any():
                    optimal = costs == costs.min()
            p_expert = epsilon_at(step, cfg.expert_act_start, 0.0, cfg.eps_decay_steps)
            if optimal.any() and rng.random() < p_expert:
                a = int(rng.choice(np.flatnonzero(optimal)))
            else:
                a = epsilon_greedy(learner.online, window.array(), eps, rng)
            experts.append(optimal)
            obs, r, terminated, truncated, info = env.step(a)
            x = task.observe(obs)
            window.push(x)
            seq.append(x)
            actions.append(a)
            rewards.append(float(r))
            terms.append(bool(terminated))
            ep_return += float(r)
            done = bool(terminated or truncated)
            step += 1
            env_rate.add()
            bar.update(1)
            if step >= cfg.learning_starts and step % cfg.train_frequency == 0 and len(replay) >= cfg.batch_size:
                t0 = time.perf_counter()
                last = learner.update(replay.sample(cfg.batch_size, rng))
                update_s += time.perf_counter() - t0
                upd_rate.add()
            if step % cfg.log_every == 0:
                sps, ups = env_rate.rate(), upd_rate.rate()
                writer.add_scalar("perf/env_steps_per_s", sps, step)
                writer.add_scalar("perf/updates_per_s", ups, step)
                writer.add_scalar("perf/observe_ms", task.observe_ms(), step)
                writer.add_scalar("charts/epsilon", eps, step)
                if last is not None:
                    writer.add_scalar("losses/td_loss", last.loss, step)
                    writer.add_scalar("losses/q_mean", last.q_mean, step)
                    writer.add_scalar("losses/target_mean", last.target_mean, step)
                    writer.add_scalar("losses/grad_norm", last.grad_norm, step)
                    if use_expert:
                        writer.add_scalar("losses/margin_loss", last.margin_loss, step)
                        writer.add_scalar("charts/expert_agreement", last.expert_agreement, step)
                bar.set_postfix(sps=f"{sps:.1f}", ups=f"{ups:.1f}", eps=f"{eps:.2f}")
            if step % cfg.checkpoint_every == 0:
                wall = time.perf_counter() - t_start
                save()
        if done:
            replay.push(np.stack(seq), actions, rewards, terms, experts if use_expert else None)
            success = bool(info.get("success", False))
            writer.add_scalar("charts/episodic_return", ep_return, step)
            writer.add_scalar("charts/episodic_length", len(actions), step)
            writer.add_scalar("charts/success", float(success), step)
            row = {"step": step, "episode": episode, "return": round(ep_return, 4), "length": len(actions), "success": int(success)}
            append_csv(out / "curve.csv", {**row, **task.episode_info(info)})
            episode += 1
    bar.close()
    wall = time.perf_counter() - t_start
    save()
    env.close()
    writer.close()
    session_s = max(time.perf_counter() - t_session, 1e-9)
    n_upd = learner.updates - updates0
    summary = {
        "run_dir": str(out),
        "checkpoint": str(ckpt_path),
        "kind": task.kind,
        "algo": task.algo,
        "steps": step,
        "episodes": episode,
        "updates": learner.updates,
        "wall_s": round(wall, 2),
        "env_steps_per_s": round((step - step0) / session_s, 2),
        "updates_per_s": round(n_upd / session_s, 2),
        "update_ms": round(1000.0 * update_s / max(n_upd, 1), 2),
        "observe_ms": round(task.observe_ms(), 2),
        "replay_transitions": len(replay),
        "replay_mb": round(replay.nbytes() / 2**20, 2),
    }
    write_json(out / "summary.json", summary)
    return summary


def seed_run(cfg: QLearnConfig) -> None:
    seed_everything(cfg.seed, cfg.threads)
