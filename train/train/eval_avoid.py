"""``python -m train eval-avoid``: success rate of an avoidance policy on held-out flights (4.2.2,
Table 9).

With no policy flags it flies the shipped pair, ``onnx-models/encoder.onnx`` and
``avoid_policy.onnx`` of this repository. Flight ``k`` uses scenario seed ``seed_start + k`` (the
env's evaluation range by default, never trained on) and family ``families[k % len(families)]``
(``--families``, by default quadsim's ``FAMILIES``); a flight succeeds when it makes
``SUCCESS_DECISIONS`` (50) decisions without a collision (``flight_success``): the flight ends there,
and a collision after the 50th decision would not fail it, the rule the SITL harness applies too. The
success rate is the mean of the per-family rates, as in the paper. Writes
``table.md`` (Table 9 with the paper's rows), ``results.json`` (with one line per flight, for
paired comparisons such as eval-avoid vs the SITL on the same seeds) and ``learning_curve.png`` (Fig. 13)
into ``--out``; ``--json`` prints ``{"success_rate": ..., "episodes": ...}`` as the last line.
While flying, each flight is appended to ``--out/flights.partial.jsonl`` as it lands, so a run cut
off (a crash, the session's end) continues where it stopped when started again with the same
arguments (``--no-resume`` flies everything again).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
from tqdm import tqdm

from train import config as cfglib
from train import networks, simenv, spec
from train.common import SHIPPED_MODELS, die_with_parent, load_checkpoint, seed_everything, write_json
from train.dqn import greedy_action
from train.replay import Window
from train.report import learning_curve_png, table_9
from train.vision import FrozenEncoder, preprocess




@dataclass
class EvalAvoidConfig:
    """Evaluate an avoidance policy (or the straight/random baselines) on held-out flights."""

    checkpoint: Path | None = None
    """avoidance checkpoint (runs/<run>/checkpoint.pt or the run folder), flown in torch instead of the shipped models"""
    onnx: Path | None = None
    """folder with exported encoder.onnx + avoid_policy.onnx and their cards: flies the exported files in
    onnxruntime, the fp16-stored weights flightd flies (the batch-1 LSTM is cheaper there than in torch).
    Default (no --checkpoint, no --onnx): the shipped pair in this repository's onnx-models/"""
    policy: Literal["checkpoint", "straight", "random"] = "checkpoint"
    """what flies: the trained network, or a Table 9 baseline"""
    episodes: int = 2000
    """held-out flights (the paper: 2000)"""
    seed_start: int | None = None
    """first scenario seed; default the env's evaluation range (train.envs.EVAL_SEED_START)"""
    families: str = ",".join(spec.FAMILIES)
    """comma-separated scenario families, cycled per flight (flight k flies the (k mod n)-th); default every
    family in sim_harness's order"""
    env_id: str = "QuadAvoid-v0"
    """Gymnasium env id (tests substitute a fake with the same API)"""
    out: Path | None = None
    """folder for table.md, results.json and learning_curve.png; default <run>/eval, runs/eval-avoid__onnx__<folder> or runs/eval-avoid__<policy>"""
    compare: str = ""
    """comma-separated other run folders whose curve.csv join the learning-curve plot (Fig. 13)"""
    merge: str = ""
    """comma-separated results.json of other policies whose rows join table.md (Table 9)"""
    seed: int = 0
    """seed for the random baseline"""
    json: bool = False
    """print {"success_rate", "episodes"} as JSON on the last line"""
    threads: int = 1
    """CPU threads per worker (torch or onnxruntime)"""
    workers: int = 1
    """processes flying flights side by side, each with its own policy, envs and --threads; the flights and
    their outcomes do not depend on it. The batch-1 encoder in onnxruntime is no faster at 2 threads than at 1
    on a 2-core machine, so --workers 2 --threads 1 flies ~2x the flights per hour there; the decision times
    are then measured with both workers busy"""
    fence_margin_m: float | None = None
    """fly the policy through the fence guard (nav_core::fence; measured, not flown by flightd) over the arena's
    known boundary walls, keeping its predicted path this many metres inside them; None (default): the policy
    alone, as Table 9 flies it. Needs a policy with Q values (--onnx or --checkpoint)"""
    fence_q_tolerance: float = 1.0
    """the guard chooses a fence-safe action only among those whose Q is within this of the policy's best
    (the policy's Q units; 1e9: a hard guard)"""
    resume: bool = True
    """continue a run that was cut off in the same --out: flights already in its flights.partial.jsonl (written as
    they land, for the same policy, seeds and families) are not flown again; the result is the unbroken run's"""


