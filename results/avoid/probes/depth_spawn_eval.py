# usage: PYTHONPATH=train python results/avoid/probes/depth_spawn_eval.py NET.pt[,NET2.pt...] START N [T] [OUT.json]  (env NET, SEEN, WORKERS)
"""The first T decisions (default 4) of flights START..START+N flown by a saved depth student
(depth_hindsight.py's round<k>.pt): how often does it choose a fatal action (one whose expert
survival tier is below the best: privileged, or visible-only with env SEEN) while the vehicle
is still leaving its spawn at rest? A dense measure of early-flight errors, with far more
decisions than whole flights give; session 30 found ~1/4 of the students' failures decided there."""
import json, os, sys
import multiprocessing as mp
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh
import depth_policy as dp

if __name__ == "__main__":
    path, start, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    T = int(sys.argv[4]) if len(sys.argv) > 4 else 4
    sds = [torch.load(p)["net"] for p in path.split(",")]
    sd = sds[0] if len(sds) == 1 else sds
    w = int(os.environ.get("WORKERS", "1"))
    with mp.get_context("fork").Pool(w) as pool:
        parts = pool.map(dh.fly_chunk, [(c, sd, 0.0, 0.0, 0, False, T) for c in dh.split(list(range(start, start + n)), w)])
    recs = sorted([q for _, _, r in parts for q in r], key=lambda q: q["seed"])
    dec = sum(len(q["fatal"]) for q in recs); fat = sum(sum(q["fatal"]) for q in recs)
    if len(sys.argv) > 5:
        with open(sys.argv[5], "w") as f:
            json.dump({"flights": [{"seed": q["seed"], "family": q["family"], "fatal": q["fatal"], "crashed": len(q["fatal"]) < T} for q in recs]}, f)
    print(json.dumps({"net": path, "seeds": [start, start + n], "decisions": dec, "fatal_choices": fat, "fatal_rate": round(fat / max(dec, 1), 5),
                      "flights_with_fatal": sum(any(q["fatal"]) for q in recs), "crashed_within_T": sum(len(q["fatal"]) < T for q in recs), "flights": len(recs)}))
