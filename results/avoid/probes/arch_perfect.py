# usage: PYTHONPATH=train NET=conv python results/avoid/probes/arch_perfect.py fit ARCH STATES_NPZ[,MORE.npz] UPDATES OUT.pt   (env LR, SEED, SURVW, THREADS, ALLSTEPS, TRUNK, INIT)
#        PYTHONPATH=train NET=conv python results/avoid/probes/arch_perfect.py fly OUT.pt START N [OUT.json]          (env WORKERS)
"""Is Table 3's decision network, not perception, what holds the camera policy at ~0.93? The
shipped D3RQN (`make_avoid_net("d3rqn")`: 3 FC of 1024, LSTM 1024, dueling head) is given PERFECT
features: each frame's 32-bin eye-level depth scan (depth_policy.scan, in [0, 1] like the encoder's
sigmoid features), every bin repeated 8 times to fill the 256 inputs. ARCH=d3rqn fits it from a fresh
net on a fixed set of labelled windows (STATES_NPZ: depth_hindsight.py's states.npz), with the same
0.02 set cross-entropy (critical weight 4) the depth students use, plus SURVW x avoid-imitate's
survival loss; the LSTM runs the 5-frame window from a zero state and only the last step is scored
(ALLSTEPS=1: every frame against its own state's labels, as avoid-imitate fits the camera D3RQN). ARCH=conv fits depth_policy's ConvNet (NET=conv) on the same windows, the same way, so
the two differ only in the network. `fly` flies the fitted net greedily on flights START.. (the
validation seeds are 900,100..).

Session 32: the camera pipeline is not a D3RQN on raw scans but on per-frame features of convolutions
trained for the decision (the encoder's refitted convs and FC). ARCH=frameconv fits depth_policy's
FrameConvNet (each frame alone through 1-D bearing convs to 256 sigmoid features, then an MLP over the
five frames). ARCH=d3rqn_frame fits Table 3's D3RQN on the frozen per-frame trunk of a fitted
frameconv (TRUNK=its OUT.pt); ARCH=mlp_frame fits a fresh copy of the frameconv's MLP head on the same
frozen trunk, the same way, so the D3RQN and the MLP head differ only in the head."""
import json, os, sys, time
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh
import depth_policy as dp
from train.avoid_imitate import survival_loss
from train.networks import make_avoid_net
from train.plan_imitate import set_cross_entropy

REP = 256 // dp.BINS  # each scan bin fills this many of the D3RQN's 256 feature inputs


class ScanD3rqn(torch.nn.Module):
    """Table 3's D3RQN on perfect features: windows [B, 5, 32] of scans -> Q [B, 5] at the last frame."""
    def __init__(s):
        super().__init__()
        s.q = make_avoid_net("d3rqn")
    def features(s, x):
        return x[..., :dp.BINS].repeat_interleave(REP, dim=-1)
    def forward(s, x):
        return s.q(s.features(x))


def step_index(X):
    """[N, 5] indices of the state whose labels belong to each frame of each window: the state
    itself for the last frame, its predecessors in the same flight before it, and the flight's
    first state for the frames a window pads with its first scan (a state follows its
    predecessor when its window is the predecessor's shifted by one frame)."""
    linked = np.zeros(len(X), bool)
    linked[1:] = (X[1:, :-1] == X[:-1, 1:]).all(axis=(1, 2))
    pos = np.zeros(len(X), np.int64)  # decisions since the flight's first state, capped at WIN - 1
    for i in range(1, len(X)):
        pos[i] = min(pos[i - 1] + 1, dp.WIN - 1) if linked[i] else 0
    back = np.arange(dp.WIN - 1, -1, -1)[None, :]  # frames before the last
    return np.arange(len(X))[:, None] - np.minimum(back, pos[:, None])


class FrameTrunk(torch.nn.Module):
    """A fitted frameconv's per-frame trunk, frozen: windows [B, 5, 32] -> features [B, 5, 256] in (0, 1)."""
    def __init__(s):
        super().__init__()
        s.c = dp.FrameConvNet().c
        for p in s.c.parameters():
            p.requires_grad_(False)
    def forward(s, x):
        n = x.shape[0]
        with torch.no_grad():
            return s.c(x[..., :dp.BINS].reshape(n * dp.WIN, 1, dp.BINS)).reshape(n, dp.WIN, -1)


class FrameD3rqn(torch.nn.Module):
    """ARCH=d3rqn_frame: Table 3's D3RQN over the frozen trunk's per-frame features (the camera pipeline's shape)."""
    def __init__(s):
        super().__init__()
        s.trunk, s.q = FrameTrunk(), make_avoid_net("d3rqn")
    def features(s, x):
        return s.trunk(x)
    def forward(s, x):
        return s.q(s.features(x))


