"""Networks of the paper: the contrastive encoder (Table 2), the obstacle-avoidance D3RQN
(Table 3), the planner D3RQN (Table 1) and the baselines with the same layer counts (4.1.2, 4.2.2).

Every Q-network takes a sequence ``[B, T, ...]`` (oldest first). Recurrent nets start from a zero
LSTM state and return Q at the last step; feed-forward baselines see each step on its own, so at
the last step they see only the newest observation (the paper's point: DQN/D3QN lack memory in
the POMDP). ``forward(x, all_steps=True)`` returns Q at every step, ``[B, T, A]``.

Layer counts of the avoidance baselines follow 4.2.2 as the brief reads it: DQN = 4 FC;
D3QN = 3 FC + dueling heads; DRQN = DQN with its third layer replaced by an LSTM (no dueling);
D3RQN = Table 3 (3 FC, LSTM, dueling). Planner baselines: DQN = 3 conv + 2 FC; D3QN = 3 conv +
1 FC + dueling heads; D3RQN = Table 1 (3 conv, LSTM, dueling).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from train import spec

AvoidAlgo = Literal["dqn", "d3qn", "drqn", "d3rqn"]
PlanAlgo = Literal["dqn", "d3qn", "d3rqn"]
AVOID_ALGOS: tuple[str, ...] = ("dqn", "d3qn", "drqn", "d3rqn")
PLAN_ALGOS: tuple[str, ...] = ("dqn", "d3qn", "d3rqn")

ENCODER_PARAMETERS = 4_379_680
"""Parameter count of the encoder (paper, 5. Discussion)."""

# (in, out, kernel, stride, padding) per Table 2; a printed stride of "0" means 1.
ENCODER_CONVS = (
    (3, 32, 7, 2, 3),
    (32, 32, 7, 1, 3),
    (32, 64, 5, 2, 2),
    (64, 64, 5, 1, 2),
    (64, 128, 3, 2, 1),
    (128, 128, 3, 1, 1),
    (128, 256, 3, 2, 1),
    (256, 256, 3, 1, 1),
    (256, 128, 3, 2, 1),
    (128, 128, 3, 1, 1),
)
ENCODER_FLAT = 128 * 8 * 10
"""Flattened conv output for a 240x320 image: 128 channels x 8 x 10 = 10,240 (Table 2 FC input)."""

# (in, out, kernel, stride) per Table 1, padding 0.
PLANNER_CONVS = ((3, 6, 8, 4), (6, 12, 4, 2), (12, 24, 3, 2))
PLANNER_FLAT = 24 * 6 * 8
"""Flattened conv output for a 120x160 map: 24 x 6 x 8 = 1,152 (Table 1 LSTM input)."""

AVOID_HIDDEN = 1024


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


class Encoder(nn.Module):
    """Table 2: ten convs with ReLU, then Linear(10240, 256) + Sigmoid.

    Input: ``[B, 3, 240, 320]`` float RGB in [0, 1] (NCHW). Output: ``[B, 256]`` in (0, 1).
    """

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for cin, cout, k, s, p in ENCODER_CONVS:
            layers += [nn.Conv2d(cin, cout, k, stride=s, padding=p), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.fc = nn.Linear(ENCODER_FLAT, spec.FEATURES)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.fc(torch.flatten(self.convs(image), 1)))


def he_init_encoder(encoder: Encoder) -> Encoder:
    """He-normal convs (zero bias) and an FC scaled for a pre-sigmoid std of about 1.

    PyTorch's default init shrinks the signal through Table 2's ten convs: on simulator images
    the default-initialised encoder gives features whose spread across images is ~1e-6, so eq. 8
    starts at its trivial point (every Dif = 0, loss = 1) with vanishing gradients. With He
    init the conv output has an RMS of about 0.2 on those images, so the FC weights get std
    5 / sqrt(10240); the spread across images is then ~0.07 and negative Dif ~0.1 at step 0.
    """
    for m in encoder.convs:
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            nn.init.zeros_(m.bias)
    nn.init.normal_(encoder.fc.weight, 0.0, 5.0 / ENCODER_FLAT**0.5)
    nn.init.zeros_(encoder.fc.bias)
    return encoder


class DuelingHead(nn.Module):
    """Eq. 3 with the usual identifiability fix: Q = V + A - mean_a(A)."""

    def __init__(self, n_in: int, n_actions: int) -> None:
        super().__init__()
        self.advantage = nn.Linear(n_in, n_actions)
        self.value = nn.Linear(n_in, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.advantage(x)
        return self.value(x) + a - a.mean(dim=-1, keepdim=True)


class QNet(nn.Module):
    """Common sequence interface. Subclasses implement ``q_steps``."""

    recurrent: bool = False
    n_actions: int

    def q_steps(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        """Q at every step ``[B, T, A]`` and the final LSTM state ``(h_n, c_n)`` (None for
        feed-forward nets). ``state``: initial LSTM state ``([1, B, H], [1, B, H])``, zero if None."""
        raise NotImplementedError

    def forward(self, x: torch.Tensor, all_steps: bool = False) -> torch.Tensor:
        q, _ = self.q_steps(x)
        return q if all_steps else q[:, -1]


def _mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class AvoidQNet(QNet):
    """Obstacle-avoidance Q-networks on encoder features ``[B, T, 256]`` -> Q over Table 4.

    ``fc_before``: hidden FC layers (ReLU) before the optional LSTM; ``lstm``: whether an LSTM
    (1024 -> 1024) follows; ``fc_after``: hidden FC layers after the LSTM; ``dueling``: the output
    is a dueling head (advantage 5, value 1) instead of Linear(1024, 5).
    """

    def __init__(self, fc_before: int, lstm: bool, fc_after: int, dueling: bool, n_actions: int = spec.AVOID_N_ACTIONS) -> None:
        super().__init__()
        h = AVOID_HIDDEN
        self.n_actions = n_actions
        self.recurrent = lstm
        self.hidden_size = h
        self.pre = _mlp((spec.FEATURES,) + (h,) * fc_before)
        self.lstm = nn.LSTM(h, h, batch_first=True) if lstm else None
        self.post = _mlp((h,) * (fc_after + 1))
        self.head: nn.Module = DuelingHead(h, n_actions) if dueling else nn.Linear(h, n_actions)

    def q_steps(self, x, state=None):
        z = self.pre(x)
        if self.lstm is not None:
            z, state = self.lstm(z, state)
        else:
            state = None
        return self.head(self.post(z)), state


class PlannerQNet(QNet):
    """Planner Q-networks on map sequences ``[B, T, 3, 120, 160]`` -> Q over 12 headings."""

    def __init__(self, mode: Literal["fc", "lstm"], dueling: bool, n_actions: int = spec.PLAN_N_ACTIONS) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for cin, cout, k, s in PLANNER_CONVS:
            layers += [nn.Conv2d(cin, cout, k, stride=s), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.n_actions = n_actions
        self.recurrent = mode == "lstm"
        self.hidden_size = PLANNER_FLAT
        self.lstm = nn.LSTM(PLANNER_FLAT, PLANNER_FLAT, batch_first=True) if self.recurrent else None
        self.fc = None if self.recurrent else nn.Sequential(nn.Linear(PLANNER_FLAT, PLANNER_FLAT), nn.ReLU(inplace=True))
        self.head: nn.Module = DuelingHead(PLANNER_FLAT, n_actions) if dueling else nn.Linear(PLANNER_FLAT, n_actions)

    def q_steps(self, x, state=None):
        b, t = x.shape[:2]
        z = torch.flatten(self.convs(x.reshape((b * t,) + tuple(x.shape[2:]))), 1).reshape(b, t, PLANNER_FLAT)
        if self.lstm is not None:
            z, state = self.lstm(z, state)
        else:
            z, state = self.fc(z), None
        return self.head(z), state


class MirrorAveraged(nn.Module):
    """A planner scored on the map window and its three mirror images (up-down, left-right,
    both), the scores mapped back to the original headings and averaged.

    Why: the map family is symmetric and the planners are trained with mirror augmentation, so
    the four views are four estimates of the same heading scores from the same weights; their
    mean flies straighter than one view (D3RQN + rules, maps reached within 30 steps: 0.980 vs
    0.952 on validation maps 900,200..901,199, where it was picked; 0.979 vs 0.957 held out).
    It costs 4 forward passes per decision, one batch. The
    weights, and so the parameter count, are the wrapped network's."""

    VIEWS = 4

    def __init__(self, net: PlannerQNet) -> None:
        super().__init__()
        self.net = net
        self.recurrent = net.recurrent
        self.hidden_size = net.hidden_size
        perms = [tuple(range(net.n_actions)), spec.PLAN_FLIP_ROWS, spec.PLAN_FLIP_COLS, tuple(spec.PLAN_FLIP_ROWS[j] for j in spec.PLAN_FLIP_COLS)]
        # view v's output j scores original heading perms[v][j]; each perm is its own inverse
        self.register_buffer("perms", torch.tensor(perms, dtype=torch.long), persistent=False)
        # Mirrors as gathers with reversed indices, not x.flip: ONNX exports flip as a Slice with
        # step -1, which tract runs as a generic Downsample (measured: 55 ms of a 90 ms decision;
        # as gathers the decision took 32 ms)
        self.register_buffer("rev_rows", torch.arange(spec.MAP_HEIGHT - 1, -1, -1), persistent=False)
        self.register_buffer("rev_cols", torch.arange(spec.MAP_WIDTH - 1, -1, -1), persistent=False)

    def scores(self, x: torch.Tensor, state=None):
        """Averaged scores at the last step ``[B, A]`` and the views' final LSTM state (batch
        ``4 B``: view-major, the unmirrored view first; None for feed-forward nets). ``state``:
        initial LSTM state for the ``4 B`` views, zero if None."""
        b = x.shape[0]
        rows = x.index_select(-2, self.rev_rows)
        views = torch.cat([x, rows, x.index_select(-1, self.rev_cols), rows.index_select(-1, self.rev_cols)])
        q, state = self.net.q_steps(views, state)
        q = q[:, -1].reshape(self.VIEWS, b, -1)
        back = torch.stack([q[v][:, self.perms[v]] for v in range(self.VIEWS)])
        return back.mean(0), state

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.scores(x)[0]


