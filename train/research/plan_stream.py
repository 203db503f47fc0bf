"""Issue 50's inference cost: the planner's window recomputation against an exact streaming form.

Today each decision of ``flightd plan`` runs the exported window graph: 5 maps x 4 mirror views
through the convolutions, then the LSTM (1152 -> 1152, 10.6 M weights) over 5 steps from the zero
state. The LSTM's 42 MB of fp32 weights are read 5 times per decision, so a decision is
memory-bound.

The streaming form gives the same Q-values: the window of decision d is maps d-4..d from the zero
state, so at any time 5 windows are in flight (consumed 5, 4, 3, 2 and 1 maps). A decision feeds the
newest map once: its 4 views through the convolutions, one input projection (shared by every
window), one recurrent product for the 4 windows with a state (16 rows: one pass over the
weights), the window that has now consumed 5 maps gives Q, and a new window starts. The first
decision feeds its map 5 times (the window starts as 5 copies of it), like the window form's
``window_fill``.

The streaming form is ``train.plan_stream.StreamPlanner`` (shipped as ``planner_stream.onnx`` since
session 42). This script builds both from the same (random, seeded) Table 1 weights, checks that a rollout of
random maps gets the same Q-values from both, exports both to ONNX and times one decision of each
in onnxruntime, one JSON line:

    PYTHONPATH=train .venv/bin/python train/research/plan_stream.py --threads 1
"""
from __future__ import annotations

import io
import json
import platform
import time
import warnings
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn

from train import config as cfglib
from train import networks, spec
from train.plan_stream import StreamPlanner  # the form python -m train export ships as planner_stream.onnx

WINDOW = 5


@dataclass
class Args:
    """Window against streaming planner: same Q, time per decision."""

    threads: int = 1
    """onnxruntime and torch threads"""
    steps: int = 12
    """decisions of the random rollout compared"""
    repeats: int = 30
    """timed decisions per form"""
    seed: int = 1
    """weights and maps"""


def onnx_session(module: nn.Module, dummy: tuple, names: list[str], outputs: list[str], threads: int):
    import onnxruntime as ort

    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, dummy, buf, dynamo=False, opset_version=17, input_names=names, output_names=outputs, do_constant_folding=True)
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(buf.getvalue(), so, providers=["CPUExecutionProvider"]), len(buf.getvalue())


def timed(fn, repeats: int) -> dict:
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return {"p50_ms": round(float(np.median(ts)), 3), "min_ms": round(float(np.min(ts)), 3)}


def main(args: Args) -> dict:
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    mirror = networks.MirrorAveraged(networks.make_planner_net("d3rqn")).eval()
    stream = StreamPlanner(mirror).eval()
    f = networks.PLANNER_FLAT
    shape = (1, 3, spec.MAP_HEIGHT, spec.MAP_WIDTH)
    maps = [torch.from_numpy((rng.random(shape) < 0.2).astype(np.float32)) for _ in range(args.steps)]

    # the same rollout through both forms
    worst = 0.0
    with torch.no_grad():
        window = [maps[0]] * WINDOW
        h = torch.zeros(WINDOW - 1, mirror.VIEWS, f)
        c = torch.zeros_like(h)
        for _ in range(WINDOW):
            q_s, h, c = stream(maps[0], h, c)
        for t in range(args.steps):
            if t > 0:
                window = window[1:] + [maps[t]]
                q_s, h, c = stream(maps[t], h, c)
            q_w = mirror(torch.stack(window, dim=1))
            worst = max(worst, float((q_w - q_s).abs().max()))
            assert int(q_w.argmax()) == int(q_s.argmax()), f"step {t}: window picks {int(q_w.argmax())}, stream {int(q_s.argmax())}"

    win_dummy = (torch.stack([maps[0]] * WINDOW, dim=1),)
    st_dummy = (maps[0], torch.zeros(WINDOW - 1, mirror.VIEWS, f), torch.zeros(WINDOW - 1, mirror.VIEWS, f))
    sess_w, bytes_w = onnx_session(mirror, win_dummy, ["maps"], ["q"], args.threads)
    sess_s, bytes_s = onnx_session(stream, st_dummy, ["obs", "h", "c"], ["q", "h_out", "c_out"], args.threads)
    win_in = {"maps": win_dummy[0].numpy()}
    st_in = {"obs": st_dummy[0].numpy(), "h": st_dummy[1].numpy(), "c": st_dummy[2].numpy()}
    ort_w = sess_w.run(None, win_in)[0]
    # 5 stream calls on copies of one map reproduce the window of 5 copies
    hh, cc = st_in["h"], st_in["c"]
    for _ in range(WINDOW):
        q_o, hh, cc = sess_s.run(None, {"obs": st_in["obs"], "h": hh, "c": cc})
    with torch.no_grad():
        out = {
            "machine": platform.machine(),
            "capability": torch.backends.cpu.get_cpu_capability(),
            "threads": args.threads,
            "steps_compared": args.steps,
            "max_abs_q_diff_torch": worst,
            "max_abs_q_diff_onnxruntime": float(np.abs(ort_w - q_o).max()),
            "onnx_bytes": {"window": bytes_w, "stream": bytes_s},
            "torch_decision": {"window": timed(lambda: mirror(win_dummy[0]), args.repeats), "stream": timed(lambda: stream(*st_dummy), args.repeats)},
            "onnxruntime_decision": {"window": timed(lambda: sess_w.run(None, win_in), args.repeats), "stream": timed(lambda: sess_s.run(None, st_in), args.repeats)},
        }
    out["onnxruntime_speedup"] = round(out["onnxruntime_decision"]["window"]["p50_ms"] / out["onnxruntime_decision"]["stream"]["p50_ms"], 2)
    return out


if __name__ == "__main__":
    print(json.dumps(main(cfglib.parse(Args, None))))
