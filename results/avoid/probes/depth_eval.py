# usage: PYTHONPATH=train python results/avoid/probes/depth_eval.py NET.pt[,NET2.pt...] START N [OUT.json]  (env NET=mlp|conv|frameconv as trained, WORKERS)
"""Flies a saved depth student (depth_hindsight.py's round<k>.pt) greedily on flights START..START+N
(family `depth_policy.family(s)`: eval-avoid's rule on held-out seeds) and prints its success rate;
OUT.json gets {"flights": [...]} (seed, family, success, fatal choices by the expert's tiers per
flight: privileged, or visible-only with env SEEN), as `python -m train.report A B` reads.
Several comma-separated nets fly as one ensemble (the mean of their action log-probabilities)."""
import json, os, sys
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh
import depth_policy as dp

if __name__ == "__main__":
    path, start, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    recs = dh.fly_greedy(dh.load_student(path), start, n, int(os.environ.get("WORKERS", "1")))
    if len(sys.argv) > 4:
        with open(sys.argv[4], "w") as f:
            json.dump({"flights": [{"seed": q["seed"], "family": q["family"], "success": q["success"], "fatal_choices": int(sum(q["fatal"]))} for q in recs]}, f)
    print(json.dumps({"net": path, "seeds": [start, start + n], "success_rate": dp.sr(recs)[0], "per_family": dp.sr(recs)[1],
                      "failed": sum(not q["success"] for q in recs), "episodes": len(recs)}))
