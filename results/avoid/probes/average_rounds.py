"""Average the D3RQN weights of several avoid-imitate round checkpoints (same run, same init):
a weight average (SWA-style) of the last rounds, written as one avoid_policy checkpoint that
eval-avoid and export read. Usage: average_rounds.py OUT.pt ROUND_CKPT.pt [ROUND_CKPT.pt ...]"""

import sys
from pathlib import Path

import torch

from train.common import load_checkpoint, save_checkpoint

out, *srcs = sys.argv[1:]
cks = [load_checkpoint(Path(s)) for s in srcs]
for c in cks[1:]:
    if c["encoder"].keys() != cks[0]["encoder"].keys() or any(not torch.equal(c["encoder"][k], cks[0]["encoder"][k]) for k in c["encoder"]):
        raise SystemExit("the checkpoints were trained on different encoders")
avg = {k: sum(c["model"][k].float() for c in cks) / len(cks) for k in cks[0]["model"]}
last = dict(cks[-1])
last["model"] = avg
last["method"] = last["method"] + f"; weights averaged over {len(cks)} round checkpoints ({', '.join(Path(s).name for s in srcs)})"
save_checkpoint(Path(out), last)
print(f"{out}: mean of {len(cks)} checkpoints, step {last['step']}")
