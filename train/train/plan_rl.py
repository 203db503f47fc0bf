"""``python -m train plan-rl``: Algorithm 1 fine-tuning of a planner network toward the rule-free goal.

The imitation planner (``plan-imitate``, the pipeline's fine-tunes) flies with known-map rules in
``flightd plan``; without them (``--rules none``) it steps into obstacles on about a quarter of the
maps. This stage trains it on the outcome, the paper's Algorithm 1 (3.2, Table 5):

- the eq. 7 reward, as ``quadsim.PlanEnv.step`` returns it (+10 at the goal, -10 on a collision,
  ``K (d_curr - d_next - d_step)`` otherwise), times ``reward_scale``, with the distances read in
  steps (``distance_unit_px``; a stated reading: in pixels a detour of one sideways step costs more
  than a crash);
- the double-DQN target (eq. 5) and the dueling head (Table 1's D3RQN): ``train.dqn.DoubleDQN``;
- episodic replay of 5-map windows (``train.replay.EpisodeReplay`` with the sparse map deltas of
  ``DeltaCodec``, the runtime's padding);
- a hard target update every ``target_update`` gradient steps (Table 5: 1000), Adam at Table 5's
  learning rate, epsilon-greedy exploration.

Stated additions: the net starts from an imitation fit whose outputs are set cross-entropy scores,
not returns, so before the first update its output layers are scaled and shifted to fit the
returns of the first flights (``calibrate``; every greedy choice is kept). With ``margin_weight >
0`` the TD loss is joined by DQfD's large-margin loss (Hester et al. 2018, ``train.dqn.margin_loss``)
on the agent's own states, each labelled with its set of A*-optimal headings
(``quadsim.heading_costs``, the labels of ``plan-imitate``), so the ranking the imitation learned
holds where the returns do not yet separate the headings. With ``flip``, each sampled window is
mirrored (up-down, left-right, both or neither), its actions and labels permuted to match: the map
family is symmetric.

The behaviour policy is what ``flightd plan --rules none`` flies: the mirror average of the four
views (``networks.MirrorAveraged``), greedy on the raw scores, with exploration ``epsilon``. Its
``n_envs`` maps are stepped together and each decision runs the convolutions on the newest map only
(the window's other four maps' features are kept), so acting costs one conv pass per view.

Every ``val_every`` updates the mirror-averaged greedy planner flies the validation maps without
rules (``train.plan_fly.fly``, eval-plan's loop); ``curve.csv`` / ``curve.png`` are SR30 against
gradient steps, the first row the start. The run passes on the weights of the best validation point
(``select``), and keeps the last ones in ``last.pt``. Checkpoints (every ``checkpoint_every``
updates) hold the learner, the replay and the curve: a cut-off run continues from the last one with
fresh flights (the flights in progress are dropped, so a resumed run is not bit-equal to an
uninterrupted one).

Seeds: training maps ``seed_start ..`` (default 40,000.., after every imitation and DAgger map of
``train/configs/plan_full.toml``), validation ``val_seed_start ..`` (900,000.., plan-imitate's
learning-curve maps); the held-out range (1,000,000..) is refused.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
import torch

from train import config as cfglib
from train import networks, plan_fly, simenv, spec
from train.common import load_checkpoint, load_init, save_checkpoint, seed_everything, write_json
from train.dqn import DoubleDQN, discounted_returns, epsilon_at, output_layers, scale_q
from train.replay import Batch, DeltaCodec, EpisodeReplay

FLIP_ROWS = np.array(spec.PLAN_FLIP_ROWS)
FLIP_COLS = np.array(spec.PLAN_FLIP_COLS)


@dataclass
class PlanRlRecipe:
    """What one Algorithm 1 fine-tune learns: the fields ``plan-rl`` and ``plan-pipeline``'s ``rl``
    stage share."""

    decisions: int = 40_000
    """environment decisions in all"""
    n_envs: int = 32
    """maps flown together, one batched forward pass per decision"""
    seed_start: int = 40_000
    """first training map (map k of the run: seed_start + k)"""
    max_steps: int = 50
    """steps after which a training flight is truncated (the target bootstraps through it)"""
    learning_starts: int = 1_000
    """decisions before the first update"""
    train_every: int = 4
    """decisions per gradient step"""
    batch_size: int = 32
    """windows per gradient step (Table 5)"""
    replay_capacity: int = 100_000
    """transitions kept (whole flights, FIFO)"""
    gamma: float = 0.99
    """discount (Table 5)"""
    lr: float = 5e-5
    """Adam learning rate (Table 5)"""
    target_update: int = 1000
    """gradient steps between target-network copies (Table 5)"""
    loss: Literal["huber", "mse"] = "huber"
    """TD loss (mse is eq. 4)"""
    max_grad_norm: float = 10.0
    """gradient norm clip"""
    reward_scale: float = 0.1
    """eq. 7 reward times this (so the goal is +1 and a collision -1)"""
    eps_start: float = 0.1
    """exploration at the start (the net starts good, so low)"""
    eps_end: float = 0.02
    """exploration after eps_decay decisions"""
    eps_decay: int = 20_000
    """decisions over which epsilon falls linearly"""
    margin_weight: float = 1.0
    """weight of DQfD's margin loss on the A*-optimal heading sets (0: TD alone, and no A* labels)"""
    collide_weight: float = 0.0
    """weight of a loss pulling Q(s, a) to the collision's scaled reward (-10 x reward_scale, terminal:
    no bootstrap) for every heading ``a`` whose step from the visited state ``s`` collides
    (``quadsim.heading_outcomes``): the simulator's answer for the headings not taken, a stated
    addition to Algorithm 1 (0: off)"""
    margin: float = 0.3
    """DQfD margin l(a) for headings outside the optimal set, in scaled-return units (one sideways
    step costs 0.3 at the default unit and scale)"""
    flip: bool = True
    """mirror each sampled window at random (actions and labels permuted to match)"""
    calibrate: bool = True
    """before the first update, scale the advantages by ``advantage_scale`` and set the value stream
    to the mean return of the flights finished so far (``calibrate``; every greedy choice kept)"""
    advantage_scale: float = 0.15
    """factor on the imitation scores' advantages: the shipped planner's best-minus-worst score is
    ~13 (median, 64 training maps), a collision against the goal ~2 in scaled returns"""
    distance_unit_px: float = spec.PLAN_STEP_PX
    """unit of eq. 7's distances (``quadsim.PlanEnv``): the step length reads them in steps; 1 reads
    them in pixels, where any detour of over 6.7 px of extra path is worth less than a crash
    (session 44: a run in pixels, whose calibration also squashed the scores 24-fold, fell from
    SR30 0.755 to 0.635 in 500 updates; the run does not separate the two causes)"""
    val_every: int = 500
    """gradient steps between validation points (and one at the start and one at the end)"""
    val_maps: int = 200
    """validation maps a point (mirror average, no rules, 30 steps)"""
    val_seed_start: int = 900_000
    """first validation map"""
    select: Literal["best_validation", "last"] = "best_validation"
    """weights passed on: the best validation point's (the earliest on a tie, so the start unless RL
    beat it) or the last"""
    checkpoint_every: int = 250
    """gradient steps between resumable checkpoints"""
    seed: int = 1
    """exploration, sampling and replay seed"""


