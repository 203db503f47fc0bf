# usage: PYTHONPATH=train python results/avoid/probes/expert_backtrack.py EXPERT_FLIGHTS.json [BACK] [MARGIN_M] [OUT.json]
"""Are the privileged expert's failures a limit of its search or of the world? For each failed
flight of an expert_seen.py file (privileged or visible-only expert flying itself), the
privileged expert (margin MARGIN_M, default 0.5) flies the seed again blind; at each of the last
BACK decisions before its crash (default 16), going back from the crash, every other action is
tried and the privileged expert flies on blind to decision 50 (`AvoidEnv.replay_blind`,
`AvoidEnv.expert_rollout`; the simulator is deterministic in lockstep). A flight is saved when
one branch survives: then an expert with one level of hindsight backtracking would have flown it,
and the world was flyable. Family: eval-avoid's rule on held-out seeds (depth_policy.family)."""
import json, os, sys, time
import numpy as np, quadsim
sys.path.insert(0, os.path.dirname(__file__))
import depth_policy as dp

src = json.load(open(sys.argv[1])); back = int(sys.argv[2]) if len(sys.argv) > 2 else 16
margin = float(sys.argv[3]) if len(sys.argv) > 3 else 0.5
failed = [q for q in src["flights"] if not q["success"]]
out, t0 = [], time.time()
for q in failed:
    s = int(q["seed"]); env = quadsim.AvoidEnv(q["family"]); env.reset(s); acts = []
    assert q["family"] == dp.family(s), (s, q["family"])
    for t in range(50):
        a = int(np.argmax(env.expert_values(margin_m=margin)))
        acts.append(a)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    rec = {"seed": s, "family": q["family"], "expert_success": bool(trunc), "crash_decision": len(acts), "saved_at": None, "branches": 0}
    if term:
        T = len(acts) - 1
        for t in range(T, max(-1, T - back), -1):
            env.replay_blind(s, acts[:t])
            v = np.asarray(env.expert_values(margin_m=margin))
            for b in np.argsort(-v):
                if int(b) == acts[t]:
                    continue
                rec["branches"] += 1
                term_b, trunc_b, _ = env.replay_blind(s, acts[:t] + [int(b)])
                ok = bool(trunc_b) or (not term_b and env.expert_rollout(margin_m=margin)[0])
                if ok:
                    rec["saved_at"] = t; rec["saved_back"] = T - t; rec["saved_action"] = int(b)
                    break
            if rec["saved_at"] is not None:
                break
    out.append(rec); print(json.dumps(rec), flush=True)
res = {"source": sys.argv[1], "back": back, "margin_m": margin, "failed_in_source": len(failed),
       "expert_fails_again": sum(not r["expert_success"] for r in out), "saved": sum(r["saved_at"] is not None for r in out), "s": round(time.time() - t0, 1)}
if len(sys.argv) > 4:
    json.dump({"summary": res, "flights": out}, open(sys.argv[4], "w"), indent=1)
print(json.dumps(res))
