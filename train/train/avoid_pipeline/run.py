"""``python -m train avoid-pipeline --config FILE --out DIR``: the shipped avoidance pair, every stage.

Stages, in order (each in ``DIR/<stage>/``, skipped when done with the same config and inputs,
see :mod:`train.avoid_pipeline.stages`); the policy half comes first, since it needs no images:

1. ``dagger``: the teacher / DAgger states on perfect scans (:mod:`.dagger`);
2. ``trunk``: the frameconv fitted on them; its per-frame layers become the frozen trunk (:mod:`.fits`);
3. ``imitation``: Table 3's D3RQN on the trunk's features, every frame scored (:mod:`.fits`);
   ``head_dagger``: DAgger rounds flown by that head, its fit continued on its own labelled states
   (:mod:`.head_dagger`; 0 rounds by default: the head passes through);
4. ``rl``: that D3RQN fine-tuned by Algorithm 2 on eq. 9 (:mod:`.rl`);
5. ``images``: camera images and their range scans (``train.collect``);
6. ``encoder``: the Table 2 encoder with eq. 8 (+ the optional range-scan loss; ``train.train_encoder``;
   a cut-off attempt continues from its checkpoints);
7. ``distill_collect`` and ``distill_fit``: the encoder's last convolutions and FC fitted to the
   trunk's features (:mod:`.distill`);
8. ``export``: ``encoder.onnx`` and ``avoid_policy.onnx`` with cards and reference vectors
   (``train.export``);
9. ``validate``: ``train.eval_avoid`` flies the exported pair on the validation seeds.

Then ``DIR/models/`` gets the exported files with cards that carry what this run measured: the
command, the git commit, the whole config, every stage's key, input and output hashes and wall
time, and the validation result. The held-out seeds (1,000,000..) are never flown here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
import torch

from train import config as cfglib
from train import spec, tomlconfig
from train.avoid_pipeline import dagger, distill, fits, head_dagger, rl
from train.avoid_pipeline import scan as scanlib
from train.avoid_pipeline.stages import StageOutput, StageResult, Stages, file_sha256, pipeline_record
from train.common import load_checkpoint, portable_argv, save_checkpoint, write_json


@dataclass
class ImagesConfig:
    """Camera images for eq. 8 (``python -m train collect``'s flights)."""

    images: int = 10_000
    """images (Table 7)"""
    seed: int = 0
    """flights' seed"""
    keep_every: int = 2
    """keep every k-th frame"""
    scan_bins: int = spec.SCAN_BINS
    """range-scan bins saved beside each image (the encoder's auxiliary target; 0: none)"""


@dataclass
class EncoderStageConfig:
    """The contrastive encoder (``python -m train encoder``'s fields)."""

    steps: int = 20_000
    """gradient steps"""
    batch_size: int = 64
    """images per batch"""
    lr: float = 5e-5
    """Adam learning rate"""
    negatives: Literal["separate", "shifted"] = "separate"
    """eq. 8 negatives"""
    aux_weight: float = 0.0
    """weight of the auxiliary range-scan loss (0: eq. 8 alone)"""
    aux_cap_m: float = spec.SCAN_CAP_M
    """range-scan target cap, m"""
    holdout: int = 500
    """images never fitted (the scan head's error is logged on them)"""
    precision: Literal["fp32", "bf16"] = "fp32"
    """bf16 only on a CPU with native bf16"""
    device: str = "cpu"
    """torch device of the encoder's training (cpu, cuda); the weights it writes are the same kind either way"""
    seed: int = 1
    """init, batches and augmentations"""


@dataclass
class ImitationConfig:
    """Table 3's D3RQN on the frozen trunk's features."""

    algo: Literal["dqn", "d3qn", "drqn", "d3rqn"] = "d3rqn"
    """head architecture (Table 3 D3RQN ships; the baselines for Table 9)"""
    fit: fits.FitConfig = field(default_factory=lambda: fits.FitConfig(updates=3000, lr=1e-3, all_steps=True, survival_weight=10.0))
    """the fit"""


@dataclass
class ValidateConfig:
    """eval-avoid on the exported pair, validation seeds (the held-out ones are never flown here)."""

    episodes: int = 600
    """flights"""
    seed_start: int = 900_100
    """first validation seed (families by quadsim's seed rule)"""
    workers: int = 2
    """processes"""
    threads: int = 1
    """threads per process"""


@dataclass
class ExportStageConfig:
    """``train.export`` of the distilled encoder and the fine-tuned head."""

    seed: int = 0
    """seed of the reference inputs"""
    fp16_weights: bool = True
    """store large initialisers as float16 (the shipped files do)"""


@dataclass
class PipelineConfig:
    """Every stage's config; a TOML file's tables fill these fields (unknown keys are refused)."""

    name: str = "avoid-pipeline"
    """run name, written into the cards"""
    threads: int = 2
    """torch threads of the fits"""
    images: ImagesConfig = field(default_factory=ImagesConfig)
    encoder: EncoderStageConfig = field(default_factory=EncoderStageConfig)
    dagger: dagger.DaggerConfig = field(default_factory=dagger.DaggerConfig)
    trunk: fits.FitConfig = field(default_factory=lambda: fits.FitConfig(updates=20_000, lr=1e-3))
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    head_dagger: head_dagger.HeadDaggerConfig = field(default_factory=head_dagger.HeadDaggerConfig)
    rl: rl.RlConfig = field(default_factory=rl.RlConfig)
    distill_collect: distill.DistillCollectConfig = field(default_factory=distill.DistillCollectConfig)
    distill_fit: distill.DistillFitConfig = field(default_factory=distill.DistillFitConfig)
    export: ExportStageConfig = field(default_factory=ExportStageConfig)
    validate: ValidateConfig = field(default_factory=ValidateConfig)


@dataclass
class PipelineArgs:
    """Run the avoidance pipeline: DAgger states -> trunk -> imitation -> RL -> images -> encoder ->
    distillation -> export -> validation, each stage skipped when already done with the same config."""

    config: Path
    """TOML file of the stages' configs (train/configs/avoid_full.toml, avoid_smoke.toml)"""
    out: Path
    """folder for every stage's outputs; the same folder again continues a cut-off run"""
    set: str = ""
    """comma-separated table.key=value overrides of the TOML file (e.g. imitation.algo=dqn for a Table 9 baseline)"""
    reuse: Path | None = None
    """a finished run's --out folder: its stages whose key equals this run's are linked here instead of run
    (a baseline reuses the D3RQN run's dagger, trunk, images and encoder)"""
    until: Literal["dagger", "trunk", "imitation", "head_dagger", "rl", "images", "encoder", "distill_collect", "distill_fit", "export", "validate"] | None = None
    """stop after this stage (a research run of the policy half: --until rl); no models are written"""
    branch: Literal["all", "camera"] = "all"
    """camera: run only the images and encoder stages (they need nothing from the policy half) and stop; a
    second process can run them beside the policy half, and the full command then skips them"""
    parallel: bool = False
    """run the camera branch (images, encoder) in a child process beside the policy half (dagger .. rl), each
    with half of ``threads``; the child's log is ``<out>/camera_branch.log``. On 2 cores this takes the
    encoder, the longest stage, out of the policy half's sequence. Once the policy half is done the child
    is sent SIGUSR1 and goes on with all of ``threads``"""
    threads_on_sigusr1: int = 0
    """(set by --parallel for its child) torch threads to take when SIGUSR1 arrives; 0: the signal is not
    handled"""


def _writer(out: Path, stage: str):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(out / "tensorboard" / stage))


