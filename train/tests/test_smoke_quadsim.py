"""The real entry points on the real simulator (QuadAvoid-v0, QuadPlan-v0, quadsim.astar/rrt),
on a budget of seconds. Nothing here is skipped: without `quadsim` every test fails with the
command that builds it (see conftest.require_quadsim)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def sim(tmp_path_factory, quadsim_required):
    return tmp_path_factory.mktemp("sim")


def test_env_api_contract(sim):
    from train import simenv

    env = simenv.make("QuadAvoid-v0", family="forest")
    obs, info = env.reset(seed=3)
    assert obs.shape == (240, 320, 3) and obs.dtype == np.uint8 and env.action_space.n == 5
    obs, r, term, trunc, info = env.step(0)
    assert {"position_ned", "nearest_obstacle_m", "collision", "success", "family", "decisions"} <= set(info)
    assert simenv.eval_seed_start() >= 1_000_000
    env = simenv.make("QuadPlan-v0")
    obs, info = env.reset(seed=3)
    assert obs.shape == (3, 120, 160) and obs.dtype == np.float32 and env.action_space.n == 12
    assert {"position_px", "goal_px", "astar_steps", "success"} <= set(info)


def test_collect_encoder_avoid_eval_export_on_the_simulator(sim, capsys):
    from train import avoid, collect, eval_avoid, export, train_encoder

    images = sim / "images.npy"
    assert collect.main(["--out", str(images), "--images", "6", "--keep-every", "1"]) == 0
    runs = sim / "runs"
    assert train_encoder.main(["--images", str(images), "--steps", "1", "--batch-size", "2", "--run-root", str(runs)]) == 0
    enc = runs / "encoder__separate__s1" / "checkpoint.pt"
    tiny = ["--total-steps", "30", "--learning-starts", "10", "--batch-size", "4", "--log-every", "10", "--checkpoint-every", "30"]
    assert avoid.main(["--encoder-checkpoint", str(enc), "--run-root", str(runs), *tiny]) == 0
    ckpt = runs / "avoid__d3rqn__mixed__s1" / "checkpoint.pt"
    capsys.readouterr()
    assert eval_avoid.main(["--checkpoint", str(ckpt), "--episodes", "3", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["episodes"] == 3 and 0.0 <= last["success_rate"] <= 1.0
    assert export.main(["--init", "checkpoint", "--checkpoint", f"{enc},{ckpt}", "--models", "encoder,avoid_policy", "--out", str(sim / "models")]) == 0


def test_eval_avoid_flights_do_not_depend_on_the_worker_count(sim):
    """--workers 2 flies the same flights (seeds, families, random actions) to the same outcomes as
    one process, and reports them in flight order."""
    from train import eval_avoid

    one = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(policy="random", episodes=8, seed_start=1_000_000, seed=5,
                                                         out=sim / "ea-w1"))
    two = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(policy="random", episodes=8, seed_start=1_000_000, seed=5,
                                                         workers=2, out=sim / "ea-w2"))
    assert [f["seed"] for f in two["flights"]] == list(range(1_000_000, 1_000_008))
    assert [f["family"] for f in two["flights"]][:3] == ["forest", "dense", "urban"]
    assert one["flights"] == two["flights"] and two["workers"] == 2
    # the random baseline's actions come from (seed, scenario): another --seed flies other actions
    other = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(policy="random", episodes=8, seed_start=1_000_000, seed=6,
                                                           out=sim / "ea-s6"))
    assert [f["decisions"] for f in other["flights"]] != [f["decisions"] for f in one["flights"]]


def test_plan_and_eval_plan_with_astar_and_rrt_on_the_simulator(sim, capsys):
    from train import eval_plan, plan

    runs = sim / "runs"
    tiny = ["--total-steps", "120", "--learning-starts", "20", "--batch-size", "4", "--log-every", "20", "--checkpoint-every", "120"]
    assert plan.main(["--run-root", str(runs), *tiny]) == 0
    ckpt = runs / "plan__d3rqn__s1" / "checkpoint.pt"
    for policy in ("checkpoint", "astar", "rrt"):
        capsys.readouterr()
        argv = ["--policy", policy, "--episodes", "3", "--json", "--out", str(sim / f"eval-{policy}")]
        if policy == "checkpoint":
            argv += ["--checkpoint", str(ckpt)]
        assert eval_plan.main(argv) == 0
        last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert set(last) == {"sr30", "sr50", "sr100", "avg_steps", "astar_ratio"}
        if policy == "astar":
            assert last["sr100"] == 1.0 and last["astar_ratio"] == pytest.approx(1.0)


def test_plan_with_astar_expert_labels_each_step_with_the_optimal_heading(sim, capsys):
    """The DQfD variant (--expert astar): the expert's headings at each state are those whose
    A* cost to go is least, so following any of them from the start reaches the goal in the
    A* optimum; and eval-plan --merge puts every policy in one Table 6."""
    from train import envs, eval_plan, plan, simenv

    env = simenv.make("QuadPlan-v0")
    obs, info = env.reset(seed=7)
    steps = 0
    first = plan.astar_expert(env, info)
    assert first.shape == (12,) and first.min() == info["astar_steps"]
    while True:
        costs = plan.astar_expert(env, info)
        a = int(np.flatnonzero(costs == costs.min())[-1])
        obs, r, term, trunc, info = env.step(a)
        steps += 1
        if term or trunc:
            break
    assert info["success"] and steps == info["astar_steps"]

    runs = sim / "runs-expert"
    tiny = ["--total-steps", "80", "--learning-starts", "20", "--batch-size", "4", "--log-every", "20", "--checkpoint-every", "80"]
    assert plan.main(["--run-root", str(runs), "--expert", "astar", "--expert-weight", "1.0", "--expert-act-start", "1.0", *tiny]) == 0
    ckpt = runs / "plan__d3rqn__s1" / "checkpoint.pt"
    assert eval_plan.main(["--policy", "astar", "--episodes", "2", "--out", str(sim / "m-astar")]) == 0
    capsys.readouterr()
    assert eval_plan.main(["--checkpoint", str(ckpt), "--episodes", "2", "--out", str(sim / "m-net"), "--merge", str(sim / "m-astar" / "results.json")]) == 0
    table = (sim / "m-net" / "table.md").read_text()
    assert "| A* | ours |" in table and "| D3RQN, mirror average + rules | ours |" in table


def test_plan_imitate_labels_windows_trains_resumes_and_feeds_eval_and_export(sim, capsys):
    """plan-imitate: noise-free expert flights take the A* optimum (one labelled state per
    step); windows follow the runtime rule (padded with the first map); a tiny run checkpoints,
    resumes where it stopped, and its checkpoint is what eval-plan and export read."""
    from train import eval_plan, export, plan_imitate

    ep = plan_imitate.label_episode((7, None, 0.0, 0, 40))
    env = plan_imitate.simenv.quadsim().PlanEnv(100, 4)
    env.reset(7)
    astar_steps = int(env.info()["astar_steps"])
    assert len(ep["costs"]) == astar_steps and ep["costs"][0].min() == astar_steps
    data = plan_imitate.Dataset()
    data.add([ep, plan_imitate.label_episode((8, None, 0.5, 1, 40))])
    x, opt = data.batch(np.array([0, 4, astar_steps]), 5)
    assert x.shape == (3, 5, 3, 120, 160) and opt.shape == (3, 5, 12)
    first = x[0, :, 2].reshape(5, -1)
    assert all(bool((first[t] == first[0]).all()) for t in range(5))  # window at state 0: 5 copies
    assert len({tuple(np.flatnonzero(x[1, t, 2].numpy())) for t in range(5)}) == 5  # 5 distinct positions
    assert bool((x[2, :, 0] != x[0, :, 0]).any())  # state astar_steps is the second map's first
    assert opt.any(dim=-1).all()

    runs = sim / "runs-imitate"
    tiny = ["--maps", "6", "--dagger-rounds", "1", "--dagger-maps", "3", "--val-every", "4", "--val-maps", "3",
            "--checkpoint-every", "4", "--batch-size", "4", "--workers", "1", "--threads", "1", "--run-root", str(runs), "--run-name", "pi"]
    assert plan_imitate.main([*tiny, "--updates", "8"]) == 0
    capsys.readouterr()
    assert plan_imitate.main([*tiny, "--updates", "12"]) == 0
    out = capsys.readouterr().out
    assert "resumed" in out and json.loads(out.strip().splitlines()[-1])["updates"] == 12
    ckpt = runs / "pi" / "checkpoint.pt"
    assert eval_plan.main(["--checkpoint", str(ckpt), "--episodes", "2", "--json", "--out", str(sim / "eval-pi")]) == 0
    assert set(json.loads(capsys.readouterr().out.strip().splitlines()[-1])) == {"sr30", "sr50", "sr100", "avg_steps", "astar_ratio"}
    assert export.main(["--init", "checkpoint", "--models", "planner", "--checkpoint", str(ckpt), "--out", str(sim / "exp-pi")]) == 0
    card = json.loads((sim / "exp-pi" / "planner.card.json").read_text())
    assert card["training"]["method"].startswith("imitation") and card["training"]["steps"] == 12

    # Fine-tuning (masked flights, mirror augmentation) starts from that checkpoint's weights and
    # its card says so, with the base run's steps and wall time.
    ft = [t if t != "pi" else "pi-ft" for t in tiny]
    assert plan_imitate.main([*ft, "--updates", "4", "--init-from", str(ckpt), "--mask", "--flip", "--dagger-seed-start", "100"]) == 0
    ft_ckpt = plan_imitate.load_checkpoint(runs / "pi-ft" / "checkpoint.pt")
    assert ft_ckpt["init"]["steps"] == 12 and ft_ckpt["init"]["wall_s"] > 0 and "fine-tuned" in ft_ckpt["method"]
    assert export.main(["--init", "checkpoint", "--models", "planner", "--checkpoint", str(runs / "pi-ft" / "checkpoint.pt"), "--out", str(sim / "exp-ft")]) == 0
    assert json.loads((sim / "exp-ft" / "planner.card.json").read_text())["training"]["fine_tuned_from"]["steps"] == 12

    # The same network in Rust (flightd plan, on its default backend) makes the same decisions on the same maps.
    flightd = Path(__file__).resolve().parents[2] / "target" / "release" / "flightd"
    if not flightd.exists():
        pytest.fail(f"needs {flightd}: run `bash scripts/test.sh` (it builds it)")
    torch_run = json.loads((sim / "eval-pi" / "results.json").read_text())
    assert eval_plan.main(["--policy", "flightd", "--model", str(sim / "exp-pi" / "planner.onnx"), "--flightd", str(flightd),
                           "--episodes", "2", "--out", str(sim / "eval-pi-rust")]) == 0
    rust_run = json.loads((sim / "eval-pi-rust" / "results.json").read_text())
    assert rust_run["final_px_per_map"] == torch_run["final_px_per_map"]
    assert rust_run["steps_per_map"] == torch_run["steps_per_map"] and rust_run["plan_ms_backend"] == eval_plan.flightd_plan_label(1)
    assert eval_plan.main(["--policy", "rrt", "--episodes", "2", "--out", str(sim / "eval-rrt"), "--vs", str(sim / "eval-pi" / "results.json")]) == 0
    assert (sim / "eval-rrt" / "vs.png").stat().st_size > 1000


def test_mirror_augmentation_matches_the_labels_of_the_mirrored_map(sim):
    """plan-imitate --flip mirrors a window and permutes its optimal set. The permutation must be
    what quadsim.heading_costs gives on the mirrored map (pixel i covers [i, i+1), so row r
    mirrors to 120 - r), or the augmentation teaches wrong headings. Ties at a pixel boundary
    may break differently, so at most 2 % of the states may disagree (3 % of full cost
    vectors differ somewhere, mostly in non-optimal headings)."""
    from train import plan_imitate as pi

    qs = pi.simenv.quadsim()
    data = pi.Dataset()
    data.add([pi.label_episode((s, None, 0.5, s, 40)) for s in range(20, 30)])
    ends = np.arange(len(data))
    x, opt = data.batch(ends, 5)
    both = type("Both", (), {"random": staticmethod(lambda n: np.zeros(n))})()  # every window gets both mirrors
    xf, optf = data.batch(ends, 5, both)
    assert bool((xf == x.flip(-1).flip(-2)).all())
    assert bool((optf == opt[..., pi.FLIP_ROWS][..., pi.FLIP_COLS]).all())
    agree = 0
    for i in ends:
        env = qs.PlanEnv(100, 4)
        env.reset(int(20 + data.state_map[i]))
        occ = np.ascontiguousarray(env.occupancy(), dtype=np.uint8)
        g = env.info()["goal_px"]
        cells = np.flatnonzero(x[i, -1, 2].numpy().reshape(-1))
        p = (float(np.mean(cells // 160)) + 0.5, float(np.mean(cells % 160)) + 0.5)  # the position disc's centre
        cost = lambda c: np.array([np.inf if v is None else v for v in c])  # noqa: E731
        here = cost(qs.heading_costs(occ, p, (g[0], g[1])))
        there = cost(qs.heading_costs(np.ascontiguousarray(occ[::-1, ::-1]), (120.0 - p[0], 160.0 - p[1]), (120.0 - g[0], 160.0 - g[1])))
        want = here[pi.FLIP_ROWS][pi.FLIP_COLS]
        agree += bool(np.array_equal(there == there.min(), want == want.min()))
    assert agree >= 0.98 * len(ends), f"only {agree} of {len(ends)} mirrored states keep the permuted optimal set"


def test_avoid_imitate_mirror_stores_the_flipped_images_features_with_left_and_right_swapped(sim):
    """--mirror: each training flight is stored twice, the second trajectory holding the features
    of the left-right flipped camera images and the expert values with +r and -r exchanged (the
    Rust test mirroring_the_world_left_right_swaps_the_values_of_opposite_yaw_rates shows that
    is what the expert says of the mirrored world). Validation flights are not mirrored."""
    import torch

    from train import avoid_imitate as ai
    from train import simenv
    from train.vision import load_frozen_encoder, preprocess

    assert ai.mirror_permutation().tolist() == [0, 2, 1, 4, 3]
    shipped = Path(__file__).resolve().parents[2] / "onnx-models" / "encoder.onnx"
    enc = load_frozen_encoder(shipped, 0)  # the shipped encoder (a random one barely tells a flip apart)
    assert enc.source == str(shipped)
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_frozen_encoder(sim / "missing-encoder.onnx", 0)
    env = simenv.make("QuadAvoid-v0", family="dense")
    obs0, _ = env.reset(seed=600_001)
    (r,) = ai.fly([env], [600_001], enc, None, np.random.default_rng(0), noise=0.3, mirror=True)
    assert r["mirror_features"].shape == r["features"].shape
    with torch.no_grad():
        want = enc.encoder(preprocess(np.ascontiguousarray(obs0[:, ::-1]))).numpy()[0]
    assert np.abs(r["mirror_features"][0].astype(np.float32) - want).max() < 2e-3  # float16 storage
    assert np.abs(r["mirror_features"][0].astype(np.float32) - r["features"][0].astype(np.float32)).max() > 1e-2
    data = ai.Dataset()
    data.add([r])
    n = r["decisions"]
    assert len(data) == 2 * n and data.traj_start[n] == n
    assert np.array_equal(data.values[n:], r["values"][:, [0, 2, 1, 4, 3]])
    assert np.array_equal(data.features[n:], r["mirror_features"])
    (v,) = ai.fly([env], [600_001], enc, None, np.random.default_rng(0), label=False, mirror=True)
    assert "mirror_features" not in v and "features" not in v


def test_avoid_imitate_labels_flights_trains_resumes_and_feeds_eval_and_export(sim, capsys):
    """avoid-imitate: the expert's flights carry one feature row and one value row per decision;
    windows are padded with the flight's first feature (the runtime rule); a tiny run resumes
    where it stopped; its checkpoint is what eval-avoid and export read; a baseline trains on
    the same states without flying."""
    from train import avoid_imitate as ai
    from train import eval_avoid, export, simenv
    from train.common import load_checkpoint
    from train.vision import load_frozen_encoder

    enc = load_frozen_encoder(None, 0)
    envs = [simenv.make("QuadAvoid-v0", family="forest")]
    recs = ai.fly(envs, [600_000], enc, None, np.random.default_rng(0))
    r = recs[0]
    assert r["features"].shape == (r["decisions"], 256) and r["values"].shape == (r["decisions"], 5)
    assert r["success"] and r["decisions"] == 50  # the noise-free expert on a seed the Rust test also flies
    data = ai.Dataset()
    data.add(recs + recs)
    x, ok = data.batch(np.array([0, 7, 50]), 0.1)
    assert x.shape == (3, 5, 256) and ok.shape == (3, 5, 5) and ok.any(dim=-1).all()
    assert all(bool((x[0, t] == x[0, 0]).all()) for t in range(5))  # window at a flight's first state: 5 copies
    assert bool((x[2, 0] == x[2, 4]).all()) and bool((x[2, 4] == x[0, 4]).all())  # second flight starts over

    runs = sim / "runs-avoid-imitate"
    tiny = ["--flights-per-round", "2", "--envs", "2", "--updates-per-round", "3", "--batch-size", "4", "--val-flights", "2",
            "--threads", "1", "--run-root", str(runs), "--run-name", "ai"]
    assert ai.main([*tiny, "--rounds", "1"]) == 0
    capsys.readouterr()
    assert ai.main([*tiny, "--rounds", "2"]) == 0
    out = capsys.readouterr().out
    last = json.loads(out.strip().splitlines()[-1])
    assert "resumed" in out and last["updates"] == 6 and last["states"] > 0
    ckpt = runs / "ai" / "checkpoint.pt"
    assert eval_avoid.main(["--checkpoint", str(ckpt), "--episodes", "2", "--json", "--out", str(sim / "eval-ai")]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 2
    # each flight's closest approach over every physics step (as the SITL log has it): a collision reaches the vehicle's ball
    lines = json.loads((sim / "eval-ai" / "results.json").read_text())["flights"]
    assert all(isinstance(f["min_obstacle_m"], float) and f["min_obstacle_m"] < 60.0 for f in lines)
    assert all(f["min_obstacle_m"] <= 0.30 for f in lines if f["collision"])  # ball radius 0.25 m
    assert export.main(["--init", "checkpoint", "--models", "avoid_policy", "--checkpoint", str(ckpt), "--out", str(sim / "exp-ai")]) == 0
    card = json.loads((sim / "exp-ai" / "avoid_policy.card.json").read_text())
    assert card["training"]["method"].startswith("imitation") and card["training"]["steps"] == 6
    assert ai.main(["--algo", "dqn", "--expert-data", str(runs / "ai" / "dataset.npz"), "--rounds", "1", "--updates-per-round", "4",
                    "--batch-size", "4", "--val-flights", "0", "--threads", "1", "--run-root", str(runs), "--run-name", "ai-dqn"]) == 0
    done = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert done["updates"] == 4 and done["states"] == last["states"] and done["fly_s"] == 0.0
    # its card names the run that flew its states and that run's wall time (part of its cost)
    assert export.main(["--init", "checkpoint", "--models", "avoid_policy", "--checkpoint", str(runs / "ai-dqn" / "checkpoint.pt"),
                        "--out", str(sim / "exp-ai-dqn")]) == 0
    src = json.loads((sim / "exp-ai-dqn" / "avoid_policy.card.json").read_text())["training"]["data_from"]
    assert src["run"] == "ai" and src["states"] == last["states"] and src["wall_s"] > 0
    assert "data_from" not in card["training"]  # the run that flew its own states has none
    assert eval_avoid.main(["--checkpoint", str(runs / "ai-dqn" / "checkpoint.pt"), "--episodes", "1", "--json", "--out", str(sim / "eval-ai-dqn")]) == 0
    capsys.readouterr()
    scored = json.loads((sim / "eval-ai-dqn" / "results.json").read_text())
    assert scored["data_h"] == pytest.approx(src["wall_s"] / 3600.0) and scored["training_h"] > 0
    # --init-from: a fine-tune starts from the checkpoint's policy weights (0 updates: unchanged)
    # and names it; another algorithm's checkpoint is refused, naming the fix
    fit = ["--expert-data", str(runs / "ai" / "dataset.npz"), "--rounds", "1", "--updates-per-round", "0", "--batch-size", "4",
           "--val-flights", "0", "--threads", "1", "--run-root", str(runs)]
    assert ai.main([*fit, "--init-from", str(ckpt), "--run-name", "ai-ft"]) == 0
    capsys.readouterr()
    ft, src_ck = load_checkpoint(runs / "ai-ft" / "checkpoint.pt"), load_checkpoint(ckpt)
    assert ft["init"]["run"] == "ai" and ft["init"]["steps"] == 6 and "fine-tuned" in ft["method"]
    assert all(bool((ft["model"][k] == v).all()) for k, v in src_ck["model"].items())
    with pytest.raises(ValueError, match="--init-from .* not an avoid_policy dqn"):
        ai.main([*fit, "--algo", "dqn", "--init-from", str(ckpt), "--run-name", "ai-ft-dqn"])
    # Features from one encoder, flown or fitted with another (here a random encoder of another
    # seed, as when --encoder-checkpoint is forgotten): refused, naming the fix.
    with pytest.raises(ValueError, match="--encoder-checkpoint"):
        ai.main(["--algo", "dqn", "--seed", "2", "--expert-data", str(runs / "ai" / "dataset.npz"), "--rounds", "1",
                 "--updates-per-round", "4", "--batch-size", "4", "--val-flights", "0", "--threads", "1",
                 "--run-root", str(runs), "--run-name", "ai-dqn-other-encoder"])
    # --expert-seen-frames: the visible-only expert labels the flight (its values are never below
    # the privileged ones, test_envs), and a negative count is refused before anything flies.
    (vis,) = ai.fly(envs, [600_000], enc, None, np.random.default_rng(0), seen_frames=1)
    assert vis["values"].shape == (vis["decisions"], 5) and vis["decisions"] > 0
    with pytest.raises(ValueError, match="--expert-seen-frames -1"):
        ai.main([*tiny[:-1], "ai-bad-seen", "--expert-seen-frames", "-1"])
    assert not (runs / "ai-bad-seen").exists()


def test_avoid_imitate_stopped_mid_round_resumes_to_the_same_states_and_weights(sim, monkeypatch):
    """A run stopped anywhere resumes to what the uninterrupted run gives: stopped during a
    round's updates (dataset.npz already holds that round's flights, the checkpoint does not),
    the flights after the checkpoint are dropped and flown again, not kept twice; with
    --flight-chunk, stopped between chunks, it flies only the rest of the round."""
    import torch

    from train import avoid_imitate as ai
    from train.common import load_checkpoint

    runs = sim / "runs-resume"
    base = ["--flights-per-round", "2", "--envs", "2", "--rounds", "2", "--updates-per-round", "2", "--batch-size", "4",
            "--val-flights", "0", "--threads", "1", "--run-root", str(runs)]

    class Stop(Exception):
        pass

    def stop_at(name: str, n: int):
        real, calls = getattr(ai, name), []

        def wrapped(*a, **k):
            calls.append(1)
            if len(calls) == n:
                raise Stop(f"{name} call {n}")
            return real(*a, **k)
        monkeypatch.setattr(ai, name, wrapped)
        return calls

    def result(name: str):
        d, ck = ai.Dataset.load(runs / name / "dataset.npz"), load_checkpoint(runs / name / "checkpoint.pt")
        return d, ck

    def same(a: str, b: str) -> None:
        (da, ca), (db, cb) = result(a), result(b)
        assert len(da) == len(db) and np.array_equal(da.features, db.features) and np.array_equal(da.values, db.values)
        assert np.array_equal(da.traj_start, db.traj_start) and ca["step"] == cb["step"] == 4
        assert all(torch.equal(ca["model"][k], cb["model"][k]) for k in ca["model"])

    for chunk, stop in (("0", ("set_cross_entropy", 4)), ("1", ("fly", 4))):
        # chunk 0: stopped in round 1's updates (call 4: rounds have 2 each); chunk 1: stopped before
        # round 1's second flight (call 4: one flight per call), after a mid-round checkpoint
        assert ai.main([*base, "--flight-chunk", chunk, "--run-name", f"whole-{chunk}"]) == 0
        calls = stop_at(*stop)
        with pytest.raises(Stop):
            ai.main([*base, "--flight-chunk", chunk, "--run-name", f"stopped-{chunk}"])
        assert len(calls) == 4
        monkeypatch.undo()
        _, ck = result(f"stopped-{chunk}")
        assert (ck["rounds_done"], ck["round_flights_done"]) == ((1, 0) if chunk == "0" else (1, 1))
        if chunk == "0":  # the dataset already holds round 1's flights, the checkpoint only round 0's
            assert len(ai.Dataset.load(runs / "stopped-0" / "dataset.npz")) > ck["states"]
        flown = stop_at("fly", 0)  # counts the calls, stops none
        assert ai.main([*base, "--flight-chunk", chunk, "--run-name", f"stopped-{chunk}"]) == 0
        assert len(flown) == 1  # chunk 0: round 1 flown again, whole; chunk 1: only its second flight
        monkeypatch.undo()
        same(f"whole-{chunk}", f"stopped-{chunk}")
    with pytest.raises(ValueError, match="--flight-chunk -1"):
        ai.main([*base, "--flight-chunk", "-1", "--run-name", "bad-chunk"])
    # a checkpoint whose flown states are lost (dataset.npz gone) is refused, naming the fix,
    # not silently trained again from nothing over that checkpoint
    (runs / "whole-1" / "dataset.npz").unlink()
    before = (runs / "whole-1" / "checkpoint.pt").read_bytes()
    with pytest.raises(FileNotFoundError, match="no dataset.npz beside it .*--no-resume"):
        ai.main([*base, "--flight-chunk", "1", "--run-name", "whole-1"])
    assert (runs / "whole-1" / "checkpoint.pt").read_bytes() == before
    d = ai.Dataset.load(runs / "whole-0" / "dataset.npz")
    with pytest.raises(ValueError, match="do not end a flight"):
        d.truncate(int(d.traj_start[-1]) + 1, runs / "whole-0" / "dataset.npz")


def test_encoder_refit_decision_target_caches_the_expert_flights_conv_outputs_and_fits_only_the_fc(sim, capsys):
    """encoder-refit --target decision: per decision of the expert's flights the cache holds the
    conv outputs of the camera image (as the encoder computes them) and of an augmented view,
    and the expert values; the fit keeps the shipped convs and changes the FC; the last flights
    are held out by flight; a hold-out that leaves nothing to fit is refused."""
    import torch

    from train import encoder_refit, simenv
    from train.common import load_checkpoint
    from train.vision import load_frozen_encoder, preprocess

    shipped = Path(__file__).resolve().parents[2] / "onnx-models" / "encoder.onnx"
    argv = ["--init", str(shipped), "--target", "decision", "--decision-flights", "3", "--holdout-flights", "1", "--steps", "20",
            "--batch-size", "8", "--lr", "1e-3", "--envs", "3", "--decision-seed-start", "600010", "--run-root", str(sim), "--run-name", "dec"]
    assert encoder_refit.main(argv) == 0
    ck = load_checkpoint(sim / "dec")
    enc = load_frozen_encoder(shipped, 0).encoder
    assert ck["kind"] == "encoder" and ck["init"]["checkpoint"] == str(shipped) and ck["init"]["card"].endswith("encoder.card.json")
    assert all(torch.equal(ck["model"][k], v) for k, v in enc.state_dict().items() if k.startswith("convs."))
    assert not torch.equal(ck["model"]["fc.weight"], enc.state_dict()["fc.weight"])
    assert ck["seeds"] == [600010, 600012] and ck["aux_head"]["4.weight"].shape == (5, 256)
    assert "eq. 8" in ck["method"] and "label-set cross-entropy" in ck["method"]  # what the exported card will state
    cache = np.load(sim / "dec" / "conv_cache.npz")
    env = simenv.make("QuadAvoid-v0", family="forest")  # flight 0 of 3 is slot 0: forest
    obs, _ = env.reset(seed=600010)
    with torch.no_grad():
        want = torch.flatten(enc.convs(preprocess(obs)), 1).numpy()[0]
    assert np.abs(cache["clean"][0].astype(np.float32) - want).max() < 2e-2 * max(1.0, float(want.max()))  # float16 storage
    assert np.abs(cache["aug"][0].astype(np.float32) - cache["clean"][0].astype(np.float32)).max() > 1e-2
    assert np.allclose(cache["values"][0], env.unwrapped.expert_values())
    n_held = int((cache["flight"] == 2).sum())
    assert ck["evaluation"]["after"]["holdout_states"] == n_held > 0 and 0.0 <= ck["evaluation"]["after"]["holdout_agree"] <= 1.0
    assert load_frozen_encoder(sim / "dec" / "checkpoint.pt", 1)(obs).shape == (256,)
    # A second fit reuses the cache, and its wall time still counts the flights that built it.
    assert encoder_refit.main(argv) == 0
    ck2 = load_checkpoint(sim / "dec")
    assert ck2["cache_built_s"] == ck["cache_built_s"] > 0 and ck2["wall_s"] > ck2["cache_built_s"]
    assert torch.equal(ck2["model"]["fc.weight"], ck["model"]["fc.weight"])
    with pytest.raises(ValueError, match="--holdout-flights 3"):
        encoder_refit.main([*argv[:6], "--holdout-flights", "3", "--run-root", str(sim)])
    # avoid-imitate --decision-cache: the cached flights become training states, their features the
    # refitted encoder's features of the flown image; another encoder is refused, naming the fix.
    from train import avoid_imitate as ai

    fit = ["--decision-cache", str(sim / "dec"), "--rounds", "1", "--updates-per-round", "2", "--batch-size", "4",
           "--val-flights", "0", "--threads", "1", "--run-root", str(sim)]
    assert ai.main([*fit, "--encoder-checkpoint", str(sim / "dec" / "checkpoint.pt"), "--run-name", "ai-cache"]) == 0
    pol = load_checkpoint(sim / "ai-cache" / "checkpoint.pt")
    assert pol["states"] == len(cache["values"]) and pol["decision_cache"]["flights"] == 3
    assert pol["decision_cache"]["seed_start"] == 600010 and pol["decision_cache"]["built_s"] == ck["cache_built_s"]
    # round 0 flew nothing and still saved what it trained on, so a second round resumes from it
    saved = ai.Dataset.load(sim / "ai-cache" / "dataset.npz")
    assert len(saved) == pol["states"]
    # a run from before that save (checkpoint, no dataset.npz) resumes too: the cache is read again
    (sim / "ai-cache" / "dataset.npz").unlink()
    more = [*fit[:2], "--rounds", "2", *fit[4:], "--flights-per-round", "1", "--envs", "1",
            "--encoder-checkpoint", str(sim / "dec" / "checkpoint.pt"), "--run-name", "ai-cache"]
    capsys.readouterr()
    assert ai.main(more) == 0
    out = capsys.readouterr().out
    assert "built again from the given data" in out and "resumed" in out and "after round 1, update 2" in out
    pol2, grown = load_checkpoint(sim / "ai-cache" / "checkpoint.pt"), ai.Dataset.load(sim / "ai-cache" / "dataset.npz")
    assert (pol2["rounds_done"], pol2["step"]) == (2, 4) and len(grown) == pol2["states"] > len(saved)
    assert np.array_equal(grown.features[:len(saved)], saved.features) and np.array_equal(grown.values[:len(saved)], saved.values)
    data = ai.Dataset()
    ai.add_decision_cache(data, sim / "dec", load_frozen_encoder(sim / "dec" / "checkpoint.pt", 1))
    first = load_frozen_encoder(sim / "dec" / "checkpoint.pt", 1)(obs)
    assert np.abs(data.features[0].astype(np.float32) - first).max() < 2e-2 and np.array_equal(data.values, cache["values"])
    assert data.traj_start[-1] == len(data) - n_held  # the last flight starts its own windows
    with pytest.raises(ValueError, match="--encoder-checkpoint .*dec/checkpoint.pt"):
        ai.main([*fit, "--encoder-checkpoint", str(shipped), "--run-name", "ai-cache-other"])


def test_encoder_refit_train_convs_caches_the_frozen_prefix_and_fits_the_last_convs_with_the_fc(sim):
    """encoder-refit --train-convs 1: the cache holds the output of the frozen convs before the
    last one, the fit changes that last conv and the FC and keeps every earlier conv, and
    avoid-imitate's --decision-cache features are the refitted encoder's features of the flown
    image. Out-of-range K and K with the scan target are refused, naming the option."""
    import torch

    from train import avoid_imitate as ai
    from train import encoder_refit, simenv
    from train.common import load_checkpoint
    from train.vision import load_frozen_encoder, preprocess

    shipped = Path(__file__).resolve().parents[2] / "onnx-models" / "encoder.onnx"
    argv = ["--init", str(shipped), "--target", "decision", "--train-convs", "1", "--decision-flights", "3", "--holdout-flights", "1",
            "--steps", "20", "--batch-size", "8", "--lr", "1e-3", "--envs", "3", "--decision-seed-start", "600010",
            "--run-root", str(sim), "--run-name", "dec-tc1"]
    assert encoder_refit.main(argv) == 0
    ck = load_checkpoint(sim / "dec-tc1")
    enc = load_frozen_encoder(shipped, 0).encoder
    old = enc.state_dict()
    assert all(torch.equal(ck["model"][k], v) for k, v in old.items() if k.startswith("convs.") and int(k.split(".")[1]) < 18)
    assert not torch.equal(ck["model"]["convs.18.weight"], old["convs.18.weight"])
    assert not torch.equal(ck["model"]["fc.weight"], old["fc.weight"])
    assert "last 1 conv layers" in ck["method"]
    cache = np.load(sim / "dec-tc1" / "conv_cache.npz")
    assert int(cache["conv_from"]) == 18 and tuple(cache["conv_shape"]) == (128, 8, 10) and cache["clean"].shape[1] == 10240
    env = simenv.make("QuadAvoid-v0", family="forest")
    obs, _ = env.reset(seed=600010)
    with torch.no_grad():
        want = torch.flatten(enc.convs[:18](preprocess(obs)), 1).numpy()[0]
    assert np.abs(cache["clean"][0].astype(np.float32) - want).max() < 2e-2 * max(1.0, float(want.max()))
    refit = load_frozen_encoder(sim / "dec-tc1" / "checkpoint.pt", 1)
    data = ai.Dataset()
    ai.add_decision_cache(data, sim / "dec-tc1", refit)
    assert np.abs(data.features[0].astype(np.float32) - refit(obs)).max() < 2e-2 and np.array_equal(data.values, cache["values"])
    # A refit started from this refit has the same frozen convs before the cut (only conv 10 and
    # the FC changed), so it reuses the cache; at another cut the frozen convs differ: rebuilt.
    import shutil

    path = sim / "dec-tc1" / "conv_cache.npz"
    stamp = path.stat().st_mtime_ns
    again = [*argv[:-2], "--init", str(sim / "dec-tc1" / "checkpoint.pt"), "--cache", str(path), "--run-name", "dec-tc1-again"]
    assert encoder_refit.main(again) == 0
    assert path.stat().st_mtime_ns == stamp and load_checkpoint(sim / "dec-tc1-again")["cache_built_s"] == ck["cache_built_s"]
    import copy

    # --precision bf16: the fit runs the fitted convs under bfloat16 autocast and stores fp32
    # weights; on cached rows its features and its gradient of the fitted conv follow fp32's.
    bf16 = [*argv[:-2], "--precision", "bf16", "--cache", str(path), "--run-name", "dec-tc1-bf16"]
    assert encoder_refit.main(bf16) == 0
    ck16 = load_checkpoint(sim / "dec-tc1-bf16")
    assert ck16["config"]["precision"] == "bf16" and ck16["model"]["convs.18.weight"].dtype == torch.float32
    assert not torch.equal(ck16["model"]["convs.18.weight"], old["convs.18.weight"])
    rows, w = torch.from_numpy(cache["clean"][:8]).float(), torch.randn(8, 256, generator=torch.Generator().manual_seed(0))
    got = {}
    for on in (False, True):
        tail, fc = copy.deepcopy(refit.encoder.convs[18:]).requires_grad_(True), refit.encoder.fc
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=on):
            z = encoder_refit.cached_features(tail, fc, rows, tuple(cache["conv_shape"]))
        (z * w).sum().backward()
        got[on] = (z.detach(), tail[0].weight.grad.flatten().clone())
    assert got[True][0].dtype == torch.float32 and (got[True][0] - got[False][0]).abs().max() < 2e-2
    assert float(torch.nn.functional.cosine_similarity(got[True][1], got[False][1], dim=0)) > 0.95
    other = sim / "other_cache.npz"
    shutil.copy(path, other)
    assert encoder_refit.main([*again[:-2], "--train-convs", "0", "--cache", str(other), "--run-name", "dec-tc0-again"]) == 0
    assert "conv_from" not in np.load(other).files and load_checkpoint(sim / "dec-tc0-again")["cache_built_s"] != ck["cache_built_s"]
    with pytest.raises(ValueError, match="--train-convs 11: give 0..10"):
        encoder_refit.main([*argv[:4], "--train-convs", "11", "--run-root", str(sim), "--run-name", "dec-tc-bad"])
    with pytest.raises(ValueError, match="--train-convs 1: only with --target decision"):
        encoder_refit.main(["--init", str(shipped), "--train-convs", "1", "--run-root", str(sim), "--run-name", "dec-tc-scan"])


def test_eval_avoid_fence_guard_changes_only_the_flights_it_overrides(sim):
    """--fence-margin-m flies the shipped models through nav_core's fence guard: a flight where
    the guard never overrides the policy is the unguarded flight exactly, the overrides are
    counted per flight, and bad guard settings or a policy without Q values are refused by name."""
    from train import eval_avoid

    models = Path(__file__).resolve().parents[2] / "onnx-models"
    base = dict(onnx=models, episodes=3, seed_start=900_100, families="dense,urban,forest")
    plain = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(**base, out=sim / "fence-off"))
    fenced = eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(**base, fence_margin_m=3.0, out=sim / "fence-on"))
    assert plain["fence_guard"] is None and fenced["policy"].endswith("+ fence guard")
    overrides = [f["fence_overrides"] for f in fenced["flights"]]
    assert fenced["fence_guard"]["overridden_decisions"] == sum(overrides)
    # 900,101 (urban) flies towards the boundary: the guard acts there
    assert overrides[1] > 0, overrides
    for p, f in zip(plain["flights"], fenced["flights"]):
        if f["fence_overrides"] == 0:
            assert {k: v for k, v in f.items() if k != "fence_overrides"} == p
        else:
            assert f["decisions"] != p["decisions"] or f.get("min_obstacle_m") != p.get("min_obstacle_m")
    with pytest.raises(ValueError, match="margin_m"):
        eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(**base, fence_margin_m=-1.0, out=sim / "fence-bad"))
    with pytest.raises(ValueError, match="--fence-margin-m needs a policy with Q values"):
        eval_avoid.evaluate(eval_avoid.EvalAvoidConfig(policy="straight", episodes=1, fence_margin_m=3.0, out=sim / "fence-straight"))


def test_fence_guard_binding_matches_the_boundary_and_refuses_bad_input(sim):
    """The env's fence is the walls' inner faces; quadsim.FenceGuard gives a clearance per action and
    names what is wrong with a bad fence or Q vector."""
    import quadsim

    env = quadsim.AvoidEnv("forest")
    env.reset(900_103)
    fence = env.fence()
    assert fence == (-39.5, 39.5, -39.5, 39.5)
    g = quadsim.FenceGuard(fence, 3.0)
    clear = g.clearances_m(env.kinematics())
    n, e = env.kinematics()[:2]
    assert len(clear) == 5 and all(c <= min(n + 39.5, 39.5 - n, e + 39.5, 39.5 - e) + 1e-4 for c in clear)
    with pytest.raises(ValueError, match="enclose nothing"):
        quadsim.FenceGuard((1.0, 1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="5 actions"):
        g.choose([1.0, 2.0], env.kinematics())


def test_depth_scan_equals_the_numpy_band_minimum_of_the_full_depth_image(quadsim_required):
    """The pipeline's perfect-perception observation is computed in Rust from the band's depth alone;
    it must be the very scan the numpy reduction of the whole depth image gives, value for value,
    along flights (a drifted band or cap would make the distillation target another quantity)."""
    import quadsim

    from train.avoid_pipeline import scan as scanlib

    env, ref = quadsim.AvoidEnv(None), quadsim.AvoidEnv(None)
    rng = np.random.default_rng(3)
    compared = near = 0
    for seed in (500_000, 500_001, 500_002):
        z = env.reset_scan(seed)
        ref.reset(seed)
        for _ in range(20):
            want = scanlib.scan_from_depth(ref.depth())
            assert np.array_equal(z, want) and np.array_equal(scanlib.scan(ref), want)
            compared += 1
            near += int(want.min() < 1.0)
            a = int(rng.integers(5))
            z, r, term, trunc = env.step_scan(a)
            _, r2, term2, trunc2, _ = ref.step(a)
            assert (r, term, trunc) == (r2, term2, trunc2)
            if term or trunc:
                break
    assert compared >= 20 and near >= 10  # obstacles were in the band's range, not only open sky


def test_avoid_batch_flies_each_slot_as_a_single_env_flies_its_seed(quadsim_required):
    """AvoidBatch (Rust threads) gives each slot what AvoidEnv gives the same seed and actions: scans,
    rewards, ends; the teacher's batched values equal the single env's; an ended slot refuses to step
    until reset; bad arguments are errors naming them."""
    import quadsim

    n = 4
    batch = quadsim.AvoidBatch(n, threads=2)
    seeds = [500_100 + k for k in range(n)]
    scans = batch.reset(seeds)
    singles = [quadsim.AvoidEnv(None) for _ in range(n)]
    for e, s, z in zip(singles, seeds, scans):
        assert np.array_equal(e.reset_scan(s), z)
    rng = np.random.default_rng(0)
    for _ in range(8):
        v = batch.expert_values(margin_m=0.5, seen_frames=1)
        acts = rng.integers(0, 5, n).tolist()
        scans, r, term, trunc, _ = batch.step(acts)
        for k, e in enumerate(singles):
            assert np.array_equal(v[k], np.asarray(e.expert_values(margin_m=0.5, seen_frames=1), np.float32))
            z, rk, tk, trk = e.step_scan(acts[k])
            assert np.array_equal(scans[k], z) and (float(r[k]), bool(term[k]), bool(trunc[k])) == (rk, tk, trk)
        done = [k for k in range(n) if term[k] or trunc[k]]
        if done:
            with pytest.raises(ValueError, match="reset it with a new seed"):
                batch.step([0] * n)
            fresh = batch.reset([600_000 + k for k in done], done)
            for k in done:
                assert np.array_equal(singles[k].reset_scan(600_000 + k), fresh[k])
    with pytest.raises(ValueError, match="actions has 2 entries; expected 4"):
        batch.step([0, 0])
    with pytest.raises(ValueError, match="a batch of 0 slots"):
        quadsim.AvoidBatch(0)


def test_batched_greedy_flights_equal_single_env_flights_in_quadsim(quadsim_required):
    """flying.fly_batched (AvoidBatch, one batched forward pass per decision, slots refilled) flies
    each seed exactly as flying.fly (one AvoidEnv per worker, one window at a time) does: the same
    actions and outcome per seed, so the RL curve and avoid-compare can use the fast path."""
    import torch

    from train.avoid_pipeline import flying
    from train.avoid_pipeline import scan as scanlib

    torch.manual_seed(3)
    net = scanlib.ConvStudent().eval()
    seeds = list(range(900_100, 900_108))
    _, _, want = flying.fly(seeds, net, flying.Teacher(), workers=1, label=False)
    got = flying.fly_batched(seeds, net, threads=2, n_envs=3)
    assert [(r["seed"], r["family"], r["success"], r["actions"]) for r in got] == [(r["seed"], r["family"], r["success"], r["actions"]) for r in want]
    assert len({tuple(r["actions"]) for r in want}) > 1  # the flights differ (the net reacts to what it sees)