@dataclass
class PlanRlConfig(PlanRlRecipe):
    """Fine-tune a planner network by Algorithm 1 (double DQN on eq. 7) toward flying without rules."""

    algo: Literal["dqn", "d3qn", "d3rqn"] = "d3rqn"
    """network (must match the start weights)"""
    init_from: Path | None = None
    """start from this planner checkpoint (plan-imitate's or plan-pipeline's)"""
    init_onnx: Path | None = None
    """or from a shipped mirror-averaged ``planner.onnx`` (weights read back, its reference I/O checked)"""
    threads: int = 2
    """torch CPU threads"""
    run_root: Path = Path("runs")
    """folder holding one subfolder per run"""
    run_name: str | None = None
    """run folder name; default plan-rl__<algo>__s<seed>"""
    resume: bool = True
    """continue from runs/<run>/checkpoint.pt when it exists"""


# ---------------------------------------------------------------- acting


class MirrorActor:
    """Greedy scores of ``MirrorAveraged(net)`` on ``n`` windows, fed one map per decision: the
    4 views' conv features of each window's 5 maps are kept, so a decision runs the convolutions on
    the newest map only. Equal (to float rounding) to ``MirrorAveraged(net)`` on the full windows."""

    def __init__(self, net: networks.PlannerQNet, n: int, window: int = spec.WINDOW) -> None:
        self.net = net
        self.mirror = networks.MirrorAveraged(net)
        self.feats = torch.zeros(n, window, networks.MirrorAveraged.VIEWS, net.hidden_size)

    def _features(self, maps: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(maps, np.float32))
        m = self.mirror
        rows = x.index_select(-2, m.rev_rows)
        views = torch.cat([x, rows, x.index_select(-1, m.rev_cols), rows.index_select(-1, m.rev_cols)])
        z = torch.flatten(self.net.convs(views), 1)
        return z.reshape(m.VIEWS, len(maps), -1).transpose(0, 1)  # [k, views, F]

    @torch.no_grad()
    def reset(self, slots: Sequence[int], maps: np.ndarray) -> None:
        """Windows ``slots`` start on ``maps`` (the first map repeated, the runtime's fill)."""
        self.feats[list(slots)] = self._features(maps)[:, None]

    @torch.no_grad()
    def push(self, slots: Sequence[int], maps: np.ndarray) -> None:
        """The newest map of each window in ``slots``."""
        idx = list(slots)
        f = self.feats[idx]
        self.feats[idx] = torch.cat([f[:, 1:], self._features(maps)[:, None]], dim=1)

    @torch.no_grad()
    def scores(self, slots: Sequence[int]) -> np.ndarray:
        """Mirror-averaged scores ``[k, 12]`` of the windows ``slots``."""
        net, m = self.net, self.mirror
        f = self.feats[list(slots)]  # [k, T, V, F]
        k, t = f.shape[:2]
        z = f.permute(2, 0, 1, 3).reshape(m.VIEWS * k, t, -1)  # view-major, as MirrorAveraged
        z = net.lstm(z)[0] if net.lstm is not None else net.fc(z)
        q = net.head(z[:, -1]).reshape(m.VIEWS, k, -1)
        return torch.stack([q[v][:, m.perms[v]] for v in range(m.VIEWS)]).mean(0).numpy()


