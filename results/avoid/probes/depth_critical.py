# usage: PYTHONPATH=train:. python results/avoid/probes/depth_critical.py  (edit the net path below)
"""How often a depth student picks a lower survival tier of the expert where the tiers differ
(critical states), by the gap between the best and worst tier (model steps): 300 validation
flights 900,100.. of session 27's round-3 net, one process."""
import sys, json, numpy as np, torch
sys.path.insert(0, 'results/avoid/probes')
import depth_hindsight as dh
sd = torch.load('/work/runs/s27/hind/round3.pt')['net']
X, Y, recs = dh.fly_chunk((list(range(900_100, 900_400)), sd, 0.0, 0.0, 0, True))
gaps = {"1": [0, 0], "2-5": [0, 0], "6+": [0, 0]}
crit = 0; wrong = 0
for q in recs:
    for t, a in enumerate(q["actions"]):
        v = Y[q["x0"] + t]; fl = np.floor(v)
        if (fl < fl.max()).any():
            crit += 1
            g = fl.max() - fl[a]
            gap = fl.max() - fl.min()
            k = "1" if gap <= 1 else ("2-5" if gap <= 5 else "6+")
            gaps[k][0] += 1; gaps[k][1] += int(g > 0)
            wrong += int(g > 0)
print(json.dumps({"flights": len(recs), "decisions": sum(len(q["actions"]) for q in recs), "critical": crit, "student_lower_tier": wrong, "by_tier_gap [states, wrong]": gaps}))