class FrameMlp(torch.nn.Module):
    """ARCH=mlp_frame: a fresh frameconv MLP head (256 x 5 -> 256 -> 256 -> 5) over the same frozen trunk."""
    def __init__(s):
        super().__init__()
        s.trunk, s.f = FrameTrunk(), dp.FrameConvNet().f
    def forward(s, x):
        return s.f(s.trunk(x).reshape(x.shape[0], -1))


ARCHS = {"d3rqn": ScanD3rqn, "conv": dp.ConvNet, "frameconv": dp.FrameConvNet, "d3rqn_frame": FrameD3rqn, "mlp_frame": FrameMlp}


def build(arch):
    if arch not in ARCHS:
        raise SystemExit(f"ARCH {arch!r}: one of {', '.join(ARCHS)}")
    return ARCHS[arch]()


def fit(arch, states, updates, out):
    seed, lr, w = int(os.environ.get("SEED", "1")), float(os.environ.get("LR", "3e-4")), float(os.environ.get("SURVW", "0"))
    rng = np.random.default_rng(seed); torch.manual_seed(seed)
    m = build(arch)
    if hasattr(m, "trunk") and not os.environ.get("INIT"):  # start from the fitted frameconv's trunk (TRUNK=its checkpoint), kept frozen
        if not os.environ.get("TRUNK"):
            raise SystemExit(f"ARCH {arch}: set TRUNK to a fitted `fit frameconv` checkpoint")
        ck = torch.load(os.environ["TRUNK"])
        if ck.get("arch") != "frameconv":
            raise SystemExit(f"TRUNK {os.environ['TRUNK']}: arch {ck.get('arch')!r}, need a frameconv checkpoint")
        m.trunk.c.load_state_dict({k[2:]: v for k, v in ck["net"].items() if k.startswith("c.")})
    if os.environ.get("INIT"):  # continue a fitted net of the same arch (head_dagger.py's rounds), trunk included
        ck = torch.load(os.environ["INIT"])
        if ck.get("arch") != arch:
            raise SystemExit(f"INIT {os.environ['INIT']}: arch {ck.get('arch')!r}, need {arch!r}")
        m.load_state_dict(ck["net"])
        os.environ.setdefault("TRUNK", str(ck.get("trunk")))  # recorded in the new checkpoint, as fitted from
    parts = [np.load(p) for p in states.split(",")]  # several files (arm B + head_dagger rounds) are one set
    Xn = np.concatenate([p["X"] for p in parts]); Y = np.concatenate([p["Y"] for p in parts])
    X = torch.from_numpy(Xn)
    ok = torch.from_numpy(Y >= Y.max(-1, keepdims=True) - 0.02)
    fl = np.floor(Y); alive = torch.from_numpy(fl >= fl.max(-1, keepdims=True))
    steps = os.environ.get("ALLSTEPS") == "1" and hasattr(m, "q")  # score every frame of the window, as avoid-imitate does
    J = torch.from_numpy(step_index(Xn)) if steps else None
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=lr); t0 = time.time(); ema = None
    for u in range(updates):
        i = torch.from_numpy(rng.integers(len(X), size=128))
        if steps:
            q, _ = m.q.q_steps(m.features(X[i]))
            i = J[i]
        else:
            q = m(X[i])
        loss, agree = set_cross_entropy(q, ok[i], 4.0)
        if w:
            loss = loss + w * survival_loss(q, alive[i])
        opt.zero_grad(); loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 10.0)
        opt.step()
        ema = float(agree) if ema is None else 0.99 * ema + 0.01 * float(agree)
        if (u + 1) % 500 == 0:
            print(json.dumps({"update": u + 1, "agree_ema": round(ema, 4), "loss": round(float(loss.detach()), 4), "s": round(time.time() - t0, 1)}), flush=True)
            torch.save({"net": m.state_dict(), "arch": arch, "updates": u + 1, "states": states, "trunk": os.environ.get("TRUNK")}, out)
    torch.save({"net": m.state_dict(), "arch": arch, "updates": updates, "states": states, "trunk": os.environ.get("TRUNK")}, out)
    print(json.dumps({"arch": arch, "states": len(X), "updates": updates, "lr": lr, "survw": w, "all_steps": steps, "params": sum(p.numel() for p in m.parameters() if p.requires_grad),
                      "agree_ema": round(ema, 4), "s": round(time.time() - t0, 1)}), flush=True)


def load(path):
    ck = torch.load(path)
    m = build(ck["arch"]); m.load_state_dict(ck["net"])
    return m.eval()


def fly(argv):
    path, start, n = argv[0], int(argv[1]), int(argv[2])
    print(json.dumps(dh.fly_summary(load(path), start, n, int(os.environ.get("WORKERS", "1")), argv[3] if len(argv) > 3 else None, net=path)), flush=True)


if __name__ == "__main__":
    dh.fit_or_fly(lambda a: fit(a[0], a[1], int(a[2]), a[3]), fly)
