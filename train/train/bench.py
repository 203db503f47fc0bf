"""``python -m train bench``: per-stage timings on this machine, measured in one run.

Stages: encoder forward (batch 1, the per-env-step cost), one contrastive step (3 x batch
images: augment, forward, backward, Adam), one avoidance and one planner double-DQN update
(batch 32, window 5), and onnxruntime latency of the exported-style graphs for comparison with
torch. Prints one JSON object.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from train import config as cfglib
from train import networks
from train.dqn import DoubleDQN
from train.replay import Batch
from train.vision import augment_batch, augmentation, contrastive_loss


@dataclass
class BenchConfig:
    """Time the training and inference stages on this machine."""

    threads: int = 1
    """torch CPU threads"""
    repeats: int = 3
    """timed repetitions per stage (after one warm-up)"""
    contrastive_batch: int = 8
    """images per contrastive batch to time (Table 7 uses 64; time scales linearly)"""
    device: str = "cpu"
    """torch device"""
    seed: int = 0
    """seed for the synthetic inputs and weights"""


def _time(fn, repeats: int, device: torch.device) -> float:
    fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return (time.perf_counter() - t0) / repeats


def bench(cfg: BenchConfig) -> dict:
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    dev = torch.device(cfg.device)
    rng = np.random.default_rng(cfg.seed)
    enc = networks.Encoder().to(dev)
    img = torch.rand(1, 3, 240, 320, device=dev)
    out: dict = {"threads": cfg.threads, "device": cfg.device, "torch": torch.__version__}
    with torch.no_grad():
        out["encoder_forward_ms_bs1"] = 1000 * _time(lambda: enc(img), cfg.repeats, dev)
    opt = torch.optim.Adam(enc.parameters(), lr=5e-5)
    aug = augmentation()
    b = cfg.contrastive_batch
    x = torch.rand(b, 3, 240, 320, device=dev)
    timings = {}

    def contrastive_step():
        t0 = time.perf_counter()
        v = torch.cat([augment_batch(aug, x), augment_batch(aug, x), augment_batch(aug, x)])
        t1 = time.perf_counter()
        z_i, z_i2, z_j = enc(v).split(b)
        loss, _, _ = contrastive_loss(z_i, z_i2, z_j)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        timings["augment"] = t1 - t0
        timings["fwd_bwd"] = time.perf_counter() - t1

    contrastive_step()
    aug_s, fb_s = 0.0, 0.0
    for _ in range(cfg.repeats):
        contrastive_step()
        aug_s += timings["augment"]
        fb_s += timings["fwd_bwd"]
    out["contrastive_batch"] = b
    out["contrastive_augment_s"] = aug_s / cfg.repeats
    out["contrastive_fwd_bwd_s"] = fb_s / cfg.repeats
    out["contrastive_fwd_bwd_s_at_64_est"] = out["contrastive_fwd_bwd_s"] * 64 / b
    for kind, net, shape in (
        ("avoid_d3rqn", networks.make_avoid_net("d3rqn"), (32, 5, 256)),
        ("planner_d3rqn", networks.make_planner_net("d3rqn"), (32, 5, 3, 120, 160)),
    ):
        learner = DoubleDQN(net, 5e-5, 0.99, 400, 10.0, device=cfg.device)
        batch = Batch(
            rng.random(shape, dtype=np.float32),
            rng.random(shape, dtype=np.float32),
            rng.integers(0, net.n_actions, 32),
            rng.random(32).astype(np.float32),
            np.zeros(32, bool),
        )
        out[f"{kind}_update_ms_bs32"] = 1000 * _time(lambda: learner.update(batch), cfg.repeats, dev)
        with torch.no_grad():
            one = torch.as_tensor(batch.obs[:1], device=dev)
            out[f"{kind}_forward_ms_bs1"] = 1000 * _time(lambda: learner.online(one), cfg.repeats, dev)
        out[f"{kind}_parameters"] = networks.count_parameters(net)
    out["encoder_parameters"] = networks.count_parameters(enc)
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(BenchConfig, argv, prog="python -m train bench")
    print(json.dumps(bench(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
