"""Smoke test of ``python -m train latency``: the real entry point on a tiny budget prints the
comparison table and, last, one JSON line with all five backend rows and the ratio."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MODELS = Path(os.environ.get("FLIGHTD_TEST_MODELS", REPO / "target" / "test-models"))
FLIGHTD = REPO / "target" / "release" / "flightd"


def test_latency_entry_point_prints_one_table_and_json_last():
    if not FLIGHTD.exists() or not (MODELS / "encoder.onnx").exists():
        pytest.fail(f"needs {FLIGHTD} and test models in {MODELS}: run `bash scripts/test.sh` (it builds and exports both)")
    r = subprocess.run([sys.executable, "-m", "train", "latency", "--models", str(MODELS), "--iterations", "2"],
                       capture_output=True, text=True, timeout=600, cwd=REPO)
    assert r.returncode == 0, r.stderr[-2000:]
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(last["rows"]) == {"onnxruntime/1", "onnxruntime/2", "torch/1", "torch/2", "flightd-tract/1"}
    assert last["ratio_tick_p99_vs_ort1"] > 0
    assert "encoder p50" in r.stdout
