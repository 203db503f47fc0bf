"""``python -m train export``: write the three shipped ONNX models, their cards and reference
vectors.

For each model ``<name>`` in ``--out``::

    <name>.onnx          opset 17, static shapes, batch 1
    <name>.card.json     what the runtime needs to drive and check the model
    <name>.ref/          input_<tensor>.npy and output_<tensor>.npy (float32), computed by torch

The planner is written twice from the same weights: ``planner.onnx`` (the window graph below) and
``planner_stream.onnx`` (``train.plan_stream``: one decision from the newest map and the LSTM
states of the windows in flight, the same Q at about a third of the cost; its card records the
largest difference from the window graph's Q). ``--planner-onnx FILE`` makes the stream from an
exported ``planner.onnx`` whose checkpoint is gone (its weights are read back and checked against
its reference output).

Large initialisers are stored as float16 and restored to float32 by Cast nodes at the top of the
graph (all three in float32 would be ~103 MB, over the 80 MB budget; in float16 ~51 MB). The
torch model's weights are rounded to float16 precision *before* the reference outputs are
computed, so the reference vectors describe exactly the weights in the file and the
torch/onnxruntime parity stays at float32 rounding level. The card records both the parity error
and how much the rounding itself moved the outputs on the reference input.

The recurrent policies take the whole window (5 steps, oldest first) and start from a zero LSTM
state inside the graph; the final LSTM state is a graph output (``h_n``, ``c_n``), so no runtime
carries state from one decision to the next.
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import numpy as np
import torch
from torch import nn

from train import config as cfglib
from train import networks, plan_fly, plan_stream, spec
from train.common import git_commit, load_checkpoint, seed_everything, write_json

OPSET = 17
MODEL_NAMES = ("encoder", "avoid_policy", "planner")
"""Model kinds a checkpoint provides."""
EXPORTED = MODEL_NAMES + ("planner_stream",)
"""Files ``export`` writes: the planner's streaming form is made from the planner's weights."""
SIZE_BUDGET_BYTES = 80 * 1024 * 1024
"""All shipped models together must stay below this (the flight computer's model partition)."""


@dataclass
class ExportConfig:
    """Export the encoder, the avoidance policy and the planner to ONNX with cards and references."""

    out: Path = Path("artifacts/models")
    """folder to write <name>.onnx, <name>.card.json and <name>.ref/ into"""
    init: Literal["random", "checkpoint"] = "random"
    """random: untrained, seeded models (for runtime tests); checkpoint: trained weights"""
    seed: int = 0
    """seed for random initialisation and for the reference inputs"""
    checkpoint: str | None = None
    """comma-separated checkpoint files or run folders; each one's kind (encoder, avoid_policy,
    planner) says which model it provides (--init checkpoint)"""
    models: str = "encoder,avoid_policy,planner,planner_stream"
    """comma-separated subset of encoder, avoid_policy, planner, planner_stream to export"""
    planner_onnx: Path | None = None
    """make planner_stream from this exported planner.onnx (its card and reference I/O beside it)
    instead of a checkpoint or random weights; only with --models planner_stream"""
    avoid_algo: Literal["dqn", "d3qn", "drqn", "d3rqn"] = "d3rqn"
    """architecture of a randomly initialised avoidance policy (checkpoints carry their own)"""
    plan_algo: Literal["dqn", "d3qn", "d3rqn"] = "d3rqn"
    """architecture of a randomly initialised planner (checkpoints carry their own)"""
    plan_mirror: bool = True
    """export the planner scored on the map window and its three mirror images, scores averaged
    (``networks.MirrorAveraged``, what eval-plan flies by default); the graph keeps the input
    ``maps`` [1, 5, 3, 120, 160] and the output ``q`` [1, 12], so the runtime is unchanged"""
    fp16_weights: bool = True
    """store float32 initialisers with at least --fp16-min-elements elements as float16 + Cast"""
    fp16_min_elements: int = 1024
    """smallest initialiser stored as float16"""
    tolerance: float = 1e-4
    """largest torch/onnxruntime difference on the reference vectors that the export accepts"""


# ----------------------------------------------------------------------------- graph wrappers


class _EncoderGraph(nn.Module):
    def __init__(self, encoder: networks.Encoder) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.encoder(image)


class _PolicyGraph(nn.Module):
    """Q at the last step, plus the final LSTM state for recurrent nets."""

    def __init__(self, net: networks.QNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor):
        state = None
        if self.net.recurrent:
            # Explicit zeros become graph constants: no Shape/Expand for the runtime to evaluate.
            # The exported batch is always 1 (static shapes).
            zeros = torch.zeros(1, 1, self.net.hidden_size)
            state = (zeros, zeros)
        q, state = self.net.q_steps(x, state)
        if state is None:
            return q[:, -1]
        return q[:, -1], state[0], state[1]


class _MirroredPlannerGraph(nn.Module):
    """``networks.MirrorAveraged`` as a graph: the four views run as one batch of 4 from a zero
    LSTM state; ``h_n``/``c_n`` are the unmirrored view's final state (outputs only, so tract
    carries no state)."""

    def __init__(self, net: networks.PlannerQNet) -> None:
        super().__init__()
        self.avg = networks.MirrorAveraged(net)

    def forward(self, x: torch.Tensor):
        state = None
        if self.avg.recurrent:
            zeros = torch.zeros(1, networks.MirrorAveraged.VIEWS, self.avg.hidden_size)
            state = (zeros, zeros)
        q, state = self.avg.scores(x, state)
        if state is None:
            return q
        return q, state[0][:, :1], state[1][:, :1]


@dataclass
class ModelSpec:
    """One exportable model: the torch graph, its tensor names and reference input."""

    name: str
    kind: str
    graph: nn.Module
    core: nn.Module
    architecture: str
    inputs: list[tuple[str, tuple[int, ...]]]
    outputs: list[str]
    training: dict[str, Any]
    evaluation: dict[str, Any]
    extra_card: dict[str, Any]
    feeds: Callable[[np.random.Generator], dict[str, np.ndarray]] | None = None
    """reference inputs by name; None: one ``_REFERENCE_INPUTS`` entry per input"""
    post_check: Callable[[], dict[str, Any]] | None = None
    """run on the exported (fp16-rounded) torch graph; its entries join the card, and it raises
    when the graph is wrong"""


# ----------------------------------------------------------------------------- reference inputs


def reference_image(rng: np.random.Generator) -> np.ndarray:
    """A camera-like image in [0, 1]: sky/ground gradient, a few dark trunks and noise."""
    h, w = spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH
    rows = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    img = np.empty((3, h, w), np.float32)
    img[0] = 0.55 + 0.2 * rows
    img[1] = 0.65 - 0.1 * rows
    img[2] = 0.9 - 0.5 * rows
    for _ in range(4):
        c0 = int(rng.integers(0, w - 30))
        width = int(rng.integers(8, 30))
        img[:, :, c0 : c0 + width] *= rng.uniform(0.2, 0.5)
    img += rng.normal(0.0, 0.03, img.shape).astype(np.float32)
    return np.clip(img, 0.0, 1.0)[None]


def reference_features(rng: np.random.Generator) -> np.ndarray:
    """Five feature vectors in (0, 1), oldest first, like sigmoid encoder outputs."""
    return rng.uniform(0.05, 0.95, (1, spec.WINDOW, spec.FEATURES)).astype(np.float32)


def reference_maps(rng: np.random.Generator) -> np.ndarray:
    """Five planner observations: 4 rectangular obstacles, a goal and a moving position."""
    t, hgt, wid = spec.WINDOW, spec.MAP_HEIGHT, spec.MAP_WIDTH
    maps = np.zeros((1, t, spec.MAP_CHANNELS, hgt, wid), np.float32)
    for _ in range(4):
        r0, c0 = int(rng.integers(0, hgt - 20)), int(rng.integers(0, wid - 20))
        maps[0, :, 0, r0 : r0 + int(rng.integers(8, 30)), c0 : c0 + int(rng.integers(8, 30))] = 1.0
    gr, gc = int(rng.integers(5, hgt - 5)), int(rng.integers(5, wid - 5))
    maps[0, :, 1, gr - 2 : gr + 3, gc - 2 : gc + 3] = 1.0
    r, c = int(rng.integers(10, hgt - 40)), int(rng.integers(10, wid - 40))
    for k in range(t):
        maps[0, k, 2, r + 5 * k - 2 : r + 5 * k + 3, c + 5 * k - 2 : c + 5 * k + 3] = 1.0
    return maps


# ----------------------------------------------------------------------------- ONNX plumbing


def round_to_fp16(module: nn.Module) -> None:
    """Round every floating parameter and buffer to the nearest float16 value (kept as float32)."""
    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            if t.is_floating_point():
                t.copy_(t.to(torch.float16).to(t.dtype))


def compact_initialisers(model, min_elements: int) -> int:
    """Store float32 initialisers that are exactly float16-representable as float16 + Cast.

    Returns the number of initialisers converted. Values are unchanged, so the graph computes
    exactly what it computed before.
    """
    from onnx import TensorProto, helper, numpy_helper

    graph = model.graph
    casts = []
    converted = 0
    for init in graph.initializer:
        if init.data_type != TensorProto.FLOAT:
            continue
        arr = numpy_helper.to_array(init)
        if arr.size < min_elements:
            continue
        half = arr.astype(np.float16)
        if not np.array_equal(half.astype(np.float32), arr):
            continue
        name = init.name
        stored = name + "__fp16"
        init.CopyFrom(numpy_helper.from_array(half, stored))
        casts.append(helper.make_node("Cast", [stored], [name], to=TensorProto.FLOAT, name=name + "__to_fp32"))
        converted += 1
    nodes = casts + list(graph.node)
    del graph.node[:]
    graph.node.extend(nodes)
    return converted


def to_onnx(graph: nn.Module, inputs: list[tuple[str, tuple[int, ...]]], outputs: list[str], cfg: ExportConfig):
    import onnx

    dummy = tuple(torch.zeros(shape) for _, shape in inputs)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            graph,
            dummy,
            buf,
            dynamo=False,
            opset_version=OPSET,
            input_names=[n for n, _ in inputs],
            output_names=outputs,
            do_constant_folding=True,
        )
    model = onnx.load_from_string(buf.getvalue())
    converted = compact_initialisers(model, cfg.fp16_min_elements) if cfg.fp16_weights else 0
    onnx.checker.check_model(model)
    return model, converted


