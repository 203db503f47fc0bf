# usage: python results/avoid/probes/depth_policy.py ROUNDS FLIGHTS_PER_ROUND UPDATES LABEL_TOL VAL_FLIGHTS  (env MARGIN=m, SEEN=k, ACTS=1, LOSS=set|soft|tier, TEMP, TIERW, HID, SHARE, SAVE=dir, NET=mlp|conv|frameconv, CH=conv channels)
"""Feasibility probe (not shipped): how well can a camera-FOV policy with PERFECT perception do on
QuadAvoid-v0? Input: per-frame depth scan (min depth over the horizon band rows 96..124, min-pooled
into 32 column bins of the 90 deg camera), window of the last 5 scans; labels: the privileged
expert, set cross-entropy, DAgger. Same seeds scheme as avoid-imitate; validation 900,100..900,249."""
import json, sys, time
import numpy as np, torch, quadsim
from train.plan_imitate import set_cross_entropy

FAM = ("forest", "dense", "urban")

def family(s):
    """Scenario family of seed s: eval-avoid's rule on the held-out seeds (flight k = s - 1,000,000
    has family k % 3), s % 3 below them (the training and validation flights, as before). Before
    session 29 the held-out flights of these probes used s % 3, a different world per seed from
    eval-avoid's and the expert's held-out files."""
    return FAM[(s - 1_000_000) % 3] if s >= 1_000_000 else FAM[s % 3]
BINS, WIN, CAP = 32, 5, 15.0
import os
MARGIN = float(os.environ.get("MARGIN", "0.5"))
SEEN = int(os.environ["SEEN"]) if os.environ.get("SEEN") else None
ACTS = os.environ.get("ACTS") == "1"  # append the one-hot action taken before each frame (ego-motion)
LOSS = os.environ.get("LOSS", "set")  # set | soft | tier
TEMP = float(os.environ.get("TEMP", "0.1"))
TIERW = float(os.environ.get("TIERW", "4"))
HID = int(os.environ.get("HID", "256"))
SHARE = float(os.environ.get("SHARE", "0.2"))
SAVE = os.environ.get("SAVE")  # folder: after each round, the net (round<k>.pt) and all states so far (states.npz)
FEAT = BINS + (5 if ACTS else 0)
torch.set_num_threads(1)

def scan(env):
    d = env.depth()[96:125]
    d = d.min(axis=0).reshape(BINS, -1).min(axis=1)
    return np.minimum(d, CAP) / CAP

class MlpNet(torch.nn.Module):
    def __init__(s):
        super().__init__()
        s.f = torch.nn.Sequential(torch.nn.Linear(FEAT * WIN, HID), torch.nn.ReLU(), torch.nn.Linear(HID, HID), torch.nn.ReLU(), torch.nn.Linear(HID, 5))
    def forward(s, x):
        return s.f(x.reshape(x.shape[0], -1))

def bearing_convs(cin, ch):
    """Three 1-D convolutions (kernel 5, the last with stride 2) over the scan's bearing bins."""
    return [torch.nn.Conv1d(cin, ch, 5, padding=2), torch.nn.ReLU(), torch.nn.Conv1d(ch, ch, 5, padding=2), torch.nn.ReLU(),
            torch.nn.Conv1d(ch, ch, 5, stride=2, padding=2), torch.nn.ReLU()]

