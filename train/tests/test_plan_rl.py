"""``python -m train plan-rl`` (Algorithm 1 fine-tuning of the planner) and its pieces.

Why: the RL stage acts with a cached-feature form of the mirror-averaged planner, mirrors replay
windows, and rescales the imitation scores to returns before TD learning. Each of these can be
silently wrong (a wrong heading permutation trains the net toward the wrong heading, a wrong view
order flies another policy than ``flightd plan``), so each is checked against the plain form.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch


def _net(seed: int = 0):
    from train import networks

    torch.manual_seed(seed)
    return networks.make_planner_net("d3rqn").eval()


def test_mirror_actor_scores_equal_the_mirror_average_on_full_windows(quadsim_required):
    from train import networks, plan_rl, simenv

    net = _net()
    qs = simenv.quadsim()
    envs = [qs.PlanEnv() for _ in range(3)]
    first = [np.asarray(e.reset(40_000 + i), np.float32) for i, e in enumerate(envs)]
    actor = plan_rl.MirrorActor(net, 3)
    actor.reset(range(3), np.stack(first))
    seqs = [[o] for o in first]
    mirror = networks.MirrorAveraged(net).eval()
    for step in range(7):  # past the window's fill, so every position of the window is checked
        full = np.stack([np.stack(([s[0]] * 5 + s)[-5:]) for s in seqs])
        with torch.no_grad():
            want = mirror(torch.from_numpy(full)).numpy()
        np.testing.assert_allclose(actor.scores(range(3)), want, atol=1e-5, rtol=0)
        new = [np.asarray(e.step(step % 12)[0], np.float32) for e in envs]
        for s, o in zip(seqs, new):
            s.append(o)
        actor.push(range(3), np.stack(new))
    # a reset slot starts a fresh window; the others keep theirs
    fresh = np.asarray(envs[1].reset(50_000), np.float32)
    actor.reset([1], fresh[None])
    seqs[1] = [fresh]
    full = np.stack([np.stack(([s[0]] * 5 + s)[-5:]) for s in seqs])
    with torch.no_grad():
        np.testing.assert_allclose(actor.scores(range(3)), mirror(torch.from_numpy(full)).numpy(), atol=1e-5, rtol=0)


def test_flip_batch_mirrors_windows_actions_and_labels_together(quadsim_required):
    """A mirrored transition is the transition of the mirrored map: stepping the mirrored heading
    from the mirrored position lands on the mirrored next position."""
    from train import plan_rl, simenv, spec
    from train.replay import Batch

    qs = simenv.quadsim()
    env = qs.PlanEnv()
    obs0 = np.asarray(env.reset(40_123), np.float32)
    occ = np.ascontiguousarray(env.occupancy(), np.uint8)
    info = env.info()
    costs = qs.heading_costs(occ, tuple(map(float, info["position_px"])), tuple(map(float, info["goal_px"])))
    a = int(next(k for k, c in enumerate(costs) if c is not None))  # a heading that does not collide
    obs1 = np.asarray(env.step(a)[0], np.float32)
    expert = np.zeros((1, 2 * spec.PLAN_N_ACTIONS), bool)  # plan-rl's two blocks: optimal, collided
    expert[0, a] = expert[0, spec.PLAN_N_ACTIONS + a] = True
    win0, win1 = np.stack([obs0] * 5)[None], np.stack([obs0] * 4 + [obs1])[None]
    batch = Batch(win0, win1, np.array([a]), np.zeros(1, np.float32), np.zeros(1, bool), expert)
    views = {"none": lambda m: m, "rows": lambda m: m[::-1], "cols": lambda m: m[:, ::-1], "both": lambda m: m[::-1, ::-1]}
    seen = set()
    for seed in range(40):
        got = plan_rl.flip_batch(batch, np.random.default_rng(seed))
        view = next(k for k, f in views.items() if np.array_equal(got.obs[0, 0], np.stack([f(c) for c in obs0])))
        seen.add(view)
        np.testing.assert_array_equal(got.next_obs[0, -1], np.stack([views[view](c) for c in obs1]))
        np.testing.assert_array_equal(got.next_obs[0, :-1], got.obs[0, 1:])
        # the position disc moves by the mirrored action's heading step
        moved = np.argwhere(got.next_obs[0, -1, 2] > 0.5).mean(0) - np.argwhere(got.obs[0, -1, 2] > 0.5).mean(0)
        _, d_row, d_col = spec.PLAN_HEADINGS[int(got.actions[0])]
        assert np.allclose(moved, (d_row, d_col), atol=1.0), (view, moved, (d_row, d_col))
        n = spec.PLAN_N_ACTIONS
        assert got.expert[0, got.actions[0]] and got.expert[0, n + got.actions[0]] and got.expert.sum() == 2  # both blocks move together
    assert seen == set(views)  # the flips are drawn, not fixed
    # mirroring twice with the same draws is the identity
    twice = plan_rl.flip_batch(plan_rl.flip_batch(batch, np.random.default_rng(7)), np.random.default_rng(7))
    np.testing.assert_array_equal(twice.obs, batch.obs)
    np.testing.assert_array_equal(twice.actions, batch.actions)


def test_calibrate_scales_the_advantages_sets_the_value_to_the_mean_return_and_keeps_every_greedy_choice():
    from train import plan_rl
    from train.dqn import discounted_returns

    net = _net(3)
    rng = np.random.default_rng(0)
    flights = []
    for k in range(4):
        f = plan_rl._Flight(k, rng.random((3, 120, 160)).astype(np.float32))
        for t in range(6):
            f.obs.append(rng.random((3, 120, 160)).astype(np.float32))
            f.actions.append(int(rng.integers(12)))
            f.rewards.append(-0.1)
            f.terminated.append(t == 5)
        f.rewards[-1] = 1.0
        flights.append(f)
    wins = torch.from_numpy(np.concatenate([f.windows() for f in flights]))
    acts = torch.tensor([a for f in flights for a in f.actions])[:, None]
    with torch.no_grad():
        before = net(wins)
    got = plan_rl.calibrate(net, flights, 0.9, 0.25)
    with torch.no_grad():
        after = net(wins)
    assert got["applied"] and got["steps"] == 24
    # per state the scores move by one constant and shrink by the factor: the same ranking
    gaps_before = before - before.mean(1, keepdim=True)
    gaps_after = after - after.mean(1, keepdim=True)
    torch.testing.assert_close(gaps_after, 0.25 * gaps_before, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(after.argmax(1), before.argmax(1))
    # the value stream is one constant now: the mean Q of the actions flown is the mean return
    returns = np.concatenate([discounted_returns(f.rewards, 0.9) for f in flights])
    assert float(after.gather(1, acts).mean()) == pytest.approx(float(returns.mean()), abs=1e-4)
    # a flight cut off by the step limit has no known return: nothing is fitted
    for f in flights:
        f.terminated[-1] = False
    assert plan_rl.calibrate(_net(3), flights, 0.9, 0.25) == {"applied": False, "steps": 0}


def test_plan_rl_refuses_held_out_maps_and_overlapping_validation():
    from train import plan_rl

    with pytest.raises(ValueError, match="held-out"):
        plan_rl.check_seeds(plan_rl.PlanRlRecipe(seed_start=999_990))
    with pytest.raises(ValueError, match="overlap the validation"):
        plan_rl.check_seeds(plan_rl.PlanRlRecipe(seed_start=899_000, decisions=2_000))
    plan_rl.check_seeds(plan_rl.PlanRlRecipe())


def test_plan_rl_entry_point_fine_tunes_writes_its_curve_and_resumes(tmp_path, capsys, quadsim_required):
    from train.__main__ import main
    from train.common import load_checkpoint, save_checkpoint

    start = tmp_path / "start.pt"
    save_checkpoint(start, {"kind": "planner", "algo": "d3rqn", "model": _net(5).state_dict(), "run_name": "start", "step": 0})
    argv = ["plan-rl", "--init-from", str(start), "--decisions", "24", "--n-envs", "4", "--max-steps", "6", "--learning-starts", "8",
            "--train-every", "4", "--batch-size", "2", "--val-every", "2", "--val-maps", "2", "--checkpoint-every", "1", "--threads", "1",
            "--run-root", str(tmp_path / "runs"), "--run-name", "r"]
    assert main(argv) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert got["decisions"] == 24 and got["updates"] == 4 and got["episodes"] > 0
    assert got["env_decisions_per_s"] > 0 and got["updates_per_s"] > 0
    run = tmp_path / "runs" / "r"
    rows = (run / "curve.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "2", "4"]
    assert (run / "curve.png").stat().st_size > 0 and (run / "last.pt").exists()
    ck = load_checkpoint(run / "checkpoint.pt")
    assert ck["kind"] == "planner" and ck["step"] == 4 and ck["init"]["checkpoint"] == str(start)
    # a finished run continues as done: no further decisions or updates
    assert main(argv) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again == got
    assert load_checkpoint(run / "checkpoint.pt")["model"].keys() == ck["model"].keys()
    # the finished checkpoint's model (what export and eval-plan read) is the selected point's weights
    assert got["selected_updates"] == ck["best"]["updates"]
    assert all(torch.equal(ck["model"][k], v) for k, v in ck["best"]["state"].items())


def test_plan_rl_without_start_weights_names_the_fix(tmp_path, capsys):
    from train.__main__ import main

    assert main(["plan-rl", "--run-root", str(tmp_path)]) == 2
    assert "--init-from" in capsys.readouterr().err


def test_state_labels_flag_exactly_the_headings_whose_step_collides(quadsim_required):
    from train import plan_rl, simenv, spec

    qs = simenv.quadsim()
    n = spec.PLAN_N_ACTIONS
    flagged = 0
    for seed in range(40_000, 40_030):
        env = qs.PlanEnv()
        env.reset(seed)
        taken: list[int] = []
        for _ in range(3):  # a few states per map, along an optimal path
            labels = plan_rl.state_labels(qs, env, env.info(), optimal=True, collided=True)
            assert labels[:n].any()  # a map always has a way to the goal
            assert not (labels[:n] & labels[n:]).any()  # an optimal heading never collides
            for k in range(n):  # the env itself, replayed to this state: a flagged heading collides, no other does
                probe = qs.PlanEnv()
                probe.reset(seed)
                for a in taken:
                    probe.step(a)
                _, r, term, _, info = probe.step(k)
                assert labels[n + k] == (term and not info["success"]), (seed, taken, k)
            flagged += int(labels[n:].sum())
            taken.append(int(np.flatnonzero(labels[:n])[0]))
            if env.step(taken[-1])[2]:
                break
    assert flagged > 0  # some visited states are next to an obstacle or the map's edge
    only_optimal = plan_rl.state_labels(qs, env, env.info(), optimal=True, collided=False)
    assert not only_optimal[n:].any()


def test_heading_outcomes_agree_with_the_env_step(quadsim_required):
    """The collision flags are the env's own step: a heading flagged "collided" ends the flight with -10."""
    from train import simenv, spec

    qs = simenv.quadsim()
    seen = set()
    for seed in range(40_000, 40_020):
        env = qs.PlanEnv()
        env.reset(seed)
        info = env.info()
        occ = np.ascontiguousarray(env.occupancy(), np.uint8)
        outcomes = qs.heading_outcomes(occ, tuple(map(float, info["position_px"])), tuple(map(float, info["goal_px"])))
        for k in range(spec.PLAN_N_ACTIONS):
            probe = qs.PlanEnv()
            probe.reset(seed)
            _, r, term, _, step_info = probe.step(k)
            want = "reached" if step_info["success"] else ("collided" if term else "moved")
            assert outcomes[k] == want, (seed, k)
            if want == "collided":
                assert r == -10.0
            seen.add(want)
    assert "moved" in seen


def test_collide_loss_pulls_only_the_flagged_headings_to_the_collision_reward():
    from train import plan_rl

    q = torch.zeros(2, 12, requires_grad=True)
    flags = torch.zeros(2, 12, dtype=torch.bool)
    flags[0, 3] = flags[1, 7] = True
    loss = plan_rl.collide_loss(q, flags, -1.0)
    loss.backward()
    assert loss.item() == pytest.approx(0.5)  # huber of a unit error
    assert (q.grad[flags] > 0).all() and (q.grad[~flags] == 0).all()  # descent lowers the flagged Q only
    assert plan_rl.collide_loss(q, torch.zeros_like(flags), -1.0).item() == 0.0
