"""``python -m train encoder-refit``: re-fit the encoder's FC layer (Table 2's last layer, 10240 ->
256, sigmoid) on its frozen conv stack, with eq. 8 plus an auxiliary range-scan loss.

Why: the 120-step contrastive encoder's features carry little of the scene's layout. A ridge
probe from its 256 features to the eye-level range scan (``QuadAvoidEnv.range_scan``) explained
about a quarter of the variance on held-out flights, and a policy flown on that scan (perfect
perception, the same expert and DAgger) reached 0.84 on validation flights where the policy on
the features reached 0.42. A stated deviation from 3.3 (whose loss is eq. 8 alone): the scan is
privileged (from the simulator's true scene), used only as a training target, like the expert's
labels; at flight time the encoder sees the camera image only and its architecture is Table 2's.

How: the conv stack is frozen, so its output is computed once per image for the clean image and
one augmented view (3.3.1) and cached. The FC and a linear head (256 -> 32 bins) are then fitted
with ``eq8(z_clean, z_aug, z_aug of another image) + aux_weight * MSE(head(z_clean), scan)``,
scan capped at ``spec.SCAN_CAP_M`` and scaled to [0, 1]. The anchor is the clean image because
random perspective moves columns, and the scan target is per column. The last ``holdout`` images
are not fitted; the checkpoint records the head's error on them.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from train import config as cfglib
from train import spec
from train.collect import DEFAULT_IMAGES, scans_path
from train.common import load_checkpoint, run_dir, save_checkpoint, seed_everything, write_json
from train.train_encoder import load_images
from train.vision import augment_batch, augmentation, contrastive_loss, load_frozen_encoder, preprocess, weights_digest


@dataclass
class EncoderRefitConfig:
    """Re-fit the encoder's FC on its frozen convs with eq. 8 + the auxiliary range-scan loss."""

    init: Path | None = None
    """encoder checkpoint (`python -m train encoder`) whose convs are kept (required)"""
    images: Path = DEFAULT_IMAGES
    """uint8 .npy [N, 240, 320, 3] from `python -m train collect`"""
    scans: Path | None = None
    """float32 .npy [N, 32] range scans, m, aligned with images; default <images>.scans.npy"""
    aux_weight: float = 1.0
    """weight of the auxiliary range-scan MSE against eq. 8 (0: eq. 8 alone)"""
    steps: int = 3000
    """gradient steps"""
    batch_size: int = 64
    """images per step (Table 7)"""
    lr: float = 1e-4
    """Adam learning rate of the FC and the head"""
    holdout: int = 1000
    """last images kept out of the fit to measure the head's error"""
    seed: int = 1
    """seed for the augmented views, head init and batch sampling"""
    threads: int = 2
    """torch CPU threads"""
    chunk: int = 50
    """images per conv pass while caching"""
    run_root: Path = Path("runs")
    """folder holding one subfolder per run"""
    run_name: str | None = None
    """run folder name; default encoder-refit__w<aux_weight>__s<seed>"""
    cache: Path | None = None
    """conv-output cache (.npz, fp16); default <run>/conv_cache.npz. Reused when it was made
    from the same encoder, images and seed"""


def _name(cfg: EncoderRefitConfig) -> str:
    return cfg.run_name or f"encoder-refit__w{cfg.aux_weight:g}__s{cfg.seed}"


def scan_targets(scans: np.ndarray, cap_m: float = spec.SCAN_CAP_M) -> torch.Tensor:
    """Range scans (m) -> the head's targets: capped at ``cap_m`` (default ``spec.SCAN_CAP_M``),
    scaled to [0, 1]. A lower cap spends the loss on the near ranges a decision depends on."""
    if not 0.0 < cap_m <= spec.SCAN_CAP_M:
        raise ValueError(f"scan cap {cap_m} m: must be in (0, {spec.SCAN_CAP_M}] (the scans are capped there)")
    return torch.from_numpy(np.minimum(np.asarray(scans, np.float32), cap_m) / cap_m)


def load_scans(images: Path, scans: Path | None, n: int) -> tuple[Path, np.ndarray]:
    """The range scans of ``images`` (``scans``, default ``<images>.scans.npy``), checked to hold
    one [SCAN_BINS] row per image; errors name the file and the fix."""
    spath = Path(scans) if scans is not None else scans_path(Path(images))
    if not spath.exists():
        raise FileNotFoundError(f"{spath}: no range scans; collect the images with scans (`python -m train collect --out {images}`)")
    arr = np.load(spath)
    if arr.shape != (n, spec.SCAN_BINS):
        raise ValueError(f"{spath}: scans are {arr.shape}, want [{n}, {spec.SCAN_BINS}] (one per image of {images})")
    return spath, arr


@torch.no_grad()
def conv_cache(encoder: torch.nn.Module, images: np.ndarray, chunk: int, desc: str = "conv cache") -> tuple[np.ndarray, np.ndarray]:
    """Flattened conv outputs ``[N, 10240]`` fp16 of each image and of one augmented view of it
    (chunk by chunk: clean pass, then the augmented pass, drawing from torch's global RNG)."""
    aug = augmentation()
    clean, view = [], []
    for k in tqdm(range(0, len(images), chunk), desc=desc, unit="chunk", mininterval=5.0):
        x = preprocess(np.ascontiguousarray(images[k : k + chunk]))
        clean.append(torch.flatten(encoder.convs(x), 1).half().numpy())
        view.append(torch.flatten(encoder.convs(augment_batch(aug, x)), 1).half().numpy())
    return np.concatenate(clean), np.concatenate(view)