def value_info(model) -> tuple[list[dict], list[dict]]:
    from onnx import helper

    def one(v):
        dims = [d.dim_value for d in v.type.tensor_type.shape.dim]
        return {"name": v.name, "shape": dims, "dtype": helper.tensor_dtype_to_np_dtype(v.type.tensor_type.elem_type).name}

    return [one(v) for v in model.graph.input], [one(v) for v in model.graph.output]


def run_onnxruntime(path: Path, feeds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(names, feeds)))


# ----------------------------------------------------------------------------- building models


_DEFAULT_METHOD = {"encoder": "contrastive learning, eq. 8, on the five augmentations of section 3.3.1"}
"""What a checkpoint that names no training method was trained by, per kind (the Q-learning
trainers and the encoder trainer predate the ``method`` key; the imitation trainers write it)."""


def _training_info(ckpt: dict[str, Any] | None, seed: int) -> dict[str, Any]:
    if ckpt is None:
        return {"init": "random", "config": None, "seeds": [seed], "steps": 0}
    return {
        "init": "checkpoint",
        "config": ckpt.get("config"),
        "seeds": [ckpt.get("seed")],
        "steps": ckpt.get("step"),
        "run": ckpt.get("run_name"),
        "method": ckpt.get("method", _DEFAULT_METHOD.get(ckpt.get("kind"), "Q-learning (Algorithm 1 / 2)")),
        "wall_s": ckpt.get("wall_s"),
        **({"fine_tuned_from": ckpt["init"]} if ckpt.get("init") else {}),
        # a fit on another run's flights (--expert-data): that run's wall time is part of the cost
        **({"data_from": ckpt["data_from"]} if ckpt.get("data_from") else {}),
        # expert flights taken from an encoder refit's decision cache (their flying is the encoder's time)
        **({"decision_cache": ckpt["decision_cache"]} if ckpt.get("decision_cache") else {}),
    }


