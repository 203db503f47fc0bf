"""Perfect perception for the avoidance pipeline: the per-frame depth scan and the nets on it.

The shipped pair was made in two halves (results/avoid/README.md, sessions 28-33): a policy fitted
on *perfect* features (a frozen per-frame trunk over the frame's true eye-level depth scan), then
the camera encoder distilled to produce those features from the image. This module holds the first
half's pieces, moved from the probes ``depth_policy.py`` and ``arch_perfect.py``:

- :func:`scan`: the frame's depth (``AvoidEnv.depth``, privileged) reduced to 32 bins in [0, 1];
- :class:`ConvStudent`: the DAgger student whose states the policy is fitted on (arm B, ``NET=conv``);
- :class:`FrameConvNet`: each frame alone through 1-D bearing convolutions to 256 sigmoid
  features (the encoder's output shape), then an MLP over the five frames; its convolutions and
  FC are the frozen :class:`FrameTrunk`;
- :class:`FrameD3rqn`: Table 3's D3RQN (``networks.make_avoid_net("d3rqn")``) on the trunk's features;
- :func:`step_index`: which state's labels belong to each frame of a stored window.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from train import networks, simenv, spec

BINS: int = simenv.quadsim().SCAN_BINS
"""Bearing bins of the scan across the 90 deg view, left to right (10 image columns each)."""
WINDOW = spec.WINDOW
"""Frames per decision window, oldest first."""
CAP_M: float = simenv.quadsim().SCAN_CAP_M
"""Depth beyond this is one value, m; the scan is depth / CAP_M, so in [0, 1]."""
BAND_ROWS: tuple[int, int] = tuple(simenv.quadsim().SCAN_BAND_ROWS)
"""Image rows [first, end) whose minimum depth per column makes the scan: the horizon band at
the camera's height (the image is 240 rows). The three constants are sim_harness's
(``avoid_env::SCAN_*``), read from quadsim, which computes the scan."""
HIDDEN = 256
"""Hidden width of the students' MLP heads."""


def family(env, seed: int) -> str:
    """The scenario family of training / validation seed ``seed``, as quadsim draws it for an env
    made without one (``AvoidEnv.family_for_seed``: ``seed % 3`` over forest, dense, urban)."""
    return str(env.family_for_seed(int(seed)))


def scan(env) -> np.ndarray:
    """The current frame's depth scan, float32 [BINS] in [0, 1]: per bin the nearest depth over
    the horizon band (m along each ray), capped at :data:`CAP_M`, divided by it. Computed in Rust
    (``AvoidEnv.depth_scan``, which renders the band's depth only); equal, value for value, to
    :func:`scan_from_depth` of the full depth image (``train/tests/test_avoid_pipeline_units.py``)."""
    return np.asarray(env.depth_scan(BINS), np.float32)


def scan_from_depth(depth: np.ndarray) -> np.ndarray:
    """The scan of a full depth image [240, 320] (``AvoidEnv.depth()``), in numpy: the reference
    :func:`scan` is tested against."""
    d = np.asarray(depth)[BAND_ROWS[0]:BAND_ROWS[1]]
    d = d.min(axis=0).reshape(BINS, -1).min(axis=1)
    return (np.minimum(d, CAP_M) / CAP_M).astype(np.float32)


def bearing_convs(cin: int, ch: int) -> list[nn.Module]:
    """Three 1-D convolutions (kernel 5, the last with stride 2) over the scan's bearing bins."""
    return [nn.Conv1d(cin, ch, 5, padding=2), nn.ReLU(), nn.Conv1d(ch, ch, 5, padding=2), nn.ReLU(),
            nn.Conv1d(ch, ch, 5, stride=2, padding=2), nn.ReLU()]


