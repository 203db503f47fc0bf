# usage: python results/avoid/probes/expert_seen.py SEEN_FRAMES|none FLIGHTS [MARGIN_M] [steady]
#   env START=seed (default 900,100), HORIZON=decisions (default: ExpertConfig's 12), OUT=file.json,
#   OPEN=openness_weight (default 0), CAP=clearance_cap_m (default 3), STAGE2=second_stage (default 0)
"""The expert itself flying (argmax of its values) on validation seeds 900,100..: privileged, or
restricted to the obstacles the camera showed at eye level in the last SEEN_FRAMES frames.
`steady`: it plans as if flying straight along its heading (no yaw rate, no sideslip), without
the motion state a camera policy must infer.
With START >= 1,000,000 (the held-out flights) the family follows eval-avoid's rule, flight index
k % 3 (forest, dense, urban), so OUT pairs line by line with an eval-avoid results.json in
`python -m train.report`; below it, the probes' seed % 3 as before."""
import os, sys, json, time, numpy as np, quadsim
FAM = ("forest", "dense", "urban")
seen = None if sys.argv[1] == "none" else int(sys.argv[1])
n = int(sys.argv[2]); margin = float(sys.argv[3]) if len(sys.argv) > 3 else 0.5
steady = len(sys.argv) > 4 and sys.argv[4] == "steady"
start = int(os.environ.get("START", "900100"))
horizon = int(os.environ["HORIZON"]) if os.environ.get("HORIZON") else None
opt = {k: float(os.environ[e]) for k, e in (("openness_weight", "OPEN"), ("clearance_cap_m", "CAP")) if os.environ.get(e)}
if os.environ.get("STAGE2"):
    opt["second_stage"] = int(os.environ["STAGE2"])
res = {f: [] for f in FAM}; flights = []; t0 = time.time()
for k, s in enumerate(range(start, start + n)):
    fam = FAM[k % 3] if start >= 1_000_000 else FAM[s % 3]
    env = quadsim.AvoidEnv(fam); env.reset(int(s)); succ = False; t = 0
    for t in range(50):
        v = np.asarray(env.expert_values(horizon_decisions=horizon, margin_m=margin, seen_frames=seen, steady_motion=steady, **opt))
        _, r, term, trunc, info = env.step(int(np.argmax(v)))
        if term: break
        if trunc: succ = True; break
    res[fam].append(succ)
    flights.append({"seed": s, "family": fam, "success": succ, "decisions": t + 1})
per = {f: round(float(np.mean(v)), 3) for f, v in res.items() if v}
summary = {"seen": seen, "steady": steady, "margin": margin, "horizon": horizon, **opt, "start": start, "n": n,
           "sr": round(float(np.mean(list(per.values()))), 4), "per": per, "s": round(time.time() - t0, 1)}
if os.environ.get("OUT"):
    with open(os.environ["OUT"], "w") as f:
        json.dump({"policy": f"expert seen={seen} margin={margin} horizon={horizon or 'default'}{' steady' if steady else ''}{''.join(f' {k}={v}' for k, v in opt.items())}",
                   "success_rate": summary["sr"], "episodes": n, "seed_start": start, "per_family": per, "flights": flights}, f, indent=1)
print(json.dumps(summary), flush=True)
