"""Which net fits the pipeline's DAgger states best: held-out label-set agreement at equal budget.

Issue 45's students fly ~2 points under their teacher, and the imitation head's label-set agreement
on its own training states is ~0.97 (``imitation`` stage, all frames), its trunk's 0.969 (last frame)
while the DAgger stage's student reached 0.986-0.995 on the same kind of states. This fits each
candidate on the same 90 % of the states (blocks of 1,000 consecutive states, every tenth block held
out, so nearly every held-out state's flight is held out with it) with the same
:class:`train.avoid_pipeline.fits.FitConfig`, and scores the last frame on the held-out tenth:

- ``conv``: the DAgger stage's :class:`ConvStudent` (the five frames as channels);
- ``frameconv``: :class:`FrameConvNet`, each frame alone through the trunk's layers (what the camera
  encoder is distilled to), 16 channels as shipped;
- ``frameconv64``: the same with 64 channels in the per-frame convolutions;
- ``head``: Table 3's D3RQN on a frozen trunk (``--trunk``, the pipeline's ``trunk/frameconv.pt``).

    PYTHONPATH=train .venv/bin/python train/research/fit_capacity.py --states RUN/dagger/states.npz \\
        --nets conv frameconv --updates 10000 --lr-final 0 --threads 1

``--train-share`` fits on a random share of the training blocks instead (the same held-out tenth): whether
more labelled states would help, as a learning curve in data.

Prints one JSON line per net: held-out agreement overall and on critical states (some action outside
the label set), the fit's training EMA, and its wall time.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from train.avoid_pipeline import fits
from train.avoid_pipeline import scan as scanlib


def make(name: str, trunk: str | None) -> torch.nn.Module:
    if name == "conv":
        return scanlib.ConvStudent()
    if name.startswith("frameconv"):
        net = scanlib.FrameConvNet()
        ch = int(name[len("frameconv"):] or 16)
        net.c = scanlib.trunk_layers(ch)
        return net
    if name == "head":
        head = scanlib.FrameD3rqn("d3rqn")
        fc = scanlib.FrameConvNet()
        fc.load_state_dict(torch.load(trunk, map_location="cpu", weights_only=True))
        scanlib.load_trunk(head, fc)
        return head
    raise SystemExit(f"unknown net {name!r}: conv, frameconv, frameconv<ch>, head")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", required=True)
    ap.add_argument("--nets", nargs="+", default=["conv", "frameconv"])
    ap.add_argument("--trunk", default=None, help="frameconv.pt for --nets head")
    ap.add_argument("--updates", type=int, default=10_000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--lr-final", type=float, default=None)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--all-steps", action="store_true", help="score every frame (recurrent head only)")
    ap.add_argument("--survival-weight", type=float, default=0.0)
    ap.add_argument("--precision", default="fp32")
    ap.add_argument("--mirror", action="store_true", help="mirror half of each batch (fits.FitConfig.mirror)")
    ap.add_argument("--train-share", type=float, default=1.0,
                    help="fit on this share of the training blocks (drawn at random, seed 0): a learning curve in data")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--save", default=None, help="folder to save each fitted net's state dict in")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    d = np.load(a.states)
    X, Y = d["X"], d["Y"]
    block = np.arange(len(X)) // 1000
    held = block % 10 == 9
    train = ~held
    if a.train_share < 1.0:
        blocks = np.unique(block[train])
        keep = np.random.default_rng(0).choice(blocks, size=max(1, round(a.train_share * len(blocks))), replace=False)
        train &= np.isin(block, keep)
    ok_h, _ = scanlib.label_sets(Y[held].astype(np.float32), 0.02)
    critical = ~ok_h.all(-1)
    for name in a.nets:
        torch.manual_seed(1)
        net = make(name, a.trunk)
        cfg = fits.FitConfig(updates=a.updates, batch_size=a.batch_size, lr=a.lr, lr_final=a.lr_final, all_steps=a.all_steps,
                             survival_weight=a.survival_weight, precision=a.precision, mirror=a.mirror, log_every=10 ** 9)
        t = time.perf_counter()
        got = fits.fit(net, X[train], Y[train], cfg, tag=name)
        wall = time.perf_counter() - t
        with torch.no_grad():
            q = torch.cat([net(torch.from_numpy(np.ascontiguousarray(X[held][i:i + 4096], np.float32))) for i in range(0, int(held.sum()), 4096)])
        hit = ok_h.gather(1, q.argmax(-1, keepdim=True)).squeeze(1)
        if a.save:
            torch.save(net.state_dict(), f"{a.save}/{name}.pt")
        print(json.dumps({"net": name, "updates": a.updates, "lr": a.lr, "lr_final": a.lr_final, "precision": a.precision,
                          "mirror": a.mirror, "train_share": a.train_share, "train_states": int(train.sum()), "held_states": int(held.sum()),
                          "held_agree": round(float(hit.float().mean()), 4), "held_agree_critical": round(float(hit[critical].float().mean()), 4),
                          "critical_share": round(float(critical.float().mean()), 4), "train_agree_ema": round(got["agree_ema"], 4),
                          "parameters": got["trained_parameters"], "wall_s": round(wall, 1)}), flush=True)


if __name__ == "__main__":
    main()
