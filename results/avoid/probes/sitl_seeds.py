# usage: .venv/bin/python results/avoid/probes/sitl_seeds.py OUT.json SEED[,SEED...] [WORK_DIR]
"""Flies the given held-out seeds (family k % 3 for seed 1,000,000 + k, as eval-avoid) in the lockstep
SITL with the shipped models, with the family test's verdict (`find_family_seeds.fly` and `problems`),
and records where the policy phase started (altitude above ground, m). Session 36 used it to re-fly
the flights on which the SITL and eval-avoid disagreed, after the take-off change (a selected set:
it shows rescues, not the rate)."""
import json, sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "hil-tests"))
from find_family_seeds import fly, problems  # noqa: E402

FAM = ("forest", "dense", "urban")
work = Path(sys.argv[3]) if len(sys.argv) > 3 else Path("/tmp/sitl_seeds")
out = []
for s in [int(x) for x in sys.argv[2].split(",")]:
    f = fly(FAM[(s - 1_000_000) % 3], s, (REPO / "onnx-models").resolve(), work / str(s))
    line = f.line()
    line["problems"] = problems(f)
    first = next((r for r in f.rows if r["cmd"] == "vel_body" and abs(float(r["cmd_a"]) - 2.0) < 1e-3), None)
    line["policy_start_alt_m"] = None if first is None else round(-float(first["z_m"]), 4)
    out.append(line)
    print(json.dumps(line), flush=True)
Path(sys.argv[1]).write_text(json.dumps(out))
