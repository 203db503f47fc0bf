# usage: PYTHONPATH=train NET=conv python results/avoid/probes/depth_safety.py fit INIT.pt STATES_NPZ UPDATES OUT.pt   (env LR, SEED, SURVW)
#        PYTHONPATH=train NET=conv python results/avoid/probes/depth_safety.py fly OUT.pt LAMBDA START N [OUT.json]  (env WORKERS, SEEN)
"""A separate survival head for the perfect-perception student (depth_policy.py's ConvNet): does
an explicit per-action "is this fatal?" judgement, used at decision time, cut the fatal choices the
policy head makes at near-ties? `fit` starts from a saved round (INIT: depth_hindsight.py's
round<k>.pt), adds a head on the penultimate layer that predicts, per action, whether the
expert's survival tier equals the best (sigmoid, binary cross-entropy, weight SURVW, default 1),
and trains both heads and the body on STATES_NPZ (the policy head keeps the 0.02 set
cross-entropy, critical weight 4). `fly` flies the argmax of log softmax(policy) + LAMBDA x log
sigmoid(survival): LAMBDA 0 is the policy head alone, so one fitted net compares decision rules
flight for flight on validation seeds (900,100..)."""
import json, os, sys, time
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh
import depth_policy as dp
from train.plan_imitate import set_cross_entropy


class SafeNet(torch.nn.Module):
    """The ConvNet body and policy head, plus a survival head on its hidden layer."""
    def __init__(s):
        super().__init__()
        s.net = dp.ConvNet(); s.surv = torch.nn.Linear(dp.HID, 5); s.lam = 0.0
    def heads(s, x):
        z = s.net.hidden(x)
        return s.net.f[2](z), s.surv(z)
    def forward(s, x):
        p, q = s.heads(x)
        return torch.log_softmax(p, -1) + s.lam * torch.nn.functional.logsigmoid(q)


def fit(init, states, updates, out):
    seed, lr, w = int(os.environ.get("SEED", "1")), float(os.environ.get("LR", "3e-4")), float(os.environ.get("SURVW", "1"))
    rng = np.random.default_rng(seed); torch.manual_seed(seed)
    m = SafeNet(); m.net.load_state_dict(torch.load(init)["net"])
    d = np.load(states); X = torch.from_numpy(d["X"]); Y = d["Y"]
    ok = torch.from_numpy(Y >= Y.max(-1, keepdims=True) - 0.02)
    fl = np.floor(Y); alive = torch.from_numpy((fl >= fl.max(-1, keepdims=True)).astype(np.float32))
    opt = torch.optim.Adam(m.parameters(), lr=lr); t0 = time.time()
    for u in range(updates):
        i = torch.from_numpy(rng.integers(len(X), size=128))
        p, q = m.heads(X[i])
        lp, agree = set_cross_entropy(p, ok[i], 4.0)
        ls = torch.nn.functional.binary_cross_entropy_with_logits(q, alive[i])
        loss = lp + w * ls
        opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        j = torch.from_numpy(rng.integers(len(X), size=20000)); p, q = m.heads(X[j])
        crit = (alive[j].min(-1).values == 0)
        acc = ((q > 0).float() == alive[j]).float()[crit].mean()
    torch.save({"safe": m.state_dict(), "init": init, "updates": updates}, out)
    print(json.dumps({"states": len(X), "updates": updates, "lr": lr, "survw": w, "policy_loss": round(float(lp.detach()), 4), "surv_loss": round(float(ls.detach()), 4),
                      "agree_last_batch": round(float(agree), 3), "surv_acc_on_critical_states_sample": round(float(acc), 4), "s": round(time.time() - t0, 1)}), flush=True)


def load(path, lam):
    m = SafeNet(); m.load_state_dict(torch.load(path)["safe"]); m.lam = lam
    return m.eval()


def fly(argv):
    path, lam, start, n = argv[0], float(argv[1]), int(argv[2]), int(argv[3])
    print(json.dumps(dh.fly_summary(load(path, lam), start, n, int(os.environ.get("WORKERS", "1")), argv[4] if len(argv) > 4 else None,
                                    net=path, **{"lambda": lam})), flush=True)


if __name__ == "__main__":
    dh.fit_or_fly(lambda a: fit(a[0], a[1], int(a[2]), a[3]), fly)
