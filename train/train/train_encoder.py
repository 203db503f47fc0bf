"""``python -m train encoder``: contrastive training of the encoder (eq. 8, Algorithm 2's encoder
phase, Table 7).

Each step draws a batch ``o_i`` and a batch ``o_j`` of other images, augments ``o_i`` twice and
``o_j`` once (3.3.1), and minimises ``Dif(z_i, z_i') + [1 - Dif(z_i, z_j)]`` with Dif the
Euclidean distance divided by sqrt(256) (features are sigmoid outputs in [0, 1]^256, so Dif is
in [0, 1]). ``--negatives shifted`` reuses the batch's own second views as negatives (z_j =
z'_{i+1}): one encoder pass fewer per step, the same loss otherwise.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import torch
from tqdm import tqdm

from train import config as cfglib
from train import networks, spec
from train.collect import DEFAULT_IMAGES
from train.common import bf16_cpu_warning, load_checkpoint, rng_state, run_dir, save_checkpoint, seed_everything, set_rng_state, write_json
from train.vision import augment_batch, augmentation, contrastive_loss, encoder_from_onnx, preprocess


@dataclass
class EncoderConfig:
    """Train the Table 2 encoder with the contrastive loss of eq. 8 on collected images."""

    images: Path = DEFAULT_IMAGES
    """uint8 .npy [N, 240, 320, 3] RGB from `python -m train collect`"""
    seed: int = 1
    """seed for batch sampling, augmentations and network init"""
    steps: int = 20_000
    """gradient steps"""
    batch_size: int = 64
    """images per batch (Table 7)"""
    lr: float = 5e-5
    """Adam learning rate (Table 7)"""
    negatives: Literal["separate", "shifted"] = "separate"
    """separate: a second batch o_j (Algorithm 2); shifted: other images' second views"""
    run_root: Path = Path("runs")
    """folder holding one subfolder per run"""
    run_name: str | None = None
    """run folder name; default encoder__<negatives>__s<seed>"""
    checkpoint_every: int = 500
    """steps between resumable checkpoints (and one at the end)"""
    checkpoint_minutes: float = 5.0
    """also checkpoint once this much wall time has passed since the last one: on a CPU a step
    takes 10-40 s, so 500 steps would be hours of work lost to an interruption"""
    resume: bool = True
    """continue from runs/<run>/checkpoint.pt when it exists"""
    log_every: int = 10
    """steps between tensorboard scalars"""
    threads: int = 1
    """torch CPU threads"""
    device: str = "cpu"
    """torch device for the encoder and the augmentations (cpu, cuda)"""
    init: Literal["he", "torch"] = "he"
    """he: He-normal convs and a scaled FC (networks.he_init_encoder); torch: PyTorch's default,
    under which Table 2's depth collapses every feature to the same value (eq. 8 stuck at 1)"""
    init_from: Path | None = None
    """start from this encoder checkpoint's weights instead of --init (a new run's step 0), or
    from an exported encoder.onnx (its fp16-stored weights restored to fp32: how a shipped
    encoder is trained further once its run folder is gone)"""
    aux_weight: float = 0.0
    """weight of the auxiliary range-scan loss, MSE(head(z), scan / 15 m) on the clean image's
    features (a stated deviation from 3.3, see train.encoder_refit); 0: eq. 8 alone (the paper).
    When > 0 the eq. 8 anchor is the clean image (the scan is per image column, and random
    perspective moves columns) and the positive its augmented view"""
    scans: Path | None = None
    """range scans aligned with --images (float32 [N, 32], m); default <images>.scans.npy"""
    holdout: int = 500
    """with --aux-weight: the last images, never fitted, on which the head's error is logged"""
    aux_cap_m: float = spec.SCAN_CAP_M
    """with --aux-weight: ranges beyond this (m) count as this, so the scan loss is spent on the
    near field (the expert's 12-decision lookahead covers ~10 m); at most the scans' 15 m cap"""
    precision: Literal["fp32", "bf16"] = "fp32"
    """bf16: the encoder's forward and backward under bfloat16 autocast, channels-last (weights,
    Adam state and the losses stay fp32). Only on CPUs with native bf16 (a warning says so
    otherwise: an AVX2-only CPU emulates it, slower than fp32). On an AMX Xeon that is ~6x faster per
    image (fwd+bwd 0.032 s against 0.197 s, batch 16, 1 thread) and per step (1.15 s against
    7.74 s, batch 32, 2 threads). The exported model is fp32
    either way; fp32 here is the reference path"""
    aux_init_images: int = 1000
    """with --aux-weight: the head starts as the ridge readout of the starting encoder's features
    on this many fitted images, so the encoder's first gradients come from a useful head (a
    random head lagged the ridge readout, R^2 0.03 vs ~0.4, after 50 steps)"""


