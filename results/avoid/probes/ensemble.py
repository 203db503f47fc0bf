"""Probe (session 12): fly an ensemble of avoidance checkpoints (mean of their action
probabilities, softmax of each net's q) on eval-avoid's flights, batched over flights.

Flight k uses seed SEED_START + k and family k % 3, as in eval-avoid, so the per-flight outcomes
pair with an eval-avoid results.json on the same seeds. Slot i of the 12 flies flights
k = i, i + 12, ... (family i % 3). All checkpoints must share one encoder (the first's is used).
Usage: ensemble.py SEED_START EPISODES OUT.json CKPT [CKPT ...]
"""

import json
import sys
import time

import numpy as np
import torch

from train import networks, simenv, spec
from train.common import load_checkpoint, seed_everything
from train.vision import preprocess, weights_digest

seed_start, episodes, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
paths = sys.argv[4:]
seed_everything(0, 1)
nets, enc = [], None
for p in paths:
    ck = load_checkpoint(p)
    net = networks.make_avoid_net(ck["algo"])
    net.load_state_dict(ck["model"])
    nets.append(net.eval())
    if enc is None:
        enc = networks.Encoder()
        enc.load_state_dict(ck["encoder"])
        enc = enc.to(memory_format=torch.channels_last).eval()
        digest = weights_digest(ck["encoder"])
    elif weights_digest(ck["encoder"]) != digest:
        print(f"note: {p} was trained on another encoder ({weights_digest(ck['encoder'])} vs {digest})")
FAM = ("forest", "dense", "urban")
B = 12
envs = [simenv.make("QuadAvoid-v0", family=FAM[i % 3]) for i in range(B)]
queues = [list(range(i, episodes, B)) for i in range(B)]
slots = [None] * B
flights = {}


def start(i):
    if queues[i]:
        k = queues[i].pop(0)
        obs, _ = envs[i].reset(seed=seed_start + k)
        slots[i] = {"k": k, "obs": obs, "win": None, "n": 0}
    else:
        slots[i] = None


for i in range(B):
    start(i)
t0 = time.perf_counter()
with torch.no_grad():
    while any(s is not None for s in slots):
        live = [i for i in range(B) if slots[i] is not None]
        z = enc(preprocess(np.stack([slots[i]["obs"] for i in live])).contiguous(memory_format=torch.channels_last)).numpy()
        wins = []
        for i, f in zip(live, z):
            s = slots[i]
            s["win"] = np.repeat(f[None], spec.WINDOW, 0) if s["win"] is None else np.concatenate([s["win"][1:], f[None]])
            wins.append(s["win"])
        x = torch.from_numpy(np.stack(wins))
        p = sum(torch.softmax(n.q_steps(x)[0][:, -1], -1) for n in nets) / len(nets)
        acts = p.argmax(-1).numpy()
        for i, a in zip(live, acts):
            s = slots[i]
            obs, _, term, trunc, info = envs[i].step(int(a))
            s["obs"], s["n"] = obs, s["n"] + 1
            if term or trunc:
                ok = bool(info.get("success", trunc and not term))
                flights[s["k"]] = {"seed": seed_start + s["k"], "family": FAM[s["k"] % 3], "success": ok, "decisions": s["n"]}
                start(i)
recs = [flights[k] for k in range(episodes)]
per = {f: float(np.mean([r["success"] for r in recs if r["family"] == f])) for f in FAM}
res = {"policy": "ensemble", "checkpoints": paths, "success_rate": float(np.mean(list(per.values()))), "per_family_rate": per,
       "episodes": episodes, "seed_start": seed_start, "wall_s": time.perf_counter() - t0, "flights": recs}
json.dump(res, open(out, "w"), indent=1)
print(json.dumps({k: v for k, v in res.items() if k != "flights"}))
