# usage: PYTHONPATH=train python results/avoid/probes/depth_spawn_eval.py NET.pt[,NET2.pt...] START N [T] [OUT.json]  (env NET, SEEN, WORKERS)
"""The first T decisions (default 4) of flights START..START+N flown by a saved depth student
(depth_hindsight.py's round<k>.pt): how often does it choose a fatal action (one whose expert
survival tier is below the best: privileged, or visible-only with env SEEN) while the vehicle
is still leaving its spawn at rest? A dense measure of early-flight errors, with far more
decisions than whole flights give; in session 29's validation files 11 of the students' 67 failures (16 %) had their first fatal
choice there."""
import json, os, sys
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh
import depth_policy as dp

if __name__ == "__main__":
    path, start, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    T = int(sys.argv[4]) if len(sys.argv) > 4 else 4
    recs = dh.fly_greedy(dh.load_student(path), start, n, int(os.environ.get("WORKERS", "1")), tmax=T)
    dec = sum(len(q["fatal"]) for q in recs); fat = sum(sum(q["fatal"]) for q in recs)
    if len(sys.argv) > 5:
        with open(sys.argv[5], "w") as f:
            json.dump({"flights": [{"seed": q["seed"], "family": q["family"], "fatal": q["fatal"], "crashed": len(q["fatal"]) < T} for q in recs]}, f)
    print(json.dumps({"net": path, "seeds": [start, start + n], "decisions": dec, "fatal_choices": fat, "fatal_rate": round(fat / max(dec, 1), 5),
                      "flights_with_fatal": sum(any(q["fatal"]) for q in recs), "crashed_within_T": sum(len(q["fatal"]) < T for q in recs), "flights": len(recs)}))
