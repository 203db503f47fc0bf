"""`python -m train export --init random` writes what the runtime consumes: four static-shape
ONNX models (opset >= 17; the planner in its window and its streaming form), cards with the agreed keys, and torch reference vectors that
onnxruntime reproduces to 1e-4. Recurrent models expose h_n/c_n as outputs and hold no state
between runs (the same input twice gives the same q), and the whole set fits in 80 MB."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from train import export

EXPECTED_IO = {
    "encoder": ({"image": [1, 3, 240, 320]}, {"features": [1, 256]}),
    "avoid_policy": ({"features": [1, 5, 256]}, {"q": [1, 5], "h_n": [1, 1, 1024], "c_n": [1, 1, 1024]}),
    "planner": ({"maps": [1, 5, 3, 120, 160]}, {"q": [1, 12], "h_n": [1, 1, 1152], "c_n": [1, 1, 1152]}),
    "planner_stream": ({"obs": [1, 3, 120, 160], "h": [4, 4, 1152], "c": [4, 4, 1152]}, {"q": [1, 12], "h_out": [4, 4, 1152], "c_out": [4, 4, 1152]}),
}
CARD_KEYS = {
    "name", "kind", "architecture", "parameters", "inputs", "outputs",
    "decision_interval_s", "window", "training", "evaluation",
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("models")
    assert export.main(["--init", "random", "--seed", "0", "--out", str(out)]) == 0
    return out


def _session(path: Path) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("name", export.EXPORTED)
def test_files_shapes_and_opset(exported, name):
    model = onnx.load(exported / f"{name}.onnx")
    onnx.checker.check_model(model)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    want_in, want_out = EXPECTED_IO[name]

    def shapes(values):
        return {v.name: [d.dim_value if d.HasField("dim_value") else None for d in v.type.tensor_type.shape.dim] for v in values}

    assert shapes(model.graph.input) == want_in
    assert shapes(model.graph.output) == want_out
    for v in list(model.graph.input) + list(model.graph.output):
        assert v.type.tensor_type.elem_type == onnx.TensorProto.FLOAT


@pytest.mark.parametrize("name", export.EXPORTED)
def test_onnxruntime_matches_torch_reference(exported, name):
    ref = exported / f"{name}.ref"
    sess = _session(exported / f"{name}.onnx")
    feeds = {i.name: np.load(ref / f"input_{i.name}.npy") for i in sess.get_inputs()}
    for a in feeds.values():
        assert a.dtype == np.float32
    outs = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, feeds)))
    for n, got in outs.items():
        want = np.load(ref / f"output_{n}.npy")
        assert want.dtype == np.float32 and want.shape == got.shape
        assert np.max(np.abs(got - want)) <= 1e-4, n


@pytest.mark.parametrize("name", ["avoid_policy", "planner"])
def test_recurrent_models_hold_no_state_between_runs(exported, name):
    sess = _session(exported / f"{name}.onnx")
    feeds = {i.name: np.load(exported / f"{name}.ref" / f"input_{i.name}.npy") for i in sess.get_inputs()}
    first = sess.run(None, feeds)
    other = {k: np.random.default_rng(1).uniform(0, 1, v.shape).astype(np.float32) for k, v in feeds.items()}
    sess.run(None, other)
    second = sess.run(None, feeds)
    for a, b in zip(first, second):
        assert np.array_equal(a, b)
    outs = [o.name for o in onnx.load(exported / f"{name}.onnx").graph.output]
    assert outs == ["q", "h_n", "c_n"]


def test_large_weights_are_fp16_restored_to_fp32_and_total_under_80_mb(exported):
    total = 0
    for name in export.EXPORTED:
        path = exported / f"{name}.onnx"
        total += path.stat().st_size
        model = onnx.load(path)
        fp16 = [i.name for i in model.graph.initializer if i.data_type == onnx.TensorProto.FLOAT16]
        assert fp16, name
        cast_outputs = {n.output[0] for n in model.graph.node if n.op_type == "Cast" and n.input[0] in fp16}
        assert len(cast_outputs) == len(fp16)
    assert total < 80 * 1024 * 1024


@pytest.mark.parametrize("name", export.EXPORTED)
def test_cards_carry_the_runtime_contract(exported, name):
    card = json.loads((exported / f"{name}.card.json").read_text())
    assert CARD_KEYS <= set(card)
    assert card["name"] == name and card["kind"] == name
    assert card["decision_interval_s"] == 0.4 and card["window"] == 5
    assert {i["name"]: i["shape"] for i in card["inputs"]} == EXPECTED_IO[name][0]
    assert {o["name"]: o["shape"] for o in card["outputs"]} == EXPECTED_IO[name][1]
    assert all(i["dtype"] == "float32" for i in card["inputs"] + card["outputs"])
    assert card["training"]["seeds"] == [0]
    if name == "encoder":
        assert card["parameters"] == 4_379_680
        norm = card["normalisation"]
        assert norm["scale"] == pytest.approx(1 / 255)
        assert (norm["mean"], norm["std"], norm["layout"], norm["channel_order"]) == ([0, 0, 0], [1, 1, 1], "NCHW", "RGB")
    elif name == "avoid_policy":
        assert [a["yaw_rate_rps"] for a in card["action_table"]] == [0.0, 0.25, -0.25, 0.5, -0.5]
        assert all(a["forward_mps"] == 2.0 for a in card["action_table"])
    else:
        assert "action_table" not in card  # the runtime parses action_table as Table 4 rows
        headings = card["headings"]
        assert [h["heading_deg"] for h in headings] == [30.0 * k for k in range(12)]
        assert headings[0]["d_row_px"] == pytest.approx(-7.0) and headings[3]["d_col_px"] == pytest.approx(7.0)


def test_random_export_is_reproducible_from_the_seed(exported, tmp_path):
    assert export.main(["--init", "random", "--seed", "0", "--out", str(tmp_path), "--models", "avoid_policy"]) == 0
    a = np.load(exported / "avoid_policy.ref" / "output_q.npy")
    b = np.load(tmp_path / "avoid_policy.ref" / "output_q.npy")
    assert np.array_equal(a, b)


def test_checkpoint_init_without_checkpoint_names_the_fix(tmp_path):
    with pytest.raises(ValueError, match="--checkpoint"):
        export.main(["--init", "checkpoint", "--out", str(tmp_path)])


def test_planner_graph_mirrors_by_gather_not_by_reversed_slices(exported):
    """The exported planner scores four mirror views (card ``mirror_average``). Its mirrors must be
    Gathers: torch's ``flip`` exports as Slice with step -1, which tract runs as a generic
    Downsample that cost 55 ms of a 90 ms planner decision (against ~1 ms as Gathers)."""
    from onnx import numpy_helper

    model = onnx.load(exported / "planner.onnx")
    consts = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    for node in model.graph.node:
        if node.op_type == "Constant":
            consts[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
    steps = [consts[n.input[4]] for n in model.graph.node if n.op_type == "Slice" and len(n.input) > 4 and n.input[4] in consts]
    assert all((s > 0).all() for s in steps), steps
    assert sum(n.op_type == "Gather" for n in model.graph.node) >= 3
    assert json.loads((exported / "planner.card.json").read_text())["mirror_average"] is True


def _stream_rollout(sess: ort.InferenceSession, maps: list[np.ndarray]) -> list[np.ndarray]:
    """The streaming planner's Q at each decision of a rollout over ``maps`` (the first map fed
    5 times from the zero state, as flightd does)."""
    h = np.zeros((4, 4, 1152), np.float32)
    c = np.zeros_like(h)
    qs = []
    for t, obs in enumerate(maps):
        for _ in range(5 if t == 0 else 1):
            q, h, c = sess.run(["q", "h_out", "c_out"], {"obs": obs, "h": h, "c": c})
        qs.append(q)
    return qs


def test_planner_stream_gives_the_window_planners_q_at_every_decision(exported):
    """The streaming graph exists to be the window graph at a third of the cost: over a rollout
    of changing maps, its Q at each decision equals planner.onnx's on that decision's window
    (the first decision's window being 5 copies of the first map)."""
    rng = np.random.default_rng(3)
    maps = [export.reference_maps(rng)[0, k : k + 1] for k in range(5)] + [export.reference_maps(rng)[0, k : k + 1] for k in range(3)]
    window_sess, stream_sess = _session(exported / "planner.onnx"), _session(exported / "planner_stream.onnx")
    stream_q = _stream_rollout(stream_sess, maps)
    window = [maps[0]] * 5
    for t, obs in enumerate(maps):
        if t:
            window = window[1:] + [obs]
        q = window_sess.run(["q"], {"maps": np.stack(window, axis=1)})[0]
        assert np.abs(q - stream_q[t]).max() <= 1e-4, t
    card = json.loads((exported / "planner_stream.card.json").read_text())
    assert card["window_q_max_abs_diff"] <= 1e-4
    assert card["made_by"]["command"][:4] == ["python", "-m", "train", "export"] and "commit" in card["made_by"]["git"]


def test_planner_stream_made_from_planner_onnx_equals_the_one_from_its_weights(exported, tmp_path):
    """``--planner-onnx`` reads an exported planner back (for the shipped one, whose checkpoint is
    gone): the stream it makes computes what the stream made from the weights themselves does."""
    assert export.main(["--models", "planner_stream", "--planner-onnx", str(exported / "planner.onnx"), "--out", str(tmp_path)]) == 0
    for n in ("q", "h_out", "c_out"):
        a = np.load(exported / "planner_stream.ref" / f"output_{n}.npy")
        b = np.load(tmp_path / "planner_stream.ref" / f"output_{n}.npy")
        assert np.abs(a - b).max() <= 1e-5, n
    card = json.loads((tmp_path / "planner_stream.card.json").read_text())
    assert card["made_by"]["input"] == {"file": "planner.onnx", "sha256": json.loads((exported / "planner.card.json").read_text())["onnx"]["sha256"]}


def test_planner_onnx_whose_weights_do_not_give_its_reference_is_refused(exported, tmp_path):
    from train import plan_stream

    for f in ("planner.onnx", "planner.card.json"):
        (tmp_path / f).write_bytes((exported / f).read_bytes())
    (tmp_path / "planner.ref").mkdir()
    (tmp_path / "planner.ref" / "input_maps.npy").write_bytes((exported / "planner.ref" / "input_maps.npy").read_bytes())
    np.save(tmp_path / "planner.ref" / "output_q.npy", np.load(exported / "planner.ref" / "output_q.npy") + 0.01)
    with pytest.raises(plan_stream.PlannerOnnxError, match="output_q.npy"):
        plan_stream.load_planner_onnx(tmp_path / "planner.onnx")


def test_planner_onnx_with_other_models_names_the_fix(exported, tmp_path):
    with pytest.raises(ValueError, match="--models planner_stream"):
        export.main(["--planner-onnx", str(exported / "planner.onnx"), "--out", str(tmp_path)])
