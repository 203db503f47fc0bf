"""Does averaging a scan head over the mirrored view make fewer crashes? Paired, on perfect perception.

The worlds and Table 4 are left-right symmetric: the scan window mirrored (bins reversed) is the
window of the mirrored world, where turning left is turning right. A head's Q on the mirrored window,
its actions swapped back (``spec.AVOID_MIRROR``: 0, 2, 1, 4, 3), is a second
estimate of the same decision from the same weights, as the planner's mirror average is
(``networks.MirrorAveraged``). This flies a pipeline head greedily and its mirror average on the
same seeds (``flying.fly_batched``, quadsim's seed rule) and pairs them (McNemar exact).

    PYTHONPATH=train .venv/bin/python train/research/mirror_average.py --head RUN/imitation/head.pt \\
        --seed-start 900100 --flights 1000

Prints one JSON line: both success rates, the discordant counts and p.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from train import spec
from train.avoid_pipeline import flying
from train.avoid_pipeline.compare import load_head
from train.report import paired_outcomes

MIRROR = spec.AVOID_MIRROR
"""Table 4's actions under a left-right mirror: straight stays, each yaw rate swaps sign."""


class MirrorAveragedHead(torch.nn.Module):
    """Windows [B, 5, 32] -> the mean of the head's Q and its Q on the mirrored windows, actions swapped back."""

    def __init__(self, head: torch.nn.Module) -> None:
        super().__init__()
        self.head = head
        self.register_buffer("perm", torch.tensor(MIRROR), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 0.5 * (self.head(x) + self.head(x.flip(-1))[:, self.perm])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--head", required=True)
    ap.add_argument("--algo", default="d3rqn")
    ap.add_argument("--seed-start", type=int, default=900_100)
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    head = load_head(a.head, a.algo)
    seeds = range(a.seed_start, a.seed_start + a.flights)
    out = {"head": a.head, "seeds": [a.seed_start, a.seed_start + a.flights]}
    recs = {}
    for name, pol in (("plain", head), ("mirror", MirrorAveragedHead(head).eval())):
        t = time.perf_counter()
        with torch.no_grad():
            recs[name] = flying.fly_batched(seeds, pol, threads=a.threads)
        out[f"{name}_sr"] = flying.success_rate(recs[name])[0]
        out[f"{name}_wall_s"] = round(time.perf_counter() - t, 1)
    out["paired"] = paired_outcomes(recs["mirror"], recs["plain"])  # a = mirror, b = plain
    print(json.dumps(out))


if __name__ == "__main__":
    main()