def _load_scan_net(path: Path, cls) -> torch.nn.Module:
    net = cls()
    net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return net.eval()


def _head(algo: str, path: Path) -> scanlib.FrameD3rqn:
    head = scanlib.FrameD3rqn(algo)
    head.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return head.eval()


class StoppedAfter(Exception):
    """``run(until=...)`` reached its last stage."""


def run(cfg: PipelineConfig, out: Path, command: Sequence[str] | None = None, reuse: Path | None = None, until: str | None = None,
        branch: str = "all", camera_process: Any = None, threads: int | None = None) -> dict[str, Any]:
    """Run (or continue) the pipeline into ``out``; returns the final cards and the stage records
    (with ``until``: ``{"stopped_after": until, "stages": ...}`` once that stage is done; with
    ``branch="camera"``: the same once the images and encoder stages are done). ``camera_process``:
    a child (``subprocess.Popen``) running this run's camera branch; it is waited for before the
    images stage. ``threads``: torch threads until then (default ``cfg.threads``)."""
    if branch not in ("all", "camera"):
        raise ValueError(f"branch = {branch!r}: choose all or camera")
    if branch == "camera":
        until = "encoder"
    try:
        return _run(cfg, out, command, reuse, until, branch, camera_process, threads)
    except StoppedAfter as stop:
        st = stop.args[0]
        return {"stopped_after": until, "branch": branch, "stages": {name: {"wall_s": r.record["wall_s"], "skipped": r.skipped, "metrics": _brief(r.record["metrics"])}
                                                   for name, r in st.results.items()}}


