"""Unit checks of the training pieces on synthetic data: the config parser, the episodic replay's
windows (what Omega_t and Omega_{t+1} contain), the double-DQN target of eq. 5, the contrastive
loss of eq. 8 and the augmentations of 3.3.1."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
import torch

from train import config, networks
from train.dqn import DoubleDQN, epsilon_at
from train.replay import Batch, DeltaCodec, EpisodeReplay, FeatureCodec, Window, window_indices
from train.vision import augment_batch, augmentation, contrastive_loss, dif, preprocess


@dataclass
class _Cfg:
    seed: int = 1
    """the seed"""
    lr: float = 5e-5
    """learning rate"""
    algo: Literal["dqn", "d3rqn"] = "d3rqn"
    """which"""
    path: Path | None = None
    """where"""
    resume: bool = True
    """resume?"""


def test_config_parses_typed_flags_with_field_docstrings_as_help():
    cfg = config.parse(_Cfg, ["--seed", "3", "--lr", "1e-3", "--algo", "dqn", "--path", "/x", "--no-resume"])
    assert cfg == _Cfg(3, 1e-3, "dqn", Path("/x"), False)
    assert config.parse(_Cfg, []) == _Cfg()
    assert config.parse(_Cfg, ["--path", "none"]).path is None
    assert "learning rate" in config.build_parser(_Cfg).format_help()
    with pytest.raises(SystemExit):
        config.parse(_Cfg, ["--algo", "ppo"])


def test_window_indices_repeat_the_first_observation():
    assert window_indices(np.array([0]), 5).tolist() == [[0, 0, 0, 0, 0, 1]]
    assert window_indices(np.array([6]), 5).tolist() == [[2, 3, 4, 5, 6, 7]]


def test_replay_windows_are_omega_t_and_omega_t_plus_1():
    replay = EpisodeReplay(capacity=100, window=5, codec=FeatureCodec())
    obs = np.arange(8, dtype=np.float32)[:, None].repeat(3, 1)  # obs k has value k
    replay.push(obs, actions=list(range(7)), rewards=np.arange(7) * 10.0, terminated=[False] * 6 + [True])
    batch = replay.sample(64, np.random.default_rng(0))
    for o, n, a, r, d in zip(batch.obs, batch.next_obs, batch.actions, batch.rewards, batch.terminated):
        t = int(a)  # action t was taken at step t in this episode
        assert o[:, 0].tolist() == [max(t + k, 0) for k in range(-4, 1)]
        assert n[:, 0].tolist() == [max(t + k, 0) for k in range(-3, 2)]
        assert r == 10.0 * t and d == (t == 6)


def test_replay_is_fifo_by_transitions_and_window_matches_acting():
    replay = EpisodeReplay(capacity=10, window=5, codec=FeatureCodec())
    for _ in range(4):
        replay.push(np.zeros((5, 2)), [0] * 4, [0.0] * 4, [False] * 4)
    assert len(replay) == 8 and len(replay.episodes) == 2
    w = Window(5)
    w.reset(np.array([1.0]))
    w.push(np.array([2.0]))
    assert w.array()[:, 0].tolist() == [1, 1, 1, 1, 2]


def test_delta_codec_reconstructs_planner_maps():
    rng = np.random.default_rng(0)
    base = (rng.random((3, 120, 160)) > 0.9).astype(np.float32)
    frames = np.stack([base] * 6)
    for k in range(6):
        frames[k, 2, 10 + k, 20:25] = 1.0
    codec = DeltaCodec()
    stored = codec.encode(frames)
    assert np.array_equal(codec.decode(stored, np.array([5, 0, 3])), frames[[5, 0, 3]])
    assert codec.nbytes(stored) < frames.nbytes / 20


def test_double_dqn_target_uses_online_argmax_and_target_values():
    torch.manual_seed(0)
    learner = DoubleDQN(networks.make_avoid_net("d3rqn"), lr=5e-5, gamma=0.99, target_update=400, max_grad_norm=10)
    with torch.no_grad():
        for p in learner.target.parameters():
            p.add_(0.1 * torch.randn_like(p))
    rng = np.random.default_rng(0)
    batch = Batch(
        obs=rng.random((4, 5, 256), dtype=np.float32),
        next_obs=rng.random((4, 5, 256), dtype=np.float32),
        actions=np.array([0, 1, 2, 3]),
        rewards=np.array([1.0, -1.0, 0.5, 2.0], np.float32),
        terminated=np.array([False, True, False, False]),
    )
    nxt = torch.as_tensor(batch.next_obs)
    with torch.no_grad():
        pick = learner.online(nxt).argmax(-1)
        want = torch.as_tensor(batch.rewards) + 0.99 * learner.target(nxt)[torch.arange(4), pick] * torch.tensor([1.0, 0.0, 1.0, 1.0])
    assert torch.allclose(learner.td_target(batch), want, atol=1e-6)
    stats = learner.update(batch)
    assert math.isfinite(stats.loss) and learner.updates == 1


def test_target_network_syncs_every_target_update_steps():
    torch.manual_seed(0)
    learner = DoubleDQN(networks.make_avoid_net("dqn"), lr=1e-3, gamma=0.99, target_update=2, max_grad_norm=10)
    rng = np.random.default_rng(0)
    batch = Batch(rng.random((8, 5, 256), dtype=np.float32), rng.random((8, 5, 256), dtype=np.float32), rng.integers(0, 5, 8), rng.random(8).astype(np.float32), np.zeros(8, bool))
    w_target = lambda: next(learner.target.parameters()).clone()  # noqa: E731
    before = w_target()
    learner.update(batch)
    assert torch.equal(w_target(), before)
    learner.update(batch)
    assert torch.equal(w_target(), next(learner.online.parameters()))
    assert epsilon_at(0, 1.0, 0.1, 10) == 1.0 and epsilon_at(5, 1.0, 0.1, 10) == pytest.approx(0.55) and epsilon_at(99, 1.0, 0.1, 10) == 0.1


def test_dif_is_normalised_euclidean_in_0_1_and_loss_is_eq_8():
    zeros, ones = torch.zeros(2, 256), torch.ones(2, 256)
    assert torch.allclose(dif(zeros, ones), torch.ones(2))
    assert torch.allclose(dif(ones, ones), torch.zeros(2))
    loss, pos, neg = contrastive_loss(ones, ones, zeros)  # perfect: identical positives, opposite negatives
    assert loss.item() == pytest.approx(0.0) and pos.item() == 0.0 and neg.item() == pytest.approx(1.0)
    loss, _, _ = contrastive_loss(ones, zeros, ones)  # worst case
    assert loss.item() == pytest.approx(2.0)


def test_augmentations_keep_shape_and_range_and_differ_per_image():
    torch.manual_seed(0)
    img = preprocess(np.random.default_rng(0).integers(0, 256, (2, 240, 320, 3), dtype=np.uint8))
    assert img.shape == (2, 3, 240, 320) and img.dtype == torch.float32 and float(img.max()) <= 1.0
    same = img[:1].repeat(4, 1, 1, 1)
    out = augment_batch(augmentation(), same)
    assert out.shape == same.shape and float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    assert not all(torch.equal(out[0], out[k]) for k in range(1, 4))
    with pytest.raises(TypeError):
        preprocess(np.zeros((240, 320, 3), np.float32))


class _TinyQ(networks.QNet):
    """One linear layer on one-hot states: enough to check the update's fixed point."""

    def __init__(self) -> None:
        super().__init__()
        self.n_actions = 2
        self.fc = torch.nn.Linear(2, 2)

    def q_steps(self, x, state=None):
        return self.fc(x), None