class OnnxAvoid:
    """The exported encoder and avoidance policy in onnxruntime, batch 1, as the runtime runs them.

    ``encode(image) -> [256]``; ``act(window [5, 256]) -> argmax_a Q``. The policy graph starts from
    a zero LSTM state each call (its card's ``initial_state``), so a window is one call.
    """

    def __init__(self, folder: Path, threads: int) -> None:
        import onnxruntime as ort

        folder = Path(folder)
        self.folder = folder
        self.cards = {}
        for name in ("encoder", "avoid_policy"):
            model, card = folder / f"{name}.onnx", folder / f"{name}.card.json"
            if not model.exists() or not card.exists():
                raise FileNotFoundError(f"--onnx {folder}: no {model.name} with {card.name} there "
                                        f"(write both with `python -m train export --models encoder,avoid_policy --out {folder}`)")
            self.cards[name] = json.loads(card.read_text())
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(int(threads), 1)
        opts.inter_op_num_threads = 1
        self.enc = ort.InferenceSession(str(folder / "encoder.onnx"), opts, providers=["CPUExecutionProvider"])
        self.pol = ort.InferenceSession(str(folder / "avoid_policy.onnx"), opts, providers=["CPUExecutionProvider"])
        want_enc = [1, 3, spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH]
        want_pol = [1, spec.WINDOW, spec.FEATURES]
        got_enc, got_pol = list(self.enc.get_inputs()[0].shape), list(self.pol.get_inputs()[0].shape)
        if got_enc != want_enc or list(self.enc.get_outputs()[0].shape) != [1, spec.FEATURES]:
            raise ValueError(f"--onnx {folder}: encoder.onnx maps {got_enc} -> {self.enc.get_outputs()[0].shape}, "
                             f"eval-avoid needs {want_enc} -> [1, {spec.FEATURES}]; re-export it")
        if got_pol != want_pol or list(self.pol.get_outputs()[0].shape) != [1, spec.AVOID_N_ACTIONS]:
            raise ValueError(f"--onnx {folder}: avoid_policy.onnx maps {got_pol} -> {self.pol.get_outputs()[0].shape}, "
                             f"eval-avoid needs {want_pol} -> [1, {spec.AVOID_N_ACTIONS}]; re-export it")
        self.enc_in, self.enc_out = self.enc.get_inputs()[0].name, self.enc.get_outputs()[0].name
        self.pol_in, self.pol_out = self.pol.get_inputs()[0].name, self.pol.get_outputs()[0].name

    def encode(self, image: np.ndarray) -> np.ndarray:
        x = preprocess(image).numpy()
        return self.enc.run([self.enc_out], {self.enc_in: x})[0][0]

    def q(self, window: np.ndarray) -> np.ndarray:
        """Q values [5] of one window."""
        return self.pol.run([self.pol_out], {self.pol_in: np.ascontiguousarray(window, np.float32)[None]})[0][0]

    def act(self, window: np.ndarray) -> int:
        return int(np.argmax(self.q(window)))

    def as_checkpoint(self) -> dict:
        """The checkpoint fields eval-avoid reports, from the policy card."""
        card = self.cards["avoid_policy"]
        training = card.get("training") or {}
        return {"algo": card.get("algo", "d3rqn"), "wall_s": training.get("wall_s", 0.0), "step": training.get("steps"),
                "run_dir": None, "onnx": str(self.folder), "data_from": training.get("data_from")}


def with_defaults(cfg: EvalAvoidConfig) -> EvalAvoidConfig:
    """``cfg`` with its defaults filled in: ``--policy checkpoint`` given neither --checkpoint nor --onnx
    flies the shipped pair (``SHIPPED_MODELS``)."""
    if cfg.policy == "checkpoint" and cfg.checkpoint is None and cfg.onnx is None:
        return dataclasses.replace(cfg, onnx=SHIPPED_MODELS)
    return cfg


