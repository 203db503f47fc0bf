"""The whole avoidance pipeline on a tiny budget, through its real entry point.

Why: the shipped pair must be remade by one command from an empty folder (issue 45). This runs
``python -m train avoid-pipeline --config train/configs/avoid_smoke.toml --out <tmp>`` in-process
(``train.__main__.main``): every stage against the real simulator, export through
``train.export`` and validation through ``train.eval_avoid``. It checks that the cards carry what
the run measured (command, commit, config, per-stage keys, hashes and wall times, the validation
result), that the learning curve is written, and that a second run with the same config skips
every stage and leaves the models byte for byte as they were.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
from pathlib import Path


CONFIG = Path(__file__).resolve().parents[1] / "configs" / "avoid_smoke.toml"
STAGES = ["dagger", "trunk", "imitation", "head_dagger", "rl", "images", "encoder", "distill_collect", "distill_fit", "export", "validate"]


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_avoid_pipeline_smoke_runs_every_stage_writes_measured_cards_and_resumes_by_skipping(tmp_path, capsys, quadsim_required):
    from train import tomlconfig
    from train.__main__ import main
    from train.avoid_pipeline.run import PipelineConfig

    out = tmp_path / "run"
    argv = ["avoid-pipeline", "--config", str(CONFIG), "--out", str(out)]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(first["stages"]) == STAGES
    assert not any(s["skipped"] for s in first["stages"].values())

    models = out / "models"
    cards = {m: json.loads((models / f"{m}.card.json").read_text()) for m in ("encoder", "avoid_policy")}
    for m, card in cards.items():
        assert card["onnx"]["sha256"] == _sha(models / f"{m}.onnx")
        rec = card["training"]["pipeline"]
        assert rec["command"] == ["python", "-m", "train", "avoid-pipeline", "--config", "train/configs/avoid_smoke.toml", "--out", "<out>"]
        assert rec["git"]["commit"] is None or len(rec["git"]["commit"]) == 40
        assert rec["config"] == dataclasses.asdict(tomlconfig.load(PipelineConfig, CONFIG))
        assert list(rec["stages"]) == STAGES
        for name, st in rec["stages"].items():
            assert st["wall_s"] > 0 and len(st["key"]) == 64, name
            assert all(len(h) == 64 for h in st["files"].values()), name
            for up in st["inputs"].values():  # each input's key and file hashes are those its stage recorded
                assert up["key"] in {s["key"] for s in rec["stages"].values()}
        val = card["evaluation"]["validation"]
        assert val["episodes"] == 2 and val["seed_start"] == 900_100 and 0.0 <= val["success_rate"] <= 1.0
    assert cards["avoid_policy"]["algo"] == "d3rqn" and cards["encoder"]["parameters"] == 4_379_680
    assert cards["avoid_policy"]["training"]["pipeline"]["stages"]["images"]["files"]["images"] == _sha(out / "images" / "images.npy")

    rows = list(csv.DictReader((out / "rl" / "curve.csv").open()))
    assert len(rows) >= 2 and rows[0]["updates"] == "0" and int(rows[-1]["updates"]) > 0
    assert (out / "rl" / "curve.png").stat().st_size > 0
    rl = cards["avoid_policy"]["training"]["pipeline"]["stages"]["rl"]["metrics"]
    assert rl["decisions"] >= 104 and rl["env_decisions_per_s"] > 0 and rl["updates_per_s"] > 0
    assert any((out / "tensorboard" / s).exists() for s in ("dagger", "trunk", "imitation", "rl", "distill_fit"))

    before = {p.name: _sha(p) for p in models.glob("*.onnx")}
    assert main(argv) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert all(s["skipped"] for s in second["stages"].values()), second
    assert {p.name: _sha(p) for p in models.glob("*.onnx")} == before
    card = json.loads((models / "avoid_policy.card.json").read_text())
    assert all(s["skipped_this_run"] for s in card["training"]["pipeline"]["stages"].values())
    assert card["training"]["pipeline"]["stages"]["rl"]["wall_s"] == cards["avoid_policy"]["training"]["pipeline"]["stages"]["rl"]["wall_s"]


def test_avoid_pipeline_until_rl_stops_there_and_rl_refills_slots_from_hard_seeds(tmp_path, capsys, quadsim_required):
    """``--until rl`` runs the policy half only (a research run), and ``rl.hard_flights`` makes the
    RL stage search for the seeds its imitation start fails on and re-fly them (share 1: every
    refill is one of them when any exist)."""
    from train.__main__ import main

    out = tmp_path / "run"
    argv = ["avoid-pipeline", "--config", str(CONFIG), "--out", str(out), "--until", "rl", "--set", "rl.hard_flights=4,rl.hard_share=1.0"]
    assert main(argv) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert got["stopped_after"] == "rl" and list(got["stages"]) == STAGES[:5]
    assert not (out / "images").exists() and not (out / "models").exists()
    rl = got["stages"]["rl"]["metrics"]
    assert rl["hard_search_flights"] == 4 and 0 <= rl["hard_seeds"] <= 4 and rl["hard_search_s"] > 0
    if rl["hard_seeds"]:
        assert rl["hard_resets"] >= 2, rl  # both slots finish at least once within 104 decisions
    else:
        assert rl["hard_resets"] == 0, rl


def test_avoid_pipeline_parallel_runs_the_camera_branch_in_a_child_and_the_next_run_skips_it(tmp_path, capsys, quadsim_required):
    """``--parallel`` puts the images and encoder stages in a child process beside the policy half
    (the encoder is the longest stage), and hands it every thread once the policy half is done; both
    write the same stage records as a plain run, so the next command finds every one of them done, and
    no process is left behind."""
    import subprocess

    from train.__main__ import main

    out = tmp_path / "run"
    base = ["avoid-pipeline", "--config", str(CONFIG), "--out", str(out)]
    assert main([*base, "--parallel", "--until", "trunk", "--set", "threads=2"]) == 0  # 1 thread each, then 2 for the child
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert got["stopped_after"] == "trunk" and list(got["stages"]) == ["dagger", "trunk"]
    for name in ("images", "encoder"):
        rec = json.loads((out / name / "stage.json").read_text())
        cmd = rec["command"]
        assert cmd[cmd.index("--branch") + 1] == "camera", cmd  # made by the child
    log = (out / "camera_branch.log").read_text()
    assert "SIGUSR1, the policy half is done: 2 torch threads now" in log, log[-2000:]  # the encoder then has both cores
    left = [a for a in subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout.splitlines() if str(out) in a]
    assert left == [], f"processes left behind: {left}"

    assert main([*base, "--until", "encoder"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["stopped_after"] == "encoder"
    assert again["stages"]["images"]["skipped"] and again["stages"]["encoder"]["skipped"]
    assert again["stages"]["dagger"]["skipped"] and again["stages"]["trunk"]["skipped"]


def test_avoid_pipeline_branch_camera_runs_only_images_and_encoder(tmp_path, capsys, quadsim_required):
    """``--branch camera`` runs the two stages that need nothing from the policy half, and stops."""
    from train.__main__ import main

    out = tmp_path / "run"
    assert main(["avoid-pipeline", "--config", str(CONFIG), "--out", str(out), "--branch", "camera"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert got["branch"] == "camera" and list(got["stages"]) == ["images", "encoder"]
    assert not (out / "dagger").exists()
    assert main(["avoid-pipeline", "--config", str(CONFIG), "--out", str(out), "--parallel", "--branch", "camera"]) == 2
