"""Issue 50: where the raw planner's decisions go wrong, by the vehicle's distance to the nearest
obstacle (or the map's edge).

The raw network (``--rules none``) fails by colliding, mostly within its first few steps (session
44). This flies the mirror-averaged planner greedily without rules on maps ``--seed-start ..`` (the
loop eval-plan uses, ``train.plan_fly.fly``). At every decision it records:
- the clearance: the distance from the position to the nearest occupied cell or the map's edge, px;
- whether the heading flown collides (``quadsim.heading_outcomes``);
- whether it is A*-optimal (``quadsim.heading_costs``' minimisers).

It prints one JSON line with the rates per clearance band. Table 1's first layer looks at the map
through 8 x 8 kernels at stride 4, so the bands are in steps of 4 px.

    PYTHONPATH=train .venv/bin/python train/research/plan_errors.py --maps 300
    PYTHONPATH=train .venv/bin/python train/research/plan_errors.py --checkpoint <plan-rl run>/checkpoint.pt
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from train import networks, plan_fly, simenv
from train.common import load_checkpoint
from train.plan_stream import load_planner_onnx

BANDS = (0, 4, 8, 12, 16, 24, 1000)


def clearance_px(occ: np.ndarray, pos: tuple[float, float]) -> float:
    """Distance from ``pos`` (row, col px) to the nearest occupied cell centre or the map's edge."""
    h, w = occ.shape
    edge = min(pos[0], h - pos[0], pos[1], w - pos[1])
    cells = np.argwhere(occ > 0) + 0.5
    if len(cells) == 0:
        return float(edge)
    return float(min(edge, np.sqrt(((cells - np.asarray(pos)) ** 2).sum(1)).min()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--onnx", default="onnx-models/planner.onnx")
    ap.add_argument("--checkpoint", default=None, help="a planner checkpoint instead of --onnx")
    ap.add_argument("--maps", type=int, default=300)
    ap.add_argument("--seed-start", type=int, default=900_000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.seed_start + args.maps > simenv.eval_seed_start():
        raise SystemExit(f"--seed-start {args.seed_start}: keep below the held-out range ({simenv.eval_seed_start()}..)")
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        ck = load_checkpoint(args.checkpoint)
        net = networks.make_planner_net(ck["algo"])
        net.load_state_dict(ck["model"])
        mirror = networks.MirrorAveraged(net)
    else:
        mirror, _ = load_planner_onnx(args.onnx)
    qs = simenv.quadsim()
    recs = plan_fly.fly(mirror, range(args.seed_start, args.seed_start + args.maps), 30, "none")
    rows = []
    for r in recs:
        env = qs.PlanEnv()
        env.reset(r["seed"])
        occ = np.ascontiguousarray(env.occupancy(), np.uint8)
        goal = tuple(r["goal_px"])
        for t, a in enumerate(r["actions"]):
            pos = tuple(r["path_px"][t])
            outcomes = qs.heading_outcomes(occ, pos, goal)
            costs = np.array([np.inf if c is None else float(c) for c in qs.heading_costs(occ, pos, goal)])
            optimal = bool(np.isfinite(costs).any() and costs[a] == costs.min())
            rows.append((clearance_px(occ, pos), outcomes[a] == "collided", optimal, t))
    c = np.array([x[0] for x in rows])
    bands = {}
    for lo, hi in zip(BANDS[:-1], BANDS[1:]):
        sel = [x for x, ci in zip(rows, c) if lo <= ci < hi]
        if sel:
            bands[f"{lo}-{hi if hi < 1000 else 'inf'}px"] = {
                "decisions": len(sel), "collide_rate": round(sum(x[1] for x in sel) / len(sel), 4),
                "optimal_rate": round(sum(x[2] for x in sel) / len(sel), 4)}
    n_coll = sum(x[1] for x in rows)
    print(json.dumps({
        "model": args.checkpoint or args.onnx, "maps": args.maps, "seed_start": args.seed_start,
        "sr30": sum(r["success"] for r in recs) / len(recs), "decisions": len(rows), "collisions": int(n_coll),
        "collisions_in_first_5_steps": int(sum(x[1] and x[3] < 5 for x in rows)),
        "collisions_within_8px": int(sum(x[1] and x[0] < 8 for x in rows)),
        "decisions_within_8px": int((c < 8).sum()), "bands": bands}))


if __name__ == "__main__":
    main()