def test_double_dqn_converges_to_the_bellman_fixed_point():
    """State A: action 1 ends the episode with +1, action 0 moves to B with 0; in B both actions
    end it with +0.5. Q*(A,1)=1, Q*(A,0)=0.99*0.5, Q*(B,.)=0.5: terminal steps must not bootstrap."""
    torch.manual_seed(0)
    learner = DoubleDQN(_TinyQ(), lr=0.05, gamma=0.99, target_update=20, max_grad_norm=10)
    a_, b_ = [1.0, 0.0], [0.0, 1.0]
    obs = np.array([[a_], [a_], [b_], [b_]], np.float32)
    nxt = np.array([[a_], [b_], [a_], [a_]], np.float32)  # next of terminal steps is arbitrary
    batch = Batch(obs, nxt, np.array([1, 0, 0, 1]), np.array([1.0, 0.0, 0.5, 0.5], np.float32), np.array([True, False, True, True]))
    for _ in range(1500):
        learner.update(batch)
    with torch.no_grad():
        q = learner.online(torch.tensor([[a_], [b_]]))
    assert q[0, 1].item() == pytest.approx(1.0, abs=0.02)
    assert q[0, 0].item() == pytest.approx(0.495, abs=0.02)
    assert q[1].tolist() == pytest.approx([0.5, 0.5], abs=0.02)