def _policy(cfg: EvalAvoidConfig):
    """(act(window, rng) -> action, encoder or None, checkpoint or None, label); with --fence-margin-m,
    act(window, rng, env) flies the policy's Q values through the fence guard."""
    act, encoder, ckpt, label, q = _policy_q(cfg)
    if cfg.fence_margin_m is None:
        return act, encoder, ckpt, label
    if q is None:
        raise ValueError(f"--fence-margin-m needs a policy with Q values (--onnx or --checkpoint), not --policy {cfg.policy}")
    margin, tol = cfg.fence_margin_m, cfg.fence_q_tolerance
    simenv.quadsim().FenceGuard((-1.0, 1.0, -1.0, 1.0), margin, None, tol)  # bad settings fail here, before any flight
    guards: dict = {}  # one guard per fence (every generated arena has the same one), not one per decision

    def guarded(window, rng, env):
        core = env.unwrapped
        fence = tuple(core.fence())
        if fence not in guards:
            guards[fence] = simenv.quadsim().FenceGuard(fence, margin, None, tol)
        a, policy_a, _ = guards[fence].choose([float(v) for v in q(window)], core.kinematics())
        return a, a != policy_a

    guarded.fenced = True
    return guarded, encoder, ckpt, f"{label} + fence guard"


def _policy_q(cfg: EvalAvoidConfig):
    """(act, encoder, checkpoint, label, q(window) -> Q values or None)."""
    if cfg.policy == "straight":
        return (lambda window, rng: 0), None, None, "Straight", None
    if cfg.policy == "random":
        return (lambda window, rng: int(rng.integers(spec.AVOID_N_ACTIONS))), None, None, "Random", None
    if cfg.onnx is not None:
        if cfg.checkpoint is not None:
            raise ValueError("give --checkpoint (torch) or --onnx (exported files), not both")
        models = OnnxAvoid(cfg.onnx, cfg.threads)
        ckpt = models.as_checkpoint()
        return (lambda window, rng: models.act(window)), models.encode, ckpt, ckpt["algo"].upper(), models.q
    ckpt = load_checkpoint(cfg.checkpoint)
    if ckpt.get("kind") != "avoid_policy":
        raise ValueError(f"{cfg.checkpoint}: a {ckpt.get('kind')!r} checkpoint, not an avoidance policy")
    net = networks.make_avoid_net(ckpt["algo"])
    net.load_state_dict(ckpt["model"])
    net.eval()
    enc = networks.Encoder()
    enc.load_state_dict(ckpt["encoder"])
    def q(window):
        import torch

        with torch.no_grad():
            return net(torch.as_tensor(window, dtype=torch.float32).unsqueeze(0))[0].numpy()

    return (lambda window, rng: greedy_action(net, window)), FrozenEncoder(enc, ckpt.get("encoder_source", "")), ckpt, ckpt["algo"].upper(), q


def flight_success(decisions: int, collided: bool) -> bool:
    """The success rule of a flight (paper 4.2.2): ``spec.SUCCESS_DECISIONS`` decisions flown and no
    collision during them. ``decisions``: decisions flown when the flight ended (at the first collision,
    or at the 50th decision); ``collided``: whether the last of them ended in a collision. A collision
    after the 50th decision is never seen here: ``fly_one`` stops flying at the 50th."""
    return decisions >= spec.SUCCESS_DECISIONS and not collided