def flip_batch(batch: Batch, rng: np.random.Generator) -> Batch:
    """Each window (and its next window) mirrored up-down and left-right with probability 1/2 each,
    its action and expert set permuted to the mirrored headings (``spec.PLAN_FLIP_*``, each its own
    inverse)."""
    obs, nxt = batch.obs.copy(), batch.next_obs.copy()
    acts = batch.actions.copy()
    expert = None if batch.expert is None else batch.expert.copy()
    for axis, perm in ((-2, FLIP_ROWS), (-1, FLIP_COLS)):
        sel = rng.random(len(acts)) < 0.5
        if sel.any():
            obs[sel] = np.flip(obs[sel], axis=axis)
            nxt[sel] = np.flip(nxt[sel], axis=axis)
            acts[sel] = perm[acts[sel]]
            if expert is not None:  # one or more blocks of per-heading flags (plan-rl: optimal, collided)
                blocks = expert.shape[1] // len(perm)
                expert[sel] = expert[sel][:, np.concatenate([perm + b * len(perm) for b in range(blocks)])]
    return Batch(np.ascontiguousarray(obs), np.ascontiguousarray(nxt), acts, batch.rewards, batch.terminated, expert)


def state_labels(qs, env, info, optimal: bool, collided: bool) -> np.ndarray:
    """Per-heading flags of the env's current state, ``[24]``: the A*-optimal headings
    (``quadsim.heading_costs``' minimisers; none where every heading is hopeless) and the headings
    whose step collides (``quadsim.heading_outcomes``); a block not asked for is all False."""
    occ = np.ascontiguousarray(env.occupancy(), dtype=np.uint8)
    pos = (float(info["position_px"][0]), float(info["position_px"][1]))
    goal = (float(info["goal_px"][0]), float(info["goal_px"][1]))
    out = np.zeros(2 * spec.PLAN_N_ACTIONS, bool)
    if optimal:
        c = np.array([np.inf if v is None else float(v) for v in qs.heading_costs(occ, pos, goal)])
        if np.isfinite(c).any():
            out[: spec.PLAN_N_ACTIONS] = c == c.min()
    if collided:
        out[spec.PLAN_N_ACTIONS:] = np.array(qs.heading_outcomes(occ, pos, goal)) == "collided"
    return out


