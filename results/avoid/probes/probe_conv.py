# usage: python results/avoid/probes/probe_conv.py FLIGHTS ENCODER.pt
"""Does the shipped encoder's conv stack (10240-d) carry the eye-level range scan, where its 256
sigmoid features do not (ridge R2 0.24)? Ridge probes by flight split 80/20."""
import sys, time, numpy as np, torch, quadsim
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "train"))
from train.vision import load_frozen_encoder, preprocess
torch.set_num_threads(1)
FAM = ("forest", "dense", "urban")
enc = load_frozen_encoder(sys.argv[2], 1).encoder
rng = np.random.default_rng(7); C, F, S, G = [], [], [], []
n = int(sys.argv[1]); t0 = time.time()
for i, s in enumerate(range(6000, 6000 + n)):
    env = quadsim.AvoidEnv(FAM[s % 3]); obs = env.reset(s); imgs = []
    for t in range(50):
        if t % 2 == 0:
            S.append(np.minimum(env.range_scan(32), 15.0) / 15.0); imgs.append(obs); G.append(i)
        v = np.asarray(env.expert_values()); a = int(rng.integers(5)) if rng.random() < 0.2 else int(np.argmax(v))
        obs, r, term, trunc, info = env.step(a)
        if term or trunc: break
    with torch.no_grad():
        c = enc.convs(preprocess(np.stack(imgs))); f = torch.sigmoid(enc.fc(torch.flatten(c, 1)))
    C.append(torch.flatten(c, 1).numpy().astype(np.float32)); F.append(f.numpy())
C, F, S, G = np.concatenate(C), np.concatenate(F), np.stack(S), np.array(G)
print("states", len(S), round(time.time() - t0), "s", flush=True)
tr, te = G < int(0.8 * n), G >= int(0.8 * n)
def ridge(X, name):
    mu, sd = X[tr].mean(0), X[tr].std(0) + 1e-6; X = (X - mu) / sd
    ym = S[tr].mean(0)
    # dual form when d > n
    for lam in [10, 100, 1000, 10000]:
        if X.shape[1] > tr.sum():
            K = X[tr] @ X[tr].T; A = np.linalg.solve(K + lam * np.eye(len(K)), S[tr] - ym); P = X[te] @ (X[tr].T @ A) + ym
        else:
            W = np.linalg.solve(X[tr].T @ X[tr] + lam * np.eye(X.shape[1]), X[tr].T @ (S[tr] - ym)); P = X[te] @ W + ym
        r2 = 1 - ((P - S[te]) ** 2).sum(0) / ((S[te] - ym) ** 2).sum(0)
        print(name, "lam", lam, "R2", round(float(r2.mean()), 3), "MAE m", round(float(np.abs(P - S[te]).mean() * 15), 2), flush=True)
print("baseline MAE m", round(float(np.abs(S[tr].mean(0) - S[te]).mean() * 15), 2))
ridge(F.astype(np.float64), "features256"); ridge(C.astype(np.float64), "conv10240")
