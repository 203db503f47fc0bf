"""Test set-up: one CPU thread, and a clear failure (never a silent skip) when the simulator is missing.

``import train`` registers the Gymnasium envs through ``train.envs``, which wraps the Rust module
``quadsim``. Tests of the networks and the exporter do not need the simulator; if ``train.envs``
cannot be imported, a placeholder module is installed so those tests still run, and every test that
needs the simulator calls :func:`require_quadsim`, which fails with the set-up command.
"""

from __future__ import annotations

import importlib
import sys
import types

import pytest
import torch

torch.set_num_threads(1)

SETUP_HINT = (
    "the Rust simulator module `quadsim` (and train/train/envs.py) must be importable for this test: "
    "run `bash scripts/setup.sh` (it builds sim-harness/py with maturin into .venv), then rerun pytest"
)

ENV_IMPORT_ERROR: BaseException | None = None
try:
    importlib.import_module("train")
except ImportError as exc:  # train.envs or quadsim missing
    ENV_IMPORT_ERROR = exc
    for mod in [m for m in sys.modules if m == "train" or m.startswith("train.")]:
        del sys.modules[mod]
    placeholder = types.ModuleType("train.envs")
    placeholder.__doc__ = f"placeholder installed by tests/conftest.py: {exc}"
    placeholder.EVAL_SEED_START = 1_000_000
    sys.modules["train.envs"] = placeholder
    importlib.import_module("train")


def require_quadsim() -> None:
    """Fail (not skip) the calling test when the simulator cannot be imported."""
    if ENV_IMPORT_ERROR is not None:
        pytest.fail(f"{SETUP_HINT} (import error: {ENV_IMPORT_ERROR})", pytrace=False)
    error = None
    try:
        importlib.import_module("quadsim")
        importlib.import_module("train.envs")
    except ImportError as exc:
        error = exc
    if error is not None:
        pytest.fail(f"{SETUP_HINT} (import error: {error})", pytrace=False)


@pytest.fixture(scope="session")
def quadsim_required() -> None:
    require_quadsim()


import fake_envs  # noqa: E402  (pytest's default "prepend" import mode puts tests/ on sys.path)

fake_envs.register()
