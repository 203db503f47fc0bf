# usage: python results/avoid/probes/probe_refit_eval.py PROBE.npz ENCODER_CHECKPOINT [FLIGHTS]
"""A refitted encoder's FC on the conv outputs that probe_convlabels.py saved (expert flights,
seeds 5000..): the same MLP probe (features -> the expert's label set, one frame, split by
flight 80/20) on its features, beside the shipped features stored in the same file."""
import json, sys
import numpy as np, torch
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[3] / "train"))
from train.common import load_checkpoint
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
from probe_fit import fit
torch.set_num_threads(1)
z = np.load(sys.argv[1]); ck = load_checkpoint(sys.argv[2]); n = int(sys.argv[3]) if len(sys.argv) > 3 else int(z["G"].max()) + 1
fc = torch.nn.Linear(10240, 256); fc.load_state_dict({"weight": ck["model"]["fc.weight"], "bias": ck["model"]["fc.bias"]})
with torch.no_grad():
    Fn = torch.cat([torch.sigmoid(fc(torch.from_numpy(z["C"][k:k + 2000]).float())) for k in range(0, len(z["C"]), 2000)]).numpy()
G, V = z["G"], z["V"]; tr, te = np.where(G < int(0.8 * n))[0], np.where(G >= int(0.8 * n))[0]
ok = V >= V.max(-1, keepdims=True) - 0.02
print(json.dumps({"states": len(G), "refit_features->labels": fit(Fn, ok, tr, te, "cls"), "stored_features->labels": fit(z["F"].astype(np.float32), ok, tr, te, "cls"),
                  "refit_feature_std": round(float(Fn.std(0).mean()), 3)}))