CAMERA_READY = "camera_branch.ready"
"""written by a ``--parallel`` child into ``--out`` (its pid) once it handles SIGUSR1"""


def wait_camera(child: Any, out: Path) -> int:
    """Wait for a ``--parallel`` child (``subprocess.Popen``): first hand it every thread (SIGUSR1, once
    it has said it handles the signal, so an early signal cannot kill it), then its exit status."""
    ready = Path(out) / CAMERA_READY
    while child.poll() is None:
        if ready.exists() and ready.read_text().strip() == str(child.pid):
            os.kill(child.pid, signal.SIGUSR1)
            break
        time.sleep(0.2)
    return child.wait()


def _run(cfg: PipelineConfig, out: Path, command: Sequence[str] | None, reuse: Path | None, until: str | None, branch: str,
         camera_process: Any, threads: int | None) -> dict[str, Any]:
    from train import collect as collectlib
    from train import eval_avoid, export, networks, simenv, train_encoder

    out = Path(out)
    torch.set_num_threads(threads or cfg.threads)
    st = Stages(out, list(command) if command is not None else None, reuse=reuse)
    t_start = time.perf_counter()

    def run_stage(name: str, *a, **kw) -> StageResult:
        r = st.run(name, *a, **kw)
        if name == until:
            raise StoppedAfter(st)
        return r

    def s_dagger(folder: Path) -> StageOutput:
        w = _writer(out, "dagger")
        try:
            return dagger.run(cfg.dagger, folder, w)
        finally:
            w.close()

    def camera_branch() -> tuple[StageResult, StageResult]:
        """The images and encoder stages: they need nothing from the policy half."""
        def s_images(folder: Path) -> StageOutput:
            meta = collectlib.collect(collectlib.CollectConfig(out=folder / "images.npy", images=cfg.images.images, seed=cfg.images.seed,
                                                               keep_every=cfg.images.keep_every, scan_bins=cfg.images.scan_bins))
            files = {"images": "images.npy"}
            if cfg.images.scan_bins:
                files["scans"] = "images.npy.scans.npy"
            return StageOutput(files, {"episodes": meta["episodes"], "per_family": meta["per_family"]})

        def s_encoder(folder: Path) -> StageOutput:
            e = cfg.encoder
            summary = train_encoder.train(train_encoder.EncoderConfig(
                images=images.path("images"), seed=e.seed, steps=e.steps, batch_size=e.batch_size, lr=e.lr, negatives=e.negatives,
                run_root=folder, run_name="run", checkpoint_every=max(e.steps, 1), resume=True, threads=cfg.threads,
                aux_weight=e.aux_weight, scans=images.path("scans") if e.aux_weight else None, holdout=e.holdout,
                aux_cap_m=e.aux_cap_m, precision=e.precision, device=e.device, aux_init_images=min(1000, max(cfg.images.images - e.holdout, 1))))
            keep = ("steps", "wall_s", "loss", "positive_dif", "negative_dif", "holdout_r2", "holdout_mae_m")
            return StageOutput({"checkpoint": "run/checkpoint.pt"}, {k: summary[k] for k in keep if k in summary})

        images = run_stage("images", cfg.images, {}, s_images)
        encoder = run_stage("encoder", cfg.encoder, {"images": images}, s_encoder, resumable=True)  # checkpoints every 5 min of wall time
        return images, encoder

    if branch == "camera":
        camera_branch()  # stops (StoppedAfter) once the encoder is done
    states = run_stage("dagger", cfg.dagger, {}, s_dagger)

    def load_states() -> tuple[np.ndarray, np.ndarray]:
        d = np.load(states.path("states"))
        return d["X"], d["Y"]

    def s_trunk(folder: Path) -> StageOutput:
        X, Y = load_states()
        torch.manual_seed(cfg.trunk.seed)
        net = scanlib.FrameConvNet()
        w = _writer(out, "trunk")
        try:
            got = fits.fit(net, X, Y, cfg.trunk, w, tag="trunk")
        finally:
            w.close()
        torch.save(net.state_dict(), folder / "frameconv.pt")
        return StageOutput({"frameconv": "frameconv.pt"}, got)

    trunk = run_stage("trunk", cfg.trunk, {"dagger": states}, s_trunk)

    def s_imitation(folder: Path) -> StageOutput:
        X, Y = load_states()
        torch.manual_seed(cfg.imitation.fit.seed)
        head = scanlib.FrameD3rqn(cfg.imitation.algo)
        scanlib.load_trunk(head, _load_scan_net(trunk.path("frameconv"), scanlib.FrameConvNet))
        w = _writer(out, "imitation")
        try:
            got = fits.fit(head, X, Y, cfg.imitation.fit, w, tag="imitation")
        finally:
            w.close()
        torch.save(head.state_dict(), folder / "head.pt")
        return StageOutput({"head": "head.pt"}, got)

    imitation = run_stage("imitation", cfg.imitation, {"dagger": states, "trunk": trunk}, s_imitation)

    def s_head_dagger(folder: Path) -> StageOutput:
        X, Y = load_states()
        head = _head(cfg.imitation.algo, imitation.path("head"))
        w = _writer(out, "head_dagger")
        try:
            _, got = head_dagger.run(cfg.head_dagger, head, X, Y, cfg.dagger.teacher(), folder, w)
        finally:
            w.close()
        return got

    hdagger = run_stage("head_dagger", cfg.head_dagger, {"dagger": states, "imitation": imitation}, s_head_dagger)

    def s_rl(folder: Path) -> StageOutput:
        head = _head(cfg.imitation.algo, hdagger.path("head"))
        w = _writer(out, "rl")
        try:
            head, got = rl.run(cfg.rl, head, folder, w)
        finally:
            w.close()
        torch.save(head.state_dict(), folder / "head.pt")
        return StageOutput({"head": "head.pt", "head_last": "head_last.pt", "curve_csv": "curve.csv", "curve_png": "curve.png"}, got)

    rl_res = run_stage("rl", cfg.rl, {"head_dagger": hdagger}, s_rl)

    if camera_process is not None:
        rc = wait_camera(camera_process, out)
        if rc != 0:
            raise RuntimeError(f"the camera branch (images, encoder) exited with {rc}: see {out / 'camera_branch.log'}")
    images, encoder = camera_branch()
    torch.set_num_threads(cfg.threads)  # the policy half may have run on fewer beside the camera branch

    def start_encoder() -> networks.Encoder:
        enc = networks.Encoder()
        enc.load_state_dict(load_checkpoint(encoder.path("checkpoint"))["model"])
        return enc.eval()

    def s_dcollect(folder: Path) -> StageOutput:
        got = distill.collect(cfg.distill_collect, start_encoder(), _head(cfg.imitation.algo, rl_res.path("head")), folder)
        return StageOutput({"conv": "conv.npy", "frames": "frames.npz"}, got)

    dcollect = run_stage("distill_collect", cfg.distill_collect, {"encoder": encoder, "rl": rl_res}, s_dcollect)

    def s_dfit(folder: Path) -> StageOutput:
        torch.set_num_threads(cfg.distill_fit.threads)
        frames = dict(np.load(dcollect.path("frames")))
        conv = np.load(dcollect.path("conv"), mmap_mode="r")
        w = _writer(out, "distill_fit")
        try:
            enc, got = distill.fit(cfg.distill_fit, start_encoder(), _head(cfg.imitation.algo, rl_res.path("head")), conv, frames, w)
        finally:
            w.close()
        torch.save(enc.state_dict(), folder / "encoder.pt")
        return StageOutput({"encoder": "encoder.pt"}, got)

    dfit = run_stage("distill_fit", cfg.distill_fit, {"distill_collect": dcollect, "encoder": encoder, "rl": rl_res}, s_dfit)

    def s_export(folder: Path) -> StageOutput:
        enc = networks.Encoder()
        enc.load_state_dict(torch.load(dfit.path("encoder"), map_location="cpu", weights_only=True))
        head = _head(cfg.imitation.algo, rl_res.path("head"))
        config = tomlconfig.to_dict(cfg)
        save_checkpoint(folder / "ck" / "encoder" / "checkpoint.pt", {
            "kind": "encoder", "model": enc.state_dict(), "seed": cfg.encoder.seed, "step": cfg.encoder.steps, "run_name": cfg.name,
            "config": config, "wall_s": sum(st.results[k].record["wall_s"] for k in ("images", "encoder", "distill_collect", "distill_fit")),
            "method": "contrastive learning, eq. 8 (avoid-pipeline encoder stage); then the last "
                      f"{cfg.distill_collect.tail} convs and the FC fitted by mean squared error to a perfect-perception trunk's per-frame "
                      "features of the frame's true eye-level depth scan (privileged, a training target only; a stated deviation)"})
        save_checkpoint(folder / "ck" / "avoid_policy" / "checkpoint.pt", {
            "kind": "avoid_policy", "algo": cfg.imitation.algo, "model": head.q.state_dict(), "encoder": enc.state_dict(),
            "seed": cfg.imitation.fit.seed, "run_name": cfg.name,
            "step": cfg.imitation.fit.updates + cfg.head_dagger.rounds * cfg.head_dagger.fit.updates + rl_res.metrics.get("updates", 0),
            "config": config, "wall_s": sum(st.results[k].record["wall_s"] for k in ("dagger", "trunk", "imitation", "head_dagger", "rl")),
            "method": "imitation of the visible-only expert (set cross-entropy) on a frozen depth-scan trunk's per-frame features, "
                      + (f"with {cfg.head_dagger.rounds} DAgger rounds flown by the head itself, " if cfg.head_dagger.rounds else "")
                      + "then Algorithm 2 (double DQN on eq. 9, dueling head, episodic replay of 5-step windows"
                      + (", DQfD margin loss on the teacher's label sets" if cfg.rl.margin_weight > 0 else "") + ") on the same features; "
                      "a stated deviation"})
        export.export_all(export.ExportConfig(out=folder / "onnx", init="checkpoint", models="encoder,avoid_policy",
                                              seed=cfg.export.seed, fp16_weights=cfg.export.fp16_weights,
                                              checkpoint=f"{folder / 'ck' / 'encoder'},{folder / 'ck' / 'avoid_policy'}"))
        shutil.rmtree(folder / "ck")  # the weights are in the ONNX files and the upstream stages
        files = {f"{m}_onnx": f"onnx/{m}.onnx" for m in ("encoder", "avoid_policy")}
        files.update({f"{m}_card": f"onnx/{m}.card.json" for m in ("encoder", "avoid_policy")})
        return StageOutput(files)

    exported = run_stage("export", cfg.export, {"distill_fit": dfit, "rl": rl_res}, s_export)

    fam_env = simenv.quadsim().AvoidEnv(None)
    families = ",".join(scanlib.family(fam_env, cfg.validate.seed_start + k) for k in range(3))  # quadsim's seed rule

    def s_validate(folder: Path) -> StageOutput:
        v = cfg.validate
        res = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(onnx=exported.dir / "onnx", episodes=v.episodes, seed_start=v.seed_start,
                                                             families=families, out=folder, workers=v.workers, threads=v.threads))
        keep = ("success_rate", "success_rate_pooled", "episodes", "per_family", "execution_hz", "decision_ms")
        return StageOutput({"results": "results.json"}, {**{k: res[k] for k in keep if k in res}, "seed_start": v.seed_start, "families": families})

    validated = run_stage("validate", cfg.validate, {"export": exported}, s_validate)
    return write_models(cfg, out, st, exported, validated, time.perf_counter() - t_start)


