"""``python -m train plan-imitate``: train a planner network (Table 1 D3RQN, or the DQN / D3QN
baselines) by imitating the A* lattice optimum, with DART noise and DAgger rounds.

Why not Algorithm 1 alone: on this 2-core CPU a Table 1 TD update takes 0.5-2 s, and a DQfD run
(``train plan --expert astar``) of 2,293 updates memorised its ~2,000 training maps (agreement
with the optimal headings 0.60 on them, 0.15 on held-out maps). What generalises is many maps:
this trainer labels every state it sees with its *set* of optimal headings
(``quadsim.heading_costs``: steps to the goal after each heading; ties are common) and fits the
net's 12 outputs with a set cross-entropy, ``-log sum_{a in optimal} softmax(Q)_a``, at every
position of each 5-map window. The outputs are then action scores (argmax = heading, eq. 6), not
discounted returns; the network, its input window and its greedy use are unchanged.

Data: expert rollouts on maps ``map_seed_start .. +maps`` (training seeds, below the evaluation
range) that take a random non-colliding heading with probability ``noise`` (DART, so recovery
states are seen), then ``dagger_rounds`` rounds that fly the current net greedily on fresh
training maps and label the states it visits (DAgger). Validation flies greedily on maps
``val_seed_start ..`` (below 1,000,000, disjoint from training maps and from eval-plan's
held-out range). Checkpoints (``kind: planner``) are what ``eval-plan`` and ``export`` read.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import torch
from tqdm import tqdm

from train import config as cfglib
from train import networks, plan_fly, simenv, spec
from train.common import ArrayStore, load_checkpoint, load_init, save_checkpoint, seed_everything

MAP_H, MAP_W = 120, 160
PLANE = MAP_H * MAP_W
FLIP_ROWS = np.array(spec.PLAN_FLIP_ROWS)
FLIP_COLS = np.array(spec.PLAN_FLIP_COLS)
POS_SLOTS = 32
"""flat indices of the position disc per state (radius 2 px covers at most 16 cells)"""


@dataclass
class ImitateRecipe:
    """What one imitation run learns (maps, budget, DAgger rounds, flights): the fields that
    ``plan-imitate`` and each stage of ``plan-pipeline`` share."""

    seed: int = 1
    """seed for network init, noise, batch sampling"""
    maps: int = 12_000
    """expert-rollout maps (seeds map_seed_start ..)"""
    map_seed_start: int = 0
    """first training map seed; DAgger maps follow the expert maps"""
    noise: float = 0.25
    """probability of a random non-colliding heading in expert rollouts (DART)"""
    rollout_steps: int = 40
    """longest rollout, steps"""
    updates: int = 12_000
    """gradient steps"""
    batch_size: int = 32
    """windows per gradient step (Table 5)"""
    lr: float = 3e-4
    """Adam learning rate (Table 5 uses 5e-5 for TD learning; a supervised fit can go faster)"""
    lr_final: float | None = None
    """with a value, the learning rate follows a cosine from ``lr`` down to this over the run
    (computed from the update count, so a resumed run keeps its schedule); None keeps ``lr``
    constant. A constant rate left the fine-tune at 0.964 training agreement: it underfits"""
    max_grad_norm: float = 10.0
    """gradient-norm clip"""
    dagger_rounds: int = 3
    """rounds of flying the current net on fresh maps and labelling what it visits"""
    dagger_maps: int = 1500
    """maps per DAgger round"""
    dagger_seed_start: int | None = None
    """first DAgger map seed; default right after the expert maps (map_seed_start + maps)"""
    val_every: int = 1000
    """gradient steps between validation flights"""
    val_maps: int = 200
    """validation maps (greedy, 30 steps), seeds val_seed_start .."""
    val_seed_start: int = 900_000
    """first validation seed: below the evaluation range, above every training map"""
    checkpoint_every: int = 500
    """gradient steps between resumable checkpoints (and one at the end)"""
    mask: bool = False
    """DAgger and validation flights use the known-obstacle mask (`flightd plan --rules mask`),
    so the states labelled are the ones a masked planner visits"""
    flip: bool = False
    """augment every window with a random left-right and up-down mirror (headings permuted to
    match): the map family is symmetric, and 4 mirror images give 4x the maps"""


@dataclass
class ImitateConfig(ImitateRecipe):
    """Imitate the A* optimum on many maps (DART + DAgger) with a Table 1 planner network."""

    algo: Literal["dqn", "d3qn", "d3rqn"] = "d3rqn"
    """network: D3RQN (Table 1) or a baseline with the same layer count (4.1.2)"""
    workers: int = 2
    """processes that label states (quadsim.heading_costs)"""
    threads: int = 2
    """torch CPU threads"""
    run_root: Path = Path("runs")
    """folder holding one subfolder per run"""
    run_name: str | None = None
    """run folder name; default plan-imitate__<algo>__s<seed>"""
    resume: bool = True
    """continue from runs/<run>/checkpoint.pt and dataset.npz when they exist"""
    init_from: Path | None = None
    """start from this planner checkpoint's weights (fine-tuning; a fresh optimizer)"""
    expert_data: Path | None = None
    """reuse another run's expert.npz (same maps, noise and seed give the same states) instead
    of labelling the expert maps again"""