class ConvNet(torch.nn.Module):
    """NET=conv: 1-D convolutions over the scan's bearing bins (the five frames as channels), so a
    gap or a wall is recognised wherever it is in the field of view; then the MLP head."""
    def __init__(s, ch=int(os.environ.get("CH", "32"))):  # env CH: conv channels
        super().__init__()
        s.c = torch.nn.Sequential(*bearing_convs(WIN, ch))
        s.f = torch.nn.Sequential(torch.nn.Linear(ch * (BINS // 2) + FEAT * WIN, HID), torch.nn.ReLU(), torch.nn.Linear(HID, 5))
    def hidden(s, x):
        """The head's hidden layer (depth_safety.py puts a second head on it)."""
        h = s.c(x[..., :BINS])
        return s.f[1](s.f[0](torch.cat([h.reshape(x.shape[0], -1), x.reshape(x.shape[0], -1)], -1)))
    def forward(s, x):
        return s.f[2](s.hidden(x))

class FrameConvNet(torch.nn.Module):
    """NET=frameconv: the shipped pipeline's shape on perfect perception. Each frame alone through
    1-D convolutions to 256 sigmoid features (as the encoder does per image), then an MLP over the
    five frames' features (as the decision head does): is the per-frame bottleneck a limit?"""
    def __init__(s, ch=16):
        super().__init__()
        s.c = torch.nn.Sequential(*bearing_convs(1, ch), torch.nn.Flatten(), torch.nn.Linear(ch * (BINS // 2), 256), torch.nn.Sigmoid())
        s.f = torch.nn.Sequential(torch.nn.Linear(256 * WIN, HID), torch.nn.ReLU(), torch.nn.Linear(HID, HID), torch.nn.ReLU(), torch.nn.Linear(HID, 5))
    def forward(s, x):
        n = x.shape[0]
        z = s.c(x[..., :BINS].reshape(n * WIN, 1, BINS))
        return s.f(z.reshape(n, -1))

Net = {"conv": ConvNet, "frameconv": FrameConvNet}.get(os.environ.get("NET", "mlp"), MlpNet)

class Ensemble(torch.nn.Module):
    """Several students voting: the mean of their action log-probabilities (softmax of the scores)."""
    def __init__(s, members):
        super().__init__()
        s.m = torch.nn.ModuleList(members)
    def forward(s, x):
        return torch.stack([torch.log_softmax(m(x), -1) for m in s.m]).mean(0)

def load_net(sd):
    """A Net from one state dict, or an Ensemble from a list of them."""
    if isinstance(sd, list):
        return Ensemble([load_net(d) for d in sd]).eval()
    net = Net(); net.load_state_dict(sd)
    return net.eval()

def fly(seeds, net, rng, noise=0.0, share=0.0, label=True, tol=0.02):
    X, Y, recs = [], [], []
    for s in seeds:
        env = quadsim.AvoidEnv(family(s))
        env.reset(int(s))
        win = None
        succ = False
        prev = np.zeros(5, np.float32)
        trace = []
        for t in range(50):
            z = scan(env)
            if ACTS:
                z = np.concatenate([z, prev])
            win = np.repeat(z[None], WIN, 0) if win is None else np.concatenate([win[1:], z[None]])
            v = np.asarray(env.expert_values(margin_m=MARGIN, seen_frames=SEEN), np.float32)
            if not label:
                v5 = np.asarray(env.expert_values(margin_m=MARGIN, seen_frames=5), np.float32)
                v1 = np.asarray(env.expert_values(margin_m=MARGIN, seen_frames=1), np.float32)
            if label:
                X.append(win.copy()); Y.append(v)
            if net is None or rng.random() < share:
                a = int(rng.integers(5)) if (net is None and rng.random() < noise) else int(np.argmax(v))
            else:
                with torch.no_grad():
                    a = int(net(torch.from_numpy(win[None].astype(np.float32))).argmax())
            if not label:
                trace.append((v, v5, v1, a))
            _, r, term, trunc, info = env.step(a)
            prev = np.eye(5, dtype=np.float32)[a]
            if term:
                break
            if trunc:
                succ = True
                break
        recs.append({"seed": int(s), "family": family(s), "success": succ, "trace": trace})
    return X, Y, recs

def fatal(net, Xa, Ya):
    with torch.no_grad():
        a = net(Xa).argmax(-1).numpy()
    fl = np.floor(Ya)
    return float((fl[np.arange(len(a)), a] < fl.max(-1)).mean())

def diag(recs, K=5):
    """Failed flights: was some decision in the last K fatal by the privileged expert, and did the
    visible-only experts (5 frames, 1 frame) see it as fatal too?"""
    out = {"failed": 0, "fatal_priv": 0, "fatal_seen5": 0, "fatal_seen1": 0, "no_fatal": 0, "decisions_fatal_priv_all": 0, "decisions_all": 0}
    for r in recs:
        for v, v5, v1, a in r["trace"]:
            out["decisions_all"] += 1
            out["decisions_fatal_priv_all"] += int(np.floor(v[a]) < np.floor(v).max())
        if r["success"]:
            continue
        out["failed"] += 1
        last = r["trace"][-K:]
        fp = any(np.floor(v[a]) < np.floor(v).max() for v, _, _, a in last)
        f5 = any(np.floor(v5[a]) < np.floor(v5).max() for _, v5, _, a in last)
        f1 = any(np.floor(v1[a]) < np.floor(v1).max() for _, _, v1, a in last)
        out["fatal_priv"] += fp; out["fatal_seen5"] += f5; out["fatal_seen1"] += f1; out["no_fatal"] += not fp
    return out

def sr(recs):
    per = {f: np.mean([r["success"] for r in recs if r["family"] == f]) for f in FAM if any(r["family"] == f for r in recs)}
    return float(np.mean(list(per.values()))), {k: round(float(v), 3) for k, v in per.items()}

def main():
    rounds, per_round, updates, tol, val_n = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    rng = np.random.default_rng(1); torch.manual_seed(1)
    net = Net(); opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    X, Y = [], []
    for rd in range(rounds):
        t0 = time.time()
        s0 = rd * per_round
        x, y, recs = fly(range(s0, s0 + per_round), None if rd == 0 else net, rng, noise=0.2, share=SHARE)
        X += x; Y += y
        Xa, Ya = torch.from_numpy(np.stack(X).astype(np.float32)), np.stack(Y)
        ok = torch.from_numpy(Ya >= Ya.max(-1, keepdims=True) - tol)
        fl = np.floor(Ya); alive = torch.from_numpy(fl >= fl.max(-1, keepdims=True))
        soft = torch.softmax(torch.from_numpy(Ya / TEMP), -1)
        tf = time.time()
        for u in range(updates):
            i = torch.from_numpy(rng.integers(len(Xa), size=128))
            q = net(Xa[i])
            if LOSS == "set":
                loss, agree = set_cross_entropy(q, ok[i], 4.0)
            elif LOSS == "soft":
                loss = -(soft[i] * torch.log_softmax(q, -1)).sum(-1).mean()
                agree = ok[i].gather(1, q.argmax(-1, keepdim=True)).float().mean()
            else:
                l1, agree = set_cross_entropy(q, ok[i], 1.0)
                l2, _ = set_cross_entropy(q, alive[i], 1.0)
                loss = l1 + TIERW * l2
            opt.zero_grad(); loss.backward(); opt.step()
        tu = time.time()
        if SAVE:
            os.makedirs(SAVE, exist_ok=True)
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "round": rd}, os.path.join(SAVE, f"round{rd}.pt"))
            np.savez(os.path.join(SAVE, "states.npz"), X=np.stack(X).astype(np.float32), Y=Ya)
        _, _, vrec = fly(range(900_100, 900_100 + val_n), net, rng, label=False)
        print(json.dumps({"round": rd, "states": len(Xa), "train_flight_sr": sr(recs)[0], "agree": round(float(agree), 3), "fatal_val": round(fatal(net, Xa, Ya), 3),
                          "val_sr": sr(vrec), "diag": diag(vrec), "fly_s": round(tf - t0, 1), "upd_s": round(tu - tf, 1), "val_s": round(time.time() - tu, 1)}), flush=True)

if __name__ == "__main__":
    print(json.dumps({k: os.environ.get(k) for k in ('LOSS','TEMP','TIERW','HID','SHARE','ACTS','SEEN')}), flush=True)
    main()
