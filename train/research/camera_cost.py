"""Where a camera flight's decision time goes, printed as one JSON line.

Per decision of an eval-avoid style flight, one process: the encoder's forward pass on the frame
(onnxruntime on an exported ``encoder.onnx``, ``--threads`` intra-op threads, batch 1, as
eval-avoid flies it) and ``AvoidEnv.step`` (physics for 0.4 s plus the RGB render of the next
frame). The avoidance head's forward pass is not timed (it is small beside the encoder). Flights
fly a fixed action; a flight that ends is replaced by the next seed. Numbers depend on the CPU and
on what else the machine runs: say so next to them.

    PYTHONPATH=train .venv/bin/python train/research/camera_cost.py --decisions 60
"""
from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from train import config as cfglib
from train.avoid_pipeline import flying
from train.vision import preprocess


@dataclass
class CameraCostConfig:
    """Time the encoder and the env step of camera decisions."""

    onnx: Path = Path("onnx-models/encoder.onnx")
    """the encoder to time"""
    decisions: int = 60
    """decisions timed"""
    seed_start: int = 900_100
    """first flight's seed (validation range)"""
    action: int = 3
    """the action every decision flies (Table 4 index)"""
    threads: int = 1
    """onnxruntime intra-op threads"""


def main(cfg: CameraCostConfig) -> dict:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = cfg.threads
    enc = ort.InferenceSession(str(cfg.onnx), so, providers=["CPUExecutionProvider"])
    name = enc.get_inputs()[0].name
    env = flying.make_env()
    seed = cfg.seed_start
    x = preprocess(env.reset(seed)).numpy().astype(np.float32)
    t_enc = t_env = 0.0
    for _ in range(cfg.decisions):
        t0 = time.perf_counter()
        enc.run(None, {name: x})
        t1 = time.perf_counter()
        frame, _, term, trunc, _ = env.step(cfg.action)
        t2 = time.perf_counter()
        t_enc += t1 - t0
        t_env += t2 - t1
        if term or trunc:
            seed += 1
            frame = env.reset(seed)
        x = preprocess(frame).numpy().astype(np.float32)
    n = max(cfg.decisions, 1)
    return {"decisions": cfg.decisions, "encoder_ms": 1000 * t_enc / n, "env_step_with_render_ms": 1000 * t_env / n,
            "threads": cfg.threads, "cpu": platform.processor() or platform.machine()}


if __name__ == "__main__":
    print(json.dumps(main(cfglib.parse(CameraCostConfig, None, prog="camera_cost.py"))))
