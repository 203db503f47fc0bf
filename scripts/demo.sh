#!/usr/bin/env bash
# The main job: a semi-known mission flown by `flightd fly --mission` with the shipped models
# against the SITL autopilot, in lockstep. The map knows the buildings and walls; the trees, poles
# and billboards are seen only by the camera. flightd plans on the known map (planner_stream.onnx),
# follows the path, lets the avoidance policy (encoder.onnx + avoid_policy.onnx) take over where the
# camera sees what the map lacks, re-plans from where it is, and lands at the goal.
#
#   bash scripts/demo.sh              # validation mission 4,000,000 (dense)
#   DEMO_SEED=4000005 bash scripts/demo.sh
#
# Writes results/demo/: table.md (goal reached, collisions, path length against A* on the full
# map), results.json, mission_<seed>.png (the planned path and the flown track over the world),
# and the flight's files (sitl-<seed>/: the autopilot's flight log and summary, flightd's log).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out=results/demo
seed=${DEMO_SEED:-4000000}
rm -rf "$out"
mkdir -p "$out"
for m in encoder avoid_policy planner; do
  [ -f "onnx-models/$m.onnx" ] || { echo "demo: onnx-models/$m.onnx is missing; the demo flies the shipped models" >&2; exit 1; }
done
.venv/bin/python -m train eval-mission --sitl --seed-start "$seed" --episodes 1 --pngs 1 --no-resume \
  --keep-flights --out "$out" --json | tee "$out/eval.log"
.venv/bin/python - "$out" "$seed" <<'PY'
import json, sys
out, seed = sys.argv[1], int(sys.argv[2])
m = json.load(open(f"{out}/results.json"))["missions"][0]
r = m["systems"]["fused"]
verdict = "reached the goal" if r["goal_reached"] else ("collided" if r["collision"] else "did not reach the goal")
print(f"demo: mission {seed} ({m['family']}): flightd {verdict} after {r['decisions']} decisions, "
      f"{r['replans']} re-plans, {r['takeovers']} avoidance take-overs, flown {r['path_m']:.1f} m "
      f"(A* on the full map {m['astar_full_m']:.1f} m), final distance to the goal "
      + (f"{r['final_goal_distance_m']:.2f} m" if r["final_goal_distance_m"] is not None else "unknown (flightd wrote no summary)"))
print(f"demo: trajectory with the planned path: {out}/mission_{seed}.png; flight files: {out}/flights/sitl-{seed}/")
PY
