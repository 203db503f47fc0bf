"""Shared plumbing for the entry points: seeding, run folders, checkpoints, timing."""

from __future__ import annotations

import json
import os
import random
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_FORMAT = 1

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository this package was installed from (train/ is editable-installed from it)."""

SHIPPED_MODELS = REPO_ROOT / "onnx-models"
"""The repository's shipped models (encoder, avoidance policy and planner ONNX files with their cards):
what the evaluators run when given no model flags."""

RELEASE_BIN = REPO_ROOT / "target" / "release"
"""Where `bash scripts/setup.sh` (cargo build --release) puts `flightd` and `sitl`."""


def die_with_parent() -> None:
    """In a pool worker (or any child): ask the kernel to SIGTERM this process when its parent dies
    (Linux ``PR_SET_PDEATHSIG``), so a killed evaluation leaves no worker flying on; elsewhere a no-op.
    Not for a run's main process: under ``nohup`` its parent is the shell that started it."""
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    PR_SET_PDEATHSIG = 1
    libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() == 1:  # the parent died before the call
        os.kill(os.getpid(), signal.SIGTERM)


def seed_everything(seed: int, threads: int | None = None) -> torch.Generator:
    """Seed Python, NumPy and torch; returns a torch generator seeded the same way."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if threads is not None and threads > 0:
        torch.set_num_threads(threads)
    g = torch.Generator()
    g.manual_seed(seed)
    return g


def native_bf16_cpu() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX). Without either, torch
    emulates it and bf16 autocast runs slower than fp32, not faster."""
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))


def bf16_cpu_warning(flag: str = "--precision bf16", fix: str = "pass --precision fp32") -> str | None:
    """The message for ``flag`` (a bf16 setting) on a CPU without native bfloat16 (None where it has
    it): the setting still works there, but at a cost the user should choose knowingly; ``fix`` says how
    to change it."""
    if native_bf16_cpu():
        return None
    return (f"{flag}: this CPU (torch capability {torch.backends.cpu.get_cpu_capability()}) has no native bfloat16 "
            "(AVX512-BF16 or AMX), so bf16 is emulated and slower than fp32 (encoder-refit --train-convs 3 on a 2-core AVX2 "
            f"EPYC: ~10 s a step against 0.9 s in fp32; an avoid-pipeline encoder step 256-367 s against ~3 s); {fix}")


def run_dir(root: Path, name: str) -> Path:
    """The folder of one run, ``root/name``, created if missing."""
    path = Path(root) / name
    path.mkdir(parents=True, exist_ok=True)
    return path


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write a checkpoint atomically (temp file + rename) so an interrupted save never corrupts it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`; a folder means ``folder/checkpoint.pt``."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no checkpoint here (train one with `python -m train encoder|avoid|plan`)")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a train checkpoint of format {CHECKPOINT_FORMAT}")
    ckpt.setdefault("run_dir", str(path.parent))  # a checkpoint lives in its run's folder
    return ckpt


def load_init(path: Path, kind: str, algo: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--init-from``: the checkpoint (refused unless it is a ``kind`` ``algo`` one, naming the
    fix) and the provenance record a fine-tune keeps under ``init`` (its card's ``fine_tuned_from``)."""
    init = load_checkpoint(Path(path))
    if init.get("kind") != kind or init.get("algo") != algo:
        raise ValueError(f"--init-from {path}: a {init.get('kind')} {init.get('algo')} checkpoint, not {'an' if kind[0] in 'aeiou' else 'a'} {kind} {algo} "
                         f"(pass --algo {init.get('algo')} or another checkpoint)")
    base = {"checkpoint": str(path), "run": init.get("run_name"), "steps": init.get("step"), "wall_s": init.get("wall_s"),
            "method": init.get("method"), "config": init.get("config")}
    return init, base


class ArrayStore:
    """Datasets held as named NumPy arrays (``FIELDS``), saved atomically to one ``.npz``."""

    FIELDS: tuple[str, ...] = ()
    OPTIONAL: tuple[str, ...] = ()
    """Fields added after files were written: absent from an older file, they keep the value
    ``__init__`` gives them. Every other field must be in the file."""

    def save(self, path: Path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **{k: getattr(self, k) for k in self.FIELDS})
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path):
        d, z = cls(), np.load(path)
        for k in cls.FIELDS:
            if k in z.files or k not in cls.OPTIONAL:
                setattr(d, k, z[k])
        return d


def write_json(path: Path, obj: Any) -> None:
    Path(path).write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")


class RateMeter:
    """Counts events and reports events per second since the last ``rate()`` call."""

    def __init__(self) -> None:
        self.count = 0
        self.t0 = time.perf_counter()

    def add(self, n: int = 1) -> None:
        self.count += n

    def rate(self) -> float:
        now = time.perf_counter()
        r = self.count / max(now - self.t0, 1e-9)
        self.count, self.t0 = 0, now
        return r


def rng_state(np_rng: np.random.Generator | None = None) -> dict[str, Any]:
    """Python, NumPy and torch RNG states (plus a NumPy Generator's), for resumable checkpoints."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "generator": np_rng.bit_generator.state if np_rng is not None else None,
    }


def set_rng_state(state: dict[str, Any], np_rng: np.random.Generator | None = None) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if np_rng is not None and state.get("generator") is not None:
        np_rng.bit_generator.state = state["generator"]


def append_csv(path: Path, row: dict[str, Any]) -> None:
    """Append one row to a CSV file, writing the header if the file is new."""
    path = Path(path)
    new = not path.exists()
    with path.open("a") as f:
        if new:
            f.write(",".join(row) + "\n")
        f.write(",".join(str(v) for v in row.values()) + "\n")


def read_csv(path: Path) -> dict[str, list[float]]:
    lines = Path(path).read_text().strip().splitlines()
    header = lines[0].split(",")
    cols: dict[str, list[float]] = {h: [] for h in header}
    for line in lines[1:]:
        for h, v in zip(header, line.split(",")):
            try:
                cols[h].append(float(v))
            except ValueError:
                cols[h].append(float("nan"))
    return cols


def portable_argv(argv: list[str]) -> list[str]:
    """``argv`` as a card or stage record keeps it, with no machine path in it: an absolute path inside
    this checkout becomes relative to its root, any other absolute path given to a flag becomes
    ``<flag>`` (``--out /tmp/run`` -> ``--out <out>``). Relative paths and other values stay as given."""
    def portable(value: str, flag: str | None) -> str:
        path = Path(value)
        if not path.is_absolute():
            return value
        try:
            return str(path.resolve().relative_to(REPO_ROOT))
        except ValueError:
            return f"<{(flag or '--path').lstrip('-')}>"

    out: list[str] = []
    flag: str | None = None
    for a in argv:
        if a.startswith("--") and "=" in a:
            f, v = a.split("=", 1)
            out.append(f"{f}={portable(v, f)}")
            flag = None
        elif a.startswith("--"):
            out.append(a)
            flag = a
        else:
            out.append(portable(a, flag))
            flag = None
    return out


def git_commit() -> dict[str, Any]:
    """The commit of the checkout this package runs from, and whether its tracked files differ from it."""
    root = REPO_ROOT
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": dirty}
