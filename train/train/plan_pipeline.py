"""``python -m train plan-pipeline --config FILE --out DIR``: the shipped planner, every stage.

The shipped ``planner.onnx`` came from four ``plan-imitate`` runs chained by hand, each started from
the last one's checkpoint and data (``results/plan/README.md``; its card names them). This entry point
runs that chain as typed stages (each in ``DIR/<stage>/``, skipped when done with the same config and
inputs, continued from its own checkpoints when cut off; :mod:`train.avoid_pipeline.stages`):

1. ``imitate``: the Table 1 network (or a baseline, ``algo``) imitating A* on the expert maps, with
   DAgger rounds (:mod:`train.plan_imitate`);
2. ``finetune1``, ``finetune2``, ``finetune3``: fine-tunes from the previous stage's weights on its
   states plus fresh DAgger rounds (a stage with ``enabled = false`` is left out and the next one starts
   from the one before);
3. ``rl``: Algorithm 1 (double DQN on eq. 7, DQfD margin on the A* sets) fine-tunes the last imitation
   weights toward flying without the known-map rules (:mod:`train.plan_rl`; off unless ``enabled``);
4. ``export``: ``planner.onnx`` (the mirror-averaged window graph) and ``planner_stream.onnx`` (its
   exact streaming form) with cards and reference vectors (:mod:`train.export`);
5. ``validate``: :mod:`train.eval_plan` flies the last checkpoint on validation maps (below the
   held-out range), with the known-map rules and without them (``--rules none``).

Then ``DIR/models/`` gets the exported files with cards that carry what this run measured: the
command, the git commit, the whole config, every stage's key, input and output hashes and wall time,
and the validation results. Held-out maps (1,000,000..) are never flown here.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Sequence

from train import config as cfglib
from train import tomlconfig
from train.avoid_pipeline.stages import StageOutput, StageResult, Stages, file_sha256, pipeline_record
from train.common import portable_argv, write_json
from train.plan_imitate import ImitateRecipe
from train.plan_rl import PlanRlRecipe

STAGES = ("imitate", "finetune1", "finetune2", "finetune3", "rl", "export", "validate")
"""every stage, in order (``--until`` takes one of them)"""


@dataclass
class ImitateStageConfig(ImitateRecipe):
    """One ``plan-imitate`` run of the chain: what it learns (:class:`train.plan_imitate.ImitateRecipe`);
    the pipeline sets the network, the folders, the start weights and the data."""

    enabled: bool = True
    """run this stage (a fine-tune left out passes the previous stage's weights on)"""


@dataclass
class RlStageConfig(PlanRlRecipe):
    """The Algorithm 1 fine-tune (:class:`train.plan_rl.PlanRlRecipe`) of the last imitation stage's weights."""

    enabled: bool = False
    """run this stage (off: the last imitation stage's weights are exported)"""


@dataclass
class PlanExportConfig:
    """``train.export`` of the last stage's checkpoint."""

    seed: int = 0
    """seed of the reference inputs"""
    fp16_weights: bool = True
    """store large initialisers as float16 (the shipped files do)"""


@dataclass
class PlanValidateConfig:
    """``eval-plan`` of the last checkpoint on validation maps."""

    episodes: int = 1000
    """maps"""
    seed_start: int = 900_200
    """first validation map (the shipped planner was picked on 900,200..901,199); below the held-out range"""
    rules: str = "all,none"
    """comma-separated ``--rules`` to fly (all: the default known-map rules; none: the raw network)"""
    batch: int = 64
    """maps per forward pass"""


@dataclass
class PlanPipelineConfig:
    """Every stage's config; a TOML file's tables fill these fields (unknown keys are refused)."""

    name: str = "plan-pipeline"
    """run name, written into the cards"""
    algo: Literal["dqn", "d3qn", "d3rqn"] = "d3rqn"
    """network: Table 1's D3RQN (shipped) or a Table 6 baseline, trained the same way"""
    threads: int = 2
    """torch threads"""
    workers: int = 2
    """processes that label states (A* heading costs)"""
    imitate: ImitateStageConfig = field(default_factory=ImitateStageConfig)
    finetune1: ImitateStageConfig = field(default_factory=lambda: ImitateStageConfig(enabled=False))
    finetune2: ImitateStageConfig = field(default_factory=lambda: ImitateStageConfig(enabled=False))
    finetune3: ImitateStageConfig = field(default_factory=lambda: ImitateStageConfig(enabled=False))
    rl: RlStageConfig = field(default_factory=RlStageConfig)
    export: PlanExportConfig = field(default_factory=PlanExportConfig)
    validate: PlanValidateConfig = field(default_factory=PlanValidateConfig)


@dataclass
class PlanPipelineArgs:
    """Run the planner pipeline: imitation -> fine-tunes -> export -> validation, each stage skipped when
    already done with the same config and inputs."""

    config: Path
    """TOML file of the stages' configs (train/configs/plan_full.toml, plan_smoke.toml)"""
    out: Path
    """folder for every stage's outputs; the same folder again continues a cut-off run"""
    set: str = ""
    """comma-separated table.key=value overrides of the TOML file (e.g. algo=dqn for a Table 6 baseline)"""
    until: Literal["imitate", "finetune1", "finetune2", "finetune3", "rl", "export", "validate"] | None = None
    """stop after this stage; no models are written"""


def exported_names(algo: str) -> tuple[str, ...]:
    """The files export writes: the window graph, and for the recurrent D3RQN its streaming form too
    (the baselines have no LSTM state to carry)."""
    return ("planner", "planner_stream") if algo == "d3rqn" else ("planner",)


def _imitate_config(cfg: PlanPipelineConfig, stage: ImitateStageConfig, folder: Path, start: StageResult | None):
    from train import plan_imitate

    recipe = {f.name: getattr(stage, f.name) for f in dataclasses.fields(ImitateRecipe)}
    return plan_imitate.ImitateConfig(
        algo=cfg.algo, workers=cfg.workers, threads=cfg.threads, run_root=folder, run_name="run", resume=True,
        init_from=start.path("checkpoint") if start is not None else None,
        expert_data=start.path("dataset") if start is not None else None, **recipe)


def run(cfg: PlanPipelineConfig, out: Path, command: Sequence[str] | None = None, until: str | None = None) -> dict[str, Any]:
    """Run (or continue) the pipeline into ``out``; returns the cards and the stage records (with
    ``until``: ``{"stopped_after": until, "stages": ...}`` once that stage is done)."""
    from train import eval_plan, export, plan_imitate, plan_rl

    out = Path(out)
    if not cfg.imitate.enabled:
        raise ValueError("imitate.enabled = false: the first stage makes the network every later stage starts from")
    st = Stages(out, list(command) if command is not None else None, label="plan-pipeline")
    t_start = time.perf_counter()

    def stopped() -> dict[str, Any]:
        return {"stopped_after": until, "stages": {n: {"wall_s": r.record["wall_s"], "skipped": r.skipped, "metrics": r.record["metrics"]} for n, r in st.results.items()}}

    last: StageResult | None = None
    for name in ("imitate", "finetune1", "finetune2", "finetune3"):
        stage = getattr(cfg, name)
        if not stage.enabled:
            if name == until:
                return stopped()
            continue
        start = last

        def s_imitate(folder: Path, stage=stage, start=start) -> StageOutput:
            got = plan_imitate.train(_imitate_config(cfg, stage, folder, start))
            keep = ("updates", "states", "wall_s", "train_agreement", "val_sr30", "val_return")
            return StageOutput({"checkpoint": "run/checkpoint.pt", "dataset": "run/dataset.npz", "curve_csv": "run/curve.csv"},
                               {k: got[k] for k in keep if k in got})

        # the stage's key holds the algorithm and thread-independent settings; the start stage is an input
        last = st.run(name, {"algo": cfg.algo, "stage": stage}, {"start": start} if start is not None else {}, s_imitate, resumable=True)
        if name == until:
            return stopped()
    assert last is not None
    trained = last
    if cfg.rl.enabled:
        imitated = last

        def s_rl(folder: Path) -> StageOutput:
            recipe = {f.name: getattr(cfg.rl, f.name) for f in dataclasses.fields(PlanRlRecipe)}
            got = plan_rl.train(plan_rl.PlanRlConfig(algo=cfg.algo, threads=cfg.threads, run_root=folder, run_name="run", resume=True,
                                                     init_from=imitated.path("checkpoint"), **recipe))
            keep = ("updates", "decisions", "episodes", "selected_updates", "val_start", "val_selected", "val_end", "calibration",
                    "env_decisions_per_s", "env_decisions_per_s_without_labels", "updates_per_s", "training_success_rate")
            return StageOutput({"checkpoint": "run/checkpoint.pt", "curve_csv": "run/curve.csv", "curve_png": "run/curve.png"},
                               {k: got[k] for k in keep})

        trained = st.run("rl", {"algo": cfg.algo, "stage": cfg.rl}, {"start": imitated}, s_rl, resumable=True)
    if until == "rl":
        return stopped()

    names = exported_names(cfg.algo)

    def s_export(folder: Path) -> StageOutput:
        export.export_all(export.ExportConfig(out=folder / "onnx", init="checkpoint", models=",".join(names), seed=cfg.export.seed,
                                              fp16_weights=cfg.export.fp16_weights, checkpoint=str(trained.path("checkpoint"))),
                          command=st.command)
        files = {f"{m}_{k}": f"onnx/{m}.{ext}" for m in names for k, ext in (("onnx", "onnx"), ("card", "card.json"))}
        return StageOutput(files)

    exported = st.run("export", cfg.export, {"trained": trained}, s_export)
    if until == "export":
        return stopped()

    def s_validate(folder: Path) -> StageOutput:
        v = cfg.validate
        metrics = {}
        for rules in [r.strip() for r in v.rules.split(",") if r.strip()]:
            res = eval_plan.evaluate(eval_plan.EvalPlanConfig(checkpoint=trained.path("checkpoint"), episodes=v.episodes, seed_start=v.seed_start,
                                                              rules=rules, out=folder / rules, threads=cfg.threads, batch=v.batch, plots=2))
            metrics[rules] = {k: res[k] for k in ("sr30", "sr50", "sr100", "avg_steps", "astar_ratio", "episodes", "seed_start")}
        return StageOutput({f"results_{r}": f"{r}/results.json" for r in metrics}, metrics)

    validated = st.run("validate", cfg.validate, {"trained": trained}, s_validate)
    if until == "validate":
        return stopped()
    return write_models(cfg, out, st, exported, validated, time.perf_counter() - t_start)


def write_models(cfg: PlanPipelineConfig, out: Path, st: Stages, exported: StageResult, validated: StageResult, wall_this_run: float) -> dict[str, Any]:
    """``out/models/``: the exported files unchanged, their cards joined by the pipeline's record."""
    models = out / "models"
    if models.exists():
        shutil.rmtree(models)
    shutil.copytree(exported.dir / "onnx", models)
    record = pipeline_record(st, tomlconfig.to_dict(cfg), wall_this_run)
    cards = {}
    for m in exported_names(cfg.algo):
        path = models / f"{m}.card.json"
        card = json.loads(path.read_text())
        if card["onnx"]["sha256"] != file_sha256(models / f"{m}.onnx"):
            raise RuntimeError(f"{models}/{m}.onnx does not match its card's sha256")
        card["training"]["pipeline"] = record
        card["evaluation"] = {"validation": {**validated.metrics, "results": {r: f"validate/{r}/results.json" for r in validated.metrics}},
                              "held_out": "not flown by the pipeline: fly `python -m train eval-plan --policy flightd --model <out>/models/planner_stream.onnx` "
                                          "on fresh held-out maps"}
        write_json(path, card)
        cards[m] = card
    write_json(out / "pipeline.json", record)
    return {"cards": cards, "record": record}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = cfglib.parse(PlanPipelineArgs, argv, prog="python -m train plan-pipeline")
    try:
        cfg = tomlconfig.load(PlanPipelineConfig, args.config, [o for o in args.set.split(",") if o.strip()])
    except tomlconfig.ConfigError as exc:
        print(f"plan-pipeline: {exc}", file=sys.stderr)
        return 2
    try:
        got = run(cfg, args.out, ["python", "-m", "train", "plan-pipeline", *portable_argv(argv)], until=args.until)
    except ValueError as exc:
        print(f"plan-pipeline: {exc}", file=sys.stderr)
        return 2
    if "stopped_after" in got:
        print(json.dumps(got, default=str))
        return 0
    rec = got["record"]
    print(json.dumps({"models": str(Path(args.out) / "models"), "validation": got["cards"]["planner"]["evaluation"]["validation"],
                      "stages": {k: {"wall_s": v["wall_s"], "skipped": v["skipped_this_run"]} for k, v in rec["stages"].items()}}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