# ---------------------------------------------------------------- labelling (worker processes)


def _pos_indices(obs: np.ndarray) -> np.ndarray:
    idx = np.flatnonzero(np.asarray(obs[2]).reshape(-1) > 0.5).astype(np.int16)
    out = np.full(POS_SLOTS, -1, np.int16)
    out[: min(len(idx), POS_SLOTS)] = idx[:POS_SLOTS]
    return out


def label_episode(job: tuple) -> dict:
    """Fly one map and label every state with quadsim.heading_costs. ``job`` is
    ``(map_seed, actions, noise, rng_seed, max_steps)``: replay ``actions`` (a learner's
    flight, DAgger) or, if None, follow the optimum with DART noise."""
    map_seed, actions, noise, rng_seed, max_steps = job
    qs = simenv.quadsim()
    env = qs.PlanEnv(100, 4)
    obs = np.asarray(env.reset(int(map_seed)))
    info = env.info()
    occ = np.ascontiguousarray(env.occupancy(), dtype=np.uint8)
    goal = (float(info["goal_px"][0]), float(info["goal_px"][1]))
    rng = np.random.default_rng(rng_seed)
    pos_idx, costs = [], []
    for t in range(max_steps if actions is None else len(actions)):
        pos = (float(info["position_px"][0]), float(info["position_px"][1]))
        c = np.array([np.inf if v is None else float(v) for v in qs.heading_costs(occ, pos, goal)], np.float32)
        pos_idx.append(_pos_indices(obs))
        costs.append(c)
        finite = np.flatnonzero(np.isfinite(c))
        if actions is not None:
            a = int(actions[t])
        elif len(finite) == 0:
            break
        elif rng.random() < noise:
            a = int(rng.choice(finite))
        else:
            a = int(rng.choice(np.flatnonzero(c == c[finite].min())))
        obs, _, terminated, truncated, info = env.step(a)
        obs = np.asarray(obs)
        if terminated or truncated:
            break
    first = np.asarray(env.reset(int(map_seed)))
    return {
        "obst": np.packbits(first[0] > 0.5),
        "goal": np.packbits(first[1] > 0.5),
        "pos_idx": np.stack(pos_idx) if pos_idx else np.zeros((0, POS_SLOTS), np.int16),
        "costs": np.stack(costs) if costs else np.zeros((0, spec.PLAN_N_ACTIONS), np.float32),
    }


