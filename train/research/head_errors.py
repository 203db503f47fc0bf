"""How often a scan head's decision is fatal on labelled states it did not train on.

A head's label-set agreement mixes near-ties in clearance (harmless) with decisions that survive
fewer lookahead steps than the best (fatal ones). This scores heads on a sample of labelled states
(a ``states.npz`` of windows ``X`` and teacher values ``Y``, e.g. the ``head_dagger`` stage's, whose
first round is the imitation head's own greedy flights labelled by the teacher), last frame only:

- ``agree``: the argmax is in the label set (within 0.02 of the best value);
- ``fatal``: the argmax survives fewer whole model steps than the best action;
- ``fatal_with_escape``: fatal where the best action survives the whole horizon (48 steps).

    PYTHONPATH=train .venv/bin/python train/research/head_errors.py --states RUN/head_dagger/states.npz \\
        --first 49593 --sample 20000 --heads A/head.pt B/head.pt

Prints one JSON line per head.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from train.avoid_pipeline import scan as scanlib
from train.avoid_pipeline.compare import load_head

FULL = 48
"""Model steps of a primitive that survives the 12-decision horizon (12 x 4 substeps)."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", required=True)
    ap.add_argument("--first", type=int, default=None, help="use only the first N states (e.g. one round's)")
    ap.add_argument("--sample", type=int, default=20_000)
    ap.add_argument("--heads", nargs="+", required=True)
    ap.add_argument("--algo", default="d3rqn")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    d = np.load(a.states)
    X, Y = d["X"][:a.first], d["Y"][:a.first].astype(np.float32)
    idx = np.sort(np.random.default_rng(0).choice(len(X), size=min(a.sample, len(X)), replace=False))
    X, Y = np.ascontiguousarray(X[idx], np.float32), Y[idx]
    ok, _ = scanlib.label_sets(Y, 0.02)
    best = np.floor(Y.max(-1))
    for path in a.heads:
        head = load_head(path, a.algo)
        with torch.no_grad():
            act = torch.cat([head(torch.from_numpy(X[i:i + 2048])).argmax(-1) for i in range(0, len(X), 2048)]).numpy()
        chosen = np.floor(Y[np.arange(len(act)), act])
        fatal = chosen < best
        print(json.dumps({"head": path, "states": len(X), "agree": round(float(ok.numpy()[np.arange(len(act)), act].mean()), 4),
                          "fatal": round(float(fatal.mean()), 5), "fatal_with_escape": round(float((fatal & (best >= FULL)).mean()), 5)}), flush=True)


if __name__ == "__main__":
    main()
