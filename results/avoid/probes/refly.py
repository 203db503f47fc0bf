"""Re-fly, in an eval-avoid results.json, only the flights whose scenario changed (session 12: the
generator now turns a spawn heading that has no escape, `Scenario::with_escape_heading`), and
rewrite the rates. Every other scenario is bit-identical and eval-avoid is deterministic per
seed for the learned policies, so their outcomes stand. (The random baseline draws from one
generator across flights: rerun it whole instead.)

Usage: refly.py RESULTS.json CHANGED.json OUT.json -- <eval-avoid policy args, e.g. --onnx onnx-models>
CHANGED.json: a list of "family:seed" strings.
"""

import json
import sys
from pathlib import Path

import numpy as np

from train import config as cfglib
from train import simenv, spec
from train.common import seed_everything
from train.eval_avoid import EvalAvoidConfig, _policy, fly_one, score_flights
from train.replay import Window

i = sys.argv.index("--")
res_path, changed_path, out_path = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
cfg = cfglib.parse(EvalAvoidConfig, sys.argv[i + 1:], prog="refly")
if cfg.policy == "random":
    raise SystemExit("the random baseline draws from one generator across flights: rerun eval-avoid whole")
res = json.loads(res_path.read_text())
changed = set(json.loads(changed_path.read_text()))
seed_everything(cfg.seed, cfg.threads)
act, encoder, _, label = _policy(cfg)
if label != res["policy"]:
    raise SystemExit(f"{res_path} holds {res['policy']}, these arguments fly {label}")
rng = np.random.default_rng(cfg.seed)
families = list(res["per_family"])
envs = {f: simenv.make(cfg.env_id, family=f) for f in families}
window = Window(spec.WINDOW)
reflown = []
for r in res["flights"]:
    if f"{r['family']}:{r['seed']}" in changed:
        new, _ = fly_one(envs[r["family"]], r["seed"], act, encoder, window, rng)
        reflown.append({"seed": r["seed"], "family": r["family"], "before": r["success"], "after": new["success"]})
        r.update(new)
res.update(score_flights(res["flights"], families))
res["reflown_after_escape_heading"] = reflown
out_path.write_text(json.dumps(res, indent=2) + "\n")
print(json.dumps({"policy": label, "reflown": len(reflown), "before": sum(x["before"] for x in reflown),
                  "after": sum(x["after"] for x in reflown), "success_rate": res["success_rate"]}))