class ConvStudent(nn.Module):
    """Windows [B, 5, 32] -> scores [B, 5]: the five frames as channels of 1-D bearing
    convolutions (32 channels), then an MLP over their output and the raw window. Arm B's DAgger
    student (``depth_policy.ConvNet``): it only chooses which states get labelled."""

    def __init__(self, ch: int = 32) -> None:
        super().__init__()
        self.c = nn.Sequential(*bearing_convs(WINDOW, ch))
        self.f = nn.Sequential(nn.Linear(ch * (BINS // 2) + BINS * WINDOW, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, spec.AVOID_N_ACTIONS))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.c(x)
        return self.f(torch.cat([h.reshape(x.shape[0], -1), x.reshape(x.shape[0], -1)], -1))


def trunk_layers(ch: int = 16) -> nn.Sequential:
    """One frame [N, 1, 32] -> 256 sigmoid features: bearing convolutions, then an FC."""
    return nn.Sequential(*bearing_convs(1, ch), nn.Flatten(), nn.Linear(ch * (BINS // 2), spec.FEATURES), nn.Sigmoid())


class FrameConvNet(nn.Module):
    """Windows [B, 5, 32] -> scores [B, 5]: each frame through :func:`trunk_layers` (``c``), then an
    MLP over the five frames' features (``f``). Fitted to make the trunk (``depth_policy.FrameConvNet``)."""

    def __init__(self) -> None:
        super().__init__()
        self.c = trunk_layers()
        self.f = nn.Sequential(nn.Linear(spec.FEATURES * WINDOW, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                               nn.Linear(HIDDEN, spec.AVOID_N_ACTIONS))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        return self.f(self.c(x.reshape(n * WINDOW, 1, BINS)).reshape(n, -1))


class FrameTrunk(nn.Module):
    """A fitted :class:`FrameConvNet`'s per-frame layers, frozen: [..., 32] -> [..., 256] in (0, 1)."""

    def __init__(self) -> None:
        super().__init__()
        self.c = trunk_layers()
        for p in self.c.parameters():
            p.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        with torch.no_grad():
            return self.c(x.reshape(-1, 1, BINS)).reshape(*lead, spec.FEATURES)


class FrameD3rqn(nn.Module):
    """Table 3's D3RQN (``q``) over the frozen trunk's per-frame features: windows [B, 5, 32] ->
    Q [B, 5] at the last frame. ``q`` alone is what ships (``avoid_policy.onnx``), fed by the
    camera encoder distilled to the trunk's features."""

    def __init__(self, algo: str = "d3rqn") -> None:
        super().__init__()
        self.trunk = FrameTrunk()
        self.q = networks.make_avoid_net(algo)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.q(self.features(x))


def load_trunk(head: FrameD3rqn, frameconv: FrameConvNet) -> None:
    """Copy a fitted frameconv's per-frame layers into ``head``'s frozen trunk."""
    head.trunk.c.load_state_dict(frameconv.c.state_dict())


def step_index(X: np.ndarray) -> np.ndarray:
    """[N, 5] indices of the state whose labels belong to each frame of each stored window ``X``
    [N, 5, 32]: the state itself for the last frame, its predecessors in the same flight before it,
    and the flight's first state for the frames a window pads with its first scan (a state follows
    its predecessor when its window is the predecessor's shifted by one frame)."""
    linked = np.zeros(len(X), bool)
    linked[1:] = (X[1:, :-1] == X[:-1, 1:]).all(axis=(1, 2))
    pos = np.zeros(len(X), np.int64)  # decisions since the flight's first state, capped at WINDOW - 1
    for i in range(1, len(X)):
        pos[i] = min(pos[i - 1] + 1, WINDOW - 1) if linked[i] else 0
    back = np.arange(WINDOW - 1, -1, -1)[None, :]
    return np.arange(len(X))[:, None] - np.minimum(back, pos[:, None])


def label_sets(Y: np.ndarray, tolerance: float) -> tuple[torch.Tensor, torch.Tensor]:
    """From expert values [N, 5]: the label sets (within ``tolerance`` of the best) and the
    surviving sets (as many whole model steps survived as the best action), both bool [N, 5]."""
    ok = torch.from_numpy(Y >= Y.max(-1, keepdims=True) - tolerance)
    fl = np.floor(Y)
    return ok, torch.from_numpy(fl >= fl.max(-1, keepdims=True))