def collide_loss(q: torch.Tensor, collided: torch.Tensor, target: float) -> torch.Tensor:
    """Huber loss of Q toward ``target`` over the (state, heading) pairs flagged in ``collided``
    ``[B, A]`` (0 when none is)."""
    if not bool(collided.any()):
        return q.sum() * 0.0
    return torch.nn.functional.smooth_l1_loss(q[collided], torch.full_like(q[collided], target))


class _Flight:
    def __init__(self, seed: int, first: np.ndarray) -> None:
        self.seed = seed
        self.obs = [first]
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self.terminated: list[bool] = []
        self.expert: list[np.ndarray] = []
        self.success = False

    def windows(self) -> np.ndarray:
        """The single-view window of every step, ``[len(actions), 5, 3, H, W]`` (calibration)."""
        seq = np.stack(self.obs)
        idx = np.maximum(np.arange(len(self.actions))[:, None] + np.arange(-spec.WINDOW + 1, 1)[None, :], 0)
        return seq[idx]


@torch.no_grad()
def calibrate(net: networks.PlannerQNet, flights: list[_Flight], gamma: float, advantage_scale: float) -> dict[str, Any]:
    """Put the imitation scores on the scale of the returns, keeping every greedy choice.

    A set cross-entropy is blind to a per-state constant, so the dueling head's value stream never
    learned anything (session 44: the start's Q of the actions flown explained 0.4 % of the variance
    of their returns). So: the advantages times ``advantage_scale``, the value stream set to the
    constant that makes the mean Q of the actions flown the mean return over the steps of flights
    that ended at the goal or in a collision (their returns are known); TD learning then fits the
    value. A plain head (dqn) is scaled and shifted as a whole. Nothing is applied without such
    steps."""
    wins, acts, gs = [], [], []
    for f in flights:
        if f.terminated and f.terminated[-1]:
            wins.append(f.windows())
            acts += f.actions
            gs.append(discounted_returns(f.rewards, gamma))
    if not wins:
        return {"applied": False, "steps": 0}
    x, g = torch.from_numpy(np.concatenate(wins)), np.concatenate(gs)
    a = torch.tensor(acts)[:, None]
    q0 = net(x).gather(1, a).squeeze(1).double().numpy()
    layers = output_layers(net)
    if len(layers) == 2:  # dueling: value, advantage
        value, adv = layers
        value.weight.zero_()
        value.bias.zero_()
        adv.weight.mul_(advantage_scale)
        adv.bias.mul_(advantage_scale)
        shift = float(g.mean() - net(x).gather(1, a).squeeze(1).double().numpy().mean())
        value.bias.fill_(shift)
    else:
        scale_q(net, advantage_scale)
        shift = float(g.mean() - net(x).gather(1, a).squeeze(1).double().numpy().mean())
        scale_q(net, 1.0, shift)
    q1 = net(x).gather(1, a).squeeze(1).double().numpy()

    def r2(q: np.ndarray) -> float:
        return float(1 - ((q - g) ** 2).sum() / max(((g - g.mean()) ** 2).sum(), 1e-12))

    return {"applied": True, "steps": len(g), "advantage_scale": advantage_scale, "shift": shift, "q_mean_before": float(q0.mean()),
            "q_mean_after": float(q1.mean()), "return_mean": float(g.mean()), "return_std": float(g.std()),
            "r2_before_fit": float(np.corrcoef(q0, g)[0, 1] ** 2) if len(g) > 1 and q0.std() > 0 and g.std() > 0 else float("nan"),
            "r2_after": r2(q1)}


