"""Camera distillation: the encoder's last convolutions and FC fitted to the trunk's features.

Moved from the probe ``distill_camera.py`` (``TAIL=2 collect`` and ``TAIL=2 fit``, session 33):

- :func:`collect`: a scan policy flies training seeds (a random action with probability
  ``noise``); per decision the output of the encoder's frozen convolutions before its last ``tail``
  (conv 8's with tail 2: 256 x 15 x 20, fp16) is cached with the frame's true depth scan, its
  flight seed and step;
- :func:`fit`: those last ``tail`` convolutions and the FC are fitted by mean squared error of
  the encoder's sigmoid features to the frozen trunk's features of the frame's scan (privileged, a
  training target only); the last ``hold_flights`` flights are held out and scored every
  ``score_every`` steps (feature error, and the head's argmax on 5-frame windows of predicted
  features against the same windows of true features); the encoder with the lowest held-out
  error is kept. At flight time the encoder sees the camera image only.

  With ``q_weight`` > 0 the fit also matches the frozen head's decisions (session 49): per sampled
  frame, the head's action distribution (softmax of its Q) on the frame's 5-frame window of
  predicted features is pulled to the one on the window of true features by KL divergence. The
  window's earlier four frames are predicted by the current encoder too, without gradient; the
  frame itself has its differentiable prediction.
  Feature MSE alone weighs every feature alike, while the head reads some far more than others;
  session 48 measured 0.83-0.85 held-out action agreement with MSE alone. In session 49 the term
  (weights 0.05 and 1.0) gave lower agreement than MSE alone at equal steps, at ~4x the cost of a
  step, so it is off by default (results/avoid/README.md, session 49).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from train import networks, spec
from train.avoid_pipeline import flying
from train.avoid_pipeline import scan as scanlib
from train.vision import preprocess


@dataclass
class DistillCollectConfig:
    """Flights whose camera frames (as cached conv activations) and depth scans the fit uses."""

    flights: int = 600
    """flights (seeds seed_start ..)"""
    seed_start: int = 300_000
    """first training seed (disjoint from the DAgger and RL ranges)"""
    noise: float = 0.1
    """probability of a random action instead of the policy's, for states off its path"""
    tail: int = 2
    """the encoder's last convolutions the fit trains (0: the FC alone)"""
    workers: int = 2
    """processes flying side by side"""
    seed: int = 1
    """the random actions' stream"""


@dataclass
class DistillFitConfig:
    """The MSE fit of the encoder's tail and FC to the trunk's features."""

    steps: int = 3000
    """gradient steps"""
    batch_size: int = 128
    """frames per step"""
    lr: float = 3e-4
    """Adam learning rate"""
    hold_flights: int = 40
    """last collection flights held out (scored, never fitted)"""
    score_every: int = 500
    """steps between held-out scores (the best kept)"""
    q_weight: float = 0.0
    """weight of the head-decision term (KL of the head's softmax on predicted against true windows; 0: MSE alone)"""
    keep_by: Literal["held_mse", "held_action_agree"] = "held_mse"
    """which held-out score picks the kept encoder (lowest error, or highest action agreement)"""
    seed: int = 1
    """batch sampling seed"""
    threads: int = 2
    """torch threads"""


def cut_of(tail: int) -> int:
    """Index into ``Encoder.convs`` ([Conv2d, ReLU] x 10) where its last ``tail`` convolutions begin."""
    if not 0 <= tail <= len(networks.ENCODER_CONVS):
        raise ValueError(f"tail = {tail}: the encoder has {len(networks.ENCODER_CONVS)} convolutions; give 0 (the FC alone) to 10")
    return 2 * (len(networks.ENCODER_CONVS) - tail)


def frozen(module: torch.nn.Module) -> torch.nn.Module:
    for p in module.parameters():
        p.requires_grad_(False)
    return module.eval()


@dataclass
class CollectJob:
    seeds: list[int]
    encoder: networks.Encoder
    policy: torch.nn.Module
    noise: float
    rng_seed: int
    tail: int
    part: str


