"""Unit checks of the avoidance pipeline's pieces on synthetic data (no simulator needed).

Why: the shipped pair depends on these nets, fits and the distillation, which lived in probe
scripts with no tests. A changed layer shape or parameter count would break loading the trunk
into the head, the export, or the distillation target; a fit or distillation that stops reducing
its loss would still "run". The stage cache decides what a resumed run reuses, so a wrong key
would silently ship stale models. The TOML loader must refuse a misspelt key rather than fall
back to a default.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pytest
import torch

from train import networks, spec, tomlconfig
from train.avoid_pipeline import distill, fits
from train.avoid_pipeline import scan as scanlib
from train.avoid_pipeline.run import PipelineConfig
from train.avoid_pipeline.stages import StageOutput, Stages
from train.plan_imitate import cosine_rate

REPO_CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"


def test_scan_nets_have_the_probes_shapes_and_parameter_counts():
    x = torch.rand(3, scanlib.WINDOW, scanlib.BINS)
    student, frameconv, head = scanlib.ConvStudent(), scanlib.FrameConvNet(), scanlib.FrameD3rqn()
    assert student(x).shape == (3, spec.AVOID_N_ACTIONS)
    assert frameconv(x).shape == (3, spec.AVOID_N_ACTIONS)
    assert head(x).shape == (3, spec.AVOID_N_ACTIONS)
    feats = head.features(x)
    assert feats.shape == (3, scanlib.WINDOW, spec.FEATURES)
    assert float(feats.min()) > 0.0 and float(feats.max()) < 1.0  # sigmoid features, the encoder's range
    # counts of the probes' nets (depth_policy.ConvNet CH=32, FrameConvNet ch=16, Table 3 D3RQN)
    assert networks.count_parameters(student) == 32 * 5 * 5 + 32 + 2 * (32 * 32 * 5 + 32) + (32 * 16 + 160) * 256 + 256 + 256 * 5 + 5
    assert networks.count_parameters(frameconv.c) == 16 * 5 + 16 + 2 * (16 * 16 * 5 + 16) + 256 * 256 + 256
    assert networks.count_parameters(head.q) == networks.count_parameters(networks.make_avoid_net("d3rqn"))
    assert not any(p.requires_grad for p in head.trunk.parameters())


def test_load_trunk_copies_the_fitted_frameconv_layers_into_the_head():
    frameconv, head = scanlib.FrameConvNet(), scanlib.FrameD3rqn()
    x = torch.rand(2, scanlib.WINDOW, scanlib.BINS)
    assert not torch.allclose(head.features(x), frameconv.c(x.reshape(-1, 1, scanlib.BINS)).reshape(2, scanlib.WINDOW, -1))
    scanlib.load_trunk(head, frameconv)
    with torch.no_grad():
        want = frameconv.c(x.reshape(-1, 1, scanlib.BINS)).reshape(2, scanlib.WINDOW, -1)
    assert torch.allclose(head.features(x), want)


def _flights(n_flights: int, length: int, rng: np.random.Generator, scans: np.ndarray | None = None) -> np.ndarray:
    """Windows of synthetic flights, stored as the collectors store them (first scan repeated)."""
    if scans is None:
        scans = rng.random((n_flights, length, scanlib.BINS), dtype=np.float32)
    X = []
    for flight in scans:
        win = None
        for z in flight:
            win = np.repeat(z[None], scanlib.WINDOW, 0) if win is None else np.concatenate([win[1:], z[None]])
            X.append(win.copy())
    return np.stack(X)


def test_step_index_points_each_frame_at_its_own_state_within_a_flight():
    X = _flights(2, 7, np.random.default_rng(0))
    J = scanlib.step_index(X)
    assert J.shape == (14, scanlib.WINDOW)
    assert (J[:, -1] == np.arange(14)).all()
    assert (J[0] == 0).all()  # a flight's first window is its first state five times
    assert J[2].tolist() == [0, 0, 0, 1, 2]
    assert J[6].tolist() == [2, 3, 4, 5, 6]
    assert J[7].tolist() == [7] * 5  # the second flight starts again
    for i in range(14):  # frame k of window i is the last frame of window J[i, k]
        assert np.array_equal(X[i], X[J[i], -1])


def _labelled(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A learnable task: each scan's five regions (bins 0-29) are each blocked (0.1) or clear
    (1.0), and action k's value is region k's clearance in the newest scan, so the label set is
    its clear regions."""
    blocked = rng.random((n // 10, 10, 5)) < 0.5
    scans = rng.random((n // 10, 10, scanlib.BINS), dtype=np.float32)
    scans[..., :30] = np.repeat(np.where(blocked, 0.1, 1.0), 6, axis=-1)
    X = _flights(n // 10, 10, rng, scans)
    return X, np.where(blocked, 1.0, 5.0).reshape(-1, 5).astype(np.float32)


def _set_loss(net, X, Y, all_steps: bool) -> float:
    from train.plan_imitate import set_cross_entropy

    ok, _ = scanlib.label_sets(Y, 0.02)
    with torch.no_grad():
        q = net(torch.from_numpy(X))
    return float(set_cross_entropy(q, ok, 4.0)[0])


def test_imitation_fits_reduce_the_set_cross_entropy_trunk_then_head():
    torch.manual_seed(0)
    X, Y = _labelled(300, np.random.default_rng(1))
    frameconv = scanlib.FrameConvNet()
    cfg = fits.FitConfig(updates=60, batch_size=32, lr=3e-3, log_every=20)
    before = _set_loss(frameconv, X, Y, False)
    got = fits.fit(frameconv, X, Y, cfg)
    after = _set_loss(frameconv, X, Y, False)
    assert after < 0.8 * before, (before, after, got)
    assert got["states"] == len(X) and got["updates"] == cfg.updates
    # the head on the fitted trunk, every frame scored against its own state's labels
    head = scanlib.FrameD3rqn()
    scanlib.load_trunk(head, frameconv)
    cfg = fits.FitConfig(updates=12, batch_size=16, lr=1e-3, all_steps=True, survival_weight=1.0, log_every=4)
    before = _set_loss(head, X, Y, True)
    got = fits.fit(head, X, Y, cfg)
    after = _set_loss(head, X, Y, True)
    assert after < 0.9 * before, (before, after, got)
    assert got["trained_parameters"] == networks.count_parameters(head.q)  # the trunk stays frozen


def test_fit_anneals_its_learning_rate_along_the_cosine_to_lr_final_and_bf16_still_learns():
    torch.manual_seed(0)
    X, Y = _labelled(300, np.random.default_rng(1))
    net = scanlib.FrameConvNet()
    opt = torch.optim.Adam(net.parameters(), lr=1.0)
    cfg = fits.FitConfig(updates=60, batch_size=32, lr=3e-3, lr_final=3e-4, precision="bf16", log_every=20)
    before = _set_loss(net, X, Y, False)
    fits.fit(net, X, Y, cfg, opt=opt)
    after = _set_loss(net, X, Y, False)
    assert after < 0.9 * before, (before, after)  # (the annealed rate learns less in 60 steps than a constant one)
    assert opt.param_groups[0]["lr"] == pytest.approx(3e-4)  # the last step's rate is lr_final
    rates = [cosine_rate(3e-3, 3e-4, u, 60) for u in range(60)]
    assert rates[0] == pytest.approx(3e-3) and rates[30] == pytest.approx(1.65e-3, rel=0.05)
    assert all(a >= b for a, b in zip(rates, rates[1:]))
    assert all(cosine_rate(3e-3, None, u, 60) == 3e-3 for u in (0, 59))  # no lr_final: constant


def test_avoid_mirror_swaps_each_yaw_rate_for_its_negative_and_keeps_straight():
    for a, m in enumerate(spec.AVOID_MIRROR):
        assert spec.AVOID_ACTIONS[m]["yaw_rate_rps"] == -spec.AVOID_ACTIONS[a]["yaw_rate_rps"]
        assert spec.AVOID_ACTIONS[m]["forward_mps"] == spec.AVOID_ACTIONS[a]["forward_mps"]
        assert spec.AVOID_MIRROR[m] == a
    assert spec.AVOID_MIRROR[0] == 0  # straight is its own mirror
    with pytest.raises(ValueError, match="mirror twins"):
        spec._mirror_of(({"forward_mps": 2.0, "yaw_rate_rps": 0.0}, {"forward_mps": 2.0, "yaw_rate_rps": 0.5}))


def _one_sided(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Windows whose left half is open and right half blocked, the best action turning left (Table 4's
    first negative yaw rate, the one action in every label set); never the mirrored case."""
    X = rng.uniform(0.0, 0.3, (n, scanlib.WINDOW, scanlib.BINS)).astype(np.float32)
    X[..., : scanlib.BINS // 2] += 0.6
    left = next(a for a, act in enumerate(spec.AVOID_ACTIONS) if act["yaw_rate_rps"] < 0)
    Y = np.zeros((n, spec.AVOID_N_ACTIONS), np.float32)
    Y[:, left] = 1.0
    return X, Y


def test_fit_with_mirror_also_learns_the_mirrored_decision_it_never_saw():
    X, Y = _one_sided(400, np.random.default_rng(3))
    Xm = np.ascontiguousarray(X[..., ::-1])
    want = spec.AVOID_MIRROR[int(Y[0].argmax())]
    picks = {}
    for mirror in (False, True):
        torch.manual_seed(0)
        net = scanlib.ConvStudent()
        fits.fit(net, X, Y, fits.FitConfig(updates=150, batch_size=32, lr=3e-3, mirror=mirror))
        with torch.no_grad():
            seen = (net(torch.from_numpy(X)).argmax(-1) == int(Y[0].argmax())).float().mean().item()
            picks[mirror] = (net(torch.from_numpy(Xm)).argmax(-1) == want).float().mean().item()
        assert seen > 0.95, (mirror, seen)  # both learn the windows they were given
    assert picks[True] > 0.95 and picks[False] < 0.5, picks
    # a recurrent head's per-frame label sets [B, frames, actions] are mirrored the same way
    ok = torch.zeros(2, scanlib.WINDOW, spec.AVOID_N_ACTIONS, dtype=torch.bool)
    ok[:, :, 1] = True
    x = torch.arange(2 * scanlib.WINDOW * scanlib.BINS, dtype=torch.float32).view(2, scanlib.WINDOW, scanlib.BINS)
    xm, okm, alm = fits.mirrored(x, ok, ok.clone(), torch.tensor([True, False]))
    assert torch.equal(xm[0], x[0].flip(-1)) and torch.equal(xm[1], x[1])
    assert okm[0, :, spec.AVOID_MIRROR[1]].all() and okm[0].sum() == scanlib.WINDOW and torch.equal(okm[1], ok[1])
    assert torch.equal(alm, okm)
    head = scanlib.FrameD3rqn()
    fits.fit(head, *_labelled(60, np.random.default_rng(2)), fits.FitConfig(updates=2, batch_size=8, all_steps=True, survival_weight=1.0, mirror=True))


def test_pipeline_warns_of_each_bf16_setting_by_name_on_a_cpu_without_native_bf16(monkeypatch):
    from train import common
    from train.avoid_pipeline import run

    cfg = PipelineConfig()
    cfg.encoder.precision = "bf16"
    cfg.imitation.fit.precision = "bf16"
    monkeypatch.setattr(common, "native_bf16_cpu", lambda: False)
    got = run.bf16_warnings(cfg)
    assert len(got) == 2, got
    assert got[0].startswith("encoder.precision = bf16:") and "set encoder.precision=fp32" in got[0]
    assert got[1].startswith("imitation.fit.precision = bf16:") and "set imitation.fit.precision=fp32" in got[1]
    assert run.bf16_warnings(PipelineConfig()) == []  # fp32 everywhere: nothing to say
    monkeypatch.setattr(common, "native_bf16_cpu", lambda: True)
    assert run.bf16_warnings(cfg) == []


def test_fit_rejects_an_unknown_precision_and_an_lr_final_above_lr():
    X, Y = _labelled(20, np.random.default_rng(1))
    with pytest.raises(ValueError, match="precision 'fp16'.*fp32, bf16"):
        fits.fit(scanlib.FrameConvNet(), X, Y, fits.FitConfig(updates=1, precision="fp16"))
    with pytest.raises(ValueError, match="lr_final 0.01 must lie in"):
        fits.fit(scanlib.FrameConvNet(), X, Y, fits.FitConfig(updates=1, lr=1e-3, lr_final=1e-2))


def test_fit_fields_added_later_keep_finished_stage_keys_at_their_old_value_and_change_them_otherwise(tmp_path):
    st = Stages(tmp_path, command=["test"], log=lambda m: None)
    cfg = PipelineConfig().imitation
    old = {k: v for k, v in dataclasses.asdict(cfg.fit).items() if k not in ("lr_final", "precision", "mirror")}
    before = tomlconfig.digest({"format": 1, "stage": "imitation", "config": {"algo": cfg.algo, "fit": old}, "inputs": {}})
    assert st.key("imitation", cfg, {}) == before  # the key the stage had before the fields existed
    for change in ({"lr_final": 0.0}, {"precision": "bf16"}, {"mirror": True}):
        other = dataclasses.replace(cfg, fit=dataclasses.replace(cfg.fit, **change))
        assert st.key("imitation", other, {}) != before, change
    enc = PipelineConfig().encoder  # the encoder's own precision field is not a later addition: always keyed
    assert st.key("encoder", enc, {}) != st.key("encoder", dataclasses.replace(enc, precision="bf16"), {})


def _toy_collection(enc: networks.Encoder, tail: int = 2, n_flights: int = 6, length: int = 6) -> tuple[np.ndarray, dict]:
    """A distillation cache of random images: conv activations before the encoder's last ``tail``
    convs and scans that are a function of the image (so the tail can learn them)."""
    cut = distill.cut_of(tail)
    images = torch.rand(n_flights * length, 3, spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH)
    with torch.no_grad():
        conv = torch.cat([enc.convs[:cut](images[i:i + 6]) for i in range(0, len(images), 6)]).half().numpy()
    scans = images.mean(dim=(1, 2)).reshape(len(images), scanlib.BINS, -1).mean(-1).numpy().astype(np.float32)
    return conv, {"scan": scans, "seed": np.repeat(np.arange(n_flights), length), "t": np.tile(np.arange(length), n_flights), "tail": np.array(tail)}


def test_distillation_reduces_the_feature_error_to_the_trunk():
    torch.manual_seed(0)
    enc = networks.he_init_encoder(networks.Encoder())
    head = scanlib.FrameD3rqn()
    cut = distill.cut_of(2)
    assert cut == 16 and isinstance(enc.convs[cut], torch.nn.Conv2d)
    conv, frames = _toy_collection(enc)
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    out, got = distill.fit(distill.DistillFitConfig(steps=30, batch_size=8, lr=1e-3, hold_flights=1, score_every=10), enc, head, conv, frames)
    assert got["kept"]["held_mse"] < got["before"]["held_mse"], got
    assert got["rows"] == 30 and got["held_rows"] == 6
    sd = out.state_dict()
    assert torch.equal(sd["convs.0.weight"], before["convs.0.weight"])  # the frozen convs stay
    assert not torch.equal(sd["convs.16.weight"], before["convs.16.weight"])  # the tail moved


def _head_kl(enc: networks.Encoder, head: scanlib.FrameD3rqn, conv: np.ndarray, frames: dict, tail: int) -> float:
    """KL of the head's softmax on windows of the encoder's features against windows of the trunk's."""
    with torch.no_grad():
        feat = torch.sigmoid(enc.fc(torch.flatten(enc.convs[distill.cut_of(tail):](torch.from_numpy(conv).float()), 1)))
        true = head.trunk(torch.from_numpy(frames["scan"]))
        W = torch.from_numpy(distill.windows(np.arange(len(feat)), frames["t"]))
        p_true = torch.softmax(head.q(true[W]), -1)
        return float(torch.nn.functional.kl_div(torch.log_softmax(head.q(feat[W]), -1), p_true, reduction="batchmean"))


def test_distillation_decision_term_brings_the_heads_choices_closer_than_feature_error_alone():
    torch.manual_seed(0)
    enc = networks.he_init_encoder(networks.Encoder())
    head = scanlib.FrameD3rqn()
    with torch.no_grad():  # a head with sharp preferences, so its choices depend on the features
        for p in head.q.head.parameters():
            p.mul_(30.0)
    tail = 2
    conv, frames = _toy_collection(enc, tail)
    before = _head_kl(enc, head, conv, frames, tail)
    kl = {}
    for w in (0.0, 1.0):
        cfg = distill.DistillFitConfig(steps=40, batch_size=8, lr=1e-3, hold_flights=1, score_every=40, q_weight=w)
        out, got = distill.fit(cfg, copy.deepcopy(enc), head, conv, frames)
        kl[w] = _head_kl(out, head, conv, frames, tail)
        assert got["kept"]["step"] == 40, got  # the fit lowered the held-out error
    assert kl[1.0] < 0.5 * kl[0.0] < 0.5 * before, (before, kl)
    assert got["last_train_q_kl"] > 0.0


def test_distillation_rejects_an_unknown_keep_rule():
    with pytest.raises(ValueError, match="keep_by"):
        distill.fit(distill.DistillFitConfig(steps=1, hold_flights=1, keep_by="lowest"), networks.Encoder(), scanlib.FrameD3rqn(),
                    np.zeros((4, 256, 15, 20), np.float16), {"scan": np.zeros((4, scanlib.BINS), np.float32), "seed": np.array([0, 0, 1, 1]),
                                                               "t": np.array([0, 1, 0, 1]), "tail": np.array(2)})


def test_distill_windows_pad_with_the_flights_first_frame():
    T = np.array([0, 1, 2, 0, 1])
    assert distill.windows(np.array([2, 4]), T).tolist() == [[0, 0, 0, 1, 2], [3, 3, 3, 3, 4]]


@dataclass
class _Inner:
    lr: float = 1e-3
    """a rate"""
    kind: Literal["a", "b"] = "a"
    """a choice"""


@dataclass
class _Outer:
    steps: int = 3
    """steps"""
    inner: _Inner = field(default_factory=_Inner)
    """nested"""


def test_toml_config_fills_nested_dataclasses_and_refuses_unknown_keys(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("steps = 5\n[inner]\nlr = 1\nkind = 'b'\n")
    assert tomlconfig.load(_Outer, p) == _Outer(5, _Inner(1.0, "b"))
    p.write_text("steps = 5\n[inner]\nlrr = 1\n")
    with pytest.raises(tomlconfig.ConfigError, match=r"unknown key 'lrr' in \[inner\] \(inner.lrr\).*lr, kind"):
        tomlconfig.load(_Outer, p)
    p.write_text("step = 5\n")
    with pytest.raises(tomlconfig.ConfigError, match="unknown key 'step' in the top level"):
        tomlconfig.load(_Outer, p)
    p.write_text("[inner]\nkind = 'c'\n")
    with pytest.raises(tomlconfig.ConfigError, match="inner.kind = 'c': choose one of 'a', 'b'"):
        tomlconfig.load(_Outer, p)
    p.write_text("steps = 1.5\n")
    with pytest.raises(tomlconfig.ConfigError, match="steps = 1.5: expected an integer"):
        tomlconfig.load(_Outer, p)


@pytest.mark.parametrize("name", ["avoid_full.toml", "avoid_smoke.toml"])
def test_committed_pipeline_configs_load(name):
    cfg = tomlconfig.load(PipelineConfig, REPO_CONFIGS / name)
    assert cfg.validate.seed_start < 1_000_000 and cfg.rl.val_seed_start < 1_000_000  # never the held-out range
    assert cfg.imitation.fit.all_steps


def test_full_config_carries_the_shipped_recipes_budgets():
    cfg = tomlconfig.load(PipelineConfig, REPO_CONFIGS / "avoid_full.toml")
    # avoid_policy.card.json training.recipe / encoder.card.json training.recipe
    assert (cfg.dagger.rounds, cfg.dagger.flights_per_round, cfg.dagger.fit.updates, cfg.dagger.spawn, cfg.dagger.spawn_decisions) == (4, 1500, 20000, 10000, 4)
    assert cfg.dagger.teacher_seen_frames == 1
    assert (cfg.trunk.updates, cfg.trunk.lr) == (20000, 1e-3)
    assert (cfg.imitation.fit.updates, cfg.imitation.fit.lr, cfg.imitation.fit.survival_weight) == (3000, 1e-3, 10.0)
    assert (cfg.distill_collect.flights, cfg.distill_collect.seed_start, cfg.distill_collect.noise, cfg.distill_collect.tail) == (600, 300000, 0.1, 2)
    assert (cfg.distill_fit.steps, cfg.distill_fit.batch_size, cfg.distill_fit.lr, cfg.distill_fit.hold_flights) == (3000, 128, 3e-4, 40)


@dataclass
class _StageCfg:
    n: int = 1
    """a number"""


def test_stages_skip_when_done_with_the_same_key_and_rerun_downstream_on_change(tmp_path):
    calls: list[str] = []

    def stage(name: str, value: int):
        def fn(folder):
            calls.append(name)
            (folder / "out.txt").write_text(str(value))
            return StageOutput({"out": "out.txt"}, {"value": value})
        return fn

    def pipeline(a: int, b: int):
        st = Stages(tmp_path, command=["test"], log=lambda m: None)
        ra = st.run("a", _StageCfg(a), {}, stage("a", a))
        rb = st.run("b", _StageCfg(b), {"a": ra}, stage("b", b))
        return ra, rb

    pipeline(1, 1)
    assert calls == ["a", "b"]
    ra, rb = pipeline(1, 1)
    assert calls == ["a", "b"] and ra.skipped and rb.skipped
    rec = json.loads((tmp_path / "b" / "stage.json").read_text())
    assert rec["inputs"]["a"]["key"] == ra.key and rec["command"] == ["test"] and rec["wall_s"] >= 0
    assert len(rec["files"]["out"]["sha256"]) == 64
    pipeline(2, 1)  # an upstream change reruns it and everything after it
    assert calls == ["a", "b", "a", "b"]
    pipeline(2, 3)  # a downstream change reruns only that stage
    assert calls == ["a", "b", "a", "b", "b"]
    (tmp_path / "b" / "stage.json").unlink()  # cut off before it finished: runs again
    (tmp_path / "b" / "partial").write_text("x")
    pipeline(2, 3)
    assert calls[-1] == "b" and len(calls) == 6 and not (tmp_path / "b" / "partial").exists()


def test_a_resumable_stage_keeps_what_its_cut_off_attempt_left_only_under_the_same_key(tmp_path):
    seen: list[bool] = []

    def fn(folder):
        seen.append((folder / "ckpt").exists())
        (folder / "ckpt").write_text("half")
        if len(seen) == 1:
            raise KeyboardInterrupt  # cut off half-way, after a checkpoint
        (folder / "out.txt").write_text("done")
        return StageOutput({"out": "out.txt"})

    st = Stages(tmp_path, command=["test"], log=lambda m: None)
    with pytest.raises(KeyboardInterrupt):
        st.run("enc", _StageCfg(1), {}, fn, resumable=True)
    assert (tmp_path / "enc" / "stage.partial.json").exists() and not (tmp_path / "enc" / "stage.json").exists()
    res = st.run("enc", _StageCfg(1), {}, fn, resumable=True)
    assert seen == [False, True] and res.record["attempts"] == 2  # the second attempt found the checkpoint
    assert not (tmp_path / "enc" / "stage.partial.json").exists()
    seen.clear()
    (tmp_path / "enc" / "stage.json").unlink()
    (tmp_path / "enc" / "stage.partial.json").write_text(json.dumps({"key": "another config", "attempts": 1}))
    with pytest.raises(KeyboardInterrupt):
        st.run("enc", _StageCfg(1), {}, fn, resumable=True)
    assert seen == [False]  # another key's leftovers are emptied, never resumed


def test_pipeline_config_fields_all_have_defaults():
    cfg = PipelineConfig()
    assert dataclasses.asdict(cfg)["rl"]["gamma"] == 0.9
    assert tomlconfig.digest(dataclasses.asdict(cfg)) == tomlconfig.digest(dataclasses.asdict(PipelineConfig()))


class _ScriptedEnv:
    """A stand-in for ``quadsim.AvoidEnv`` with known scans and values: the depth image's band
    holds ``seed + t`` in bin 0 (so each frame is identifiable), every flight collides at
    decision ``length`` unless it flies action 0 throughout (then it ends truncated after 50),
    and the teacher's values make action 1 the best."""

    length = 6

    def __init__(self, *a, **k) -> None:
        self.calls = 0

    def family_for_seed(self, seed):
        return ("forest", "dense", "urban")[seed % 3]

    def reset(self, seed):
        self.seed, self.t, self.straight = int(seed), 0, True
        return np.full((spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH, 3), seed % 255, np.uint8)

    def depth(self):
        d = np.full((spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH), 30.0, np.float32)
        d[:, :10] = (self.seed + self.t) % 15
        return d

    def expert_values(self, margin_m=None, seen_frames=None):
        self.calls += 1
        return [2.0, 3.0, 1.0, 0.5, 2.99]

    def step(self, a):
        self.t += 1
        self.straight &= a == 0
        term = self.t >= self.length and not self.straight
        trunc = not term and self.t >= spec.SUCCESS_DECISIONS
        return np.zeros((spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH, 3), np.uint8), 1.0, term, trunc, {}

    def depth_scan(self, bins=32):
        return scanlib.scan_from_depth(self.depth())

    def reset_scan(self, seed):
        self.reset(seed)
        return self.depth_scan()

    def step_scan(self, a):
        _, r, term, trunc, _ = self.step(a)
        return self.depth_scan(), r, term, trunc


class _ScriptedBatch:
    """A stand-in for ``quadsim.AvoidBatch`` over :class:`_ScriptedEnv` slots."""

    def __init__(self, n, threads=0) -> None:
        self.envs = [_ScriptedEnv() for _ in range(n)]

    def reset(self, seeds, slots=None):
        for i, s in zip(range(len(self.envs)) if slots is None else slots, seeds):
            self.envs[i].reset(s)
        return np.stack([e.depth_scan() for e in self.envs])

    def step(self, actions):
        out = [e.step(a) for e, a in zip(self.envs, actions)]
        return (np.stack([e.depth_scan() for e in self.envs]), np.array([o[1] for o in out], np.float32),
                np.array([o[2] for o in out]), np.array([o[3] for o in out]), np.ones(len(out), np.float32))

    def expert_values(self, margin_m=None, seen_frames=None):
        return np.array([e.expert_values(margin_m, seen_frames) for e in self.envs], np.float32)


class _Fixed(torch.nn.Module):
    """A scan policy that always scores ``action`` best."""

    def __init__(self, action: int) -> None:
        super().__init__()
        self.action = action

    def forward(self, x):
        return torch.nn.functional.one_hot(torch.full((len(x),), self.action), spec.AVOID_N_ACTIONS).float()


def test_flying_collector_stores_shifted_windows_with_the_teachers_values(monkeypatch):
    from train.avoid_pipeline import flying

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    teacher = flying.Teacher()
    X, Y, recs = flying.fly([3, 4], None, teacher, workers=1, noise=0.0)  # the teacher flies: action 1, collides at 6
    assert len(X) == 12 and len(Y) == 12
    X = np.stack(X)
    assert X.shape == (12, scanlib.WINDOW, scanlib.BINS)
    assert np.allclose(X[0, :, 0] * scanlib.CAP_M, 3.0)  # the first window is the first scan five times
    assert np.allclose(X[3, :, 0] * scanlib.CAP_M, [3, 3, 4, 5, 6])
    assert np.allclose(X[3, :, 1], 30.0 / scanlib.CAP_M if 30.0 < scanlib.CAP_M else 1.0)  # capped
    assert (scanlib.step_index(X)[7] == [6, 6, 6, 6, 7]).all()  # the second flight starts again
    assert [r["actions"] for r in recs] == [[1] * 6, [1] * 6]
    assert [r["family"] for r in recs] == ["forest", "dense"] and not any(r["success"] for r in recs)
    assert all(r["fatal"] == [0] * 6 for r in recs)
    _, _, recs = flying.fly([5], None, teacher, workers=1, decisions=2)  # spawn flights: the first decisions only
    assert len(recs[0]["actions"]) == 2


def test_validation_flights_do_not_call_the_teacher(monkeypatch):
    from train.avoid_pipeline import flying

    made = []

    def env():
        made.append(_ScriptedEnv())
        return made[-1]

    def batch(n, threads=0):
        b = _ScriptedBatch(n, threads)
        made.extend(b.envs)
        return b

    monkeypatch.setattr(flying, "make_env", env)
    monkeypatch.setattr(flying, "make_batch", batch)

    v = flying.validate(_Fixed(0), 900_100, 3, workers=1)
    assert v["success_rate"] == 1.0 and v["failed"] == 0 and set(v["per_family"]) == {"dense", "urban", "forest"}
    assert sum(e.calls for e in made) == 0


def test_batched_flights_record_what_single_flights_record(monkeypatch):
    """fly_batched (the slots refilled as flights end, the last ones padded) gives fly's records:
    same seeds in order, families, actions, successes; torch's thread count is left as it was."""
    from train.avoid_pipeline import flying

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(flying, "make_batch", _ScriptedBatch)

    class Alternating(torch.nn.Module):  # a turn (a scripted collision) only on a padded window whose first bin is far:
        def forward(self, x):             # the first decision of seeds 10..13; 3..5 fly straight to success
            turn = (x[:, 0] == x[:, -1]).all(-1) & (x[:, -1, 0] * scanlib.CAP_M > 6)
            return torch.nn.functional.one_hot(turn.long(), spec.AVOID_N_ACTIONS).float()

    seeds = [10, 3, 11, 4, 12, 5, 13]
    _, _, want = flying.fly(seeds, Alternating(), flying.Teacher(), workers=1, label=False)
    threads = torch.get_num_threads()
    for n_envs in (1, 3, 64):
        got = flying.fly_batched(seeds, Alternating(), threads=1, n_envs=n_envs)
        assert got == want
    assert torch.get_num_threads() == threads
    assert {r["success"] for r in want} == {True, False}  # both outcomes are exercised
    assert flying.fly_batched([], Alternating()) == []


def test_distill_collect_caches_conv8_activations_and_scans_in_flight_order(monkeypatch, tmp_path):
    from train.avoid_pipeline import flying

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(_ScriptedEnv, "length", 2)
    enc = networks.he_init_encoder(networks.Encoder())
    got = distill.collect(distill.DistillCollectConfig(flights=2, seed_start=10, noise=0.0, tail=2, workers=1), enc, _Fixed(1), tmp_path)
    conv = np.load(tmp_path / "conv.npy", mmap_mode="r")
    frames = np.load(tmp_path / "frames.npz")
    assert got["frames"] == 4 and conv.shape == (4, 256, 15, 20) and conv.dtype == np.float16
    assert frames["seed"].tolist() == [10, 10, 11, 11] and frames["t"].tolist() == [0, 1, 0, 1]
    assert np.allclose(frames["scan"][:, 0] * scanlib.CAP_M, [10, 11, 11, 12])
    with torch.no_grad():
        want = enc.convs[:distill.cut_of(2)](torch.full((1, 3, spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH), 10 / 255.0))
    assert np.allclose(conv[0].astype(np.float32), want[0].numpy(), atol=2e-2 * float(want.abs().max()))
    assert not list(tmp_path.glob("conv.part*"))


def test_rl_stage_writes_a_learning_curve_and_updates_only_the_head(monkeypatch, tmp_path):
    from train.avoid_pipeline import flying, rl

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(flying, "make_batch", _ScriptedBatch)
    torch.manual_seed(0)
    head = scanlib.FrameD3rqn()
    trunk_before = {k: v.clone() for k, v in head.trunk.state_dict().items()}
    q_before = {k: v.clone() for k, v in head.q.state_dict().items()}
    cfg = rl.RlConfig(decisions=24, n_envs=2, learning_starts=8, train_every=4, batch_size=4, target_update=2, eps_decay=24,
                      val_every=2, val_flights=1, workers=1, threads=1, select="last")
    head, got = rl.run(cfg, head, tmp_path)
    assert got["decisions"] == 24 and got["updates"] == 4 and got["episodes"] == 4  # flights end at 6 decisions
    assert got["env_decisions_per_s"] > 0 and got["updates_per_s"] > 0
    rows = list(__import__("csv").DictReader((tmp_path / "curve.csv").open()))
    assert [int(r["updates"]) for r in rows] == [0, 2, 4]
    assert (tmp_path / "curve.png").stat().st_size > 0
    assert all(torch.equal(v, trunk_before[k]) for k, v in head.trunk.state_dict().items())
    assert any(not torch.equal(v, q_before[k]) for k, v in head.q.state_dict().items())


def test_rl_stage_passes_on_the_weights_of_its_best_validation_point(monkeypatch, tmp_path):
    from train.avoid_pipeline import flying, rl

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(flying, "make_batch", _ScriptedBatch)
    rates = iter([0.5, 0.9, 0.7])  # validation at updates 0, 2, 4: the middle one is best
    snapshots = []

    def validate(policy, *a, **k):
        snapshots.append({n: v.clone() for n, v in policy.state_dict().items()})
        return {"success_rate": next(rates), "per_family": {}}

    monkeypatch.setattr(flying, "validate", validate)
    torch.manual_seed(0)
    cfg = rl.RlConfig(decisions=24, n_envs=2, learning_starts=8, train_every=4, batch_size=4, target_update=2, eps_decay=24,
                      val_every=2, val_flights=1, workers=1, threads=1)
    head, got = rl.run(cfg, scanlib.FrameD3rqn(), tmp_path)
    assert got["selected_updates"] == 2 and got["val_selected"] == 0.9 and got["val_end"] == 0.7
    assert all(torch.equal(v, snapshots[1][n]) for n, v in head.state_dict().items())
    last = torch.load(tmp_path / "head_last.pt", weights_only=True)
    assert all(torch.equal(v, snapshots[2][n]) for n, v in last.items())
    assert any(not torch.equal(v, snapshots[1][n]) for n, v in last.items())


def test_avoid_compare_flies_both_heads_on_the_same_seeds_and_pairs_them(monkeypatch, tmp_path):
    from train.avoid_pipeline import compare, flying

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(flying, "make_batch", _ScriptedBatch)
    monkeypatch.setattr(_ScriptedEnv, "length", 3)
    run = tmp_path / "run"
    (run / "x").mkdir(parents=True)
    for name, action in (("straight.pt", 0), ("turning.pt", 1)):
        head = scanlib.FrameD3rqn()
        with torch.no_grad():  # a head whose dueling output always prefers `action`
            for p in head.q.parameters():
                p.zero_()
            head.q.head.advantage.bias[action] = 1.0
        torch.save(head.state_dict(), run / "x" / name)
    argv = ["--run", str(run), "--a", "x/straight.pt", "--b", "x/turning.pt", "--seed-start", "10", "--flights", "4", "--workers", "1",
            "--out", str(tmp_path / "cmp")]
    assert compare.main(argv) == 0
    paired = json.loads((tmp_path / "cmp" / "paired.json").read_text())
    # straight (action 0 throughout) survives every scripted flight, turning collides at decision 3
    assert paired["flights"] == 4 and paired["only_a"] == 4 and paired["only_b"] == 0 and paired["a_success_rate"] == 1.0
    assert [f["seed"] for f in json.loads((tmp_path / "cmp" / "b.json").read_text())["flights"]] == [10, 11, 12, 13]
    with pytest.raises(FileNotFoundError, match="no such head"):
        compare.main([*argv[:2], "--a", "x/missing.pt", *argv[4:]])


def test_a_run_reuses_another_runs_stages_only_where_the_keys_match(tmp_path):
    calls: list[str] = []

    def stage(name: str):
        def fn(folder):
            calls.append(name)
            (folder / "out.txt").write_text(name)
            return StageOutput({"out": "out.txt"})
        return fn

    def pipeline(out, a: int, b: int, reuse=None):
        st = Stages(out, command=["test"], log=lambda m: None, reuse=reuse)
        ra = st.run("a", _StageCfg(a), {}, stage("a"))
        return ra, st.run("b", _StageCfg(b), {"a": ra}, stage("b"))

    pipeline(tmp_path / "d3rqn", 1, 1)
    ra, rb = pipeline(tmp_path / "dqn", 1, 2, reuse=tmp_path / "d3rqn")
    assert calls == ["a", "b", "b"] and ra.skipped and not rb.skipped  # a linked, b (another config) run here
    assert (tmp_path / "dqn" / "a").is_symlink() and (tmp_path / "dqn" / "a" / "out.txt").read_text() == "a"
    pipeline(tmp_path / "dqn", 3, 2, reuse=tmp_path / "d3rqn")  # a changed: runs here, the other run's folder untouched
    assert calls[-2:] == ["a", "b"] and not (tmp_path / "dqn" / "a").is_symlink()
    assert json.loads((tmp_path / "d3rqn" / "a" / "stage.json").read_text())["config"]["n"] == 1


def test_config_overrides_set_nested_keys_and_refuse_unknown_ones(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[imitation]\nalgo = \"d3rqn\"\n[rl]\ndecisions = 10\n")
    cfg = tomlconfig.load(PipelineConfig, path, ["imitation.algo=dqn", "rl.decisions=20", "rl.lr=1e-4"])
    assert cfg.imitation.algo == "dqn" and cfg.rl.decisions == 20 and cfg.rl.lr == 1e-4
    with pytest.raises(tomlconfig.ConfigError, match="rl.decisionz"):
        tomlconfig.load(PipelineConfig, path, ["rl.decisionz=5"])
    with pytest.raises(tomlconfig.ConfigError, match="table.key=value"):
        tomlconfig.load(PipelineConfig, path, ["rl"])


def test_rl_calibration_scales_q_to_the_returns_and_keeps_every_greedy_choice():
    from train.avoid_pipeline import rl

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    head = scanlib.FrameD3rqn()
    with torch.no_grad():  # imitation-like scores: far larger than any return
        for layer in rl.output_layers(head.q):
            layer.weight.mul_(50.0)
            layer.bias.add_(40.0)
    flights = []
    for k in range(3):
        f = rl._Flight(k, rng.random(scanlib.BINS).astype(np.float32))
        for t in range(40):
            f.obs.append(rng.random(scanlib.BINS).astype(np.float32))
            f.actions.append(int(rng.integers(spec.AVOID_N_ACTIONS)))
            f.rewards.append(0.5)
            f.terminated.append(k == 0 and t == 39)  # flight 0 collides; 1 and 2 are cut at 40 decisions
        flights.append(f)
    probe = torch.from_numpy(rng.random((64, scanlib.WINDOW, scanlib.BINS)).astype(np.float32))
    before = head(probe)
    got = rl.calibrate(head, flights, gamma=0.9, horizon=30)
    assert got["applied"] and got["steps"] == 40 + 10 + 10  # every step of the collision, the first 10 of the others
    after = head(probe)
    assert torch.allclose(after, before * got["scale"], rtol=1e-4, atol=1e-4)
    assert torch.equal(after.argmax(-1), before.argmax(-1))
    assert 0 < got["scale"] < 0.5 and abs(got["q_mean_after"] - got["return_mean"]) < abs(got["q_mean_before"] - got["return_mean"])
    g = rl.discounted_returns([1.0, 1.0, 1.0], 0.5)
    assert np.allclose(g, [1.75, 1.5, 1.0])
    assert rl.calibrate(head, [], 0.9, 30) == {"scale": 1.0, "steps": 0, "applied": False}


def test_branch_plan_replays_a_prefix_of_the_failed_flight_then_takes_a_different_action():
    from train.avoid_pipeline import rl

    rng = np.random.default_rng(0)
    failed = [1, 2, 3, 4, 0, 1, 2, 3]
    seen = set()
    for _ in range(400):
        forced, b = rl.branch_plan(failed, 3, rng)
        assert len(failed) - 3 <= b < len(failed) and len(forced) == b + 1
        assert forced[:b] == failed[:b] and forced[b] != failed[b] and 0 <= forced[b] < spec.AVOID_N_ACTIONS
        seen.add((b, forced[b]))
    assert len(seen) == 3 * (spec.AVOID_N_ACTIONS - 1)  # every branch point and every other action is drawn
    assert rl.branch_plan([2], 16, rng)[1] == 0
    with pytest.raises(ValueError, match="at least one decision"):
        rl.branch_plan([], 4, rng)


class _LoggingBatch(_ScriptedBatch):
    """A :class:`_ScriptedBatch` that keeps every finished episode's seed and actions."""

    episodes: list[tuple[int, list[int]]] = []

    def __init__(self, n, threads=0) -> None:
        super().__init__(n, threads)
        self.acts = [[] for _ in range(n)]

    def reset(self, seeds, slots=None):
        for i in range(len(self.envs)) if slots is None else slots:
            if self.acts[i]:
                _LoggingBatch.episodes.append((self.envs[i].seed, self.acts[i]))
            self.acts[i] = []
        return super().reset(seeds, slots)

    def step(self, actions):
        for a, acts in zip(actions, self.acts):
            acts.append(int(a))
        return super().step(actions)


def test_rl_branches_refly_a_collisions_actions_up_to_the_branch_then_differ(monkeypatch, tmp_path):
    from train.avoid_pipeline import flying, rl

    monkeypatch.setattr(flying, "make_env", _ScriptedEnv)
    monkeypatch.setattr(flying, "make_batch", _LoggingBatch)
    _LoggingBatch.episodes = []
    torch.manual_seed(0)
    cfg = rl.RlConfig(decisions=60, n_envs=2, learning_starts=8, train_every=4, batch_size=4, target_update=2, eps_start=0.0,
                      eps_end=0.0, val_every=100, val_flights=1, workers=1, threads=1, hard_flights=2, branch_share=1.0,
                      branch_back=3, seed_start=10, hard_seed_start=20)
    _, got = rl.run(cfg, scanlib.FrameD3rqn(), tmp_path)
    hard = [e for e in _LoggingBatch.episodes if e[0] in (20, 21)][:2]  # the hard-seed search's flights (all collide at 6)
    assert [len(a) for _, a in hard] == [6, 6]
    failed = {s: a for s, a in hard}
    rl_eps = [e for e in _LoggingBatch.episodes if all(e is not h for h in hard)]
    branched = [(s, a) for s, a in rl_eps if s in failed]
    assert got["branches"] > 0 and len(branched) >= 2, got
    for s, a in branched:  # a branch of the search's flight, or of an earlier branch of it (also a collision)
        parents = [p for q, p in _LoggingBatch.episodes if q == s and p is not a]
        assert any(any(a[:b] == p[:b] and a[b] != p[b] for b in range(max(0, len(p) - 3), min(len(p), len(a)))) for p in parents), (a, parents)
    assert got["branch_pool"] >= 2 and got["branch_success_rate"] is not None


class _CountingEnv(_ScriptedEnv):
    """:class:`_ScriptedEnv` counting the teacher's labels over every instance."""

    labels = 0

    def expert_values(self, margin_m=None, seen_frames=None):
        _CountingEnv.labels += 1
        return super().expert_values(margin_m, seen_frames)


def test_head_dagger_labels_every_decision_of_the_heads_own_flights_and_fits_on_them_with_the_old_states(monkeypatch, tmp_path):
    from train.avoid_pipeline import flying, head_dagger

    monkeypatch.setattr(flying, "make_env", _CountingEnv)
    _CountingEnv.labels = 0
    torch.manual_seed(0)
    head = scanlib.FrameD3rqn()
    before = {k: v.clone() for k, v in head.q.state_dict().items()}
    trunk_before = {k: v.clone() for k, v in head.trunk.state_dict().items()}
    X = np.random.default_rng(0).random((20, scanlib.WINDOW, scanlib.BINS)).astype(np.float32)
    Y = np.tile(np.array([0.0, 0.0, 0.0, 0.0, 1.0], np.float32), (20, 1))
    cfg = head_dagger.HeadDaggerConfig(rounds=2, flights_per_round=2, seed_start=40, val_flights=0, workers=1,
                                       fit=fits.FitConfig(updates=5, batch_size=8, lr=1e-3, all_steps=True))
    out, got = head_dagger.run(cfg, head, X, Y, flying.Teacher(0.5, 1), tmp_path)
    new = np.load(tmp_path / "states.npz")
    assert _CountingEnv.labels > 0 and len(new["X"]) == len(new["Y"]) == _CountingEnv.labels == got.metrics["new_states"]
    assert np.allclose(new["Y"], [2.0, 3.0, 1.0, 0.5, 2.99])  # the teacher's values of the head's own decisions
    rows = list(csv.DictReader((tmp_path / "rounds.csv").open()))
    assert [r["round"] for r in rows] == ["-1", "0", "1"]
    assert int(rows[-1]["states"]) == len(X) + _CountingEnv.labels  # the old states stay in the fit
    assert any(not torch.equal(v, before[k]) for k, v in out.q.state_dict().items())
    assert all(torch.equal(v, trunk_before[k]) for k, v in out.trunk.state_dict().items())  # the trunk stays frozen
    assert (tmp_path / "head.pt").exists()


def test_head_dagger_with_no_rounds_passes_the_head_through(tmp_path):
    from train.avoid_pipeline import flying, head_dagger

    head = scanlib.FrameD3rqn()
    want = {k: v.clone() for k, v in head.state_dict().items()}
    X = np.zeros((3, scanlib.WINDOW, scanlib.BINS), np.float32)
    out, got = head_dagger.run(head_dagger.HeadDaggerConfig(rounds=0, val_flights=0), head, X, np.zeros((3, 5), np.float32),
                               flying.Teacher(0.5, 1), tmp_path)
    saved = torch.load(tmp_path / "head.pt", weights_only=True)
    assert all(torch.equal(saved[k], want[k]) for k in want) and got.metrics["new_states"] == 0
