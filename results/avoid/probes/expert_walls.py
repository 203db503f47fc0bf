# usage: PYTHONPATH=train python results/avoid/probes/expert_walls.py '{"horizon_decisions": 20}' START N OUT.json [FENCE_MARGIN_M [Q_TOLERANCE]]
"""The visible-only expert (arm B's teacher: margin 0.5 m, seen_frames 1) flown alone on START..START+N with
expert_values keywords (JSON) added or overriding those (`{"seen_frames": null}`: the privileged expert), recording per flight whether it ended at the arena's boundary wall
(|north| or |east| > 38.5 m at the collision; the walls stand at 40 m). Session 34: does a longer horizon or
a second stage keep the teacher off the walls? Session 35: FENCE_MARGIN_M flies the expert's values through the
runtime's fence guard (`quadsim.FenceGuard`, nav_core::fence) with that margin and Q_TOLERANCE (expert value units:
model steps survived; default 1e9, a hard guard)."""
import json, sys, time, numpy as np, quadsim
sys.path.insert(0, 'results/avoid/probes')
import depth_policy as dp
kw = json.loads(sys.argv[1]); start, n = int(sys.argv[2]), int(sys.argv[3])
margin = float(sys.argv[5]) if len(sys.argv) > 5 else None
tol = float(sys.argv[6]) if len(sys.argv) > 6 else 1e9
t0 = time.time(); recs = []
for s in range(start, start + n):
    fam = dp.family(s); env = quadsim.AvoidEnv(fam); env.reset(int(s))
    guard = quadsim.FenceGuard(env.fence(), margin, None, tol) if margin is not None else None; overrides = 0
    for t in range(50):
        v = np.asarray(env.expert_values(**{"margin_m": 0.5, "seen_frames": 1, **kw}))
        a = int(np.argmax(v))
        if guard is not None:
            a, pa, _ = guard.choose([float(x) for x in v], env.kinematics()); overrides += a != pa
        out = env.step(a)
        if out[2] or out[3]: break
    p = out[4]['position_ned']
    recs.append({"seed": s, "family": fam, "success": not out[2], "decisions": t + 1, "wall": bool(out[2] and max(abs(p[0]), abs(p[1])) > 38.5), "overrides": overrides})
sr = dp.sr(recs)
print(json.dumps({"expert": kw, "fence_margin_m": margin, "q_tolerance": tol if margin is not None else None, "overridden_decisions": sum(r["overrides"] for r in recs), "seen": kw.get("seen_frames", 1), "margin": kw.get("margin_m", 0.5), "seeds": [start, start + n], "success_rate": sr[0], "per_family": sr[1],
                  "failed": sum(not r["success"] for r in recs), "failed_at_wall": sum(r["wall"] for r in recs), "s": round(time.time() - t0, 1)}))
json.dump(recs, open(sys.argv[4], "w"))