def _evaluate(fc: torch.nn.Linear, head: torch.nn.Linear, clean: torch.Tensor, targets: torch.Tensor, fit: np.ndarray, held: np.ndarray) -> dict:
    with torch.no_grad():
        z = torch.sigmoid(fc(clean[held].float()))
        p = head(z)
        t = targets[held]
        mean = targets[fit].mean(0)
        ss = float(((t - mean) ** 2).sum())
        return {
            "holdout_mae_m": float((p - t).abs().mean()) * spec.SCAN_CAP_M,
            "holdout_mean_predictor_mae_m": float((mean - t).abs().mean()) * spec.SCAN_CAP_M,
            "holdout_r2": 1.0 - float(((p - t) ** 2).sum()) / max(ss, 1e-12),
            "feature_std": float(z.std(0).mean()),
        }


def train(cfg: EncoderRefitConfig) -> dict:
    if cfg.init is None:
        raise ValueError("--init: name the encoder checkpoint whose convs to keep (from `python -m train encoder`)")
    from torch.utils.tensorboard import SummaryWriter

    seed_everything(cfg.seed, cfg.threads)
    frozen = load_frozen_encoder(cfg.init, cfg.seed)
    encoder = frozen.encoder
    images = load_images(cfg.images)
    spath, scans = load_scans(Path(cfg.images), cfg.scans, len(images))
    if not 0 < cfg.holdout < len(images) - cfg.batch_size:
        raise ValueError(f"--holdout {cfg.holdout}: must leave at least --batch-size {cfg.batch_size} of {len(images)} images to fit")
    out = run_dir(cfg.run_root, _name(cfg))
    ckpt_path = out / "checkpoint.pt"
    cache_path = Path(cfg.cache) if cfg.cache is not None else out / "conv_cache.npz"
    key = {"encoder": weights_digest(encoder.state_dict()), "images": str(Path(cfg.images).resolve()), "n": len(images), "seed": cfg.seed, "chunk": cfg.chunk}
    t_start = time.perf_counter()
    cached = None
    if cache_path.exists():
        z = np.load(cache_path)
        if "key" in z.files and json.loads(str(z["key"])) == key:
            cached = (z["clean"], z["aug"])
            print(f"reusing {cache_path}")
    if cached is None:
        cached = conv_cache(encoder, images, cfg.chunk)
        tmp = cache_path.with_suffix(".tmp.npz")
        np.savez(tmp, clean=cached[0], aug=cached[1], key=np.array(json.dumps(key)))
        tmp.replace(cache_path)
    cache_s = time.perf_counter() - t_start
    clean, view = torch.from_numpy(cached[0]), torch.from_numpy(cached[1])
    targets = scan_targets(scans)
    fit, held = np.arange(len(images) - cfg.holdout), np.arange(len(images) - cfg.holdout, len(images))
    torch.manual_seed(cfg.seed)
    fc = torch.nn.Linear(encoder.fc.in_features, spec.FEATURES)
    fc.load_state_dict(encoder.fc.state_dict())
    head = torch.nn.Linear(spec.FEATURES, spec.SCAN_BINS)
    opt = torch.optim.Adam(list(fc.parameters()) + list(head.parameters()), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    writer = SummaryWriter(str(out))
    before = _evaluate(fc, head, clean, targets, fit, held)
    t0 = time.perf_counter()
    last = {}
    for step in tqdm(range(1, cfg.steps + 1), desc=_name(cfg), unit="step", mininterval=2.0):
        i = torch.from_numpy(rng.choice(fit, cfg.batch_size, replace=False))
        z1, z2 = torch.sigmoid(fc(clean[i].float())), torch.sigmoid(fc(view[i].float()))
        l8, pos, neg = contrastive_loss(z1, z2, torch.roll(z2, 1, 0))
        la = ((head(z1) - targets[i]) ** 2).mean()
        loss = l8 + cfg.aux_weight * la
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        last = {"eq8": l8.item(), "positive_dif": float(pos), "negative_dif": float(neg), "aux_mse": la.item()}
        if step % 100 == 0 or step == cfg.steps:
            for k, v in last.items():
                writer.add_scalar(f"losses/{k}", v, step)
            for k, v in _evaluate(fc, head, clean, targets, fit, held).items():
                writer.add_scalar(f"holdout/{k}", v, step)
    fit_s = time.perf_counter() - t0
    after = _evaluate(fc, head, clean, targets, fit, held)
    writer.close()
    state = {k: v.clone() for k, v in encoder.state_dict().items()}
    state["fc.weight"], state["fc.bias"] = fc.weight.detach().clone(), fc.bias.detach().clone()
    wall = time.perf_counter() - t_start
    init_ck = load_checkpoint(cfg.init)
    evaluation = {"before": before, "after": after, **last}
    save_checkpoint(ckpt_path, {
        "kind": "encoder", "algo": "contrastive + auxiliary range scan (FC re-fit on frozen convs)",
        "model": state, "aux_head": {k: v.detach().clone() for k, v in head.state_dict().items()},
        "config": cfglib.to_dict(cfg), "seed": cfg.seed, "step": cfg.steps, "wall_s": wall,
        "run_name": _name(cfg), "run_dir": str(out), "images": str(cfg.images), "scans": str(spath),
        "init": {"checkpoint": str(cfg.init), "step": init_ck.get("step"), "wall_s": init_ck.get("wall_s"), "config": init_ck.get("config")},
        "evaluation": evaluation,
    })
    summary = {"run_dir": str(out), "checkpoint": str(ckpt_path), "steps": cfg.steps, "wall_s": round(wall, 1),
               "cache_s": round(cache_s, 1), "fit_s": round(fit_s, 1), "before": before, "after": after}
    write_json(out / "summary.json", summary)
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EncoderRefitConfig, argv, prog="python -m train encoder-refit")
    print(json.dumps(train(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
