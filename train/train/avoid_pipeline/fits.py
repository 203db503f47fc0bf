"""Imitation fits on labelled scan windows: the trunk (frameconv) and the frame D3RQN.

Moved from the probe ``arch_perfect.py`` (``fit``): set cross-entropy over the expert's label set
(``plan_imitate.set_cross_entropy``, values within ``tolerance`` of the best, critical weight) plus
``survival_weight`` x ``avoid_imitate.survival_loss``; Adam, batches drawn uniformly with
replacement, gradient norm clipped at 10. With ``all_steps`` a recurrent head is scored at every
frame of the window against that frame's own state's labels (:func:`scan.step_index`), as the
camera D3RQN was fitted.

Two options came later (session 50), both off by default so the shipped recipe's fits are unchanged:
``lr_final`` (as the planner's ``ImitateConfig`` has it) anneals the learning rate from ``lr`` to it
along a cosine over the fit, and
``precision = "bf16"`` runs the forward pass under CPU bf16 autocast (weights, Adam state and the
loss stay fp32). bf16 pays only on a CPU with native bf16 (AVX512-BF16 or AMX): on the 2-core EPYC
an imitation step (batch 128, Table 3's D3RQN) took 0.14-0.16 s against 0.21-0.26 s in fp32.
A third (session 51), also off by default: ``mirror`` augments each batch with left-right mirrored
windows (:func:`mirrored`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from tqdm import tqdm

from train import spec
from train.avoid_imitate import survival_loss
from train.avoid_pipeline import scan as scanlib
from train.plan_imitate import cosine_rate, set_cross_entropy


@dataclass
class FitConfig:
    """One imitation fit."""

    updates: int = 3000
    """gradient steps"""
    batch_size: int = 128
    """windows per step"""
    lr: float = 1e-3
    """Adam learning rate"""
    tolerance: float = 0.02
    """an action is in the label set when its expert value is within this of the best"""
    critical_weight: float = 4.0
    """weight of states where some action is outside the label set (set cross-entropy)"""
    survival_weight: float = 0.0
    """weight of the survival loss (-log p of the actions that survive as long as the best)"""
    all_steps: bool = False
    """score every frame of the window (recurrent heads), not only the last"""
    seed: int = 1
    """batch sampling and init seed"""
    log_every: int = 500
    """steps between tensorboard scalars and the progress line"""
    lr_final: float | None = None
    """None: ``lr`` throughout; else the cosine from ``lr`` at the first step to this at the last"""
    precision: Literal["fp32", "bf16"] = "fp32"
    """forward pass in fp32, or under CPU bf16 autocast (native bf16 CPUs only; see the module doc)"""
    mirror: bool = False
    """mirror each window of a batch with probability 1/2: bearing bins reversed, labels through
    ``spec.AVOID_MIRROR`` (the worlds and Table 4 are left-right symmetric, so it is a window of the
    mirrored world)"""

    KEY_OMITS_AT_DEFAULT: ClassVar[dict[str, Any]] = {"lr_final": None, "precision": "fp32", "mirror": False}
    """The fields added after runs existed (sessions 50-51), each with the value that fits as before
    them: at that value a stage key leaves the field out (``stages._key_config``)."""


PRECISIONS = ("fp32", "bf16")


def check(cfg: FitConfig) -> None:
    """Reject a fit config a run would fail on later, naming the field and its choices."""
    if cfg.lr_final is not None and not 0.0 <= cfg.lr_final <= cfg.lr:
        raise ValueError(f"fit lr_final {cfg.lr_final} must lie in [0, lr = {cfg.lr}] (or be left out for a constant rate)")
    if cfg.precision not in PRECISIONS:
        raise ValueError(f"fit precision {cfg.precision!r} is unknown; choose one of {', '.join(PRECISIONS)}")


def mirrored(x: torch.Tensor, ok: torch.Tensor, alive: torch.Tensor, flip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Windows ``x`` [B, 5, BINS] and their label / surviving sets ``ok``, ``alive`` ([B, 5] or
    [B, frames, 5]) with the rows where ``flip`` [B] is true mirrored: bins reversed (the scan runs left
    to right), actions permuted by ``spec.AVOID_MIRROR``."""
    perm = torch.tensor(spec.AVOID_MIRROR)
    f = flip.view(-1, *([1] * (x.dim() - 1)))
    x = torch.where(f, x.flip(-1), x)
    g = flip.view(-1, *([1] * (ok.dim() - 1)))
    return x, torch.where(g, ok[..., perm], ok), torch.where(g, alive[..., perm], alive)


def fit(model: torch.nn.Module, X: np.ndarray, Y: np.ndarray, cfg: FitConfig, writer=None, tag: str = "fit",
        opt: torch.optim.Optimizer | None = None) -> dict[str, Any]:
    """Fit ``model`` (windows -> scores; with ``cfg.all_steps`` a :class:`scan.FrameD3rqn`) on
    windows ``X`` [N, 5, 32] labelled by expert values ``Y`` [N, 5]. Returns the first and last
    logged loss and the training agreement (EMA) with the label sets. ``opt``: an Adam to continue
    (the DAgger rounds keep one, as the probe did); its learning rate is set by ``cfg`` (``lr``, ``lr_final``)."""
    check(cfg)
    rng = np.random.default_rng(cfg.seed)
    Xt = torch.from_numpy(np.ascontiguousarray(X, np.float32))
    ok, alive = scanlib.label_sets(np.asarray(Y, np.float32), cfg.tolerance)
    J = torch.from_numpy(scanlib.step_index(X)) if cfg.all_steps else None
    params = [p for p in model.parameters() if p.requires_grad]
    if opt is None:
        opt = torch.optim.Adam(params, lr=cfg.lr)
    for g in opt.param_groups:
        g["lr"] = cfg.lr
    ema, first, loss_v = None, None, float("nan")
    model.train()
    autocast = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if cfg.precision == "bf16" else contextlib.nullcontext
    for u in tqdm(range(cfg.updates), desc=tag, unit="step", mininterval=2.0):
        if cfg.lr_final is not None:
            for g in opt.param_groups:
                g["lr"] = cosine_rate(cfg.lr, cfg.lr_final, u, cfg.updates)
        i = torch.from_numpy(rng.integers(len(Xt), size=cfg.batch_size))
        x, lab = Xt[i], (J[i] if J is not None else i)
        ok_b, alive_b = ok[lab], alive[lab]
        if cfg.mirror:
            x, ok_b, alive_b = mirrored(x, ok_b, alive_b, torch.from_numpy(rng.random(cfg.batch_size) < 0.5))
        with autocast():
            if J is not None:
                q, _ = model.q.q_steps(model.features(x))
            else:
                q = model(x)
        q = q.float()
        loss, agree = set_cross_entropy(q, ok_b, cfg.critical_weight)
        if cfg.survival_weight:
            loss = loss + cfg.survival_weight * survival_loss(q, alive_b)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        loss_v = float(loss.detach())
        first = loss_v if first is None else first
        ema = float(agree) if ema is None else 0.99 * ema + 0.01 * float(agree)
        if writer is not None and ((u + 1) % cfg.log_every == 0 or u + 1 == cfg.updates):
            writer.add_scalar(f"{tag}/loss", loss_v, u + 1)
            writer.add_scalar(f"{tag}/agree_ema", ema, u + 1)
            writer.add_scalar(f"{tag}/lr", opt.param_groups[0]["lr"], u + 1)
    model.eval()
    return {"updates": cfg.updates, "states": int(len(Xt)), "first_loss": first, "last_loss": loss_v, "agree_ema": ema,
            "trained_parameters": int(sum(p.numel() for p in params))}
