"""Stage caching for ``avoid-pipeline``: a stage runs once per (its config, its inputs).

Each stage writes into ``<out>/<stage>/`` and, when it finishes, ``stage.json``: its key (the
sha256 of its config, its name and its input stages' keys), the config, the inputs' keys and the
sha256 of every file they listed, the files it wrote with their sha256, what it measured, its wall
time and the command that ran it. A later run finds ``stage.json`` with the same key and skips the
stage; a changed config (or a changed upstream stage) gives another key, so the folder is emptied
and the stage runs again, and so does every stage after it. A stage cut off before ``stage.json``
was written runs again from the start, unless it is run as ``resumable`` (it continues from its own
checkpoints; ``stage.partial.json`` holds the key of the attempt that left them).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable

from train.common import git_commit
from train.tomlconfig import digest

STAGE_FORMAT = 1
"""Bump when what a stage writes changes meaning, so old folders are not taken for new ones."""


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes, read in 16 MiB blocks (the image and conv caches are GBs)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 24), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class StageResult:
    """A finished stage: its folder, key and ``stage.json`` record."""

    name: str
    dir: Path
    key: str
    record: dict[str, Any]
    skipped: bool = False

    def path(self, name: str) -> Path:
        """One of the files the stage listed, by its name in ``record["files"]``."""
        if name not in self.record["files"]:
            raise KeyError(f"stage {self.name} wrote no file {name!r} (it wrote {', '.join(self.record['files'])})")
        return self.dir / self.record["files"][name]["path"]

    @property
    def metrics(self) -> dict[str, Any]:
        return self.record.get("metrics", {})


@dataclass
class StageOutput:
    """What a stage function returns: files it wrote (name -> path inside its folder) and measurements."""

    files: dict[str, str]
    metrics: dict[str, Any] = field(default_factory=dict)


def _key_config(cfg: Any) -> Any:
    """A stage's config as its key sees it: :func:`_config_dict`, less each field a config dataclass
    lists in its ``KEY_OMITS_AT_DEFAULT`` (a ``ClassVar``: field name -> value) while the field holds
    that value. Fields added to a stage's config after runs of it existed (``fits.FitConfig``'s) are
    listed there with the value that does what the stage did before them, so finished stages keep their
    keys (and ``--reuse`` keeps working); any other value changes the key. The stage record still
    lists every field."""
    if is_dataclass(cfg) and not isinstance(cfg, type):
        omit = getattr(type(cfg), "KEY_OMITS_AT_DEFAULT", {})
        return {f.name: _key_config(getattr(cfg, f.name)) for f in fields(cfg)
                if not (f.name in omit and getattr(cfg, f.name) == omit[f.name])}
    if isinstance(cfg, dict):
        return {k: _key_config(v) for k, v in cfg.items()}
    if isinstance(cfg, (list, tuple)):
        return type(cfg)(_key_config(v) for v in cfg)
    return cfg


def _config_dict(cfg: Any) -> Any:
    """A stage's config as plain data: a dataclass, or a dict of dataclasses and values."""
    if is_dataclass(cfg) and not isinstance(cfg, type):
        return asdict(cfg)
    if isinstance(cfg, dict):
        return {k: _config_dict(v) for k, v in cfg.items()}
    return cfg


