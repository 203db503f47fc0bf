"""Probe (session 11): fit an avoidance net to the privileged expert's action *values* (Huber
regression of q to the values relative to the state's best, /4, clipped at -3) instead of
avoid-imitate's set cross-entropy, on an existing avoid-imitate dataset; the checkpoint is an
avoid_policy that eval-avoid flies. Usage:
  value_regression.py DATASET.npz ENCODER(.onnx|.pt) ALGO UPDATES OUT_DIR"""

import sys
import time
from pathlib import Path

import numpy as np
import torch

from train import networks
from train.avoid_imitate import Dataset
from train.common import save_checkpoint, seed_everything
from train.vision import load_frozen_encoder

data_path, enc_path, algo, updates, out = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), Path(sys.argv[5])
seed_everything(1, 2)
rng = np.random.default_rng(1)
data = Dataset.load(Path(data_path))
enc = load_frozen_encoder(Path(enc_path), 1)
net = networks.make_avoid_net(algo)
opt = torch.optim.Adam(net.parameters(), lr=3e-4)
t0 = time.perf_counter()
for u in range(updates):
    ends = rng.integers(len(data), size=32)
    x, _ = data.batch(ends, 0.02)
    offs = np.arange(5) - 4
    j = np.maximum(ends[:, None] + offs[None, :], data.traj_start[ends][:, None])
    v = torch.from_numpy(data.values[j])
    target = ((v - v.amax(-1, keepdim=True)) / 4.0).clamp(min=-3.0)
    q, _ = net.q_steps(x)
    loss = torch.nn.functional.smooth_l1_loss(q, target)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
    opt.step()
    if u % 500 == 0:
        best = (q[:, -1].argmax(-1)[:, None] == torch.arange(5)).float()
        ok = (v[:, -1] >= v[:, -1].amax(-1, keepdim=True) - 0.02).float()
        print(f"update {u} loss {loss.item():.4f} agreement {(best * ok).sum(-1).mean().item():.3f}", flush=True)
wall = time.perf_counter() - t0
save_checkpoint(out / "checkpoint.pt", {
    "kind": "avoid_policy", "algo": algo, "method": "probe: Huber regression to the expert's relative action values",
    "model": net.state_dict(), "encoder": enc.encoder.state_dict(), "encoder_source": enc.source,
    "config": {"dataset": data_path, "updates": updates}, "seed": 1, "step": updates, "wall_s": wall, "run_name": out.name, "run_dir": str(out),
})
print(f"{out}: {updates} updates in {wall:.0f} s")
