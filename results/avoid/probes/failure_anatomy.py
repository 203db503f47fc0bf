"""Probe: what the student does in the decisions before it crashes.

Flies the exported models (onnxruntime, as eval-avoid --onnx) on validation seeds and logs, per
decision, the policy's 5 outputs, the privileged expert's 5 values and the action flown. Prints
per-failure summaries and pooled statistics (fatal decisions, how far the flown action's output was
from the expert's choice, left/right reversals before a crash against the same in successful
flights). Writes the log to OUT (npz).

    .venv/bin/python results/avoid/probes/failure_anatomy.py ONNX_DIR SEED_START FLIGHTS OUT.npz
"""

import sys
from pathlib import Path

import numpy as np

from train import simenv, spec
from train.eval_avoid import OnnxAvoid
from train.replay import Window

folder, seed0, n, out = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4])
models = OnnxAvoid(folder, 1)
fams = ("forest", "dense", "urban")
envs = {f: simenv.make("QuadAvoid-v0", family=f) for f in fams}
full = 48.0  # model steps of a primitive that survives the 12-decision horizon
rates = np.array([a["yaw_rate_rps"] for a in spec.AVOID_ACTIONS])
logs = []
for k in range(n):
    fam, seed = fams[k % 3], seed0 + k
    env = envs[fam]
    obs, info = env.reset(seed=seed)
    win = Window(spec.WINDOW)
    qs, vs, acts = [], [], []
    done, t = False, 0
    while not done:
        f = models.encode(obs)
        win.reset(f) if t == 0 else win.push(f)
        q = models.pol.run([models.pol_out], {models.pol_in: np.ascontiguousarray(win.array(), np.float32)[None]})[0][0]
        v = np.asarray(env.unwrapped.expert_values(), np.float32)
        a = int(np.argmax(q))
        qs.append(q), vs.append(v), acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        t += 1
        done = bool(term or trunc)
    ok = bool(info.get("success", trunc and not term))
    logs.append({"seed": seed, "family": fam, "success": ok, "q": np.array(qs), "v": np.array(vs), "a": np.array(acts)})
    print(f"{seed} {fam} {'ok ' if ok else 'CRASH'} decisions {t}", flush=True)

np.savez_compressed(out, **{f"{i}_{key}": np.asarray(l[key]) for i, l in enumerate(logs) for key in ("q", "v", "a")},
                    meta=np.array([(l["seed"], fams.index(l["family"]), l["success"]) for l in logs]))

def surv(v):
    return np.floor(v)

fatal_all, dec_all = 0, 0
for l in logs:
    v, a, q = l["v"], l["a"], l["q"]
    s = surv(v)
    fatal = s[np.arange(len(a)), a] < s.max(1)
    fatal_all += int(fatal.sum()); dec_all += len(a)
print(f"\nfatal decisions (flown action survives fewer lookahead steps than the best): {fatal_all} of {dec_all} ({fatal_all / dec_all:.4f})")
print("\nper crash, last 8 decisions: flown action, expert best, survival of flown / best, student softmax p(flown), p(best)")
rev_crash, rev_ok, n_crash_windows, n_ok_windows = 0, 0, 0, 0
for l in logs:
    v, a, q = l["v"], l["a"], l["q"]
    s = surv(v)
    p = np.exp(q - q.max(1, keepdims=True)); p /= p.sum(1, keepdims=True)
    sign = np.sign(rates[a])
    def reversals(lo, hi):
        sg = [x for x in sign[lo:hi] if x != 0]
        return sum(1 for i in range(1, len(sg)) if sg[i] != sg[i - 1])
    if not l["success"]:
        T = len(a)
        rev_crash += reversals(max(0, T - 8), T); n_crash_windows += 1
        rows = []
        for t in range(max(0, T - 8), T):
            b = int(np.argmax(v[t]))
            rows.append(f"t{t}:a{a[t]}/e{b} {int(s[t, a[t]])}/{int(s[t].max())} p{p[t, a[t]]:.2f}/{p[t, b]:.2f}")
        print(f"{l['seed']} {l['family']}: " + " | ".join(rows))
    else:
        T = len(a)
        for lo in range(0, T - 8, 8):
            rev_ok += reversals(lo, lo + 8); n_ok_windows += 1
print(f"\nleft/right reversals per 8-decision window: before a crash {rev_crash / max(n_crash_windows, 1):.2f} "
      f"({n_crash_windows} crashes), in successful flights {rev_ok / max(n_ok_windows, 1):.2f} ({n_ok_windows} windows)")
print(f"SR (pooled) {np.mean([l['success'] for l in logs]):.3f}")
