"""Every model shipped in onnx-models/ carries its card and reference tensors, and onnxruntime
reproduces the reference outputs (made by torch at export) within 1e-4; tract is checked on the
same tensors by the cargo test `shipped_models_match_their_references`. Together the shipped
files stay under 80 MB."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

SHIPPED = Path(__file__).resolve().parents[2] / "onnx-models"
MODELS = sorted(SHIPPED.glob("*.onnx"))


def test_shipped_models_fit_in_80_mb():
    total = sum(f.stat().st_size for f in SHIPPED.rglob("*") if f.is_file())
    assert total < 80 * 2**20, f"onnx-models/ holds {total / 2**20:.1f} MiB"


@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_shipped_model_matches_its_card_and_torch_reference_in_onnxruntime(model):
    import onnxruntime as ort

    card = json.loads(model.with_suffix(".card.json").read_text())
    assert card["onnx"]["sha256"] == hashlib.sha256(model.read_bytes()).hexdigest(), f"{model.name} differs from its card"
    assert card["training"]["init"] == "checkpoint", f"{model.name} is not a trained model"
    ref = model.parent / card["reference"]["folder"]
    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    feeds = {i.name: np.load(ref / f"input_{i.name}.npy") for i in sess.get_inputs()}
    outs = sess.run(None, feeds)
    for o, got in zip(sess.get_outputs(), outs):
        want = np.load(ref / f"output_{o.name}.npy")
        assert got.shape == want.shape and float(np.abs(got - want).max()) <= 1e-4, o.name