def collect_job(job: CollectJob) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    torch.set_num_threads(1)
    rng = np.random.default_rng(job.rng_seed)
    env = flying.make_env()
    cut = cut_of(job.tail)
    C, Z, S, T = [], [], [], []
    for s in job.seeds:
        frame = env.reset(int(s))
        win = None
        for t in range(spec.SUCCESS_DECISIONS):
            z = scanlib.scan(env)
            with torch.no_grad():
                c = job.encoder.convs[:cut](preprocess(frame))
            C.append((c if job.tail else torch.flatten(c, 1))[0].half().numpy())
            Z.append(z)
            S.append(int(s))
            T.append(t)
            win = np.repeat(z[None], scanlib.WINDOW, 0) if win is None else np.concatenate([win[1:], z[None]])
            if rng.random() < job.noise:
                a = int(rng.integers(5))
            else:
                with torch.no_grad():
                    a = int(job.policy(torch.from_numpy(win[None])).argmax())
            frame, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    np.save(job.part, np.stack(C))  # a worker's share of a cache of GBs goes to disk, not through the pool's pipe
    return job.part, np.stack(Z), np.array(S), np.array(T)


def collect(cfg: DistillCollectConfig, encoder: networks.Encoder, policy: torch.nn.Module, folder: Path) -> dict[str, Any]:
    """Fly and cache (see the module doc); writes ``conv.npy`` (fp16 [N, ...]) and ``frames.npz``
    (scan [N, 32], seed [N], t [N]), flight by flight, step by step."""
    encoder, policy = frozen(encoder), frozen(policy)
    jobs = [CollectJob(c, encoder, policy, cfg.noise, cfg.seed * 1000 + i, cfg.tail, str(folder / f"conv.part{i}.npy"))
            for i, c in enumerate(flying.split(list(range(cfg.seed_start, cfg.seed_start + cfg.flights)), max(cfg.workers, 1))) if c]
    parts = flying.parallel(collect_job, jobs, cfg.workers)
    Z, S, T = (np.concatenate([p[k] for p in parts]) for k in range(1, 4))
    src = [np.load(p[0], mmap_mode="r") for p in parts]
    C = np.lib.format.open_memmap(folder / "conv.npy", mode="w+", dtype=np.float16, shape=(len(S), *src[0].shape[1:]))
    row = 0
    for a in src:  # each part holds whole flights in order, so the parts one after another do too
        for b in range(0, len(a), 1000):
            C[row:row + len(a[b:b + 1000])] = a[b:b + 1000]
            row += len(a[b:b + 1000])
    C.flush()
    del C, src
    for p in parts:
        os.remove(p[0])
    np.savez(folder / "frames.npz", scan=Z, seed=S, t=T, tail=np.array(cfg.tail))
    return {"frames": int(len(S)), "flights": cfg.flights, "seeds": [cfg.seed_start, cfg.seed_start + cfg.flights]}


def windows(rows: np.ndarray, T: np.ndarray) -> np.ndarray:
    """[N, 5] row indices of each row's 5-frame window (its flight's earlier rows, the first
    repeated, as the runtime pads)."""
    back = np.arange(scanlib.WINDOW - 1, -1, -1)[None, :]
    return rows[:, None] - np.minimum(back, T[rows][:, None])


