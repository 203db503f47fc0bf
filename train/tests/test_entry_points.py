"""Every entry point runs end to end on a tiny budget against the fake envs (tests/fake_envs.py),
so the loops, checkpoints, resumption, reports and export-from-checkpoint are exercised without
the Rust simulator; test_smoke_quadsim.py runs the same entry points on the real envs."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from train import __main__ as cli
from train import avoid, collect, encoder_refit, eval_avoid, eval_plan, export, plan, train_encoder
from train.common import load_checkpoint, save_checkpoint

TINY_Q = ["--total-steps", "40", "--learning-starts", "12", "--train-frequency", "4", "--batch-size", "4", "--log-every", "10", "--checkpoint-every", "20", "--eps-decay-steps", "30"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("work")


@pytest.fixture(scope="module")
def images(work):
    out = work / "images.npy"
    assert collect.main(["--env-id", "FakeQuadAvoid-v0", "--out", str(out), "--images", "10", "--keep-every", "3"]) == 0
    return out


@pytest.fixture(scope="module")
def encoder_ckpt(work, images):
    argv = ["--images", str(images), "--steps", "2", "--batch-size", "3", "--run-root", str(work / "runs"), "--checkpoint-every", "1"]
    assert train_encoder.main(argv) == 0
    return work / "runs" / "encoder__separate__s1" / "checkpoint.pt"


@pytest.fixture(scope="module")
def avoid_ckpt(work, encoder_ckpt):
    argv = ["--env-id", "FakeQuadAvoid-v0", "--encoder-checkpoint", str(encoder_ckpt), "--run-root", str(work / "runs"), *TINY_Q]
    assert avoid.main(argv) == 0
    return work / "runs" / "avoid__d3rqn__mixed__s1" / "checkpoint.pt"


@pytest.fixture(scope="module")
def plan_ckpt(work):
    assert plan.main(["--env-id", "FakeQuadPlan-v0", "--run-root", str(work / "runs"), *TINY_Q]) == 0
    return work / "runs" / "plan__d3rqn__s1" / "checkpoint.pt"


def test_collect_writes_a_uint8_memmap_with_sidecar(images):
    arr = np.load(images, mmap_mode="r")
    assert arr.shape == (10, 240, 320, 3) and arr.dtype == np.uint8
    meta = json.loads(images.with_name(images.name + ".json").read_text())
    assert sum(meta["per_family"].values()) == 10 and set(meta["per_family"]) == {"forest", "dense", "urban"}


def test_collect_saves_one_range_scan_per_image_from_the_env(images):
    scans = np.load(collect.scans_path(images))
    assert scans.shape == (10, 32) and scans.dtype == np.float32
    assert np.all(scans > 0) and np.all(scans <= 12.0)  # FakeAvoid's rays stop at 12 m
    assert json.loads(images.with_name(images.name + ".json").read_text())["scans"] == str(collect.scans_path(images))


def test_encoder_refit_keeps_the_convs_fits_the_fc_and_reuses_its_cache(work, images, encoder_ckpt):
    run = work / "runs" / "refit"
    argv = ["--init", str(encoder_ckpt), "--images", str(images), "--steps", "30", "--batch-size", "4", "--holdout", "3",
            "--lr", "1e-3", "--chunk", "4", "--run-root", str(work / "runs"), "--run-name", "refit"]
    assert encoder_refit.main(argv) == 0
    ck, init = load_checkpoint(run), load_checkpoint(encoder_ckpt)
    assert ck["kind"] == "encoder" and ck["init"]["checkpoint"] == str(encoder_ckpt)
    assert all(torch.equal(ck["model"][k], init["model"][k]) for k in init["model"] if k.startswith("convs."))
    assert not torch.equal(ck["model"]["fc.weight"], init["model"]["fc.weight"])
    assert ck["aux_head"]["weight"].shape == (32, 256)
    ev = ck["evaluation"]
    assert np.isfinite(ev["after"]["holdout_mae_m"]) and np.isfinite(ev["eq8"])
    # The frozen encoder loads it like any encoder checkpoint.
    from train.vision import load_frozen_encoder

    assert load_frozen_encoder(run / "checkpoint.pt", 1)(np.zeros((240, 320, 3), np.uint8)).shape == (256,)
    # A second run with the same encoder, images and seed reuses the conv cache and fits the same weights.
    stamp = (run / "conv_cache.npz").stat().st_mtime_ns
    assert encoder_refit.main(argv) == 0
    assert (run / "conv_cache.npz").stat().st_mtime_ns == stamp
    assert torch.equal(load_checkpoint(run)["model"]["fc.weight"], ck["model"]["fc.weight"])


def test_encoder_refit_refuses_scans_that_do_not_match_the_images(work, images, encoder_ckpt, tmp_path):
    bad = tmp_path / "scans.npy"
    np.save(bad, np.ones((9, 32), np.float32))
    with pytest.raises(ValueError, match="one per image"):
        encoder_refit.main(["--init", str(encoder_ckpt), "--images", str(images), "--scans", str(bad), "--run-root", str(tmp_path)])
    with pytest.raises(ValueError, match="--init"):
        encoder_refit.main(["--images", str(images), "--run-root", str(tmp_path)])


def test_encoder_with_the_auxiliary_loss_starts_from_a_checkpoint_and_logs_the_scan_error(work, images, encoder_ckpt):
    argv = ["--images", str(images), "--steps", "2", "--batch-size", "3", "--negatives", "shifted", "--aux-weight", "5", "--holdout", "3",
            "--init-from", str(encoder_ckpt), "--run-root", str(work / "runs"), "--run-name", "encoder-aux"]
    assert train_encoder.main(argv) == 0
    ck = load_checkpoint(work / "runs" / "encoder-aux")
    assert ck["kind"] == "encoder" and ck["step"] == 2 and ck["aux_head"]["weight"].shape == (32, 256)
    ev = ck["evaluation"]
    assert np.isfinite(ev["aux_mse"]) and np.isfinite(ev["holdout_mae_m"]) and np.isfinite(ev["loss"])
    # Resumes with its head; a run without the auxiliary loss cannot resume it silently.
    assert train_encoder.main([*argv[: argv.index("--steps") + 1], "3", *argv[argv.index("--steps") + 2 :]]) == 0
    assert load_checkpoint(work / "runs" / "encoder-aux")["step"] == 3
    not_an_encoder = work / "policy.pt"
    save_checkpoint(not_an_encoder, {"kind": "avoid_policy"})
    with pytest.raises(ValueError, match="--init-from"):
        train_encoder.main(["--images", str(images), "--steps", "1", "--init-from", str(not_an_encoder), "--run-root", str(work / "runs"), "--run-name", "x"])


def test_encoder_in_bf16_trains_and_its_gradient_step_follows_the_fp32_one(work, images, encoder_ckpt):
    """--precision bf16 (autocast, channels-last) runs the real entry point, stores fp32 weights,
    and its first step moves the weights the way the fp32 reference step does."""
    base = ["--images", str(images), "--steps", "1", "--batch-size", "3", "--negatives", "shifted", "--aux-weight", "5", "--aux-cap-m", "8",
            "--holdout", "3", "--init-from", str(encoder_ckpt), "--run-root", str(work / "runs")]
    start = load_checkpoint(encoder_ckpt)["model"]["fc.weight"]
    deltas = {}
    for prec in ("fp32", "bf16"):
        assert train_encoder.main([*base, "--precision", prec, "--run-name", f"enc-{prec}"]) == 0
        ck = load_checkpoint(work / "runs" / f"enc-{prec}")
        assert ck["model"]["fc.weight"].dtype == torch.float32 and ck["config"]["precision"] == prec
        assert np.isfinite(ck["evaluation"]["holdout_mae_m"]) and ck["evaluation"]["holdout_mae_m"] <= 8.0
        deltas[prec] = (ck["model"]["fc.weight"] - start).flatten()
    cos = float(torch.nn.functional.cosine_similarity(deltas["fp32"], deltas["bf16"], dim=0))
    assert deltas["bf16"].abs().max() > 0 and cos > 0.9, cos


def test_bf16_on_a_cpu_without_native_bf16_warns_and_names_fp32(work, images, encoder_ckpt, monkeypatch, capsys):
    """Without AVX512-BF16 or AMX torch emulates bfloat16, and --precision bf16 runs slower than
    fp32 (~11x on an AVX2 EPYC): the entry point still trains, but says so and names the fix;
    on a CPU that has it, or in fp32, nothing is printed."""
    from train import common

    base = ["--images", str(images), "--steps", "1", "--batch-size", "3", "--init-from", str(encoder_ckpt), "--run-root", str(work / "runs")]
    for native, prec, warned in ((False, "bf16", True), (True, "bf16", False), (False, "fp32", False)):
        monkeypatch.setattr(common, "native_bf16_cpu", lambda: native)
        capsys.readouterr()
        assert train_encoder.main([*base, "--precision", prec, "--run-name", f"enc-warn-{native}-{prec}"]) == 0
        err = capsys.readouterr().err
        assert ("no native bfloat16" in err and "pass --precision fp32" in err) == warned, err[-500:]
    monkeypatch.undo()  # this CPU, as it is: the message exactly where there is no native bf16
    assert (common.bf16_cpu_warning() is None) == common.native_bf16_cpu()


def test_encoder_starts_from_an_exported_onnx_with_its_weights(work, images, encoder_ckpt):
    """--init-from encoder.onnx: step 0 is the exported model's weights (fp16-stored, so within
    fp16 rounding of the checkpoint it was exported from)."""
    out = work / "exp-enc"
    assert export.main(["--init", "checkpoint", "--models", "encoder", "--checkpoint", str(encoder_ckpt), "--out", str(out)]) == 0
    argv = ["--images", str(images), "--steps", "1", "--batch-size", "3", "--negatives", "shifted", "--lr", "0",
            "--init-from", str(out / "encoder.onnx"), "--run-root", str(work / "runs"), "--run-name", "enc-from-onnx"]
    assert train_encoder.main(argv) == 0
    got, want = load_checkpoint(work / "runs" / "enc-from-onnx")["model"], load_checkpoint(encoder_ckpt)["model"]
    for k in want:
        assert torch.allclose(got[k], want[k], rtol=1e-3, atol=1e-4), k
    with pytest.raises(FileNotFoundError, match="--init-from"):
        train_encoder.main([*argv[:-4], "--init-from", str(out / "missing.onnx"), "--run-root", str(work / "runs"), "--run-name", "x"])


def test_scan_targets_cap_the_near_field_and_refuse_a_cap_beyond_the_scans():
    from train.encoder_refit import scan_targets

    t = scan_targets(np.array([[2.0, 8.0, 15.0]], np.float32), cap_m=8.0)
    assert torch.allclose(t, torch.tensor([[0.25, 1.0, 1.0]]))
    with pytest.raises(ValueError, match="scan cap"):
        scan_targets(np.ones((1, 3), np.float32), cap_m=20.0)


def test_the_aux_head_starts_as_the_ridge_readout_and_fits_better_than_the_mean(images):
    from train.collect import scans_path
    from train.encoder_refit import scan_targets
    from train.networks import Encoder, he_init_encoder

    torch.manual_seed(0)
    enc, head = he_init_encoder(Encoder()), torch.nn.Linear(256, 32)
    arr, t = np.load(images, mmap_mode="r"), scan_targets(np.load(scans_path(images)))
    train_encoder.ridge_init_head(enc, head, arr, t, len(arr), torch.device("cpu"))
    with torch.no_grad():
        p = head(enc(torch.from_numpy(np.asarray(arr)).permute(0, 3, 1, 2).float() / 255))
    assert float(((p - t) ** 2).mean()) < float(((t - t.mean(0)) ** 2).mean())


def test_encoder_trains_checkpoints_and_resumes(work, images, encoder_ckpt):
    ckpt = load_checkpoint(encoder_ckpt)
    assert ckpt["kind"] == "encoder" and ckpt["step"] == 2 and np.isfinite(ckpt["evaluation"]["loss"])
    summary = json.loads((encoder_ckpt.parent / "summary.json").read_text())
    assert summary["fwd_bwd_s_per_batch"] > 0
    argv = ["--images", str(images), "--steps", "3", "--batch-size", "3", "--run-root", str(work / "runs"), "--negatives", "shifted", "--run-name", "encoder__separate__s1"]
    assert train_encoder.main(argv) == 0
    assert load_checkpoint(encoder_ckpt)["step"] == 3


def test_avoid_trains_logs_rates_and_embeds_the_encoder(avoid_ckpt, encoder_ckpt):
    ckpt = load_checkpoint(avoid_ckpt)
    assert ckpt["kind"] == "avoid_policy" and ckpt["algo"] == "d3rqn" and ckpt["step"] == 40
    assert ckpt["learner"]["updates"] > 0
    enc = load_checkpoint(encoder_ckpt)["model"]
    assert all(torch.equal(ckpt["encoder"][k], enc[k]) for k in enc)
    summary = json.loads((avoid_ckpt.parent / "summary.json").read_text())
    assert summary["env_steps_per_s"] > 0 and summary["updates_per_s"] > 0 and summary["observe_ms"] > 0
    assert (avoid_ckpt.parent / "curve.csv").exists()
    assert list(avoid_ckpt.parent.glob("events.out.tfevents.*"))


@pytest.mark.parametrize("algo", ["dqn", "d3qn", "drqn"])
def test_avoid_baselines_train(work, algo):
    argv = ["--env-id", "FakeQuadAvoid-v0", "--algo", algo, "--family", "forest", "--run-root", str(work / "runs"), *TINY_Q, "--total-steps", "20"]
    assert avoid.main(argv) == 0
    assert load_checkpoint(work / "runs" / f"avoid__{algo}__forest__s1")["algo"] == algo


def test_avoid_resumes_from_its_checkpoint(work, encoder_ckpt):
    base = ["--env-id", "FakeQuadAvoid-v0", "--encoder-checkpoint", str(encoder_ckpt), "--run-root", str(work / "runs"), "--run-name", "resume", *TINY_Q]
    assert avoid.main(base + ["--total-steps", "25"]) == 0
    first = load_checkpoint(work / "runs" / "resume")
    assert avoid.main(base + ["--total-steps", "45"]) == 0
    second = load_checkpoint(work / "runs" / "resume")
    assert (first["step"], second["step"]) == (25, 45)
    assert second["episode"] >= first["episode"] and second["learner"]["updates"] > first["learner"]["updates"]


def test_eval_avoid_prints_table_9_and_json_last(avoid_ckpt, work, capsys):
    baseline = work / "runs" / "avoid__dqn__forest__s1"  # from test_avoid_baselines_train (module order)
    argv = ["--env-id", "FakeQuadAvoid-v0", "--checkpoint", str(avoid_ckpt), "--episodes", "3", "--seed-start", "1000000", "--json", "--compare", str(baseline)]
    assert eval_avoid.main(argv) == 0
    out = capsys.readouterr().out.strip().splitlines()
    last = json.loads(out[-1])
    assert set(last) == {"success_rate", "episodes"} and last["episodes"] == 3
    assert any("| D3RQN | paper |" in line for line in out) and any("| D3RQN | ours |" in line for line in out)
    eval_dir = avoid_ckpt.parent / "eval"
    assert (eval_dir / "learning_curve.png").stat().st_size > 0
    res = json.loads((eval_dir / "results.json").read_text())
    assert res["execution_hz"] > 0 and set(res["per_family"]) == {"forest", "dense", "urban"}
    # One line per flight (seed, family, outcome) for paired comparisons; the counts agree with them.
    assert [f["seed"] for f in res["flights"]] == [1_000_000, 1_000_001, 1_000_002]
    assert [f["family"] for f in res["flights"]] == ["forest", "dense", "urban"]
    assert sum(f["success"] for f in res["flights"]) == sum(s["successes"] for s in res["per_family"].values())
    assert "flights" not in json.loads((avoid_ckpt.parent / "evaluation.json").read_text())  # the card stays small
    # Flights on training seeds do not replace the held-out evaluation the card is made from.
    assert eval_avoid.main([*argv[:argv.index("--seed-start")], "--seed-start", "5", "--out", str(work / "avoid-train-seeds")]) == 0
    assert json.loads((avoid_ckpt.parent / "evaluation.json").read_text())["seed_start"] == 1_000_000


def test_eval_avoid_onnx_flies_the_exported_files_like_the_torch_checkpoint(work, encoder_ckpt, avoid_ckpt, monkeypatch):
    """--onnx flies encoder.onnx + avoid_policy.onnx in onnxruntime (what ships): the same flights,
    and the same outcome per flight, as the torch checkpoint they were exported from."""
    out = work / "exp-eval"
    assert export.main(["--init", "checkpoint", "--models", "encoder,avoid_policy", "--checkpoint", f"{encoder_ckpt},{avoid_ckpt}", "--out", str(out)]) == 0
    base = ["--env-id", "FakeQuadAvoid-v0", "--episodes", "3", "--seed-start", "1000000"]
    assert eval_avoid.main([*base, "--checkpoint", str(avoid_ckpt), "--out", str(work / "ev-torch")]) == 0
    assert eval_avoid.main([*base, "--onnx", str(out), "--out", str(work / "ev-onnx")]) == 0
    torch_res, onnx_res = (json.loads((work / d / "results.json").read_text()) for d in ("ev-torch", "ev-onnx"))
    assert (torch_res["backend"], onnx_res["backend"]) == ("torch", "onnxruntime")
    assert onnx_res["flights"] == torch_res["flights"]
    assert onnx_res["policy"] == "D3RQN" and onnx_res["execution_hz"] > 0 and onnx_res["onnx"] == str(out)
    assert "(onnxruntime)" in (work / "ev-onnx" / "table.md").read_text()
    before = sorted(p.name for p in out.iterdir())
    monkeypatch.chdir(work)  # the default --out is runs/... under the working directory
    assert eval_avoid.main([*base[:-4], "--episodes", "1", "--seed-start", "1000000", "--onnx", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == before, "eval-avoid wrote into the models folder"
    assert (work / "runs" / "eval-avoid__onnx__exp-eval" / "results.json").exists()
    with pytest.raises(FileNotFoundError, match="encoder.onnx"):
        eval_avoid.main([*base, "--onnx", str(work / "no-models-here")])
    with pytest.raises(ValueError, match="not both"):
        eval_avoid.main([*base, "--onnx", str(out), "--checkpoint", str(avoid_ckpt)])


def test_eval_avoid_cut_off_resumes_from_its_partial_file_and_matches_the_unbroken_run(work, monkeypatch):
    """Session 33 lost 2,000 flights (72 min) to a crash after the last one: flights now land in
    flights.partial.jsonl as they are flown, and the same command continues from it."""
    base = ["--env-id", "FakeQuadAvoid-v0", "--policy", "random", "--episodes", "12", "--seed-start", "1000000"]
    assert eval_avoid.main([*base, "--seed", "3", "--out", str(work / "resume-whole")]) == 0
    whole = json.loads((work / "resume-whole" / "results.json").read_text())
    assert not (work / "resume-whole" / eval_avoid.PARTIAL).exists()
    out = work / "resume-cut"

    def crash(*a, **k):
        raise RuntimeError("cut off after the last flight")
    with monkeypatch.context() as m:
        m.setattr(eval_avoid, "score_flights", crash)
        with pytest.raises(RuntimeError):
            eval_avoid.main([*base, "--seed", "3", "--out", str(out)])
    lines = (out / eval_avoid.PARTIAL).read_text().splitlines()
    assert len(lines) == 1 + 12
    (out / eval_avoid.PARTIAL).write_text("\n".join(lines[:6]) + '\n{"k": 7, "fli')  # 5 flights and a torn line
    flown = []
    real = eval_avoid.fly_one
    monkeypatch.setattr(eval_avoid, "fly_one", lambda env, seed, *a: flown.append(seed) or real(env, seed, *a))
    assert eval_avoid.main([*base, "--seed", "3", "--out", str(out)]) == 0
    assert len(flown) == 12 - 5 and not (out / eval_avoid.PARTIAL).exists()
    resumed = json.loads((out / "results.json").read_text())
    assert resumed["flights"] == whole["flights"] and resumed["success_rate"] == whole["success_rate"]
    # a partial file of another run (here the random baseline's seed) is not this run's flights
    (out / eval_avoid.PARTIAL).write_text("\n".join(lines) + "\n")
    flown.clear()
    assert eval_avoid.main([*base, "--seed", "4", "--out", str(out)]) == 0
    assert len(flown) == 12


@pytest.mark.parametrize("policy", ["straight", "random"])
def test_eval_avoid_baselines(policy, work):
    argv = ["--env-id", "FakeQuadAvoid-v0", "--policy", policy, "--episodes", "3", "--seed-start", "1000000", "--out", str(work / policy)]
    assert eval_avoid.main(argv) == 0
    assert json.loads((work / policy / "results.json").read_text())["episodes"] == 3


def test_plan_trains_and_eval_plan_reports_table_6(plan_ckpt, capsys):
    ckpt = load_checkpoint(plan_ckpt)
    assert ckpt["kind"] == "planner" and ckpt["step"] == 40 and ckpt["learner"]["updates"] > 0
    argv = ["--env-id", "FakeQuadPlan-v0", "--checkpoint", str(plan_ckpt), "--episodes", "3", "--seed-start", "1000000", "--json", "--plots", "2"]
    assert eval_plan.main(argv) == 0
    out = capsys.readouterr().out.strip().splitlines()
    last = json.loads(out[-1])
    assert set(last) == {"sr30", "sr50", "sr100", "avg_steps", "astar_ratio"}
    assert last["sr30"] <= last["sr50"] <= last["sr100"] <= 1.0
    assert (plan_ckpt.parent / "eval" / "paths.png").stat().st_size > 0
    held_out = json.loads((plan_ckpt.parent / "evaluation.json").read_text())
    assert (held_out["seed_start"], held_out["rules"], held_out["mirror_average"]) == (1_000_000, "all", True)
    # Validation maps (below the held-out range) leave the card's evaluation alone.
    assert eval_plan.main(["--env-id", "FakeQuadPlan-v0", "--checkpoint", str(plan_ckpt), "--episodes", "2", "--seed-start", "900000", "--out", str(plan_ckpt.parent / "val")]) == 0
    assert json.loads((plan_ckpt.parent / "evaluation.json").read_text())["seed_start"] == 1_000_000


def test_single_view_evaluation_is_kept_apart_from_the_mirror_averaged_one_and_both_reach_the_card(plan_ckpt, work):
    """eval-plan --no-mirror scores the network on the window alone; its held-out result must
    not replace the default (mirror-averaged) one that the exported model flies, and the card
    carries both, each saying which it is."""
    base = ["--env-id", "FakeQuadPlan-v0", "--checkpoint", str(plan_ckpt), "--episodes", "2", "--seed-start", "1000000"]
    assert eval_plan.main([*base, "--out", str(work / "mirror")]) == 0
    assert eval_plan.main([*base, "--no-mirror", "--out", str(work / "single")]) == 0
    assert json.loads((plan_ckpt.parent / "evaluation.json").read_text())["mirror_average"] is True
    single = json.loads((plan_ckpt.parent / "evaluation_single_view.json").read_text())
    assert single["mirror_average"] is False and "mirror average" not in single["policy"]
    assert export.main(["--init", "checkpoint", "--models", "planner", "--checkpoint", str(plan_ckpt), "--out", str(work / "exp-views")]) == 0
    card = json.loads((work / "exp-views" / "planner.card.json").read_text())
    assert card["mirror_average"] is True and card["evaluation"]["mirror_average"] is True
    assert card["evaluation"]["single_view"]["mirror_average"] is False
    assert export.main(["--init", "checkpoint", "--models", "planner", "--no-plan-mirror", "--checkpoint", str(plan_ckpt), "--out", str(work / "exp-single")]) == 0
    card = json.loads((work / "exp-single" / "planner.card.json").read_text())
    assert card["mirror_average"] is False and card["evaluation"]["mirror_average"] is False
    assert card["evaluation"]["mirror_average_view"]["mirror_average"] is True


@pytest.mark.parametrize("algo", ["dqn", "d3qn"])
def test_plan_baselines_train(work, algo):
    assert plan.main(["--env-id", "FakeQuadPlan-v0", "--algo", algo, "--run-root", str(work / "runs"), *TINY_Q, "--total-steps", "20"]) == 0


def test_export_from_checkpoints_matches_the_trained_torch_nets(work, encoder_ckpt, avoid_ckpt, plan_ckpt):
    out = work / "exported"
    assert eval_avoid.main(["--env-id", "FakeQuadAvoid-v0", "--checkpoint", str(avoid_ckpt), "--episodes", "1", "--seed-start", "1000000"]) == 0
    argv = ["--init", "checkpoint", "--checkpoint", f"{encoder_ckpt},{avoid_ckpt},{plan_ckpt}", "--out", str(out)]
    assert export.main(argv) == 0
    card = json.loads((out / "avoid_policy.card.json").read_text())
    assert card["training"]["init"] == "checkpoint" and card["training"]["steps"] == 40
    assert card["evaluation"]["episodes"] == 1 and "success_rate" in card["evaluation"]
    enc_card = json.loads((out / "encoder.card.json").read_text())
    assert enc_card["training"]["method"].startswith("contrastive"), enc_card["training"]["method"]  # not Q-learning
    sess = ort.InferenceSession(str(out / "avoid_policy.onnx"), providers=["CPUExecutionProvider"])
    x = np.load(out / "avoid_policy.ref" / "input_features.npy")
    from train import networks

    net = networks.make_avoid_net("d3rqn")
    net.load_state_dict(load_checkpoint(avoid_ckpt)["model"])
    export.round_to_fp16(net)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    assert np.max(np.abs(sess.run(["q"], {"features": x})[0] - want)) <= 1e-4


def test_cli_lists_every_command_and_dispatches(capsys):
    assert cli.main([]) == 2
    assert set(cli.COMMANDS) == {"collect", "encoder", "encoder-refit", "avoid", "avoid-imitate", "eval-avoid", "plan", "plan-imitate", "eval-plan", "export", "bench", "latency", "avoid-pipeline", "avoid-compare", "eval-mission", "plan-pipeline", "plan-rl"}
    for name in cli.COMMANDS:
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 0
    assert "--seed" in capsys.readouterr().out
