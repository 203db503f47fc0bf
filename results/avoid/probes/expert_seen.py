# usage: python results/avoid/probes/expert_seen.py SEEN_FRAMES|none FLIGHTS [MARGIN_M] [steady]
"""The expert itself flying (argmax of its values) on validation seeds 900,100..: privileged, or
restricted to the obstacles the camera showed at eye level in the last SEEN_FRAMES frames.
`steady`: it plans as if flying straight along its heading (no yaw rate, no sideslip), without
the motion state a camera policy must infer."""
import sys, json, time, numpy as np, quadsim
FAM = ("forest", "dense", "urban")
seen = None if sys.argv[1] == "none" else int(sys.argv[1])
n = int(sys.argv[2]); margin = float(sys.argv[3]) if len(sys.argv) > 3 else 0.5
steady = len(sys.argv) > 4 and sys.argv[4] == "steady"
res = {f: [] for f in FAM}; t0 = time.time()
for s in range(900_100, 900_100 + n):
    env = quadsim.AvoidEnv(FAM[s % 3]); env.reset(int(s)); succ = False
    for t in range(50):
        v = np.asarray(env.expert_values(margin_m=margin, seen_frames=seen, steady_motion=steady))
        _, r, term, trunc, info = env.step(int(np.argmax(v)))
        if term: break
        if trunc: succ = True; break
    res[FAM[s % 3]].append(succ)
per = {f: round(float(np.mean(v)), 3) for f, v in res.items()}
print(json.dumps({"seen": seen, "steady": steady, "margin": margin, "n": n, "sr": round(float(np.mean(list(per.values()))), 3), "per": per, "s": round(time.time() - t0, 1)}), flush=True)
