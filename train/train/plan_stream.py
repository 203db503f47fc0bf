"""The planner's streaming form: the same Q-values as the window graph at a fraction of the cost.

The window graph (``planner.onnx``) runs, at every decision, 5 maps x 4 mirror views through the
convolutions and then the LSTM (1152 -> 1152, 10.6 M weights) over 5 steps from the zero state:
each decision reads the LSTM's weights 5 times.

The window of decision d is maps d-4..d from the zero state, so at any time 5 windows are in
flight, having consumed 5, 4, 3, 2 and 1 maps. A decision of the streaming form feeds only the
newest map: its 4 views through the convolutions, one input projection (shared by every window),
one recurrent product for the 4 windows that have a state (16 rows, one pass over the weights);
the window that has now consumed 5 maps gives Q, and a new window starts from zero. The first
decision feeds its map 5 times (its window is 5 copies of it, like the window form's
``window_fill``); the Q of those first 4 calls is not a decision.

``StreamPlanner``: ``(obs [1, 3, H, W], h [4, 4, F], c [4, 4, F]) -> (q [1, 12], h_out, c_out)``,
window axis oldest first (row 0 has consumed 4 maps), view axis as ``MirrorAveraged`` orders its
views. ``python -m train export`` writes it as ``planner_stream.onnx`` beside ``planner.onnx``;
``load_planner_onnx`` reads a shipped ``planner.onnx`` back into torch (its reference I/O checked),
so a stream can be made for a planner whose checkpoint is gone.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from train import networks, spec

WINDOW = spec.WINDOW
IN_FLIGHT = WINDOW - 1
"""Windows whose state crosses from one decision to the next (the fifth starts from zero)."""


class StreamPlanner(nn.Module):
    """One decision of ``networks.MirrorAveraged(PlannerQNet d3rqn)`` from the newest map and the
    states of the windows in flight (see the module docstring)."""

    def __init__(self, mirror: networks.MirrorAveraged) -> None:
        super().__init__()
        if not mirror.recurrent:
            raise ValueError("the streaming form needs the recurrent planner (d3rqn); dqn/d3qn have no state to carry")
        self.m = mirror

    def state_shape(self) -> tuple[int, int, int]:
        """Shape of ``h`` and ``c``: windows in flight, views, LSTM width."""
        return (IN_FLIGHT, self.m.VIEWS, self.m.hidden_size)

    def forward(self, obs: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        m = self.m
        lstm = m.net.lstm
        rows = obs.index_select(-2, m.rev_rows)
        views = torch.cat([obs, rows, obs.index_select(-1, m.rev_cols), rows.index_select(-1, m.rev_cols)])
        x = torch.flatten(m.net.convs(views), 1)  # [4 views, F]
        # the two biases stay separate parameters (the window graph's); their sum is folded at export
        xw = x @ lstm.weight_ih_l0.t() + (lstm.bias_ih_l0 + lstm.bias_hh_l0)  # [4, 4F], shared by every window
        gates = torch.cat([xw.unsqueeze(0) + h @ lstm.weight_hh_l0.t(), xw.unsqueeze(0)])  # [5, 4, 4F]; the new window from 0
        c_prev = torch.cat([c, torch.zeros_like(c[:1])])
        i, f, g, o = gates.chunk(4, dim=-1)
        c_new = torch.sigmoid(f) * c_prev + torch.sigmoid(i) * torch.tanh(g)
        h_new = torch.sigmoid(o) * torch.tanh(c_new)
        q = m.net.head(h_new[0])  # the window that has consumed 5 maps: [4 views, 12]
        back = torch.stack([q[v][m.perms[v]] for v in range(m.VIEWS)])
        return back.mean(0, keepdim=True), h_new[1:], c_new[1:]


def stream_states(stream: StreamPlanner, maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Feed ``maps`` [T, 3, H, W] in order from the zero state; returns the last call's Q and the
    state after it. With T = 5 the Q is the window graph's on those 5 maps."""
    h = torch.zeros(stream.state_shape())
    c = torch.zeros_like(h)
    q = torch.zeros(1, stream.m.net.n_actions)
    for t in range(maps.shape[0]):
        q, h, c = stream(maps[t : t + 1], h, c)
    return q, h, c


# ----------------------------------------------------------------------------- reading planner.onnx back


_ONNX_GATES = ("i", "o", "f", "c")
"""ONNX LSTM gate order in W, R and B; torch's is i, f, g (= c), o."""
_TORCH_GATES = ("i", "f", "c", "o")