def _evaluation(ckpt: dict[str, Any] | None, mirror: bool | None = None) -> dict[str, Any]:
    """A checkpoint's evaluation: its own, or ``evaluation.json`` that eval-* wrote into its run.
    For a planner (``mirror`` set), the files of its view (mirror-averaged or single view, see
    ``plan_fly.evaluation_file``) under each rule set, plus the other view's default-rules one."""
    if ckpt is None:
        return {}
    found = dict(ckpt.get("evaluation") or {})
    run = ckpt.get("run_dir")
    files = {None: "evaluation.json"}
    if mirror is not None:
        files = {None: plan_fly.evaluation_file("all", mirror), "no_mask": plan_fly.evaluation_file("none", mirror),
                 "mask_only": plan_fly.evaluation_file("mask", mirror), "mask_goal": plan_fly.evaluation_file("mask-goal", mirror),
                 "single_view" if mirror else "mirror_average_view": plan_fly.evaluation_file("all", not mirror)}
    for key, name in files.items():
        if run and (Path(run) / name).exists():
            got = json.loads((Path(run) / name).read_text())
            if key is None:
                found.update(got)
            else:
                found[key] = got
    per_map = ("steps_per_map", "final_px_per_map", "drawn", "flights")  # eval-plan's per-map lists stay in its results.json
    for d in (found, *(found.get(k) or {} for k in files if k)):
        for k in per_map:
            d.pop(k, None)
    return found


