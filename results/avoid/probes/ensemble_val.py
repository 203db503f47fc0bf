"""Probe: fly avoidance policies, alone or as an ensemble (mean of their log-softmax scores), on
the validation flights, batched as ``avoid-imitate``'s validation flies them (torch).

Why: the shipped D3RQN and the refitted DQN each fail ~10 % of the 2,000 held-out flights, but
both fail only 79 of them (4 %): their mistakes are partly independent, which an average of
their scores could remove.

    python results/avoid/probes/ensemble_val.py OUT.json SEED_START FLIGHTS THREADS CKPT [CKPT ...]

Every checkpoint must be an ``avoid_policy`` checkpoint on the same encoder (checked). Writes
``{"success_rate", "members", "flights": [...]}`` (one line per flight: ``train.report`` pairs it).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from train import networks, simenv
from train.avoid_imitate import FAMILIES, flight_stats, fly
from train.common import load_checkpoint, seed_everything
from train.networks import Encoder
from train.vision import FrozenEncoder, weights_digest


class Ensemble(torch.nn.Module):
    """Mean of the members' log-softmax over actions, per step: the members were fitted with
    the set cross-entropy, so their outputs are logits of one softmax and comparable after it."""

    def __init__(self, nets: list[networks.QNet]) -> None:
        super().__init__()
        self.nets = torch.nn.ModuleList(nets)

    def q_steps(self, x: torch.Tensor, state=None):
        return torch.stack([torch.log_softmax(n.q_steps(x)[0], -1) for n in self.nets]).mean(0), None


def main(argv: list[str]) -> int:
    out, seed_start, flights, threads, paths = Path(argv[0]), int(argv[1]), int(argv[2]), int(argv[3]), argv[4:]
    seed_everything(0, threads)
    nets, digest, enc_state = [], None, None
    for p in paths:
        ck = load_checkpoint(p)
        if ck.get("kind") != "avoid_policy":
            raise SystemExit(f"{p}: a {ck.get('kind')!r} checkpoint, not an avoid_policy")
        d = weights_digest(ck["encoder"])
        if digest is not None and d != digest:
            raise SystemExit(f"{p}: trained on another encoder than {paths[0]}; an ensemble needs one encoder")
        digest, enc_state = d, ck["encoder"]
        net = networks.make_avoid_net(ck["algo"])
        net.load_state_dict(ck["model"])
        nets.append(net.eval())
    enc = Encoder()
    enc.load_state_dict(enc_state)
    encoder = FrozenEncoder(enc, paths[0])
    policy = Ensemble(nets).eval()
    t0 = time.perf_counter()
    recs = []
    # flight k has family FAMILIES[k % 3], as in eval-avoid, so flights pair by seed with its results
    for i, fam in enumerate(FAMILIES):
        envs = [simenv.make("QuadAvoid-v0", family=fam) for _ in range(12)]
        seeds = [seed_start + k for k in range(flights) if k % 3 == i]
        recs += fly(envs, seeds, encoder, policy, np.random.default_rng(0), label=False, desc=f"ensemble {fam}")
        for e in envs:
            e.close()
    wall = time.perf_counter() - t0
    recs.sort(key=lambda r: r["seed"])
    st = flight_stats(recs)
    res = {"success_rate": st["success"], "members": paths, "seed_start": seed_start, "episodes": flights, "wall_s": wall,
           **{k: v for k, v in st.items() if k.startswith("sr_")}, "flights": recs}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "flights"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
