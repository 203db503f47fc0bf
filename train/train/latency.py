"""``python -m train latency``: flightd (tract) vs onnxruntime vs PyTorch, in one run.

Runs the same ONNX files (encoder.onnx, avoid_policy.onnx from ``--models``) in onnxruntime
at 1 and 2 threads, the same Table 2/3 modules in PyTorch at 1 and 2 threads (architecture
and shapes from ``train.networks``; latency does not depend on the weight values), and
``flightd bench --json`` (tract) as a subprocess, one after the other in this process run so
that machine noise hits all of them alike. Prints one table (p50 / p99 ms and the ratio of
ours to onnxruntime) and, last, one JSON line.
"""

from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from train import config as cfglib

REPO = Path(__file__).resolve().parents[2]


@dataclass
class LatencyConfig:
    """Compare inference latency of flightd (tract), onnxruntime and PyTorch."""

    models: str = str(REPO / "onnx-models")
    """folder with encoder.onnx and avoid_policy.onnx (and their .ref/ inputs)"""
    iterations: int = 30
    """timed runs per stage and backend (after 3 warm-up runs)"""
    flightd: str = str(REPO / "target" / "release" / "flightd")
    """the flightd binary to benchmark"""
    seed: int = 0
    """seed of the PyTorch modules' initial weights"""


def _pct(ms: list[float]) -> dict:
    a = np.sort(np.asarray(ms))
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a[-1])}


def _time(fn, n: int) -> dict:
    for _ in range(3):
        fn()
    ms = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1e3)
    return _pct(ms)


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(LatencyConfig, argv, prog="python -m train latency")
    import onnxruntime as ort
    import torch

    from train import networks

    models = Path(cfg.models)
    for f in ("encoder.onnx", "avoid_policy.onnx"):
        if not (models / f).exists():
            raise SystemExit(f"{models / f} missing: pass --models DIR (e.g. `python -m train export --init random --seed 0 --out DIR`)")
    image = np.random.default_rng(cfg.seed).random((1, 3, 240, 320), dtype=np.float32)
    window = np.random.default_rng(cfg.seed + 1).random((1, 5, 256), dtype=np.float32)
    rows: dict[str, dict] = {}
    for threads in (1, 2):
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        enc = ort.InferenceSession(str(models / "encoder.onnx"), so, providers=["CPUExecutionProvider"])
        pol = ort.InferenceSession(str(models / "avoid_policy.onnx"), so, providers=["CPUExecutionProvider"])
        rows[f"onnxruntime/{threads}"] = {
            "encoder": _time(lambda: enc.run(None, {"image": image}), cfg.iterations),
            "policy": _time(lambda: pol.run(None, {"features": window}), cfg.iterations),
        }
        torch.set_num_threads(threads)
        torch.manual_seed(cfg.seed)
        tenc = networks.Encoder().eval()
        tpol = networks.make_avoid_net("d3rqn").eval()
        ti, tw = torch.from_numpy(image), torch.from_numpy(window)
        with torch.inference_mode():
            rows[f"torch/{threads}"] = {"encoder": _time(lambda: tenc(ti), cfg.iterations), "policy": _time(lambda: tpol(tw), cfg.iterations)}
    out = subprocess.run([cfg.flightd, "bench", "--json", "--iterations", str(cfg.iterations), "--models", str(models)],
                         capture_output=True, text=True, check=True)
    ours = json.loads(out.stdout.strip().splitlines()[-1])
    rows["flightd-tract/1"] = {"encoder": ours["encoder"], "policy": ours["policy"], "tick": ours["tick"]}
    ort1 = rows["onnxruntime/1"]
    print(f"{'backend/threads':18} {'encoder p50':>12} {'p99':>9} {'policy p50':>11} {'p99':>9} {'tick p99':>9}  ratio ours/ort1 (p99)")
    for name, r in rows.items():
        tick = r.get("tick", {}).get("p99_ms", float("nan"))
        print(f"{name:18} {r['encoder']['p50_ms']:12.2f} {r['encoder']['p99_ms']:9.2f} {r['policy']['p50_ms']:11.2f} {r['policy']['p99_ms']:9.2f} {tick:9.2f}")
    ratio_tick = ours["tick"]["p99_ms"] / (ort1["encoder"]["p99_ms"] + ort1["policy"]["p99_ms"])
    ratio_enc = ours["encoder"]["p99_ms"] / ort1["encoder"]["p99_ms"]
    print(f"ours tick p99 / onnxruntime (encoder + policy) p99 at 1 thread: {ratio_tick:.2f}; encoder alone: {ratio_enc:.2f}")
    print("flightd runs tract single-threaded in this build: no 2-thread row for ours yet")
    print(json.dumps({"rows": rows, "ratio_tick_p99_vs_ort1": ratio_tick, "ratio_encoder_p99_vs_ort1": ratio_enc, "allocs_per_run": {k: ours[k]["allocs_per_run"] for k in ("encoder", "policy", "tick")}}))
    return 0