def make_avoid_net(algo: str) -> AvoidQNet:
    """dqn: 4 FC; d3qn: 3 FC + dueling; drqn: FC, FC, LSTM, FC; d3rqn: Table 3."""
    if algo == "dqn":
        return AvoidQNet(fc_before=3, lstm=False, fc_after=0, dueling=False)
    if algo == "d3qn":
        return AvoidQNet(fc_before=3, lstm=False, fc_after=0, dueling=True)
    if algo == "drqn":
        return AvoidQNet(fc_before=2, lstm=True, fc_after=0, dueling=False)
    if algo == "d3rqn":
        return AvoidQNet(fc_before=3, lstm=True, fc_after=0, dueling=True)
    raise ValueError(f"unknown avoidance algorithm {algo!r}; choose one of {', '.join(AVOID_ALGOS)}")


def make_planner_net(algo: str) -> PlannerQNet:
    """dqn: 3 conv + 2 FC; d3qn: 3 conv + FC + dueling; d3rqn: Table 1."""
    if algo == "dqn":
        return PlannerQNet("fc", dueling=False)
    if algo == "d3qn":
        return PlannerQNet("fc", dueling=True)
    if algo == "d3rqn":
        return PlannerQNet("lstm", dueling=True)
    raise ValueError(f"unknown planner algorithm {algo!r}; choose one of {', '.join(PLAN_ALGOS)}")
