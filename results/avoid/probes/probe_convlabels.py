# usage: python results/avoid/probes/probe_convlabels.py FLIGHTS THREADS ENCODER [OUT.npz]
"""Is the decision lost in the encoder's FC or before it? On expert flights (noise 0.2, seeds
5000..), per decision: the conv stack's 10,240 outputs, the 256 features, the eye-level scan and
the expert values. MLP probes pick the expert's label set (0.02) from one frame, split by flight
80/20: from the features (the FC as trained by eq. 8), from the conv outputs through a fresh
Linear(10240, 256) + Sigmoid (the FC refitted for the decision) and from the scan."""
import json, sys, time
import numpy as np, torch, quadsim
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "train"))
from train.vision import load_frozen_encoder, preprocess
from train.plan_imitate import set_cross_entropy
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
from probe_fit import fit
FAM = ("forest", "dense", "urban"); BINS, CAP = 32, 15.0
torch.set_num_threads(int(sys.argv[2]))
n = int(sys.argv[1]); enc = load_frozen_encoder(sys.argv[3], 1).encoder
rng = np.random.default_rng(7); C, F, S, V, G = [], [], [], [], []; t0 = time.time()
for i, s in enumerate(range(5000, 5000 + n)):
    env = quadsim.AvoidEnv(FAM[s % 3]); obs = env.reset(s); imgs = []
    for t in range(50):
        S.append(np.minimum(env.range_scan(BINS), CAP) / CAP); v = np.asarray(env.expert_values(), np.float32)
        V.append(v); G.append(i); imgs.append(obs)
        a = int(rng.integers(5)) if rng.random() < 0.2 else int(np.argmax(v))
        obs, r, term, trunc, info = env.step(a)
        if term or trunc: break
    with torch.no_grad():
        c = torch.flatten(enc.convs(preprocess(np.stack(imgs))), 1)
        C.append(c.numpy().astype(np.float16)); F.append(torch.sigmoid(enc.fc(c)).numpy())
    if i % 25 == 0: print("flight", i, len(G), round(time.time() - t0), "s", flush=True)
C, F, S, V, G = np.concatenate(C), np.concatenate(F), np.stack(S), np.stack(V), np.array(G)
print("collected", len(F), round(time.time() - t0), "s", flush=True)
tr, te = np.where(G < int(0.8 * n))[0], np.where(G >= int(0.8 * n))[0]
ok = V >= V.max(-1, keepdims=True) - 0.02


def fit_fc(steps=4000, wd=1e-4, init=True):
    """Linear(10240, 256) + Sigmoid (from the encoder's FC when init) + the probe's MLP head."""
    torch.manual_seed(0); x = torch.from_numpy(C); y = torch.from_numpy(ok)
    fc = torch.nn.Linear(C.shape[1], 256)
    if init: fc.load_state_dict(enc.fc.state_dict())
    head = torch.nn.Sequential(torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, 5))
    opt = torch.optim.Adam(list(fc.parameters()) + list(head.parameters()), 1e-4, weight_decay=wd); r = np.random.default_rng(0)
    for _ in range(steps):
        i = torch.from_numpy(r.choice(tr, 128)); p = head(torch.sigmoid(fc(x[i].float())))
        loss = set_cross_entropy(p, y[i], 4.0)[0]; opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        p = head(torch.sigmoid(fc(x[te].float())))
        ptr = head(torch.sigmoid(fc(x[tr[:4000]].float())))
    okt = y[te]; crit = ~okt.all(1)
    return {"agree": round(float(okt.gather(1, p.argmax(1, keepdim=True)).float().mean()), 3),
            "agree_critical": round(float(okt[crit].gather(1, p[crit].argmax(1, keepdim=True)).float().mean()), 3),
            "train_agree": round(float(y[tr[:4000]].gather(1, ptr.argmax(1, keepdim=True)).float().mean()), 3)}


out = {"states": len(F), "train": len(tr), "test": len(te), "features->labels": fit(F, ok, tr, te, "cls"),
       "scan->labels": fit(S, ok, tr, te, "cls")}
print(json.dumps(out), flush=True)
out["conv->fc(init)->labels"] = fit_fc(); print(json.dumps(out), flush=True)
out["conv->fc(fresh)->labels"] = fit_fc(init=False); print(json.dumps(out), flush=True)
out["wall_s"] = round(time.time() - t0); print(json.dumps(out), flush=True)
np.savez(sys.argv[4] if len(sys.argv) > 4 else "probe_convlabels.npz", C=C, F=F.astype(np.float16), S=S, V=V, G=G)