def fly_one(env, seed: int, act, encoder, window: Window, rng: np.random.Generator) -> tuple[dict, float]:
    """One flight of scenario ``seed``: ``({"success", "collision", "decisions", "end_ned_m", "min_obstacle_m"},
    seconds spent deciding)``. ``min_obstacle_m``: the closest approach to an obstacle surface over
    every physics step of the flight, m, as the SITL flight log reports it; ``end_ned_m``: (north, east)
    where the flight ended, m (so a failure at the boundary wall can be told from one in the trees)."""
    obs, info = env.reset(seed=seed)
    done, steps, decide_s, overrides, collided = False, 0, 0.0, 0, False
    fenced = getattr(act, "fenced", False)
    closest = float(info.get("nearest_obstacle_m", float("inf")))
    while not done:
        t0 = time.perf_counter()
        if encoder is not None:
            f = encoder(obs)
            if steps == 0:
                window.reset(f)
            else:
                window.push(f)
        if fenced:
            a, overridden = act(window.array(), rng, env)
            overrides += int(overridden)
        else:
            a = act(window.array() if encoder is not None else None, rng)
        decide_s += time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(a)
        closest = min(closest, float(info.get("min_obstacle_m", info.get("nearest_obstacle_m", closest))))
        steps += 1
        collided = bool(info.get("collision", terminated))
        # The flight is judged on its first SUCCESS_DECISIONS decisions: it ends there even in an env
        # that would fly on, so nothing after the 50th decision can fail it.
        done = bool(terminated or truncated) or collided or steps >= spec.SUCCESS_DECISIONS
    rec = {"success": flight_success(steps, collided), "collision": collided, "decisions": steps}
    if "position_ned" in info:  # where a flight ended, m (local NED): e.g. at the boundary wall or not
        rec["end_ned_m"] = [round(float(v), 2) for v in info["position_ned"][:2]]
    if closest != float("inf"):
        rec["min_obstacle_m"] = round(closest, 3)
    if fenced:
        rec["fence_overrides"] = overrides
    return rec, decide_s


_CHUNK = 6
"""flights per task handed to a worker: small enough for a smooth progress bar, large enough that
the hand-over costs nothing beside flights of 1-4 s"""

_WORKER: dict = {}
"""this process's policy, encoder, envs and window (a worker's, or the main process's at --workers 1)"""


def _families(cfg: EvalAvoidConfig) -> list[str]:
    """The scenario families of ``--families``, in flight order (flight k flies ``[k % len]``)."""
    return [f.strip() for f in cfg.families.split(",") if f.strip()]


def _pool_init(cfg: EvalAvoidConfig) -> None:
    die_with_parent()
    _worker_init(cfg)


def _worker_init(cfg: EvalAvoidConfig, loaded=None) -> None:
    """Build what one process flies with: the policy (``loaded`` = (act, encoder) when the caller has
    it already), one env per family and the feature window."""
    seed_everything(cfg.seed, cfg.threads)
    act, encoder = loaded if loaded is not None else _policy(cfg)[:2]
    _WORKER.update(act=act, encoder=encoder, seed=cfg.seed, window=Window(spec.WINDOW),
                   envs={fam: simenv.make(cfg.env_id, family=fam) for fam in _families(cfg)})


def _worker_close() -> None:
    for env in _WORKER.pop("envs", {}).values():
        env.close()
    _WORKER.clear()


def _fly_flights(ks: Sequence[int], seed_start: int, families: Sequence[str]) -> list[tuple[int, dict, float]]:
    """Fly flights ``ks`` (flight k: seed ``seed_start + k``, family ``families[k % len]``) with this
    process's policy: ``[(k, flight line, seconds deciding)]``. The random baseline draws from a
    generator seeded by (config seed, scenario seed), so a flight's actions do not depend on which
    process flew it or what it flew before."""
    w = _WORKER
    out = []
    for k in ks:
        fam, seed = families[k % len(families)], seed_start + k
        rng = np.random.default_rng([w["seed"], seed])
        rec, seconds = fly_one(w["envs"][fam], seed, w["act"], w["encoder"], w["window"], rng)
        out.append((k, {"seed": seed, "family": fam, **rec}, seconds))
    return out


def family_rates(flights: list[dict], families: Sequence[str]) -> dict:
    """Per family: episodes, successes, collisions, decisions, success_rate, from one line per flight."""
    per = {f: {"episodes": 0, "successes": 0, "collisions": 0, "decisions": 0} for f in families}
    for r in flights:
        s = per[r["family"]]
        s["episodes"] += 1
        s["successes"] += int(r["success"])
        s["collisions"] += int(r.get("collision", not r["success"]))
        s["decisions"] += r["decisions"]
    for s in per.values():
        s["success_rate"] = s["successes"] / max(s["episodes"], 1)
    return per