def build_encoder(ckpt: dict[str, Any] | None, seed: int) -> ModelSpec:
    torch.manual_seed(seed)
    enc = networks.Encoder()
    if ckpt is not None:
        enc.load_state_dict(ckpt["model"])
    return ModelSpec(
        name="encoder",
        kind="encoder",
        graph=_EncoderGraph(enc),
        core=enc,
        architecture="Table 2: 10 conv (ReLU) 3-32-32-64-64-128-128-256-256-128-128, FC 10240->256 + Sigmoid",
        inputs=[("image", (1, 3, spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH))],
        outputs=["features"],
        training=_training_info(ckpt, seed),
        evaluation=_evaluation(ckpt),
        extra_card={
            "normalisation": {"scale": 1.0 / 255.0, "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0], "layout": "NCHW", "channel_order": "RGB"},
            "feature_range": [0.0, 1.0],
        },
    )


_AVOID_ARCH = {
    "dqn": "DQN: FC 256-1024-1024-1024 (ReLU), FC 1024->5",
    "d3qn": "D3QN: FC 256-1024-1024-1024 (ReLU), dueling heads A 1024->5, V 1024->1",
    "drqn": "DRQN: FC 256-1024-1024 (ReLU), LSTM 1024->1024, FC 1024->5",
    "d3rqn": "Table 3 D3RQN: FC 256-1024-1024-1024 (ReLU), LSTM 1024->1024, dueling heads A 1024->5, V 1024->1; Q = V + A - mean(A)",
}
_PLAN_ARCH = {
    "dqn": "DQN: conv 3-6 k8s4, 6-12 k4s2, 12-24 k3s2 (ReLU), FC 1152->1152 (ReLU), FC 1152->12",
    "d3qn": "D3QN: conv 3-6 k8s4, 6-12 k4s2, 12-24 k3s2 (ReLU), FC 1152->1152 (ReLU), dueling heads A 1152->12, V 1152->1",
    "d3rqn": "Table 1 D3RQN: conv 3-6 k8s4, 6-12 k4s2, 12-24 k3s2 (ReLU), LSTM 1152->1152, dueling heads A 1152->12, V 1152->1; Q = V + A - mean(A)",
}


MIRROR_ARCH = "; scored on the window and its up-down, left-right and doubly mirrored images (one batch of 4), scores mapped back to the original headings and averaged"


def _policy_outputs(net: networks.QNet) -> list[str]:
    return ["q", "h_n", "c_n"] if net.recurrent else ["q"]


def build_avoid(ckpt: dict[str, Any] | None, seed: int, algo: str) -> ModelSpec:
    algo = ckpt.get("algo", algo) if ckpt else algo
    torch.manual_seed(seed + 1)
    net = networks.make_avoid_net(algo)
    if ckpt is not None:
        net.load_state_dict(ckpt["model"])
    return ModelSpec(
        name="avoid_policy",
        kind="avoid_policy",
        graph=_PolicyGraph(net),
        core=net,
        architecture=_AVOID_ARCH[algo],
        inputs=[("features", (1, spec.WINDOW, spec.FEATURES))],
        outputs=_policy_outputs(net),
        training={"algo": algo, **_training_info(ckpt, seed)},
        evaluation=_evaluation(ckpt),
        extra_card={
            "algo": algo,
            "recurrent": net.recurrent,
            "action_table": [dict(index=i, **a) for i, a in enumerate(spec.AVOID_ACTIONS)],
            "action_frame": "forward_mps along body x (FRD); yaw_rate_rps about body z (FRD, z down), positive turns right",
            "decision_interval_s": spec.DECISION_INTERVAL_S,
            "window": spec.WINDOW,
            "window_order": "oldest first",
            "window_fill": "until five features exist, the window holds copies of the first one (as in training)",
            "initial_state": "zero, inside the graph; h_n/c_n are outputs only",
        },
    )


def _planner_card(algo: str, recurrent: bool, mirror: bool) -> dict[str, Any]:
    """The card fields both planner forms carry: what the runtime checks (headings, window) and what the map is."""
    return {
        "algo": algo,
        "recurrent": recurrent,
        "mirror_average": mirror,
        # Not "action_table": the runtime reads that key as avoidance actions (forward_mps, yaw_rate_rps).
        "headings": [dict(index=i, **h) for i, h in enumerate(spec.plan_headings())],
        "action_frame": "heading 0 = north (-row), clockwise in 30-degree steps (3 = east), step 7 px",
        "map_channels": ["obstacles", "goal", "position"],
        "decision_interval_s": spec.DECISION_INTERVAL_S,
        "window": spec.WINDOW,
    }


def build_planner(ckpt: dict[str, Any] | None, seed: int, algo: str, mirror: bool = True) -> ModelSpec:
    algo = ckpt.get("algo", algo) if ckpt else algo
    torch.manual_seed(seed + 2)
    net = networks.make_planner_net(algo)
    if ckpt is not None:
        net.load_state_dict(ckpt["model"])
    return ModelSpec(
        name="planner",
        kind="planner",
        graph=_MirroredPlannerGraph(net) if mirror else _PolicyGraph(net),
        core=net,
        architecture=_PLAN_ARCH[algo] + (MIRROR_ARCH if mirror else ""),
        inputs=[("maps", (1, spec.WINDOW, spec.MAP_CHANNELS, spec.MAP_HEIGHT, spec.MAP_WIDTH))],
        outputs=_policy_outputs(net),
        training={"algo": algo, **_training_info(ckpt, seed)},
        evaluation=_evaluation(ckpt, mirror),
        extra_card={
            **_planner_card(algo, net.recurrent, mirror),
            "window_order": "oldest first",
            "window_fill": "until five maps exist, the window holds copies of the first one (as in training)",
            "initial_state": "zero, inside the graph; h_n/c_n are outputs only",
        },
    )


def build_planner_stream(mirror: networks.MirrorAveraged, training: dict[str, Any], evaluation: dict[str, Any], tolerance: float) -> ModelSpec:
    """``planner_stream``: ``plan_stream.StreamPlanner`` around ``mirror``. Its reference input is
    the planner's reference maps: the state after maps 0..3 from zero and map 4 as ``obs``, so
    its reference ``q`` is the window graph's on the planner's reference window."""
    stream = plan_stream.StreamPlanner(mirror)
    f = mirror.hidden_size
    state = plan_stream.IN_FLIGHT, mirror.VIEWS, f
    obs_shape = (1, spec.MAP_CHANNELS, spec.MAP_HEIGHT, spec.MAP_WIDTH)

    def feeds(rng: np.random.Generator) -> dict[str, np.ndarray]:
        maps = torch.from_numpy(reference_maps(rng)[0])
        with torch.no_grad():
            _, h, c = plan_stream.stream_states(stream, maps[:-1])
        return {"obs": maps[-1:].numpy(), "h": h.numpy(), "c": c.numpy()}

    def post_check() -> dict[str, Any]:
        # the property the stream exists for: its Q after 5 maps from zero is the window graph's
        maps = torch.from_numpy(reference_maps(np.random.default_rng(12345)))
        with torch.no_grad():
            q_window = mirror(maps)
            q_stream, _, _ = plan_stream.stream_states(stream, maps[0])
        err = float((q_window - q_stream).abs().max())
        if not err <= tolerance:
            raise RuntimeError(f"planner_stream: Q differs from the window graph's by {err:.3g} > {tolerance:g}")
        return {"window_q_max_abs_diff": err}

    return ModelSpec(
        name="planner_stream",
        kind="planner_stream",
        graph=stream,
        core=mirror.net,
        architecture=_PLAN_ARCH["d3rqn"] + MIRROR_ARCH + "; streaming form: one decision from the newest map and the LSTM state of the 4 windows in flight",
        inputs=[("obs", obs_shape), ("h", state), ("c", state)],
        outputs=["q", "h_out", "c_out"],
        training=training,
        evaluation=evaluation,
        extra_card={
            **_planner_card("d3rqn", True, True),
            "state": ("h, c [windows in flight, views, LSTM width]: row 0 is the window that has consumed 4 maps (oldest "
                      "first), the views as in the window graph; h_out/c_out are the next decision's h/c"),
            "first_decision": "start from zero h, c and feed the first map 5 times; the fifth call's q is the decision (the window form's 5 copies)",
        },
        feeds=feeds,
        post_check=post_check,
    )


_REFERENCE_INPUTS = {"image": reference_image, "features": reference_features, "maps": reference_maps}


def export_one(model_spec: ModelSpec, cfg: ExportConfig, out: Path) -> dict[str, Any]:
    """Export one model; returns its card (also written to disk)."""
    import onnx

    graph = model_spec.graph.eval()
    rng = np.random.default_rng(cfg.seed)
    feeds = model_spec.feeds(rng) if model_spec.feeds else {name: _REFERENCE_INPUTS[name](rng) for name, _ in model_spec.inputs}

    def run_torch() -> dict[str, np.ndarray]:
        with torch.no_grad():
            result = graph(*(torch.from_numpy(feeds[n]) for n, _ in model_spec.inputs))
        result = result if isinstance(result, tuple) else (result,)
        return {n: t.numpy().astype(np.float32) for n, t in zip(model_spec.outputs, result)}

    rounding_change = 0.0
    if cfg.fp16_weights:
        before = run_torch()
        round_to_fp16(graph)
        after = run_torch()
        rounding_change = max(float(np.max(np.abs(after[n] - before[n]))) for n in model_spec.outputs)
        if model_spec.feeds:  # inputs made by the model itself (the stream's state): from the weights in the file
            feeds = model_spec.feeds(np.random.default_rng(cfg.seed))
    model, converted = to_onnx(graph, model_spec.inputs, model_spec.outputs, cfg)
    path = out / f"{model_spec.name}.onnx"
    onnx.save(model, path)
    torch_out = run_torch()

    ref = out / f"{model_spec.name}.ref"
    ref.mkdir(parents=True, exist_ok=True)
    for n, a in feeds.items():
        np.save(ref / f"input_{n}.npy", a.astype(np.float32))
    for n, a in torch_out.items():
        np.save(ref / f"output_{n}.npy", a)

    ort_out = run_onnxruntime(path, feeds)
    err = max(float(np.max(np.abs(ort_out[n] - torch_out[n]))) for n in model_spec.outputs)
    if not err <= cfg.tolerance:
        raise RuntimeError(f"{path}: onnxruntime differs from torch by {err:.3g} > {cfg.tolerance:g}")

    checked = model_spec.post_check() if model_spec.post_check else {}
    inputs, outputs = value_info(model)
    card = {
        "name": model_spec.name,
        "kind": model_spec.kind,
        "architecture": model_spec.architecture,
        "parameters": networks.count_parameters(model_spec.core),
        "inputs": inputs,
        "outputs": outputs,
        **model_spec.extra_card,
        **checked,
        "training": model_spec.training,
        "evaluation": model_spec.evaluation,
        "onnx": {
            "file": path.name,
            "opset": OPSET,
            "bytes": path.stat().st_size,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "weights_storage": f"{converted} initialisers float16 + Cast to float32" if converted else "float32",
            "fp16_rounding_max_abs_change": rounding_change,
        },
        "reference": {
            "folder": ref.name,
            "inputs": [f"input_{n}.npy" for n in feeds],
            "outputs": [f"output_{n}.npy" for n in torch_out],
            "producer": f"torch {torch.__version__}",
            "onnxruntime_max_abs_diff": err,
        },
    }
    card.setdefault("decision_interval_s", spec.DECISION_INTERVAL_S)
    card.setdefault("window", spec.WINDOW)
    write_json(out / f"{model_spec.name}.card.json", card)
    return card


def _checkpoints_by_kind(arg: str | None) -> dict[str, dict[str, Any]]:
    found: dict[str, dict[str, Any]] = {}
    for item in filter(None, (s.strip() for s in (arg or "").split(","))):
        ckpt = load_checkpoint(Path(item))
        kind = ckpt.get("kind")
        if kind not in MODEL_NAMES:
            raise ValueError(f"{item}: checkpoint kind {kind!r} is not one of {', '.join(MODEL_NAMES)}")
        if kind in found:
            raise ValueError(f"{item}: a second {kind} checkpoint; pass one per model")
        found[kind] = ckpt
    return found


def _stream_spec(cfg: ExportConfig, ckpt: dict[str, Any] | None) -> ModelSpec:
    """planner_stream from --planner-onnx, or from the planner's checkpoint / random weights."""
    if cfg.planner_onnx is not None:
        source = Path(cfg.planner_onnx)
        mirror, card = plan_stream.load_planner_onnx(source, cfg.tolerance)
        spec_ = build_planner_stream(mirror, dict(card.get("training") or {}), dict(card.get("evaluation") or {}), cfg.tolerance)
        spec_.extra_card["made_by"] = {"input": {"file": source.name, "sha256": hashlib.sha256(source.read_bytes()).hexdigest()}}
        return spec_
    if not cfg.plan_mirror:
        raise ValueError("planner_stream is the mirror-averaged planner's streaming form; with --no-plan-mirror drop planner_stream from --models")
    window = build_planner(ckpt, cfg.seed, cfg.plan_algo, mirror=True)
    if window.training["algo"] != "d3rqn":
        raise ValueError(f"planner_stream: the {window.training['algo']} planner has no LSTM state to stream; drop planner_stream from --models")
    return build_planner_stream(window.graph.avg, window.training, window.evaluation, cfg.tolerance)


def export_all(cfg: ExportConfig, command: list[str] | None = None) -> dict[str, dict[str, Any]]:
    wanted = [m.strip() for m in cfg.models.split(",") if m.strip()]
    unknown = sorted(set(wanted) - set(EXPORTED))
    if unknown:
        raise ValueError(f"--models: unknown {', '.join(unknown)}; choose from {', '.join(EXPORTED)}")
    if cfg.planner_onnx is not None and wanted != ["planner_stream"]:
        raise ValueError("--planner-onnx makes planner_stream only: pass --models planner_stream")
    ckpts = _checkpoints_by_kind(cfg.checkpoint)
    if cfg.init == "checkpoint" and cfg.planner_onnx is None:
        missing = [m for m in wanted if m.removesuffix("_stream") not in ckpts]
        if missing:
            raise ValueError(
                f"--init checkpoint: no checkpoint for {', '.join(missing)}; pass --checkpoint runs/<run>/checkpoint.pt "
                f"(comma-separated, one per model) or narrow --models"
            )
    elif ckpts:
        raise ValueError("--checkpoint given with --init random; use --init checkpoint")
    seed_everything(cfg.seed)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    builders = {
        "encoder": lambda: build_encoder(ckpts.get("encoder"), cfg.seed),
        "avoid_policy": lambda: build_avoid(ckpts.get("avoid_policy"), cfg.seed, cfg.avoid_algo),
        "planner": lambda: build_planner(ckpts.get("planner"), cfg.seed, cfg.plan_algo, cfg.plan_mirror),
        "planner_stream": lambda: _stream_spec(cfg, ckpts.get("planner")),
    }
    cards = {}
    for name in wanted:
        started = time.perf_counter()
        cards[name] = export_one(builders[name](), cfg, out)
        if name == "planner_stream":  # made by this command from its inputs: say which, and how long it took
            cards[name]["made_by"] = {"command": command, "git": git_commit(), "wall_s": round(time.perf_counter() - started, 1), **cards[name].get("made_by", {})}
            write_json(out / f"{name}.card.json", cards[name])
    total = sum((out / f"{n}.onnx").stat().st_size for n in EXPORTED if (out / f"{n}.onnx").exists())
    if total >= SIZE_BUDGET_BYTES:
        raise RuntimeError(f"{out}: models total {total / 2**20:.1f} MiB, over the {SIZE_BUDGET_BYTES / 2**20:.0f} MiB budget")
    return cards


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(ExportConfig, argv, prog="python -m train export")
    cards = export_all(cfg, ["python", "-m", "train", "export", *(sys.argv[1:] if argv is None else argv)])
    for name, card in cards.items():
        print(
            f"{cfg.out}/{name}.onnx: {card['parameters']:,} parameters, {card['onnx']['bytes'] / 2**20:.1f} MiB, "
            f"onnxruntime vs torch {card['reference']['onnxruntime_max_abs_diff']:.2e}"
        )
    print(json.dumps({name: f"{cfg.out}/{name}.onnx" for name in cards}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