# ---------------------------------------------------------------- validation


def sr30_flights(net: networks.PlannerQNet, seeds: Sequence[int]) -> list[dict]:
    """``flightd plan --rules none``'s planner (mirror average, raw argmax) flown greedily on
    ``seeds``: per map ``seed``, ``success`` (goal within 30 steps), ``steps``, ``astar_steps``, ``return`` (eq. 7)."""
    recs = plan_fly.fly(networks.MirrorAveraged(net), seeds, 30, "none")
    return [{"seed": r["seed"], "success": bool(r["success"]), "steps": r["steps"], "astar_steps": r["astar_steps"], "return": r["return"]} for r in recs]


def _val_point(net, cfg: PlanRlRecipe, updates: int, decisions: int) -> dict[str, Any]:
    recs = sr30_flights(net, range(cfg.val_seed_start, cfg.val_seed_start + cfg.val_maps))
    ok = [r for r in recs if r["success"]]
    return {"updates": updates, "decisions": decisions, "val_sr30": len(ok) / max(len(recs), 1), "val_maps": len(recs),
            "val_return": float(np.mean([r["return"] for r in recs])),
            "val_astar_ratio": float(np.mean([r["steps"] / r["astar_steps"] for r in ok])) if ok else float("nan")}


# ---------------------------------------------------------------- the loop


def check_seeds(cfg: PlanRlRecipe) -> None:
    """Refuse training or validation maps in the held-out range, or overlapping each other."""
    held = simenv.eval_seed_start()
    train_stop = cfg.seed_start + cfg.decisions + cfg.n_envs  # at most one map per decision, plus the first n_envs
    val = range(cfg.val_seed_start, cfg.val_seed_start + cfg.val_maps)
    if train_stop > held or val.stop > held:
        raise ValueError(f"rl maps reach the held-out range (>= {held}): training {cfg.seed_start}..{train_stop - 1}, "
                         f"validation {val.start}..{val.stop - 1}; pick lower seed_start / val_seed_start")
    if cfg.seed_start < val.stop and val.start < train_stop:
        raise ValueError(f"rl training maps {cfg.seed_start}..{train_stop - 1} overlap the validation maps {val.start}..{val.stop - 1}")