class Dataset(ArrayStore):
    """Labelled states, trajectory by trajectory (contiguous), with the runtime's window rule:
    the window ending at state i holds states i-4 .. i of its flight, padded with the first."""

    FIELDS = ("obst", "goal", "state_map", "traj_start", "pos_idx", "costs")

    def __init__(self) -> None:
        self.obst = np.zeros((0, PLANE // 8), np.uint8)
        self.goal = np.zeros((0, PLANE // 8), np.uint8)
        self.state_map = np.zeros(0, np.int32)
        self.traj_start = np.zeros(0, np.int64)
        self.pos_idx = np.zeros((0, POS_SLOTS), np.int16)
        self.costs = np.zeros((0, spec.PLAN_N_ACTIONS), np.float32)

    def __len__(self) -> int:
        return len(self.state_map)

    def add(self, episodes: list[dict]) -> None:
        eps = [e for e in episodes if len(e["costs"])]
        if not eps:
            return
        m0, n0 = len(self.obst), len(self)
        lens = np.array([len(e["costs"]) for e in eps])
        starts = n0 + np.concatenate([[0], np.cumsum(lens)[:-1]])
        self.obst = np.concatenate([self.obst, np.stack([e["obst"] for e in eps])])
        self.goal = np.concatenate([self.goal, np.stack([e["goal"] for e in eps])])
        self.state_map = np.concatenate([self.state_map, np.repeat(np.arange(m0, m0 + len(eps), dtype=np.int32), lens)])
        self.traj_start = np.concatenate([self.traj_start, np.repeat(starts, lens)])
        self.pos_idx = np.concatenate([self.pos_idx] + [e["pos_idx"] for e in eps])
        self.costs = np.concatenate([self.costs] + [e["costs"] for e in eps])

    def labelled(self) -> np.ndarray:
        """States with at least one heading that reaches the goal (the rest carry no label)."""
        return np.flatnonzero(np.isfinite(self.costs).any(axis=1))

    def optimal(self, idx: np.ndarray) -> np.ndarray:
        c = self.costs[idx]
        return c == c.min(axis=-1, keepdims=True)

    def batch(self, ends: np.ndarray, window: int, rng: np.random.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Maps ``[B, window, 3, 120, 160]`` and optimal-heading masks ``[B, window, 12]``; with
        ``rng``, each window is mirrored up-down and left-right with probability 1/2 each."""
        offs = np.arange(window) - (window - 1)
        j = np.maximum(ends[:, None] + offs[None, :], self.traj_start[ends][:, None])
        b = len(ends)
        x = np.zeros((b, window, 3, PLANE), np.float32)
        maps = self.state_map[ends]
        x[:, :, 0] = np.unpackbits(self.obst[maps], axis=1)[:, None, :]
        x[:, :, 1] = np.unpackbits(self.goal[maps], axis=1)[:, None, :]
        pos = self.pos_idx[j].astype(np.int64)
        bb, tt, _ = np.nonzero(pos >= 0)
        x[bb, tt, 2, pos[pos >= 0]] = 1.0
        opt = self.optimal(j.reshape(-1)).reshape(b, window, -1)
        x = x.reshape(b, window, 3, MAP_H, MAP_W)
        if rng is not None:
            for axis, perm in ((-2, FLIP_ROWS), (-1, FLIP_COLS)):
                sel = rng.random(b) < 0.5
                if sel.any():
                    x[sel] = np.flip(x[sel], axis=axis)
                    opt[sel] = opt[sel][..., perm]
        return torch.from_numpy(np.ascontiguousarray(x)), torch.from_numpy(opt)


def set_cross_entropy(q: torch.Tensor, optimal: torch.Tensor, critical_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """``-log sum_{a in E} softmax(q)_a`` over rows (E = the correct actions, often several), as a
    weighted mean where rows with some incorrect action weigh ``critical_weight`` and rows where
    every action is correct weigh 1; and the fraction of rows whose argmax is in E."""
    q, optimal = q.reshape(-1, q.shape[-1]), optimal.reshape(-1, optimal.shape[-1])
    logp = torch.log_softmax(q, dim=-1)
    nll = -torch.logsumexp(logp.masked_fill(~optimal, float("-inf")), dim=-1)
    agree = optimal.gather(1, q.argmax(dim=-1, keepdim=True)).float().mean()
    if critical_weight == 1.0:
        return nll.mean(), agree
    w = torch.where(optimal.all(dim=-1), 1.0, critical_weight)
    return (w * nll).sum() / w.sum(), agree


def learning_rate(cfg: ImitateConfig, update: int) -> float:
    """The rate for gradient step ``update`` (0-based): ``cfg.lr``, or the cosine from ``cfg.lr``
    at step 0 to ``cfg.lr_final`` at the last step."""
    return cosine_rate(cfg.lr, cfg.lr_final, update, cfg.updates)


def cosine_rate(lr: float, lr_final: float | None, update: int, updates: int) -> float:
    """Step ``update`` (0-based) of ``updates``: ``lr`` when ``lr_final`` is None, else the cosine
    from ``lr`` at step 0 to ``lr_final`` at the last step (the planner's and the avoidance
    pipeline's fits share it)."""
    if lr_final is None:
        return lr
    frac = min(max(update / max(updates - 1, 1), 0.0), 1.0)
    return lr_final + 0.5 * (lr - lr_final) * (1.0 + math.cos(math.pi * frac))


# ---------------------------------------------------------------- greedy flights (train.plan_fly)


def flight_stats(recs: list[dict], within: int = 30) -> dict:
    ok = [r for r in recs if r["success"] and r["steps"] <= within]
    return {
        f"sr{within}": len(ok) / max(len(recs), 1),
        "astar_ratio": float(np.mean([r["steps"] / r["astar_steps"] for r in ok])) if ok else float("nan"),
        "return": float(np.mean([r["return"] for r in recs])) if recs else float("nan"),
    }


# ---------------------------------------------------------------- the loop


def _label(jobs: list[tuple], workers: int, desc: str) -> list[dict]:
    if workers <= 1:
        return [label_episode(j) for j in tqdm(jobs, desc=desc, unit="map", mininterval=2.0)]
    with mp.get_context("spawn").Pool(workers) as pool:
        return list(tqdm(pool.imap(label_episode, jobs, chunksize=16), total=len(jobs), desc=desc, unit="map", mininterval=2.0))


def train(cfg: ImitateConfig) -> dict:
    if cfg.val_seed_start >= simenv.eval_seed_start():
        raise ValueError(f"--val-seed-start {cfg.val_seed_start} is in the evaluation range (>= {simenv.eval_seed_start()}); pick a training seed")
    dagger0 = cfg.map_seed_start + cfg.maps if cfg.dagger_seed_start is None else cfg.dagger_seed_start
    val = range(cfg.val_seed_start, cfg.val_seed_start + cfg.val_maps)
    for name, first, n in (("training maps", cfg.map_seed_start, cfg.maps), ("DAgger maps", dagger0, cfg.dagger_rounds * cfg.dagger_maps)):
        if first < val.stop and val.start < first + n:
            raise ValueError(f"validation seeds {val.start}..{val.stop - 1} overlap {name} {first}..{first + n - 1}")
        if first + n > simenv.eval_seed_start():
            raise ValueError(f"{name} {first}..{first + n - 1} reach the evaluation range (>= {simenv.eval_seed_start()})")
    seed_everything(cfg.seed, cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    run = Path(cfg.run_root) / (cfg.run_name or f"plan-imitate__{cfg.algo}__s{cfg.seed}")
    run.mkdir(parents=True, exist_ok=True)
    ckpt_path, data_path, curve_path = run / "checkpoint.pt", run / "dataset.npz", run / "curve.csv"
    net = networks.make_planner_net(cfg.algo)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    update, rounds_done, wall0, base = 0, 0, 0.0, None
    if cfg.resume and ckpt_path.exists() and data_path.exists():
        ck = load_checkpoint(ckpt_path)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        update, rounds_done, wall0, base = ck["step"], ck["dagger_rounds_done"], ck["wall_s"], ck.get("init")
        rng = np.random.default_rng(ck["numpy_rng"])
        rng.bit_generator.state = ck["numpy_rng_state"]
        torch.set_rng_state(ck["torch_rng"])
        data = Dataset.load(data_path)
        print(f"resumed {run} at update {update}, {len(data)} states")
    else:
        if cfg.expert_data is not None:
            data = Dataset.load(Path(cfg.expert_data))
        else:
            jobs = [(s, None, cfg.noise, (cfg.seed, s), cfg.rollout_steps) for s in range(cfg.map_seed_start, cfg.map_seed_start + cfg.maps)]
            data = Dataset()
            data.add(_label(jobs, cfg.workers, "expert maps"))
            data.save(run / "expert.npz")
        data.save(data_path)
        curve_path.write_text("step,return,success,agreement,states\n")
        if cfg.init_from is not None:
            init, base = load_init(cfg.init_from, "planner", cfg.algo)
            net.load_state_dict(init["model"])
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run))
    t_start = time.perf_counter()
    rounds_at = [int(cfg.updates * (r + 1) / (cfg.dagger_rounds + 1)) for r in range(cfg.dagger_rounds)]
    pool = data.labelled()

    def wall() -> float:
        return wall0 + time.perf_counter() - t_start

    method = "imitation (A* optimal-heading sets, DART + DAgger" + (", masked flights" if cfg.mask else "") + (", mirror augmentation" if cfg.flip else "") \
        + (f", fine-tuned from {cfg.init_from}" if cfg.init_from else "") + ")"

    def checkpoint() -> None:
        save_checkpoint(ckpt_path, {
            "kind": "planner", "algo": cfg.algo, "method": method,
            "model": {k: v.cpu() for k, v in net.state_dict().items()}, "optimizer": opt.state_dict(),
            "config": cfglib.to_dict(cfg), "seed": cfg.seed, "step": update, "dagger_rounds_done": rounds_done,
            "wall_s": wall(), "init": base, "run_name": run.name, "run_dir": str(run), "states": len(data),
            "numpy_rng": cfg.seed, "numpy_rng_state": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
        })

    bar = tqdm(total=cfg.updates, initial=update, desc=f"plan-imitate {cfg.algo}", unit="upd", mininterval=2.0)
    agree_ema, loss_ema, val = float("nan"), float("nan"), {}
    while update < cfg.updates:
        if rounds_done < cfg.dagger_rounds and update >= rounds_at[rounds_done]:
            s0 = dagger0 + rounds_done * cfg.dagger_maps
            flights = plan_fly.fly(net, range(s0, s0 + cfg.dagger_maps), cfg.rollout_steps, "mask" if cfg.mask else "none")
            jobs = [(f["seed"], f["actions"], 0.0, 0, len(f["actions"])) for f in flights]
            data.add(_label(jobs, cfg.workers, f"DAgger round {rounds_done + 1}"))
            data.save(data_path)
            pool = data.labelled()
            rounds_done += 1
            st = flight_stats(flights)
            writer.add_scalar("dagger/sr30_on_new_maps", st["sr30"], update)
            checkpoint()
        lr_now = learning_rate(cfg, update)
        for g in opt.param_groups:
            g["lr"] = lr_now
        ends = pool[rng.integers(len(pool), size=cfg.batch_size)]
        x, optimal = data.batch(ends, spec.WINDOW, rng if cfg.flip else None)
        q, _ = net.q_steps(x)
        loss, agree = set_cross_entropy(q, optimal)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
        opt.step()
        update += 1
        bar.update(1)
        a, l = float(agree), loss.item()
        agree_ema = a if agree_ema != agree_ema else 0.98 * agree_ema + 0.02 * a
        loss_ema = l if loss_ema != loss_ema else 0.98 * loss_ema + 0.02 * l
        if update % 50 == 0:
            writer.add_scalar("losses/set_cross_entropy", loss_ema, update)
            writer.add_scalar("losses/agreement", agree_ema, update)
            writer.add_scalar("charts/learning_rate", lr_now, update)
            writer.add_scalar("perf/updates_per_s", update / max(wall(), 1e-9), update)
            bar.set_postfix(loss=f"{loss_ema:.3f}", agree=f"{agree_ema:.3f}", states=len(data), **{k: f"{v:.3f}" for k, v in val.items()})
        if update % cfg.val_every == 0 or update == cfg.updates:
            val = flight_stats(plan_fly.fly(net, range(cfg.val_seed_start, cfg.val_seed_start + cfg.val_maps), 30, "mask" if cfg.mask else "none"))
            for k, v in val.items():
                writer.add_scalar(f"val/{k}", v, update)
            with curve_path.open("a") as f:
                f.write(f"{update},{val['return']:.4f},{val['sr30']:.4f},{agree_ema:.4f},{len(data)}\n")
        if update % cfg.checkpoint_every == 0 or update == cfg.updates:
            checkpoint()
    bar.close()
    writer.close()
    result = {"run": str(run), "updates": update, "states": len(data), "wall_s": round(wall(), 1), "train_agreement": agree_ema, **{f"val_{k}": v for k, v in val.items()}}
    (run / "train_result.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(ImitateConfig, argv, prog="python -m train plan-imitate")
    print(json.dumps(train(cfg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
