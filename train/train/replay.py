"""Episodic replay of observation windows (Algorithms 1 and 2: "push local memory into M").

Whole episodes are stored; a sample is a transition ``t`` of an episode together with the window
``Omega_t`` (the ``window`` observations up to ``t``) and ``Omega_{t+1}``. Before an episode has
``window`` observations, the window is filled by repeating its first observation, exactly as
the agents fill their window when acting (:class:`Window`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np


class FeatureCodec:
    """Stores observation arrays as float16 (encoder features, exact enough for Q-learning)."""

    def encode(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=np.float16)

    def decode(self, stored: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return stored[idx].astype(np.float32)

    def nbytes(self, stored: np.ndarray) -> int:
        return int(stored.nbytes)


class DeltaCodec:
    """Stores an episode of maps as its first frame (sparse) plus sparse per-step differences.

    Planner observations (3x120x160 float32, 230 kB) are mostly zeros and change in a few pixels
    per step (the position disc), so an episode costs a few kB plus ~0.2 kB per step instead of
    230 kB per step. Values are kept as float16.
    """

    def encode(self, obs: np.ndarray) -> dict[str, Any]:
        obs = np.asarray(obs, dtype=np.float16)
        flat = obs.reshape(len(obs), -1)
        base = flat[0]
        nz = np.flatnonzero(base).astype(np.int32)
        diffs = []
        for frame in flat:
            idx = np.flatnonzero(frame != base).astype(np.int32)
            diffs.append((idx, frame[idx]))
        return {"shape": obs.shape[1:], "base_idx": nz, "base_val": base[nz], "diffs": diffs}

    def decode(self, stored: dict[str, Any], idx: np.ndarray) -> np.ndarray:
        shape = stored["shape"]
        size = int(np.prod(shape))
        base = np.zeros(size, np.float32)
        base[stored["base_idx"]] = stored["base_val"]
        out = np.broadcast_to(base, (len(idx), size)).copy()
        for row, k in enumerate(np.asarray(idx)):
            i, v = stored["diffs"][int(k)]
            out[row, i] = v
        return out.reshape((len(idx),) + tuple(shape))

    def nbytes(self, stored: dict[str, Any]) -> int:
        return int(stored["base_idx"].nbytes + stored["base_val"].nbytes + sum(i.nbytes + v.nbytes for i, v in stored["diffs"]))


@dataclass
class Episode:
    obs: Any
    """codec-encoded observations, length + 1 of them (the last is after the last action)"""
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    """True where the transition ended the episode without bootstrapping (collision, goal)"""
    expert: np.ndarray | None = None
    """[steps, n_actions] bool: per step, the set of expert (optimal) actions at that state
    (all False: the expert had none), for the demonstration loss"""

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class Batch:
    obs: np.ndarray
    """windows Omega_t, [B, window, ...]"""
    next_obs: np.ndarray
    """windows Omega_{t+1}, [B, window, ...]"""
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    expert: np.ndarray | None = None
    """[B, n_actions] bool, the expert actions at Omega_t's last state (None: no expert in the run)"""


def window_indices(t: np.ndarray, window: int) -> np.ndarray:
    """Observation indices ``t - window + 1 .. t + 1`` (window + 1 of them), clipped at 0."""
    offsets = np.arange(-window + 1, 2)
    return np.maximum(t[:, None] + offsets[None, :], 0)


class EpisodeReplay:
    """FIFO of whole episodes holding at most ``capacity`` transitions."""

    def __init__(self, capacity: int, window: int, codec: FeatureCodec | DeltaCodec) -> None:
        if capacity <= 0 or window <= 0:
            raise ValueError("replay capacity and window must be positive")
        self.capacity = capacity
        self.window = window
        self.codec = codec
        self.episodes: deque[Episode] = deque()
        self.transitions = 0

    def __len__(self) -> int:
        return self.transitions

    def push(self, obs: np.ndarray, actions, rewards, terminated, expert=None) -> None:
        """Add one episode: ``obs`` has one more entry than ``actions``; ``expert`` (optional)
        per step a bool mask of the expert's actions, all False where it had none."""
        actions = np.asarray(actions, np.int64)
        if len(actions) == 0:
            return
        if len(obs) != len(actions) + 1:
            raise ValueError(f"an episode of {len(actions)} actions needs {len(actions) + 1} observations, got {len(obs)}")
        if expert is not None and len(expert) != len(actions):
            raise ValueError(f"an episode of {len(actions)} actions needs {len(actions)} expert actions, got {len(expert)}")
        exp = None if expert is None else np.asarray(expert, bool)
        ep = Episode(self.codec.encode(obs), actions, np.asarray(rewards, np.float32), np.asarray(terminated, bool), exp)
        self.episodes.append(ep)
        self.transitions += len(ep)
        while self.transitions > self.capacity and len(self.episodes) > 1:
            self.transitions -= len(self.episodes.popleft())

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        if self.transitions == 0:
            raise ValueError("replay is empty")
        lengths = np.fromiter((len(e) for e in self.episodes), np.int64, len(self.episodes))
        flat = rng.integers(0, lengths.sum(), batch_size)
        ends = np.cumsum(lengths)
        ep_idx = np.searchsorted(ends, flat, side="right")
        t = flat - (ends[ep_idx] - lengths[ep_idx])
        seqs, acts, rews, terms, exps = [], [], [], [], []
        for e, ti in zip(ep_idx, t):
            ep = self.episodes[int(e)]
            idx = window_indices(np.array([ti]), self.window)[0]
            seqs.append(self.codec.decode(ep.obs, idx))
            acts.append(ep.actions[ti])
            rews.append(ep.rewards[ti])
            terms.append(ep.terminated[ti])
            exps.append(getattr(ep, "expert", None))
            if exps[-1] is not None:
                exps[-1] = exps[-1][ti]
        seq = np.stack(seqs)
        expert = None
        if any(e is not None for e in exps):
            width = next(len(e) for e in exps if e is not None)
            expert = np.stack([np.zeros(width, bool) if e is None else e for e in exps])
        return Batch(seq[:, :-1], seq[:, 1:], np.array(acts), np.array(rews, np.float32), np.array(terms, bool), expert)

    def nbytes(self) -> int:
        return sum(self.codec.nbytes(e.obs) for e in self.episodes)

    def state(self) -> dict[str, Any]:
        """Picklable contents, for resumable checkpoints."""
        return {"capacity": self.capacity, "window": self.window, "episodes": list(self.episodes)}

    def load_state(self, state: dict[str, Any]) -> None:
        self.episodes = deque(state["episodes"])
        self.transitions = sum(len(e) for e in self.episodes)


class Window:
    """The agent's last ``size`` observations, oldest first; filled with the first one at reset."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.items: deque[np.ndarray] = deque(maxlen=size)

    def reset(self, first: np.ndarray) -> None:
        self.items.clear()
        for _ in range(self.size):
            self.items.append(first)

    def push(self, obs: np.ndarray) -> None:
        self.items.append(obs)

    def array(self) -> np.ndarray:
        return np.stack(list(self.items))