def train(cfg: PlanRlConfig) -> dict[str, Any]:
    """Run (or continue) the fine-tune into ``run_root/run_name`` from ``init_from`` or
    ``init_onnx``; returns what it measured."""
    if cfg.loss not in ("huber", "mse") or cfg.select not in ("best_validation", "last"):
        raise ValueError(f"loss {cfg.loss!r} / select {cfg.select!r}: choose huber|mse and best_validation|last")
    if cfg.n_envs <= 0 or cfg.train_every <= 0 or cfg.batch_size <= 0 or cfg.val_every <= 0:
        raise ValueError("n_envs, train_every, batch_size and val_every must be positive")
    check_seeds(cfg)
    seed_everything(cfg.seed, cfg.threads)
    run = Path(cfg.run_root) / (cfg.run_name or f"plan-rl__{cfg.algo}__s{cfg.seed}")
    run.mkdir(parents=True, exist_ok=True)
    ckpt_path = run / "checkpoint.pt"
    net = networks.make_planner_net(cfg.algo)
    if cfg.init_from is not None:
        init, base = load_init(cfg.init_from, "planner", cfg.algo)
        net.load_state_dict(init["model"])
    elif cfg.init_onnx is not None:
        from train import plan_stream

        if cfg.algo != "d3rqn":
            raise ValueError(f"init_onnx reads the mirror-averaged d3rqn planner; algo is {cfg.algo}")
        mirror, card = plan_stream.load_planner_onnx(Path(cfg.init_onnx))
        net.load_state_dict(mirror.net.state_dict())
        from train.avoid_pipeline.stages import file_sha256

        base = {"onnx": Path(cfg.init_onnx).name, "sha256": file_sha256(Path(cfg.init_onnx)), "method": card.get("training", {}).get("method")}
    else:
        raise ValueError("plan-rl needs start weights: --init-from CHECKPOINT or --init-onnx onnx-models/planner.onnx")
    agent = DoubleDQN(net, cfg.lr, cfg.gamma, cfg.target_update, cfg.max_grad_norm, cfg.loss, margin_weight=cfg.margin_weight, margin=cfg.margin)
    replay = EpisodeReplay(cfg.replay_capacity, spec.WINDOW, DeltaCodec())
    rng = np.random.default_rng(cfg.seed)
    rows: list[dict] = []
    best: dict[str, Any] = {}
    decisions = episodes = successes = collisions = 0
    next_seed = cfg.seed_start
    calibration: dict[str, Any] = {"applied": False, "skipped": "calibrate = false"}
    times = {"act_s": 0.0, "labels_s": 0.0, "env_s": 0.0, "update_s": 0.0, "val_s": 0.0}
    wall0 = 0.0
    if cfg.resume and ckpt_path.exists():
        ck = load_checkpoint(ckpt_path)
        if ck.get("finished") and (run / "train_result.json").exists():
            print(f"{run}: finished at update {ck['step']}, {ck['decisions']} decisions; nothing to do")
            return json.loads((run / "train_result.json").read_text())
        agent.load_state(ck["learner"])
        replay.load_state(ck["replay"])
        rows, best, calibration, times = ck["curve"], ck["best"], ck["calibration"], ck["times"]
        decisions, episodes, successes, collisions, next_seed = ck["decisions"], ck["episodes"], ck["successes"], ck["collisions"], ck["next_seed"]
        wall0, base = ck["wall_s"], ck.get("init") or base
        rng.bit_generator.state = ck["numpy_rng_state"]
        torch.set_rng_state(ck["torch_rng"])
        print(f"resumed {run} at update {agent.updates}, {decisions} decisions")
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from train.report import write_curve

    writer = SummaryWriter(str(run))
    t_start = time.perf_counter()

    def wall() -> float:
        return wall0 + time.perf_counter() - t_start

    method = ("Algorithm 1 fine-tune (double DQN on eq. 7" + (", DQfD margin on A*-optimal sets" if cfg.margin_weight > 0 else "")
              + (", collision targets for the headings not taken" if cfg.collide_weight > 0 else "")
              + (", calibrated start" if cfg.calibrate else "") + (", mirror augmentation" if cfg.flip else "") + ")")

    def checkpoint(finished: bool = False) -> None:
        save_checkpoint(ckpt_path, {
            "finished": finished,
            "kind": "planner", "algo": cfg.algo, "method": method, "model": {k: v.cpu() for k, v in net.state_dict().items()},
            "learner": agent.state(), "replay": replay.state(), "curve": rows, "best": best, "calibration": calibration, "times": times,
            "config": cfglib.to_dict(cfg), "seed": cfg.seed, "step": agent.updates, "decisions": decisions, "episodes": episodes,
            "successes": successes, "collisions": collisions, "next_seed": next_seed, "wall_s": wall(), "init": base,
            "run_name": run.name, "run_dir": str(run), "numpy_rng_state": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
        })

    def validate_point() -> None:
        tv = time.perf_counter()
        net.eval()
        row = _val_point(net, cfg, agent.updates, decisions)
        times["val_s"] += time.perf_counter() - tv
        rows.append(row)
        if not best or row["val_sr30"] > best["val_sr30"]:
            best.clear()
            best.update(updates=agent.updates, val_sr30=row["val_sr30"], state=copy.deepcopy(net.state_dict()))
        writer.add_scalar("rl/val_sr30", row["val_sr30"], agent.updates)
        write_curve(rows, run, "planner RL fine-tuning (no rules)", y="val_sr30", count="val_maps", unit="validation maps")

    if not rows:
        validate_point()
        checkpoint()
    qs = simenv.quadsim()
    n = cfg.n_envs
    envs = [qs.PlanEnv(max_steps=cfg.max_steps, distance_unit_px=cfg.distance_unit_px) for _ in range(n)]
    actor = MirrorActor(net, n)
    flights: list[_Flight] = []
    for env in envs:
        flights.append(_Flight(next_seed, np.asarray(env.reset(next_seed), np.float32)))
        next_seed += 1
    infos = [env.info() for env in envs]
    actor.reset(range(n), np.stack([f.obs[0] for f in flights]))
    finished: list[_Flight] = []  # flights before the first update, for the calibration
    use_labels = cfg.margin_weight > 0 or cfg.collide_weight > 0
    last_ckpt, last_val = agent.updates, rows[-1]["updates"]
    bar = tqdm(total=cfg.decisions, initial=decisions, desc="plan-rl", unit="dec", mininterval=2.0)
    st = None
    while decisions < cfg.decisions:
        t0 = time.perf_counter()
        net.eval()
        q = actor.scores(range(n))
        t1 = time.perf_counter()
        if use_labels:
            for f, env, info in zip(flights, envs, infos):
                f.expert.append(state_labels(qs, env, info, cfg.margin_weight > 0, cfg.collide_weight > 0))
        t2 = time.perf_counter()
        eps = epsilon_at(decisions, cfg.eps_start, cfg.eps_end, cfg.eps_decay)
        explore = rng.random(n) < eps
        actions = np.where(explore, rng.integers(spec.PLAN_N_ACTIONS, size=n), q.argmax(1))
        done, new_obs = [], []
        for j, (env, f) in enumerate(zip(envs, flights)):
            obs, r, term, trunc, info = env.step(int(actions[j]))
            infos[j] = info
            obs = np.asarray(obs, np.float32)
            f.actions.append(int(actions[j]))
            f.rewards.append(float(r) * cfg.reward_scale)
            f.terminated.append(bool(term))
            f.obs.append(obs)
            new_obs.append(obs)
            if term or trunc:
                f.success = bool(info.get("success", False))
                done.append(j)
        actor.push(range(n), np.stack(new_obs))
        for j in done:
            f = flights[j]
            replay.push(np.stack(f.obs), f.actions, f.rewards, f.terminated, np.stack(f.expert) if use_labels else None)
            episodes += 1
            successes += int(f.success)
            collisions += int(f.terminated[-1] and not f.success)
            if agent.updates == 0:
                finished.append(f)
            obs = np.asarray(envs[j].reset(next_seed), np.float32)
            infos[j] = envs[j].info()
            flights[j] = _Flight(next_seed, obs)
            next_seed += 1
        if done:
            actor.reset(done, np.stack([flights[j].obs[0] for j in done]))
        decisions += n
        bar.update(n)
        times["act_s"] += t1 - t0
        times["labels_s"] += t2 - t1
        times["env_s"] += time.perf_counter() - t2
        due = max(0, (decisions - cfg.learning_starts) // cfg.train_every)
        if agent.updates < due and len(replay) >= cfg.batch_size:
            tu = time.perf_counter()
            if agent.updates == 0 and cfg.calibrate and not calibration.get("applied"):
                net.eval()
                calibration = calibrate(net, finished, cfg.gamma, cfg.advantage_scale)
                agent.sync_target()
                finished.clear()
            while agent.updates < due:
                b = replay.sample(cfg.batch_size, rng)
                b = flip_batch(b, rng) if cfg.flip else b
                aux = None
                if b.expert is not None:
                    collided = torch.from_numpy(b.expert[:, spec.PLAN_N_ACTIONS:])
                    b = dataclasses.replace(b, expert=b.expert[:, : spec.PLAN_N_ACTIONS] if cfg.margin_weight > 0 else None)
                    if cfg.collide_weight > 0:
                        def aux(q: torch.Tensor, collided=collided) -> torch.Tensor:
                            return cfg.collide_weight * collide_loss(q, collided, -10.0 * cfg.reward_scale)
                st = agent.update(b, aux)
                if agent.updates % 50 == 0:
                    writer.add_scalar("rl/loss", st.loss, agent.updates)
                    writer.add_scalar("rl/q_mean", st.q_mean, agent.updates)
                    writer.add_scalar("rl/margin_loss", st.margin_loss, agent.updates)
                    writer.add_scalar("rl/expert_agreement", st.expert_agreement, agent.updates)
                    writer.add_scalar("rl/epsilon", eps, agent.updates)
                    writer.add_scalar("rl/training_success_rate", successes / max(episodes, 1), agent.updates)
            times["update_s"] += time.perf_counter() - tu
            if agent.updates - last_val >= cfg.val_every:
                last_val = agent.updates
                validate_point()
            if agent.updates - last_ckpt >= cfg.checkpoint_every:
                last_ckpt = agent.updates
                checkpoint()
            if st is not None:
                bar.set_postfix(upd=agent.updates, loss=f"{st.loss:.3f}", sr=f"{successes / max(episodes, 1):.3f}", val=f"{rows[-1]['val_sr30']:.3f}")
    bar.close()
    if rows[-1]["updates"] != agent.updates:
        validate_point()
    torch.save({k: v.cpu() for k, v in net.state_dict().items()}, run / "last.pt")
    if cfg.select == "best_validation":
        net.load_state_dict(best["state"])
    checkpoint(finished=True)  # its "model" is the selected weights, what export and eval-plan read
    writer.close()
    acted = times["act_s"] + times["labels_s"] + times["env_s"]
    result = {
        "run": str(run), "checkpoint": str(ckpt_path), "updates": agent.updates, "decisions": decisions, "episodes": episodes,
        "training_success_rate": successes / max(episodes, 1), "training_collision_rate": collisions / max(episodes, 1),
        "select": cfg.select, "selected_updates": best["updates"] if cfg.select == "best_validation" else agent.updates,
        "val_start": rows[0]["val_sr30"], "val_selected": best["val_sr30"] if cfg.select == "best_validation" else rows[-1]["val_sr30"],
        "val_end": rows[-1]["val_sr30"], "calibration": calibration,
        "env_decisions_per_s": decisions / acted if acted else None,
        "env_decisions_per_s_without_labels": decisions / (acted - times["labels_s"]) if acted > times["labels_s"] else None,
        "updates_per_s": agent.updates / times["update_s"] if times["update_s"] and agent.updates else None,
        **{k: round(v, 2) for k, v in times.items()}, "wall_s": round(wall(), 1), "curve": rows,
    }
    write_json(run / "train_result.json", result)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(PlanRlConfig, argv, prog="python -m train plan-rl")
    try:
        got = train(cfg)
    except ValueError as exc:
        import sys

        print(f"plan-rl: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in got.items() if k != "curve"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
