"""One eq. 8 training step of the Table 2 encoder in fp32 against bf16 autocast, one JSON line.

The step is what ``train-encoder`` does per batch (forward of ``2 x batch`` images, backward,
Adam), on random images, so it times the arithmetic only. bf16 is fast only on a CPU with native
bfloat16 (AVX512-BF16 or AMX: ``train.common.native_bf16_cpu``); elsewhere torch emulates it.
Compare the two within one run: the machines are shared.

    PYTHONPATH=train .venv/bin/python train/research/encoder_precision.py --threads 1
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import torch

from train import config as cfglib
from train import networks
from train.common import native_bf16_cpu


@dataclass
class Args:
    """fp32 against bf16, seconds per encoder training step."""

    threads: int = 1
    """torch threads"""
    batch_size: int = 32
    """pairs per step (the full config's 32: 64 images through the encoder)"""
    repeats: int = 3
    """timed steps per precision (the first includes warm-up; all are printed)"""
    seed: int = 0
    """weights and images"""


def main(args: Args) -> dict:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out: dict = {"capability": torch.backends.cpu.get_cpu_capability(), "native_bf16": native_bf16_cpu(), "threads": args.threads, "images_per_step": 2 * args.batch_size}
    for precision in ("fp32", "bf16"):
        bf16 = precision == "bf16"
        enc = networks.Encoder()
        x = torch.rand(2 * args.batch_size, 3, 240, 320)
        if bf16:
            enc, x = enc.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
        opt = torch.optim.Adam(enc.parameters(), lr=1e-4)
        steps = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                z = enc(x).float()
            loss = z.pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            steps.append(round(time.perf_counter() - t, 3))
        out[f"{precision}_s_per_step"] = steps
    out["fp32_over_bf16"] = round(min(out["fp32_s_per_step"]) / min(out["bf16_s_per_step"]), 2)
    return out


if __name__ == "__main__":
    print(json.dumps(main(cfglib.parse(Args, None))))
