# usage: python results/avoid/probes/probe_features.py FLIGHTS THREADS ENCODER.pt
"""Perception probe (not shipped): do the shipped encoder's 256 features carry the depth scan the
depth probe policy flies on? Expert flights (noise 0.2) on seeds 5000.., per decision: RGB ->
encoder features, depth scan (as depth_dagger.scan), expert values. An MLP probe features -> scan
and features -> expert label set (single frame) vs scan -> label set, split by flight 80/20."""
import json, sys, time
import numpy as np, torch, quadsim
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "train"))
from train.vision import load_frozen_encoder, preprocess
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
from probe_fit import fit
FAM = ("forest", "dense", "urban"); BINS, CAP = 32, 15.0
torch.set_num_threads(int(sys.argv[2]) if len(sys.argv) > 2 else 1)

def scan(env):
    d = env.depth()[96:125].min(axis=0).reshape(BINS, -1).min(axis=1)
    return np.minimum(d, CAP) / CAP

def collect(n, ckpt):
    enc = load_frozen_encoder(ckpt, 1)
    rng = np.random.default_rng(7)
    F, S, V, G = [], [], [], []
    for i, s in enumerate(range(5000, 5000 + n)):
        env = quadsim.AvoidEnv(FAM[s % 3]); obs = env.reset(s); imgs = []
        for t in range(50):
            S.append(scan(env)); v = np.asarray(env.expert_values(), np.float32); V.append(v); G.append(i); imgs.append(obs)
            a = int(rng.integers(5)) if rng.random() < 0.2 else int(np.argmax(v))
            obs, r, term, trunc, info = env.step(a)
            if term or trunc: break
        with torch.no_grad():
            F.append(enc.encoder(preprocess(np.stack(imgs))).numpy())
    return np.concatenate(F), np.stack(S), np.stack(V), np.array(G)

n = int(sys.argv[1]); t0 = time.time()
F, S, V, G = collect(n, sys.argv[3])
print("collected", len(F), round(time.time() - t0), "s", flush=True)
tr, te = np.where(G < int(0.8 * n))[0], np.where(G >= int(0.8 * n))[0]
ok = V >= V.max(-1, keepdims=True) - 0.02
out = {"states": len(F), "features->scan": fit(F, S, tr, te, "reg"), "features->labels": fit(F, ok, tr, te, "cls"),
       "scan->labels": fit(S, ok, tr, te, "cls"), "straight_agree": round(float(ok[te, 0].mean()), 3)}
print(json.dumps(out), flush=True)
np.savez_compressed("probe_data.npz", F=F.astype(np.float16), S=S, V=V, G=G)
