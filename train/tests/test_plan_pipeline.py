"""The whole planner pipeline on a tiny budget, through its real entry point.

Why: the shipped planner must be remade by one command from an empty folder (issue 50). This runs
``python -m train plan-pipeline --config train/configs/plan_smoke.toml --out <tmp>`` in-process
(``train.__main__.main``): imitation, a fine-tune and the Algorithm 1 stage against the real map environment, export
through ``train.export`` (the window graph and its streaming form) and validation through
``train.eval_plan``. It checks that the cards carry what the run measured, that the fine-tune starts
from the imitation stage's weights and data, that a second run skips every stage and leaves the
models as they were, and that changing one stage's config runs that stage and those after it only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "plan_smoke.toml"
FULL = Path(__file__).resolve().parents[1] / "configs" / "plan_full.toml"
STAGES = ["imitate", "finetune1", "rl", "export", "validate"]


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_plan_pipeline_smoke_runs_every_stage_writes_measured_cards_and_resumes_by_skipping(tmp_path, capsys, quadsim_required):
    from train import tomlconfig
    from train.__main__ import main
    from train.common import load_checkpoint
    from train.plan_pipeline import PlanPipelineConfig

    out = tmp_path / "run"
    argv = ["plan-pipeline", "--config", str(CONFIG), "--out", str(out)]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(first["stages"]) == STAGES  # finetune2 and finetune3 are disabled in the smoke config
    assert not any(s["skipped"] for s in first["stages"].values())

    models = out / "models"
    cards = {m: json.loads((models / f"{m}.card.json").read_text()) for m in ("planner", "planner_stream")}
    for m, card in cards.items():
        assert card["onnx"]["sha256"] == _sha(models / f"{m}.onnx")
        rec = card["training"]["pipeline"]
        assert rec["command"] == ["python", "-m", "train", "plan-pipeline", "--config", "train/configs/plan_smoke.toml", "--out", "<out>"]
        assert rec["config"] == dataclasses.asdict(tomlconfig.load(PlanPipelineConfig, CONFIG))
        assert list(rec["stages"]) == STAGES
        for name, st in rec["stages"].items():
            assert st["wall_s"] > 0 and len(st["key"]) == 64, name
            assert all(len(h) == 64 for h in st["files"].values()), name
        val = card["evaluation"]["validation"]
        for rules in ("all", "none"):
            assert val[rules]["episodes"] == 2 and val[rules]["seed_start"] == 900_200 and 0.0 <= val[rules]["sr30"] <= 1.0
    assert cards["planner"]["algo"] == "d3rqn" and cards["planner"]["mirror_average"] is True
    assert cards["planner_stream"]["kind"] == "planner_stream" and cards["planner_stream"]["window_q_max_abs_diff"] < 1e-4

    # the fine-tune started from the imitation stage's checkpoint and its states
    rec = cards["planner"]["training"]["pipeline"]
    assert rec["stages"]["finetune1"]["inputs"]["start"]["key"] == rec["stages"]["imitate"]["key"]
    ft = load_checkpoint(out / "finetune1" / "run" / "checkpoint.pt")
    assert Path(ft["config"]["init_from"]) == out / "imitate" / "run" / "checkpoint.pt"
    assert Path(ft["config"]["expert_data"]) == out / "imitate" / "run" / "dataset.npz"
    assert ft["states"] > load_checkpoint(out / "imitate" / "run" / "checkpoint.pt")["states"]  # plus its own DAgger round
    # the RL stage started from the last imitation stage, and its checkpoint is what was exported
    assert rec["stages"]["rl"]["inputs"]["start"]["key"] == rec["stages"]["finetune1"]["key"]
    rl = load_checkpoint(out / "rl" / "run" / "checkpoint.pt")
    assert Path(rl["init"]["checkpoint"]) == out / "finetune1" / "run" / "checkpoint.pt"
    assert rl["step"] == 2 and rl["decisions"] == 16  # (16 decisions - 8 before the first update) / 4 per update
    assert cards["planner"]["training"]["steps"] == rl["step"] and cards["planner"]["training"]["method"].startswith("Algorithm 1")
    curve = (out / "rl" / "run" / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("updates,decisions,val_sr30") and [r.split(",")[0] for r in curve[1:]] == ["0", "1", "2"]

    before = {p.name: _sha(p) for p in models.glob("*.onnx")}
    assert main(argv) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert all(s["skipped"] for s in second["stages"].values())
    assert {p.name: _sha(p) for p in models.glob("*.onnx")} == before

    # one stage's config changed: that stage and those after it run again, the one before is kept
    assert main([*argv, "--set", "finetune1.lr=2e-4", "--until", "finetune1"]) == 0
    third = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert third["stopped_after"] == "finetune1"
    assert third["stages"]["imitate"]["skipped"] and not third["stages"]["finetune1"]["skipped"]


def test_plan_pipeline_refuses_an_unknown_key_and_a_disabled_first_stage(tmp_path, capsys):
    from train.__main__ import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[imitate]\nupdate = 5\n")
    assert main(["plan-pipeline", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "update" in err and "updates" in err
    assert main(["plan-pipeline", "--config", str(CONFIG), "--out", str(tmp_path / "o2"), "--set", "imitate.enabled=false"]) == 2
    assert "imitate.enabled = false" in capsys.readouterr().err


def test_plan_full_config_is_the_shipped_chain_with_disjoint_map_seeds():
    from train import tomlconfig
    from train.plan_pipeline import PlanPipelineConfig

    cfg = tomlconfig.load(PlanPipelineConfig, FULL)
    stages = [cfg.imitate, cfg.finetune1, cfg.finetune2, cfg.finetune3]
    assert all(s.enabled for s in stages)
    assert [s.updates for s in stages] == [12_000, 7_000, 4_500, 10_000]
    ranges = [range(0, cfg.imitate.maps)] + [range(s.dagger_seed_start, s.dagger_seed_start + s.dagger_rounds * s.dagger_maps) for s in stages]
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            assert a.stop <= b.start or b.stop <= a.start, (a, b)
    assert max(r.stop for r in ranges) == 37_500  # the README's training maps 0..37,499
    val = range(cfg.validate.seed_start, cfg.validate.seed_start + cfg.validate.episodes)
    curve = range(cfg.imitate.val_seed_start, cfg.imitate.val_seed_start + cfg.imitate.val_maps)
    assert val.start >= curve.stop and val.stop <= 1_000_000  # validation below the held-out range, apart from the curve's maps
    assert cfg.finetune3.lr_final == pytest.approx(1e-6)
    # the rl stage's maps come after every imitation map and below the validation ranges
    from train.plan_rl import check_seeds

    check_seeds(cfg.rl)
    assert cfg.rl.seed_start >= max(r.stop for r in ranges) and cfg.rl.seed_start + cfg.rl.decisions + cfg.rl.n_envs <= curve.start