class Stages:
    """Runs stages into ``out``, skipping those whose ``stage.json`` carries the same key."""

    def __init__(self, out: Path, command: list[str] | None = None, log: Callable[[str], None] | None = None, reuse: Path | None = None,
                 label: str = "avoid-pipeline") -> None:
        self.label = label
        self.reuse = Path(reuse).resolve() if reuse is not None else None
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.command = list(sys.argv if command is None else command)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.results: dict[str, StageResult] = {}

    def key(self, name: str, cfg: Any, inputs: dict[str, StageResult]) -> str:
        return digest({"format": STAGE_FORMAT, "stage": name, "config": _key_config(cfg), "inputs": {k: r.key for k, r in sorted(inputs.items())}})

    def run(self, name: str, cfg: Any, inputs: dict[str, StageResult], fn: Callable[[Path], StageOutput], resumable: bool = False) -> StageResult:
        """The stage ``name``: its cached result, or ``fn(folder)`` run now and recorded.

        ``resumable``: ``fn`` continues from what a cut-off attempt left in its folder (its own
        checkpoints), so a folder whose ``stage.partial.json`` carries the same key is kept rather
        than emptied; the record then counts the attempts (``wall_s`` is the last attempt's)."""
        folder = self.out / name
        key = self.key(name, cfg, inputs)
        record_path = folder / "stage.json"
        partial_path = folder / "stage.partial.json"
        if record_path.exists():
            record = json.loads(record_path.read_text())
            if record.get("key") == key:
                self.log(f"[{self.label}] {name}: skipped (done, key {key[:12]}, {record['wall_s']:.1f} s when it ran)")
                res = StageResult(name, folder, key, record, skipped=True)
                self.results[name] = res
                return res
            self.log(f"[{self.label}] {name}: config or inputs changed (key {record.get('key', '?')[:12]} -> {key[:12]}); running again")
        if self.reuse is not None:
            theirs = self.reuse / name / "stage.json"
            if theirs.exists() and json.loads(theirs.read_text()).get("key") == key:
                if folder.is_symlink():
                    folder.unlink()
                elif folder.exists():
                    shutil.rmtree(folder)
                folder.symlink_to(self.reuse / name, target_is_directory=True)
                record = json.loads(theirs.read_text())
                self.log(f"[{self.label}] {name}: reused from {self.reuse / name} (same key {key[:12]})")
                res = StageResult(name, folder, key, record, skipped=True)
                self.results[name] = res
                return res
        if folder.is_symlink():
            folder.unlink()  # a stage once reused from another run, now with another key: run here
        attempts = 1
        partial = json.loads(partial_path.read_text()) if partial_path.exists() and not record_path.exists() else {}
        if resumable and partial.get("key") == key:
            attempts = int(partial.get("attempts", 1)) + 1
            self.log(f"[{self.label}] {name}: continuing a cut-off attempt (key {key[:12]}, attempt {attempts})")
        elif folder.exists():
            shutil.rmtree(folder)  # a stale or cut-off stage: nothing of it is reused
        folder.mkdir(parents=True, exist_ok=True)
        partial_path.write_text(json.dumps({"key": key, "attempts": attempts, "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}) + "\n")
        self.log(f"[{self.label}] {name}: running (key {key[:12]})")
        t0 = time.perf_counter()
        got = fn(folder)
        wall = time.perf_counter() - t0
        files = {}
        for k, rel in got.files.items():
            p = folder / rel
            if not p.exists():
                raise RuntimeError(f"stage {name} listed {rel} but did not write it")
            files[k] = {"path": rel, "sha256": file_sha256(p), "bytes": p.stat().st_size}
        record = {
            "format": STAGE_FORMAT,
            "stage": name,
            "key": key,
            "config": _config_dict(cfg),
            "inputs": {k: {"key": r.key, "files": {n: f["sha256"] for n, f in r.record["files"].items()}} for k, r in sorted(inputs.items())},
            "files": files,
            "metrics": got.metrics,
            "wall_s": round(wall, 3),
            "attempts": attempts,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": self.command,
        }
        tmp = record_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str) + "\n")
        tmp.replace(record_path)  # stage.json appears only once everything else is written
        partial_path.unlink(missing_ok=True)
        self.log(f"[{self.label}] {name}: done in {wall:.1f} s")
        res = StageResult(name, folder, key, record)
        self.results[name] = res
        return res


def pipeline_record(st: Stages, config: dict[str, Any], wall_this_run: float, brief: Callable[[dict[str, Any]], dict[str, Any]] = dict) -> dict[str, Any]:
    """What a pipeline's cards carry: the command, the git commit, the whole config, and every stage's key,
    wall time, inputs, file hashes and (``brief``-ed) metrics, with the wall time summed over stages."""
    return {
        "command": st.command,
        "git": git_commit(),
        "config": config,
        "stages": {name: {"key": r.key, "wall_s": r.record["wall_s"], "finished_utc": r.record["finished_utc"], "command": r.record["command"],
                          "skipped_this_run": r.skipped, "inputs": r.record["inputs"],
                          "files": {k: f["sha256"] for k, f in r.record["files"].items()}, "metrics": brief(r.record["metrics"])}
                   for name, r in st.results.items()},
        "wall_s_all_stages": round(sum(r.record["wall_s"] for r in st.results.values()), 3),
        "wall_s_this_run": round(wall_this_run, 3),
    }