def test_margin_loss_is_zero_only_when_an_expert_action_leads_by_the_margin():
    import torch

    from train.dqn import margin_loss

    q = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.5, 0.0], [3.0, 0.0, 0.0], [0.2, 0.1, 1.0]])
    opt = torch.tensor([[True, False, False], [False, True, False], [False, False, False], [True, False, True]])
    loss, agree = margin_loss(q, opt, margin=0.8)
    # row 0 leads by 1.0 >= 0.8: 0; row 1 leads by 0.5: 0.3; row 2 has no expert; row 3: a tie
    # set {0, 2} whose best (1.0) leads the non-expert action 1 by 0.9: 0
    assert loss.item() == pytest.approx((0.0 + 0.3 + 0.0) / 3)
    assert agree.item() == 1.0
    loss, agree = margin_loss(q, torch.tensor([[False, True, False], [True, False, False], [False, False, True], [False, True, False]]), margin=0.8)
    assert loss.item() == pytest.approx((1.8 + 1.3 + 3.8 + (1.8 - 0.1)) / 4)
    assert agree.item() == 0.0


def test_set_cross_entropy_is_zero_when_the_optimal_set_holds_all_mass_and_log_k_over_ties():
    import math

    import torch

    from train.plan_imitate import set_cross_entropy

    q = torch.zeros(2, 12)
    q[0, 3] = 50.0  # all mass on heading 3, which is optimal
    opt = torch.zeros(2, 12, dtype=torch.bool)
    opt[0, 3] = True
    opt[1, [2, 3, 4]] = True  # uniform scores, three tied optimal headings: -log(3/12)
    loss, agree = set_cross_entropy(q, opt)
    assert loss.item() == pytest.approx((0.0 + math.log(4.0)) / 2, abs=1e-5)
    assert agree.item() == 0.5  # row 1's argmax (heading 0) is not optimal
    q2 = q.clone()
    q2[0, 3], q2[0, 5] = 0.0, 50.0  # all mass on a non-optimal heading: a large loss
    assert set_cross_entropy(q2, opt)[0].item() > 20.0


def test_plan_imitate_cosine_schedule_starts_at_lr_ends_at_lr_final_and_is_constant_without_one():
    from train.plan_imitate import ImitateConfig, learning_rate

    cfg = ImitateConfig(lr=1e-4, lr_final=1e-6, updates=101)
    assert learning_rate(cfg, 0) == pytest.approx(1e-4)
    assert learning_rate(cfg, 50) == pytest.approx(0.5 * (1e-4 + 1e-6))
    assert learning_rate(cfg, 100) == pytest.approx(1e-6)
    rates = [learning_rate(cfg, u) for u in range(101)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))  # monotone: a resumed run never jumps back up
    assert learning_rate(ImitateConfig(lr=3e-4), 77) == 3e-4