def _onnx_to_torch_gates(w: np.ndarray, hidden: int) -> np.ndarray:
    blocks = {g: w[k * hidden : (k + 1) * hidden] for k, g in enumerate(_ONNX_GATES)}
    return np.concatenate([blocks[g] for g in _TORCH_GATES])


class PlannerOnnxError(ValueError):
    """A planner ONNX that is not the mirror-averaged Table 1 D3RQN this module can read back."""


def load_planner_onnx(path: Path, tolerance: float = 1e-4) -> tuple[networks.MirrorAveraged, dict]:
    """The mirror-averaged D3RQN planner in ``path`` (a ``planner.onnx`` written by
    ``python -m train export``) as a torch module, and its card. Checks the card (kind planner,
    d3rqn, mirror average) and that the module reproduces the file's reference output ``q``
    within ``tolerance``: a wrong weight mapping cannot pass silently."""
    import onnx
    from onnx import numpy_helper

    path = Path(path)
    card_path = path.with_suffix(".card.json")
    if not path.is_file() or not card_path.is_file():
        raise PlannerOnnxError(f"{path}: needs the ONNX file and its card {card_path.name} beside it (python -m train export writes both)")
    card = json.loads(card_path.read_text())
    if card.get("kind") != "planner" or card.get("algo") != "d3rqn" or not card.get("mirror_average"):
        raise PlannerOnnxError(
            f"{card_path}: kind {card.get('kind')!r}, algo {card.get('algo')!r}, mirror_average {card.get('mirror_average')!r}; "
            "the streaming form is made from the mirror-averaged d3rqn planner only")
    model = onnx.load(str(path))
    init = {i.name.removesuffix("__fp16"): numpy_helper.to_array(i).astype(np.float32) for i in model.graph.initializer}
    lstm_nodes = [n for n in model.graph.node if n.op_type == "LSTM"]
    if len(lstm_nodes) != 1:
        raise PlannerOnnxError(f"{path}: {len(lstm_nodes)} LSTM nodes, expected 1")
    w_name, r_name, b_name = lstm_nodes[0].input[1:4]
    net = networks.make_planner_net("d3rqn")
    mirror = networks.MirrorAveraged(net)
    hidden = net.hidden_size
    state = {}
    for k in (0, 2, 4):
        for p in ("weight", "bias"):
            name = f"avg.net.convs.{k}.{p}"
            if name not in init:
                raise PlannerOnnxError(f"{path}: no initialiser {name}")
            state[f"convs.{k}.{p}"] = init[name]
    state["lstm.weight_ih_l0"] = _onnx_to_torch_gates(init[w_name][0], hidden)
    state["lstm.weight_hh_l0"] = _onnx_to_torch_gates(init[r_name][0], hidden)
    b = init[b_name][0]
    state["lstm.bias_ih_l0"] = _onnx_to_torch_gates(b[: 4 * hidden], hidden)
    state["lstm.bias_hh_l0"] = _onnx_to_torch_gates(b[4 * hidden :], hidden)
    # the dueling head's weights are MatMul constants [F, A] and [F, 1] (transposed Linear weights)
    mats = {v.shape: v for k, v in init.items() if v.ndim == 2 and v.shape[0] == hidden}
    adv, val = mats.get((hidden, net.n_actions)), mats.get((hidden, 1))
    if adv is None or val is None or "avg.net.head.advantage.bias" not in init or "avg.net.head.value.bias" not in init:
        raise PlannerOnnxError(f"{path}: no dueling head ({hidden}x{net.n_actions} advantage, {hidden}x1 value) among the initialisers")
    state["head.advantage.weight"] = adv.T
    state["head.advantage.bias"] = init["avg.net.head.advantage.bias"]
    state["head.value.weight"] = val.T
    state["head.value.bias"] = init["avg.net.head.value.bias"]
    net.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in state.items()})
    mirror.eval()
    ref = path.with_suffix(".ref")
    maps = np.load(ref / "input_maps.npy")
    want = np.load(ref / "output_q.npy")
    with torch.no_grad():
        got = mirror(torch.from_numpy(maps)).numpy()
    err = float(np.abs(got - want).max())
    if not err <= tolerance:
        raise PlannerOnnxError(f"{path}: the weights read back give q {err:.3g} away from {ref.name}/output_q.npy (> {tolerance:g}); the file is not a planner this reader knows")
    return mirror, card