def score_flights(flights: list[dict], families: Sequence[str]) -> dict:
    """``per_family``, ``success_rate`` (mean of the family rates, as the paper) and
    ``success_rate_pooled`` of one line per flight."""
    per = family_rates(flights, families)
    rates = [per[f]["success_rate"] for f in families if per[f]["episodes"]]
    pooled = sum(s["successes"] for s in per.values()) / max(len(flights), 1)
    return {"per_family": per, "success_rate": float(np.mean(rates)), "success_rate_pooled": pooled}


def training_hours(ckpt: dict | None) -> float | None:
    """Wall hours of the policy's training from its checkpoint or card; None where it names none.

    Why: a card written from a checkpoint without a wall time holds ``"wall_s": null``; eval-avoid
    used to divide it after flying every flight and lost the whole run (session 33, 2,000 flights)."""
    wall = (ckpt or {}).get("wall_s")
    return None if wall is None else float(wall) / 3600.0


PARTIAL = "flights.partial.jsonl"
"""In --out while eval-avoid flies: a header line (what is flown), then one line per flight as it lands."""


def _partial_header(cfg: EvalAvoidConfig, seed_start: int, families: Sequence[str]) -> dict:
    """What decides a flight's outcome: a partial file from another policy, seed range or family
    cycle is not this run's and is started afresh."""
    return {"policy": cfg.policy, "checkpoint": str(cfg.checkpoint) if cfg.checkpoint else None,
            "onnx": str(Path(cfg.onnx).resolve()) if cfg.onnx else None, "seed_start": seed_start,
            "families": list(families), "env_id": cfg.env_id, "seed": cfg.seed,
            **({"fence_margin_m": cfg.fence_margin_m, "fence_q_tolerance": cfg.fence_q_tolerance} if cfg.fence_margin_m is not None else {})}


def _resume_partial(path: Path, header: dict) -> dict[int, tuple[int, dict, float]]:
    """The flights a cut-off run already flew (``{k: (k, line, seconds deciding)}``), or {} when
    ``path`` is missing or was written for something else. A torn last line (the process died
    mid-write) is dropped, so that flight is flown again."""
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    try:
        if not lines or json.loads(lines[0]) != header:
            print(f"{path}: written for another policy, seed range or family cycle; flying every flight again")
            return {}
    except json.JSONDecodeError:
        return {}
    done = {}
    for line in lines[1:]:
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue
        done[int(d["k"])] = (int(d["k"]), d["flight"], float(d["decide_s"]))
    return done