def test_paired_outcomes_count_discordant_flights_by_seed_and_give_mcnemars_exact_p():
    from train.report import paired_outcomes

    a = [{"seed": s, "success": s % 2 == 0} for s in range(10)]  # 0 2 4 6 8
    b = [{"seed": s, "success": s < 3} for s in range(9, -1, -1)]  # 0 1 2, listed in another order
    r = paired_outcomes(a, b)
    assert (r["flights"], r["both"], r["only_a"], r["only_b"], r["neither"]) == (10, 2, 3, 1, 4)
    assert r["mcnemar_p"] == pytest.approx(2 * (1 + 4) / 16)  # binomial(4, 1/2): P(X <= 1) twice
    assert paired_outcomes(a, a)["mcnemar_p"] == 1.0
    assert paired_outcomes([{"seed": 0, "success": True}] * 1 + [{"seed": k, "success": True} for k in range(1, 8)],
                           [{"seed": k, "success": False} for k in range(8)])["mcnemar_p"] == pytest.approx(2 / 256)
    with pytest.raises(ValueError, match="share no scenario seed"):
        paired_outcomes(a, [{"seed": 99, "success": True}])


def test_paired_outcomes_refuse_a_seed_flown_in_two_families_because_it_is_two_worlds():
    from train.report import paired_outcomes

    fam = ("forest", "dense", "urban")
    a = [{"seed": s, "family": fam[(s - 900_100) % 3], "success": True} for s in range(900_100, 900_106)]  # eval-avoid's rule
    same = [{"seed": s, "family": fam[(s - 900_100) % 3], "success": s % 2 == 0} for s in range(900_100, 900_106)]
    probe = [{"seed": s, "family": fam[s % 3], "success": True} for s in range(900_100, 900_106)]  # the depth probes' rule
    assert paired_outcomes(a, same)["only_a"] == 3
    assert paired_outcomes(a, [{"seed": s, "success": False} for s in range(900_100, 900_106)])["only_a"] == 6  # no family: by seed
    with pytest.raises(ValueError, match=r"6 of the 6 shared seeds are different worlds \(seed 900100: family 'forest'"):
        paired_outcomes(a, probe)


def test_table_9_training_time_adds_the_data_runs_hours_only_where_a_fit_used_another_runs_flights():
    from train.report import table_9

    row = {"policy": "D3RQN", "success_rate": 0.9, "episodes": 3, "per_family": {}, "training_h": 0.5}
    own, fitted = table_9([row], ["forest"]), table_9([{**row, "data_h": 0.75}], ["forest"])
    assert "| D3RQN | ours | 0.50 h | - |" in own and "data" not in own.split("| ours |")[1]
    assert "| D3RQN | ours | 0.50 h + 0.75 h data | - |" in fitted


def test_history_dropout_replaces_a_windows_earlier_features_by_its_last_and_keeps_labels_per_position():
    """avoid-imitate --history-dropout: a dropped window is five copies of its last state (the
    runtime's padding at a flight's first decision); kept windows are untouched; 0 draws nothing."""
    from train.avoid_imitate import Dataset

    data = Dataset()
    feats = np.arange(12 * 256, dtype=np.float32).reshape(12, 256).astype(np.float16) / 4096
    values = np.zeros((12, 5), np.float32)
    values[np.arange(12), np.arange(12) % 5] = 1.0  # state t's correct action: t % 5
    data.add([{"features": feats[:6], "values": values[:6]}, {"features": feats[6:], "values": values[6:]}])
    ends = np.array([5, 11, 8, 3] * 50)
    whole, ok_whole = data.batch(ends, 0.02)
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    same, _ = data.batch(ends, 0.02, 0.0, rng)
    assert torch.equal(same, whole) and rng.bit_generator.state == state  # 0: no draw, no change
    x, ok = data.batch(ends, 0.02, 0.5, rng)
    dropped = torch.tensor([torch.equal(x[i], x[i, -1:].expand(5, -1)) for i in range(len(ends))])
    assert 60 < int(dropped.sum()) < 140  # about half of 200
    assert torch.equal(x[~dropped], whole[~dropped])
    assert torch.equal(x[:, -1], whole[:, -1])  # the decision's own state is never dropped
    # every position of a dropped window carries the last state's label
    assert torch.equal(ok[dropped], ok_whole[dropped][:, -1:].expand(-1, 5, -1))
    with pytest.raises(ValueError, match="needs an rng"):
        data.batch(ends, 0.02, 0.5)


