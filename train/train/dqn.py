"""Double DQN on observation windows, shared by the avoidance and planning trainers.

Loss eq. 4 on the last step of each window, with the double-DQN target of eq. 5 as used by
D3QN/D3RQN: the online net picks ``argmax_a Q(Omega_{t+1}, a; theta)``, the target net
evaluates it. Targets do not bootstrap through terminations (collision, goal); a truncation
(the 50-decision success, a planner step limit) does bootstrap.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from train.networks import QNet
from train.replay import Batch


@dataclass
class UpdateStats:
    loss: float
    q_mean: float
    target_mean: float
    grad_norm: float
    margin_loss: float = 0.0
    """the demonstration term J_E (0 without an expert)"""
    expert_agreement: float = float("nan")
    """fraction of expert-labelled samples whose greedy action is the expert's"""


def margin_loss(q: torch.Tensor, optimal: torch.Tensor, margin: float) -> tuple[torch.Tensor, torch.Tensor]:
    """DQfD's large-margin demonstration loss (Hester et al. 2018, eq. 2) with ties allowed:
    ``J_E = max_a [Q(s, a) + l(a)] - max_{a in E} Q(s, a)``, where ``E`` is the set of expert
    actions at ``s`` (``optimal[b, a]`` True; several headings are often equally short) and
    ``l(a) = margin`` for ``a`` outside ``E``, 0 inside. Averaged over samples with a non-empty
    ``E``. It pushes an expert action to be greedy by ``margin`` while the TD loss keeps Q a value
    estimate.

    Returns (loss, agreement): agreement is the fraction of those samples whose greedy action
    is already in ``E``."""
    has = optimal.any(dim=1)
    if not bool(has.any()):
        return q.sum() * 0.0, torch.tensor(float("nan"))
    qe, opt = q[has], optimal[has]
    bonus = (~opt).to(qe.dtype) * margin
    best_expert = qe.masked_fill(~opt, float("-inf")).max(dim=1).values
    loss = ((qe + bonus).max(dim=1).values - best_expert).mean()
    agree = opt.gather(1, qe.argmax(dim=1, keepdim=True)).float().mean()
    return loss, agree


def epsilon_at(step: int, start: float, end: float, decay_steps: int) -> float:
    """Linear schedule from ``start`` to ``end`` over ``decay_steps`` env steps, then flat."""
    if decay_steps <= 0 or step >= decay_steps:
        return end
    frac = max(step, 0) / decay_steps
    return start + frac * (end - start)


@torch.no_grad()
def greedy_action(net: QNet, window: np.ndarray) -> int:
    """argmax_a Q(Omega_t, a) for one window ``[T, ...]`` (eq. 6), on the net's device."""
    device = next(net.parameters()).device
    q = net(torch.as_tensor(window, dtype=torch.float32, device=device).unsqueeze(0))
    return int(q.argmax(dim=-1).item())


def epsilon_greedy(net: QNet, window: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
    if rng.random() < epsilon:
        return int(rng.integers(net.n_actions))
    return greedy_action(net, window)


def discounted_returns(rewards: list[float], gamma: float) -> np.ndarray:
    """G_t = r_t + gamma G_{t+1} over one flight, with G after its last step 0."""
    g = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        g[t] = acc
    return g


def output_layers(qnet: torch.nn.Module) -> list[torch.nn.Linear]:
    """The linear layers whose outputs sum to the net's Q (the dueling head's value and
    advantage, or the plain head): scaling them all by s scales Q by s."""
    head = qnet.head
    if isinstance(head, torch.nn.Linear):
        return [head]
    layers = [m for m in (getattr(head, "value", None), getattr(head, "advantage", None)) if isinstance(m, torch.nn.Linear)]
    if len(layers) != 2:
        raise TypeError(f"{type(head).__name__}: not a dueling head or a Linear; cannot scale its Q")
    return layers


def scale_q(net: torch.nn.Module, scale: float, shift: float = 0.0) -> None:
    """Make ``net``'s Q ``scale * Q + shift`` for every action (``scale > 0`` keeps every greedy
    choice): the output layers' weights and biases times ``scale``, ``shift`` added to the value
    stream's bias (a plain head: to every action's bias)."""
    layers = output_layers(net)
    with torch.no_grad():
        for layer in layers:
            layer.weight.mul_(scale)
            layer.bias.mul_(scale)
        layers[0].bias.add_(shift)


class DoubleDQN:
    """Online/target pair with Adam; ``update`` does one gradient step on a replay batch."""

    def __init__(
        self,
        net: QNet,
        lr: float,
        gamma: float,
        target_update: int,
        max_grad_norm: float,
        loss: str = "mse",
        device: str = "cpu",
        margin_weight: float = 0.0,
        margin: float = 0.8,
    ) -> None:
        if loss not in ("mse", "huber"):
            raise ValueError(f"loss must be mse or huber, got {loss!r}")
        self.device = torch.device(device)
        self.online = net.to(self.device)
        self.target = copy.deepcopy(net).eval()
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=lr)
        self.gamma = gamma
        self.target_update = target_update
        self.max_grad_norm = max_grad_norm
        self.loss_kind = loss
        self.margin_weight = margin_weight
        self.margin = margin
        self.updates = 0

    def td_target(self, batch: Batch) -> torch.Tensor:
        dev = self.device
        next_obs = torch.as_tensor(batch.next_obs, dtype=torch.float32, device=dev)
        rewards = torch.as_tensor(batch.rewards, dtype=torch.float32, device=dev)
        not_done = 1.0 - torch.as_tensor(batch.terminated, dtype=torch.float32, device=dev)
        with torch.no_grad():
            best = self.online(next_obs).argmax(dim=-1, keepdim=True)
            q_next = self.target(next_obs).gather(1, best).squeeze(1)
        return rewards + self.gamma * not_done * q_next

    def update(self, batch: Batch, aux=None) -> UpdateStats:
        """One gradient step; ``aux``, if given, maps the online net's ``Q(Omega_t, .)`` ``[B, A]``
        to a loss added to the TD (and margin) loss."""
        self.online.train()
        obs = torch.as_tensor(batch.obs, dtype=torch.float32, device=self.device)
        actions = torch.as_tensor(batch.actions, dtype=torch.int64, device=self.device)
        target = self.td_target(batch)
        q_all = self.online(obs)
        q = q_all.gather(1, actions[:, None]).squeeze(1)
        loss = F.mse_loss(q, target) if self.loss_kind == "mse" else F.smooth_l1_loss(q, target)
        je, agree = torch.zeros(()), torch.tensor(float("nan"))
        if self.margin_weight > 0.0 and batch.expert is not None:
            je, agree = margin_loss(q_all, torch.as_tensor(batch.expert, dtype=torch.bool, device=self.device), self.margin)
            loss = loss + self.margin_weight * je
        if aux is not None:
            loss = loss + aux(q_all)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.online.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self.updates += 1
        if self.updates % self.target_update == 0:
            self.sync_target()
        return UpdateStats(float(loss.item()), float(q.mean().item()), float(target.mean().item()), float(grad_norm), float(je.item()), float(agree.item()))

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def state(self) -> dict:
        return {
            "model": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state(self, state: dict) -> None:
        self.online.load_state_dict(state["model"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])  # moves its state to the params' device
        self.updates = int(state["updates"])