def fit(cfg: DistillFitConfig, encoder: networks.Encoder, head: scanlib.FrameD3rqn, conv: np.ndarray, frames: dict,
        writer=None) -> tuple[networks.Encoder, dict[str, Any]]:
    """Fit ``encoder``'s tail and FC (see the module doc); returns the kept encoder and its scores."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    tail = int(frames["tail"])
    S, T = np.asarray(frames["seed"]), np.asarray(frames["t"])
    C = torch.from_numpy(np.asarray(conv))
    head = frozen(head)
    with torch.no_grad():
        target = head.trunk(torch.from_numpy(np.asarray(frames["scan"], np.float32)))
    seeds = np.unique(S)
    if len(seeds) <= cfg.hold_flights:
        raise ValueError(f"distill: {len(seeds)} collected flights, need more than hold_flights = {cfg.hold_flights}")
    held = np.isin(S, seeds[-cfg.hold_flights:]) if cfg.hold_flights else np.zeros(len(S), bool)
    fit_rows, held_rows = np.flatnonzero(~held), np.flatnonzero(held)
    fc, convs = encoder.fc, encoder.convs[cut_of(tail):]
    params = list(fc.parameters()) + list(convs.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=cfg.lr)

    def features(x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-3] if tail else x.shape[:-1]
        x = x.reshape(-1, *x.shape[len(lead):]).float()
        return torch.sigmoid(fc(torch.flatten(convs(x), 1))).reshape(*lead, -1)

    def score() -> dict[str, float]:
        if not len(held_rows):
            return {"held_mse": float("nan"), "held_action_agree": float("nan")}
        with torch.no_grad():
            pred = torch.cat([features(C[i]) for i in np.array_split(held_rows, max(1, len(held_rows) // 64))])
            full = target.clone()
            full[held_rows] = pred
            W = torch.from_numpy(windows(held_rows, T))
            agree = (head.q(target[W]).argmax(-1) == head.q(full[W]).argmax(-1)).float().mean()
        return {"held_mse": float(((pred - target[held_rows]) ** 2).mean()), "held_action_agree": float(agree)}

    def better(sc: dict[str, float]) -> bool:
        if cfg.keep_by == "held_action_agree":
            return sc["held_action_agree"] > best["held_action_agree"]
        return sc["held_mse"] < best["held_mse"]

    if cfg.keep_by not in ("held_mse", "held_action_agree"):
        raise ValueError(f"distill_fit.keep_by = {cfg.keep_by!r}: give 'held_mse' or 'held_action_agree'")
    best = {"step": 0, **score()}
    start = dict(best)
    kept = {k: v.detach().clone() for k, v in encoder.state_dict().items()}
    loss = mse = qkl = torch.zeros(())
    for u in tqdm(range(cfg.steps), desc="distill", unit="step", mininterval=2.0):
        i = torch.from_numpy(rng.choice(fit_rows, size=cfg.batch_size))
        f = features(C[i])
        mse = ((f - target[i]) ** 2).mean()
        loss = mse
        if cfg.q_weight > 0:
            W = torch.from_numpy(windows(i.numpy(), T))
            with torch.no_grad():
                earlier = features(C[W[:, :-1]])
                p_true = torch.softmax(head.q(target[W]), -1)
            win = torch.cat([earlier, f[:, None]], 1)
            qkl = torch.nn.functional.kl_div(torch.log_softmax(head.q(win), -1), p_true, reduction="batchmean")
            loss = mse + cfg.q_weight * qkl
        opt.zero_grad()
        loss.backward()
        opt.step()
        if (u + 1) % cfg.score_every == 0 or u + 1 == cfg.steps:
            sc = {"step": u + 1, **score()}
            if writer is not None:
                writer.add_scalar("distill/train_mse", float(mse.detach()), u + 1)
                writer.add_scalar("distill/train_q_kl", float(qkl.detach()), u + 1)
                writer.add_scalar("distill/held_mse", sc["held_mse"], u + 1)
                writer.add_scalar("distill/held_action_agree", sc["held_action_agree"], u + 1)
            if not len(held_rows) or better(sc):
                best = sc
                kept = {k: v.detach().clone() for k, v in encoder.state_dict().items()}
    encoder.load_state_dict(kept)
    for p in encoder.parameters():
        p.requires_grad_(False)
    return encoder.eval(), {"tail": tail, "rows": int(len(fit_rows)), "held_rows": int(len(held_rows)), "before": start, "kept": best,
                            "last_train_mse": float(mse.detach()), "last_train_q_kl": float(qkl.detach())}