def write_models(cfg: PipelineConfig, out: Path, st: Stages, exported: StageResult, validated: StageResult, wall_this_run: float) -> dict[str, Any]:
    """``out/models/``: the exported files unchanged, their cards joined by the pipeline's record."""
    models = out / "models"
    if models.exists():
        shutil.rmtree(models)
    shutil.copytree(exported.dir / "onnx", models)
    record = pipeline_record(st, tomlconfig.to_dict(cfg), wall_this_run, _brief)
    cards = {}
    for m in ("encoder", "avoid_policy"):
        path = models / f"{m}.card.json"
        card = json.loads(path.read_text())
        if card["onnx"]["sha256"] != file_sha256(models / f"{m}.onnx"):
            raise RuntimeError(f"{models}/{m}.onnx does not match its card's sha256")
        card["training"]["pipeline"] = record
        card["evaluation"] = {"validation": {**validated.metrics, "results": "validate/results.json"},
                              "held_out": "not flown by the pipeline: fly `python -m train eval-avoid --onnx <out>/models` on fresh held-out seeds"}
        write_json(path, card)
        cards[m] = card
    write_json(out / "pipeline.json", record)
    return {"cards": cards, "record": record}


def _brief(metrics: dict[str, Any]) -> dict[str, Any]:
    """A stage's metrics for the card, without per-point lists (the curve stays in its CSV)."""
    return {k: v for k, v in metrics.items() if k not in ("curve",)}