def evaluate(cfg: EvalAvoidConfig) -> dict:
    cfg = with_defaults(cfg)
    seed_everything(cfg.seed, cfg.threads)
    families = _families(cfg)
    if cfg.episodes <= 0 or not families:
        raise ValueError("--episodes must be positive and --families non-empty")
    seed_start = cfg.seed_start if cfg.seed_start is not None else simenv.eval_seed_start()
    if cfg.env_id.startswith("Quad") and seed_start < simenv.eval_seed_start():
        print(f"warning: seed_start {seed_start} is inside the training range (< {simenv.eval_seed_start()})")
    if cfg.workers < 1:
        raise ValueError("--workers must be at least 1")
    # loaded here too (not only in the workers): bad --onnx/--checkpoint fails before a pool starts
    act, encoder, ckpt, label = _policy(cfg)
    run = Path(ckpt["run_dir"]) if ckpt and ckpt.get("run_dir") else None
    # never into the --onnx folder itself: onnx-models/ holds only what ships
    default = Path("runs") / (f"eval-avoid__onnx__{Path(cfg.onnx).resolve().name}" if cfg.onnx else f"eval-avoid__{cfg.policy}")
    out = Path(cfg.out) if cfg.out else (run / "eval" if run else default)
    out.mkdir(parents=True, exist_ok=True)
    header, partial_path = _partial_header(cfg, seed_start, families), out / PARTIAL
    before = _resume_partial(partial_path, header) if cfg.resume else {}
    done = [v for k, v in sorted(before.items()) if k < cfg.episodes]
    beyond = [v for k, v in sorted(before.items()) if k >= cfg.episodes]  # a longer run's: kept in the file
    if done:
        print(f"{partial_path}: resuming, {len(done)} of {cfg.episodes} flights already flown")
    flown = {k for k, _, _ in done}
    todo = [k for k in range(cfg.episodes) if k not in flown]
    chunks = [todo[i:i + _CHUNK] for i in range(0, len(todo), _CHUNK)]
    bar = tqdm(total=cfg.episodes, initial=len(done), desc=f"eval-avoid {label}", unit="flight", mininterval=2.0)
    with partial_path.open("w") as log:
        def write(part: list[tuple[int, dict, float]]) -> None:
            for k, line, seconds in part:
                log.write(json.dumps({"k": k, "flight": line, "decide_s": seconds}) + "\n")
            log.flush()

        def landed(part: list[tuple[int, dict, float]]) -> None:
            write(part)
            done.extend(part)
            bar.update(len(part))

        log.write(json.dumps(header) + "\n")
        write(done + beyond)
        if not chunks:
            pass  # every flight was in the partial file
        elif cfg.workers == 1:
            _worker_init(cfg, (act, encoder))
            for ks in chunks:
                landed(_fly_flights(ks, seed_start, families))
            _worker_close()
        else:
            with mp.get_context("spawn").Pool(cfg.workers, initializer=_pool_init, initargs=(cfg,)) as pool:
                for part in pool.imap_unordered(partial(_fly_flights, seed_start=seed_start, families=families), chunks):
                    landed(part)
    bar.close()
    done.sort(key=lambda d: d[0])
    flights = [rec for _, rec, _ in done]
    decide_s = sum(s for _, _, s in done)
    decisions = sum(rec["decisions"] for rec in flights)
    score = score_flights(flights, families)
    result = {
        "policy": label,
        "success_rate": score["success_rate"],
        "success_rate_pooled": score["success_rate_pooled"],
        "episodes": cfg.episodes,
        "seed_start": seed_start,
        "per_family": score["per_family"],
        "execution_hz": (decisions / decide_s) if encoder is not None and decide_s > 0 else None,
        "decision_ms": 1000.0 * decide_s / max(decisions, 1) if encoder is not None else None,
        "training_h": training_hours(ckpt),
        # fitted on another run's flights (--expert-data): that run's wall hours (its flying and its own updates)
        "data_h": ((ckpt.get("data_from") or {}).get("wall_s") or 0.0) / 3600.0 if ckpt and ckpt.get("data_from") else None,
        "checkpoint": str(cfg.checkpoint) if cfg.checkpoint else None,
        "onnx": str(cfg.onnx) if cfg.onnx else None,
        "backend": ("onnxruntime" if cfg.onnx else "torch") if encoder is not None else None,
        "training_steps": ckpt.get("step") if ckpt else None,
        "workers": cfg.workers,
        "threads": cfg.threads,
        "fence_guard": ({"margin_m": cfg.fence_margin_m, "q_tolerance": cfg.fence_q_tolerance,
                         "overridden_decisions": sum(r.get("fence_overrides", 0) for r in flights)}
                        if cfg.fence_margin_m is not None else None),
        "flights": flights,
    }
    others = [json.loads(Path(p.strip()).read_text()) for p in cfg.merge.split(",") if p.strip()]
    (out / "table.md").write_text(table_9(others + [result], families))
    if run is not None:
        curves = {label: run / "curve.csv", **{Path(r).name: Path(r) / "curve.csv" for r in cfg.compare.split(",") if r.strip()}}
        png = learning_curve_png(curves, out / "learning_curve.png", f"obstacle avoidance, {label}")
        result["learning_curve_png"] = str(png) if png else None
        if seed_start >= simenv.eval_seed_start():  # only held-out flights speak for the model (its card)
            write_json(run / "evaluation.json", {k: v for k, v in result.items() if k not in ("learning_curve_png", "flights")})
    write_json(out / "results.json", result)
    if not beyond:
        partial_path.unlink()  # results.json holds every flight now
    result["out"] = str(out)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    cfg = cfglib.parse(EvalAvoidConfig, argv, prog="python -m train eval-avoid")
    result = evaluate(cfg)
    print((Path(result["out"]) / "table.md").read_text())
    if cfg.json:
        print(json.dumps({"success_rate": result["success_rate"], "episodes": result["episodes"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