def test_survival_loss_falls_only_on_states_with_an_action_that_dies_before_the_best():
    """avoid-imitate --survival-weight: an action survives when its value's integer part (model
    steps survived) equals the best's, whatever its clearance bonus; the loss is -log of the
    probability on the survivors, zero on a state where nothing is fatal."""
    from train.avoid_imitate import Dataset, survival_loss

    data = Dataset()
    values = np.array([[48.7, 48.1, 48.99, 48.0, 48.5],   # all survive the horizon: nothing fatal
                       [30.2, 29.9, 30.9, 12.0, 30.0]], np.float32)  # actions 1 and 3 die sooner
    data.add([{"features": np.zeros((2, 256), np.float16), "values": values}])
    surv = data.surviving(np.array([0, 1]))
    assert surv.tolist() == [[True] * 5, [True, False, True, False, True]]
    q = torch.tensor([[3.0, -1.0, 0.5, 2.0, 0.0], [0.0, 2.0, 0.0, 1.0, 0.0]])
    p = torch.softmax(q, dim=-1)
    want = (0.0 - torch.log(p[1, [0, 2, 4]].sum())) / 2
    assert torch.allclose(survival_loss(q, torch.from_numpy(surv)), want)
    assert float(survival_loss(q[:1], torch.from_numpy(surv[:1]))) == pytest.approx(0.0, abs=1e-6)


def test_training_hours_is_none_for_a_card_without_wall_time_because_eval_avoid_must_not_crash_after_its_flights():
    from train.eval_avoid import training_hours
    assert training_hours({"wall_s": None}) is None
    assert training_hours({}) is None and training_hours(None) is None
    assert training_hours({"wall_s": 7200.0}) == 2.0


def test_eval_plan_pairs_two_results_map_by_map_on_sr30():
    from train.eval_plan import paired_sr30

    a = {"seed_start": 900_200, "steps_per_map": [12, None, 31, 20, 15]}
    b = {"seed_start": 900_201, "steps_per_map": [14, None, None, 18]}  # maps 900,201..900,204
    got = paired_sr30(a, b)
    # shared maps 900,201..900,204: a = fail, fail (31 > 30), ok, ok; b = ok, fail, fail, ok
    assert (got["flights"], got["both"], got["neither"], got["only_a"], got["only_b"]) == (4, 1, 1, 1, 1)
    assert got["mcnemar_p"] == 1.0


def test_portable_argv_keeps_no_machine_path_in_a_recorded_command(tmp_path):
    from train.common import REPO_ROOT, portable_argv

    argv = ["--config", str(REPO_ROOT / "train" / "configs" / "avoid_full.toml"), "--out", str(tmp_path / "run"),
            f"--reuse={tmp_path}", "--set", "threads=1", "--until", "rl", "--out", "relative/dir"]
    assert portable_argv(argv) == ["--config", "train/configs/avoid_full.toml", "--out", "<out>", "--reuse=<reuse>",
                                   "--set", "threads=1", "--until", "rl", "--out", "relative/dir"]