def _name(cfg: EncoderConfig) -> str:
    return cfg.run_name or f"encoder__{cfg.negatives}__s{cfg.seed}"


def load_images(path: Path) -> np.ndarray:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no images; collect them with `python -m train collect --out {path}`")
    images = np.load(path, mmap_mode="r")
    want = (spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH, 3)
    if images.dtype != np.uint8 or images.ndim != 4 or tuple(images.shape[1:]) != want:
        raise ValueError(f"{path}: images are {images.dtype} {images.shape}, want uint8 [N, {want[0]}, {want[1]}, 3]")
    if len(images) < 2:
        raise ValueError(f"{path}: need at least 2 images for negative pairs, found {len(images)}")
    return images


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def sample_pairs(n: int, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Indices i (distinct when n >= batch) and j with j != i elementwise: a negative pair is
    always two different images, for both --negatives modes."""
    i = rng.choice(n, batch, replace=False) if n >= batch else rng.integers(0, n, batch)
    j = (i + rng.integers(1, n, batch)) % n
    return i, j


@torch.no_grad()
def holdout_scan_error(encoder, head, images: np.ndarray, targets: torch.Tensor, n_fit: int, device: torch.device, chunk: int = 50, cap_m: float = spec.SCAN_CAP_M) -> dict:
    """The aux head's range-scan error on the held-out images ``n_fit ..`` (clean): MAE in m and
    R^2 against the fitted images' mean scan."""
    was = encoder.training
    encoder.eval()
    preds = [head(encoder(preprocess(np.ascontiguousarray(images[k : min(k + chunk, len(images))])).to(device))) for k in range(n_fit, len(images), chunk)]
    encoder.train(was)
    p, t, mean = torch.cat(preds), targets[n_fit:], targets[:n_fit].mean(0)
    return {"holdout_mae_m": float((p - t).abs().mean()) * cap_m,
            "holdout_r2": 1.0 - float(((p - t) ** 2).sum()) / max(float(((t - mean) ** 2).sum()), 1e-12)}


@torch.no_grad()
def ridge_init_head(encoder, head: torch.nn.Linear, images: np.ndarray, targets: torch.Tensor, n: int, device: torch.device, lam: float = 1.0, chunk: int = 50) -> None:
    """Set ``head`` to the ridge regression (``lam``, bias unpenalised) of ``targets[:n]`` on the
    encoder's features of ``images[:n]`` (clean, eval mode)."""
    was = encoder.training
    encoder.eval()
    z = torch.cat([encoder(preprocess(np.ascontiguousarray(images[k : min(k + chunk, n)])).to(device)) for k in range(0, n, chunk)]).double()
    encoder.train(was)
    x = torch.cat([z, torch.ones(len(z), 1, dtype=z.dtype, device=z.device)], 1)
    reg = lam * torch.eye(x.shape[1], dtype=z.dtype, device=z.device)
    reg[-1, -1] = 0.0
    w = torch.linalg.solve(x.T @ x + reg, x.T @ targets[:n].double())
    head.weight.copy_(w[:-1].T.float())
    head.bias.copy_(w[-1].float())


def train(cfg: EncoderConfig) -> dict:
    from torch.utils.tensorboard import SummaryWriter

    seed_everything(cfg.seed, cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    images = load_images(cfg.images)
    out = run_dir(cfg.run_root, _name(cfg))
    device = torch.device(cfg.device)
    encoder = networks.Encoder()
    if cfg.init == "he":
        networks.he_init_encoder(encoder)
    if cfg.init_from is not None and Path(cfg.init_from).suffix == ".onnx":
        encoder.load_state_dict(encoder_from_onnx(Path(cfg.init_from), "--init-from").state_dict())
    elif cfg.init_from is not None:
        src = load_checkpoint(cfg.init_from)
        if src.get("kind") != "encoder":
            raise ValueError(f"--init-from {cfg.init_from}: a {src.get('kind')!r} checkpoint, not an encoder")
        encoder.load_state_dict(src["model"])
    encoder = encoder.to(device)
    bf16 = cfg.precision == "bf16"
    if bf16 and device.type == "cpu" and (slow := bf16_cpu_warning()):
        print(f"warning: {slow}", file=sys.stderr)
    if bf16:
        encoder = encoder.to(memory_format=torch.channels_last)
    head, targets, n_fit = None, None, len(images)
    if cfg.aux_weight > 0:
        from train.encoder_refit import load_scans, scan_targets

        _, scans = load_scans(Path(cfg.images), cfg.scans, len(images))
        if not 0 < cfg.holdout < len(images) - 1:
            raise ValueError(f"--holdout {cfg.holdout}: must leave images to fit among {len(images)}")
        targets, n_fit = scan_targets(scans, cfg.aux_cap_m).to(device), len(images) - cfg.holdout
        head = torch.nn.Linear(spec.FEATURES, spec.SCAN_BINS).to(device)
    params = list(encoder.parameters()) + (list(head.parameters()) if head is not None else [])
    opt = torch.optim.Adam(params, lr=cfg.lr)
    step, wall = 0, 0.0
    ckpt_path = out / "checkpoint.pt"
    if cfg.resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        if ckpt.get("kind") != "encoder":
            raise ValueError(f"{ckpt_path}: holds a {ckpt.get('kind')} checkpoint; pick another --run-name")
        encoder.load_state_dict(ckpt["model"])
        if head is not None:
            if "aux_head" not in ckpt:
                raise ValueError(f"{ckpt_path}: trained without --aux-weight; resume it without, or pick another --run-name")
            head.load_state_dict(ckpt["aux_head"])
        opt.load_state_dict(ckpt["optimizer"])
        step, wall = ckpt["step"], ckpt["wall_s"]
        set_rng_state(ckpt["rng"], rng)
        print(f"resumed {ckpt_path} at step {step}")
    elif head is not None:
        ridge_init_head(encoder, head, images, targets, min(cfg.aux_init_images, n_fit), device)

    def save(evaluation: dict) -> None:
        save_checkpoint(
            ckpt_path,
            {
                "kind": "encoder",
                "algo": "contrastive" if head is None else f"contrastive + {cfg.aux_weight:g} x auxiliary range scan",
                "model": {k: v.cpu() for k, v in encoder.state_dict().items()},
                "optimizer": opt.state_dict(),
                "config": cfglib.to_dict(cfg),
                "seed": cfg.seed,
                "step": step,
                "wall_s": wall,
                "run_name": _name(cfg),
                "run_dir": str(out),
                "images": str(cfg.images),
                **({"aux_head": {k: v.cpu() for k, v in head.state_dict().items()}} if head is not None else {}),
                "rng": rng_state(rng),
                "evaluation": evaluation,
            },
        )

    aug = augmentation()
    writer = SummaryWriter(str(out))
    t_start = time.perf_counter() - wall
    last_save = time.perf_counter()
    timing = {"augment_s": 0.0, "fwd_bwd_s": 0.0, "steps": 0}
    last = {}
    bar = tqdm(total=cfg.steps, initial=step, desc=_name(cfg), unit="step", mininterval=2.0)
    encoder.train()
    while step < cfg.steps:
        i, j = sample_pairs(n_fit, cfg.batch_size, rng)
        t0 = time.perf_counter()
        x_i = preprocess(np.ascontiguousarray(images[i])).to(device)
        v1 = x_i if head is not None else augment_batch(aug, x_i)
        v2 = augment_batch(aug, x_i)
        vj = augment_batch(aug, preprocess(np.ascontiguousarray(images[j])).to(device)) if cfg.negatives == "separate" else None
        _sync(device)
        t1 = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            x = torch.cat([v1, v2] if vj is None else [v1, v2, vj])
            z = encoder(x.contiguous(memory_format=torch.channels_last) if bf16 else x).float()
        if vj is None:
            z_i, z_i2 = z[: cfg.batch_size], z[cfg.batch_size :]
            z_j = torch.roll(z_i2, 1, dims=0)
        else:
            z_i, z_i2, z_j = z.split(cfg.batch_size)
        loss, pos, neg = contrastive_loss(z_i, z_i2, z_j)
        eq8 = loss
        aux = None
        if head is not None:
            aux = ((head(z_i) - targets[torch.from_numpy(i).to(device)]) ** 2).mean()
            loss = eq8 + cfg.aux_weight * aux
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(device)
        t2 = time.perf_counter()
        step += 1
        timing["augment_s"] += t1 - t0
        timing["fwd_bwd_s"] += t2 - t1
        timing["steps"] += 1
        last = {"loss": float(eq8.item()), "positive_dif": float(pos), "negative_dif": float(neg)}
        if aux is not None:
            last["aux_mse"] = float(aux.item())
        bar.update(1)
        if step % cfg.log_every == 0 or step == cfg.steps:
            writer.add_scalar("losses/contrastive", last["loss"], step)
            writer.add_scalar("losses/positive_dif", last["positive_dif"], step)
            writer.add_scalar("losses/negative_dif", last["negative_dif"], step)
            if aux is not None:
                writer.add_scalar("losses/aux_mse", last["aux_mse"], step)
            writer.add_scalar("perf/fwd_bwd_s_per_batch", t2 - t1, step)
            writer.add_scalar("perf/augment_s_per_batch", t1 - t0, step)
            writer.add_scalar("perf/images_per_s", (3 if vj is not None else 2) * cfg.batch_size / (t2 - t0), step)
            bar.set_postfix(loss=f"{last['loss']:.3f}", pos=f"{last['positive_dif']:.3f}", neg=f"{last['negative_dif']:.3f}")
        if step % cfg.checkpoint_every == 0 or time.perf_counter() - last_save >= 60.0 * cfg.checkpoint_minutes:
            wall = time.perf_counter() - t_start
            if head is not None:
                last.update(holdout_scan_error(encoder, head, images, targets, n_fit, device, cap_m=cfg.aux_cap_m))
                for k in ("holdout_mae_m", "holdout_r2"):
                    writer.add_scalar(f"holdout/{k}", last[k], step)
            save(last)
            last_save = time.perf_counter()
    bar.close()
    wall = time.perf_counter() - t_start
    if head is not None:
        last.update(holdout_scan_error(encoder, head, images, targets, n_fit, device, cap_m=cfg.aux_cap_m))
    save(last)
    writer.close()
    n = max(timing["steps"], 1)
    summary = {
        "run_dir": str(out),
        "checkpoint": str(ckpt_path),
        "steps": step,
        "wall_s": round(wall, 2),
        "augment_s_per_batch": round(timing["augment_s"] / n, 4),
        "fwd_bwd_s_per_batch": round(timing["fwd_bwd_s"] / n, 4),
        "batch_size": cfg.batch_size,
        "negatives": cfg.negatives,
        "precision": cfg.precision,
        **last,
    }
    write_json(out / "summary.json", summary)
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EncoderConfig, argv, prog="python -m train encoder")
    print(json.dumps(train(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
