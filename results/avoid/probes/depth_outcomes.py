# usage: python results/avoid/probes/depth_outcomes.py ROUND.pt VAL_FLIGHTS  (env BACK, WORKERS, MARGIN; OUT=file.json)
"""Where a perfect-perception student's crashes are decided, and whether the teacher saw it.
Flies a saved depth-student net (depth_policy.py / depth_hindsight.py, SAVE folder's round<k>.pt)
on validation flights 900,100..; for each failed flight, goes back from the crash trying every
action with the privileged expert flying on to the end (depth_hindsight.hindsight_chunk). At the
decisive states (some actions survive, some do not) it asks: did the student pick a fatal one,
and would the expert's own choice, and every action of its 0.02 label set, have survived?"""
import json, os, sys
import multiprocessing as mp
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_hindsight as dh


def main():
    path, val_n = sys.argv[1], int(sys.argv[2])
    sd = torch.load(path)["net"]
    pool = mp.get_context("fork").Pool(dh.WORKERS)
    parts = pool.map(dh.fly_chunk, [(c, sd, 0.0, 0.0, 0, True) for c in dh.split(list(range(900_100, 900_100 + val_n)), dh.WORKERS)])
    recs, Y = [], []
    for _, y, r in parts:
        for q in r:
            q["y"] = y[q["x0"]:q["x0"] + len(q["actions"])]
        recs += r
    failed = [q for q in recs if not q["success"]]
    by_seed = {q["seed"]: q for q in failed}
    res = pool.map(dh.hindsight_chunk, dh.split([(q["seed"], q["actions"]) for q in failed], dh.WORKERS))
    c = {"flights": len(recs), "failed": len(failed), "doomed_states": 0, "decisive_states": 0, "student_fatal": 0,
         "expert_choice_fatal": 0, "label_set_holds_fatal": 0, "flights_with_decisive_state": 0, "flights_student_fatal_at_decisive": 0,
         "flights_expert_choice_fatal_at_decisive": 0, "doomed_run": []}
    per = []
    for rows_all, _ in res:
        for seed, rows in rows_all:
            q = by_seed[seed]
            doomed = 0
            dec = []
            for t, surv in rows:
                surv = np.asarray(surv)
                if not surv.any():
                    doomed += 1
                    continue
                if surv.all():
                    continue
                y = q["y"][t]
                s02 = y >= y.max() - 0.02
                d = {"t": t, "surv": surv.astype(int).tolist(), "student": q["actions"][t], "expert": int(np.argmax(y)),
                     "student_fatal": bool(not surv[q["actions"][t]]), "expert_fatal": bool(not surv[int(np.argmax(y))]),
                     "set_fatal": bool((s02 & ~surv).any()), "values": np.round(y, 3).tolist()}
                dec.append(d)
                c["decisive_states"] += 1
                c["student_fatal"] += d["student_fatal"]; c["expert_choice_fatal"] += d["expert_fatal"]; c["label_set_holds_fatal"] += d["set_fatal"]
            c["doomed_states"] += doomed
            c["doomed_run"].append(doomed)
            c["flights_with_decisive_state"] += bool(dec)
            c["flights_student_fatal_at_decisive"] += any(d["student_fatal"] for d in dec)
            c["flights_expert_choice_fatal_at_decisive"] += any(d["expert_fatal"] for d in dec)
            per.append({"seed": seed, "crash_decision": len(q["actions"]), "doomed": doomed, "decisive": dec})
    c["doomed_run"] = {"median": float(np.median(c["doomed_run"])) if c["doomed_run"] else None, "max": int(max(c["doomed_run"], default=0))}
    c["success_rate"] = round(float(np.mean([q["success"] for q in recs])), 4)
    print(json.dumps(c), flush=True)
    if os.environ.get("OUT"):
        with open(os.environ["OUT"], "w") as f:
            json.dump({"summary": c, "net": path, "failures": per}, f)


if __name__ == "__main__":
    main()
