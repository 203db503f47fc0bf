"""The networks match the paper's tables: the encoder's parameter count (4,379,680, paper 5.),
Table 1/3 shapes, eq. 3 dueling, and the sequence contract the runtime relies on (zero initial
LSTM state, Q at the last step)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from train import networks, spec


def test_encoder_has_exactly_the_papers_parameter_count():
    enc = networks.Encoder()
    assert networks.count_parameters(enc) == networks.ENCODER_PARAMETERS == 4_379_680


def test_he_init_gives_images_distinct_features_where_the_default_init_collapses_them():
    # Smooth random "images" (low-frequency noise upsampled), like the simulator's frames.
    g = torch.Generator().manual_seed(0)
    x = torch.nn.functional.interpolate(torch.rand(4, 3, 15, 20, generator=g), size=(240, 320), mode="bilinear")
    torch.manual_seed(1)
    default = networks.Encoder().eval()
    torch.manual_seed(1)
    he = networks.he_init_encoder(networks.Encoder()).eval()
    with torch.no_grad():
        spread_default = default(x).std(dim=0).mean().item()
        spread_he = he(x).std(dim=0).mean().item()
    assert spread_default < 1e-4, spread_default  # eq. 8 starts at its trivial point: every Dif ~ 0
    assert spread_he > 1e-2, spread_he


def test_encoder_maps_a_camera_image_to_256_sigmoid_features():
    torch.manual_seed(0)
    enc = networks.Encoder().eval()
    with torch.no_grad():
        z = enc(torch.rand(2, 3, spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH))
        flat = torch.flatten(enc.convs(torch.rand(1, 3, 240, 320)), 1)
    assert z.shape == (2, 256)
    assert flat.shape[1] == networks.ENCODER_FLAT == 10_240
    assert bool(((z > 0) & (z < 1)).all())
    convs = [m for m in enc.convs if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size[0], c.stride[0], c.padding[0]) for c in convs] == list(
        networks.ENCODER_CONVS
    )
    assert sum(isinstance(m, nn.ReLU) for m in enc.convs) == 10


def _layers(net: nn.Module) -> list[str]:
    return [type(m).__name__ for m in net.modules() if isinstance(m, (nn.Linear, nn.LSTM, nn.Conv2d))]


@pytest.mark.parametrize(
    "algo, layers",
    [
        ("dqn", ["Linear"] * 4),
        ("d3qn", ["Linear"] * 3 + ["Linear", "Linear"]),
        ("drqn", ["Linear", "Linear", "LSTM", "Linear"]),
        ("d3rqn", ["Linear"] * 3 + ["LSTM", "Linear", "Linear"]),
    ],
)
def test_avoid_nets_have_the_papers_layer_counts(algo, layers):
    net = networks.make_avoid_net(algo)
    assert _layers(net) == layers
    assert net.recurrent == ("rqn" in algo)


def test_avoid_d3rqn_is_table_3():
    net = networks.make_avoid_net("d3rqn")
    fcs = [m for m in net.pre if isinstance(m, nn.Linear)]
    assert [(l.in_features, l.out_features) for l in fcs] == [(256, 1024), (1024, 1024), (1024, 1024)]
    assert (net.lstm.input_size, net.lstm.hidden_size, net.lstm.num_layers) == (1024, 1024, 1)
    assert (net.head.advantage.out_features, net.head.value.out_features) == (5, 1)


@pytest.mark.parametrize(
    "algo, layers",
    [
        ("dqn", ["Conv2d"] * 3 + ["Linear"] * 2),
        ("d3qn", ["Conv2d"] * 3 + ["Linear"] * 3),
        ("d3rqn", ["Conv2d"] * 3 + ["LSTM", "Linear", "Linear"]),
    ],
)
def test_planner_nets_have_the_papers_layer_counts(algo, layers):
    assert _layers(networks.make_planner_net(algo)) == layers


def test_planner_d3rqn_is_table_1():
    net = networks.make_planner_net("d3rqn")
    convs = [m for m in net.convs if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size[0], c.stride[0], c.padding[0]) for c in convs] == [
        (3, 6, 8, 4, 0),
        (6, 12, 4, 2, 0),
        (12, 24, 3, 2, 0),
    ]
    assert (net.lstm.input_size, net.lstm.hidden_size) == (1152, 1152)
    assert (net.head.advantage.out_features, net.head.value.out_features) == (12, 1)
    with torch.no_grad():
        q = net(torch.rand(2, 5, 3, 120, 160))
    assert q.shape == (2, 12)


def test_dueling_head_is_eq_3_with_zero_mean_advantage():
    torch.manual_seed(0)
    head = networks.DuelingHead(8, 5)
    x = torch.randn(4, 8)
    q = head(x)
    assert torch.allclose(q.mean(dim=-1, keepdim=True), head.value(x), atol=1e-6)
    a = head.advantage(x)
    assert torch.allclose(q - head.value(x), a - a.mean(-1, keepdim=True), atol=1e-6)


@pytest.mark.parametrize("algo", networks.AVOID_ALGOS)
def test_sequence_contract_last_step_and_zero_initial_state(algo):
    torch.manual_seed(0)
    net = networks.make_avoid_net(algo).eval()
    x = torch.rand(3, 5, 256)
    with torch.no_grad():
        q_last = net(x)
        q_all = net(x, all_steps=True)
        # A sequence of length 1 sees only that step, from zero state: equals step 0 of the long run.
        q_first = net(x[:, :1])
    assert q_last.shape == (3, 5) and q_all.shape == (3, 5, 5)
    assert torch.allclose(q_last, q_all[:, -1])
    assert torch.allclose(q_first, q_all[:, 0], atol=1e-6)
    with torch.no_grad():
        changed = x.clone()
        changed[:, 0] = torch.rand(3, 256)
        moved = net(changed)
    # Recurrent nets remember the oldest step; feed-forward baselines only see the newest.
    assert torch.allclose(moved, q_last, atol=1e-6) == (not net.recurrent)


def test_unknown_algorithm_names_the_choices():
    with pytest.raises(ValueError, match="d3rqn"):
        networks.make_avoid_net("ppo")
    with pytest.raises(ValueError, match="d3qn"):
        networks.make_planner_net("drqn")


@pytest.mark.parametrize("algo", ["d3rqn", "dqn"])
def test_mirror_average_is_the_mean_of_the_four_views_and_invariant_under_mirroring_the_map(algo):
    """MirrorAveraged maps each mirror view's scores back to the original headings. Mirroring the
    window only reorders the views, so the averaged scores of a mirrored window are the
    original's, permuted like the headings (spec.PLAN_FLIP_ROWS / PLAN_FLIP_COLS). A wrong or
    non-inverted permutation breaks this; so would an unmirrored view counted twice."""
    torch.manual_seed(0)
    net = networks.make_planner_net(algo).eval()
    avg = networks.MirrorAveraged(net).eval()
    x = (torch.rand(2, spec.WINDOW, 3, spec.MAP_HEIGHT, spec.MAP_WIDTH) < 0.1).float()
    rows, cols = list(spec.PLAN_FLIP_ROWS), list(spec.PLAN_FLIP_COLS)
    with torch.no_grad():
        q = avg(x)
        views = [net(x), net(x.flip(-2))[:, rows], net(x.flip(-1))[:, cols], net(x.flip(-2).flip(-1))[:, rows][:, cols]]
        assert torch.allclose(q, torch.stack(views).mean(0), atol=1e-5)
        assert not torch.allclose(q, views[0], atol=1e-3)  # the views do differ: the mean is not one of them
        assert torch.allclose(avg(x.flip(-2)), q[:, rows], atol=1e-5)
        assert torch.allclose(avg(x.flip(-1)), q[:, cols], atol=1e-5)
        assert torch.allclose(avg(x.flip(-2).flip(-1)), q[:, rows][:, cols], atol=1e-5)
    assert networks.count_parameters(avg) == networks.count_parameters(net)