def bf16_warnings(cfg: Any, prefix: str = "") -> list[str]:
    """One :func:`train.common.bf16_cpu_warning` per ``precision = "bf16"`` field of the pipeline
    config (the encoder's and the fits'), named by its dotted path; none on a CPU with native bf16."""
    from train.common import bf16_cpu_warning

    out = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out += bf16_warnings(v, f"{prefix}{f.name}.")
        elif f.name == "precision" and v == "bf16" and (msg := bf16_cpu_warning(f"{prefix}precision = bf16", f"set {prefix}precision=fp32 (--set)")):
            out.append(msg)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = cfglib.parse(PipelineArgs, argv, prog="python -m train avoid-pipeline")
    try:
        cfg = tomlconfig.load(PipelineConfig, args.config, [o for o in args.set.split(",") if o.strip()])
    except tomlconfig.ConfigError as exc:
        print(f"avoid-pipeline: {exc}", file=sys.stderr)
        return 2
    for msg in bf16_warnings(cfg):
        print(f"avoid-pipeline: warning: {msg}", file=sys.stderr)
    if args.reuse is not None and not Path(args.reuse).is_dir():
        print(f"avoid-pipeline: --reuse {args.reuse}: no such folder (give a finished run's --out)", file=sys.stderr)
        return 2
    command = ["python", "-m", "train", "avoid-pipeline", *portable_argv(argv)]  # the cards name no machine path
    if args.parallel and args.branch == "camera":
        print("avoid-pipeline: --parallel runs the camera branch itself; give one of --parallel and --branch camera", file=sys.stderr)
        return 2
    if args.threads_on_sigusr1 > 0:
        def grow(*_: Any) -> None:
            cfg.threads = args.threads_on_sigusr1  # read when the encoder stage starts, if it has not yet (not part of any stage's key)
            torch.set_num_threads(args.threads_on_sigusr1)
            os.write(2, f"[avoid-pipeline] camera branch: SIGUSR1, the policy half is done: {args.threads_on_sigusr1} torch threads now\n".encode())
        signal.signal(signal.SIGUSR1, grow)
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / CAMERA_READY).write_text(f"{os.getpid()}\n")
    child, threads = None, None
    if args.parallel:
        camera_threads = max(1, cfg.threads // 2)
        threads = max(1, cfg.threads - camera_threads)
        Path(args.out).mkdir(parents=True, exist_ok=True)
        sets = ",".join(o for o in [args.set, f"threads={camera_threads}"] if o.strip())
        child_argv = ["--config", str(args.config), "--out", str(args.out), "--branch", "camera", "--set", sets,
                      "--threads-on-sigusr1", str(cfg.threads)]
        if args.reuse is not None:
            child_argv += ["--reuse", str(args.reuse)]
        with open(Path(args.out) / "camera_branch.log", "ab") as log:
            child = subprocess.Popen([sys.executable, "-m", "train", "avoid-pipeline", *child_argv], stdout=log, stderr=subprocess.STDOUT,
                                     start_new_session=True)  # its own process group, so a failed run can take down all of it
    try:
        got = run(cfg, args.out, command, reuse=args.reuse, until=args.until, branch=args.branch, camera_process=child, threads=threads)
        if child is not None and wait_camera(child, args.out) != 0:  # --until in the policy half stops before waiting for it
            print(f"avoid-pipeline: the camera branch exited with {child.returncode}: see {Path(args.out) / 'camera_branch.log'}", file=sys.stderr)
            return 1
    finally:
        if child is not None and child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)  # this run failed: leave no process behind
            child.wait()
    if "stopped_after" in got:
        print(json.dumps(got, default=str))
        return 0
    rec = got["record"]
    print(json.dumps({"models": str(Path(args.out) / "models"), "validation_success_rate": got["cards"]["avoid_policy"]["evaluation"]["validation"].get("success_rate"),
                      "stages": {k: {"wall_s": v["wall_s"], "skipped": v["skipped_this_run"]} for k, v in rec["stages"].items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
