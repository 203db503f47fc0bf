"""The MLP probe both feature probes fit (one place): held-out R^2 / MAE for a scan target,
label-set agreement for the expert's correct actions, split by flight."""
import numpy as np, torch
from train.plan_imitate import set_cross_entropy

CAP = 15.0


def fit(x, y, tr, te, kind, steps=3000):
    torch.manual_seed(0)
    x = torch.from_numpy(x.astype(np.float32)); mu, sd = x[tr].mean(0), x[tr].std(0) + 1e-6; x = (x - mu) / sd
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-4); rng = np.random.default_rng(0)
    yt = torch.from_numpy(y)
    for _ in range(steps):
        i = torch.from_numpy(rng.choice(tr, 128))
        p = net(x[i])
        loss = ((p - yt[i]) ** 2).mean() if kind == "reg" else set_cross_entropy(p, yt[i], 4.0)[0]
        opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        p = net(x[te])
    if kind == "reg":
        r2 = 1 - ((p - yt[te]) ** 2).sum(0) / ((yt[te] - yt[tr].mean(0)) ** 2).sum(0)
        return {"r2_mean": round(float(r2.mean()), 3), "mae_m": round(float((p - yt[te]).abs().mean() * CAP), 3)}
    ok = yt[te]; agree = ok.gather(1, p.argmax(1, keepdim=True)).float().mean()
    crit = ~ok.all(1)
    return {"agree": round(float(agree), 3), "agree_critical": round(float(ok[crit].gather(1, p[crit].argmax(1, keepdim=True)).float().mean()), 3), "critical": int(crit.sum())}
