# usage: python results/avoid/probes/depth_hindsight.py ROUNDS FLIGHTS_PER_ROUND UPDATES VAL_FLIGHTS
#   env HINDSIGHT=1|0 (default 1), BACK=decisions examined before each crash (default 8),
#   HREP=times each outcome-labelled state is added (default 10), WORKERS (default 2), SAVE=dir,
#   MARGIN (expert margin, default 0.5), SHARE (DAgger expert share, default 0.2),
#   CRIT=rows of each batch drawn from critical states (default 0: off), TIERW (default 1), NET=mlp|conv|frameconv,
#   SEEN=k: label with the expert that knows only the obstacles shown at eye level in the last k frames (default: privileged),
#   SPAWN=n: also fly n more flights a round (seeds SPAWN_START + round * n ..; default start 100,000) for their first
#   SPAWN_T decisions only (default 4), labelled and added like the others (student with expert share SHARE; round 0 the noisy expert),
#   RESUME=SAVE/roundK.pt: continue after round K from its net, Adam state and SAVE/states.npz (saved by round K, the
#   last round written there), flying round K+1 onwards on the same seeds an unbroken run would; the batch sampler is
#   re-seeded from K, so the updates are not the unbroken run's draw for draw
"""Outcome labels for the perfect-perception student (depth_policy.py): does learning from how
flights end lift it past the ~0.94 where imitation of the lookahead expert stops?

Same recipe as depth_policy.py (five eye-level depth scans, MLP 256 x 2, the expert's 0.02 label
set with critical weight 4, DART 0.2 in round 0, DAgger with expert share 0.2, 20,000 updates of
128 a round, validation flights 900,100..). Added: after each round's training flights, every
failed flight is replayed from its seed (the simulator is deterministic in lockstep). At each of
its last BACK decisions (going back from the crash, stopping at the first where every action
survives), each of the five actions is tried and the privileged expert then flies on to decision 50. A state where some actions survive and some do not is relabelled by that
outcome (the surviving actions correct, the others fatal) and added HREP times. This reaches the
crashes whose cause the expert's 12-decision horizon does not see (session 26: about half of the
student's failures had no expert-fatal choice in their last five decisions).
Flights run in WORKERS processes, so the random stream differs from depth_policy.py's.
Session 27 (results/avoid/README.md): rounds 0-3 flew 0.843 / 0.923 / 0.913 / 0.930 on 300
validation flights against 0.847 / 0.897 / 0.917 / 0.957 without outcome labels: no lift."""
import json, os, sys, time
import multiprocessing as mp
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_policy as dp
import quadsim
from train.plan_imitate import set_cross_entropy

HINDSIGHT = os.environ.get("HINDSIGHT", "1") == "1"
BACK = int(os.environ.get("BACK", "8"))
HREP = int(os.environ.get("HREP", "10"))
WORKERS = int(os.environ.get("WORKERS", "2"))
SAVE = os.environ.get("SAVE")
SPAWN = int(os.environ.get("SPAWN", "0"))  # extra flights a round that fly (and label) only their first SPAWN_T decisions
SPAWN_T = int(os.environ.get("SPAWN_T", "4"))
SPAWN_START = int(os.environ.get("SPAWN_START", "100000"))  # their seeds: SPAWN_START + round * SPAWN ..
CRIT = int(os.environ.get("CRIT", "0"))  # rows of each batch of 128 drawn from the critical states
TIERW = float(os.environ.get("TIERW", "1"))  # weight of the critical rows' survival-set loss plus expected regret
FAM = dp.FAM


def fly_chunk(args):
    """Flies `seeds` (student `sd`: state dict, list of them, or a module; the noisy expert when `sd` is None); returns the windows,
    expert values, and per flight its seed, actions and outcome."""
    seeds, sd, noise, share, rseed, label = args[:6]
    tmax = args[6] if len(args) > 6 else 50  # decisions flown per flight (SPAWN flies only the first few)
    torch.set_num_threads(1)
    rng = np.random.default_rng(rseed)
    net = sd if isinstance(sd, torch.nn.Module) else (None if sd is None else dp.load_net(sd))  # a module (depth_safety.py) or state dict(s)
    X, Y, recs = [], [], []
    for s in seeds:
        env = quadsim.AvoidEnv(dp.family(s))
        env.reset(int(s))
        win, succ, acts, x0, fatal = None, False, [], len(X), []
        for t in range(tmax):
            z = dp.scan(env)
            win = np.repeat(z[None], dp.WIN, 0) if win is None else np.concatenate([win[1:], z[None]])
            v = np.asarray(env.expert_values(margin_m=dp.MARGIN, seen_frames=dp.SEEN), np.float32)
            if label:
                X.append(win.astype(np.float32)); Y.append(v)
            if net is None or rng.random() < share:
                a = int(rng.integers(5)) if (net is None and rng.random() < noise) else int(np.argmax(v))
            else:
                with torch.no_grad():
                    a = int(net(torch.from_numpy(win[None].astype(np.float32))).argmax())
            _, end, succ = record_step(env, v, a, fatal, acts)
            if end:
                break
        recs.append({"seed": int(s), "family": dp.family(s), "success": succ, "actions": acts, "x0": x0, "fatal": fatal})
    return X, Y, recs


def record_step(env, v, a, fatal, acts):
    """Decision `a` of a flight: marks it fatal or not under the expert's survival tiers `v` (fewer whole
    model steps survived than the best action), records it, and steps `env`. Returns (frame, ended, succeeded)."""
    fatal.append(int(np.floor(v[a]) < np.floor(v).max()))
    acts.append(a)
    frame, _, term, trunc, _ = env.step(a)
    return frame, bool(term or trunc), bool(trunc and not term)


def survives(env, seed, prefix, b):
    """Replays `prefix` from `seed` blind, takes `b`, then the privileged expert flies blind to
    the end (`AvoidEnv.replay_blind`, `AvoidEnv.expert_rollout`). None: the replay collided
    before `b`, so it diverged from the recorded flight."""
    term, trunc, _ = env.replay_blind(int(seed), [int(a) for a in prefix])
    if term:
        return None
    term, trunc, _ = env.replay_blind(int(seed), [int(a) for a in prefix] + [int(b)])
    if term:
        return False
    if trunc:
        return True
    return env.expert_rollout(margin_m=dp.MARGIN)[0]


def hindsight_chunk(flights):
    """For each failed flight, the survival of every action at each of its last BACK decisions,
    going back from the crash and stopping at the first decision where every action survives."""
    out, diverged = [], 0
    for seed, acts in flights:
        env = quadsim.AvoidEnv(dp.family(seed))
        T = len(acts) - 1
        rows = []
        for t in range(T, max(-1, T - BACK), -1):
            surv = []
            for b in range(5):
                if t == T and b == acts[T]:
                    surv.append(False)  # the recorded crash
                    continue
                r = survives(env, seed, acts[:t], b)
                if r is None:
                    diverged += 1
                    r = False
                surv.append(r)
            rows.append((t, surv))
            if all(surv):
                break  # the flight could be saved from here by any action: the mistakes came later
        out.append((seed, rows))
    return out, diverged


def split(xs, n):
    return [xs[i::n] for i in range(n)]


def load_student(paths):
    """The `sd` fly_chunk takes from comma-separated round<k>.pt paths: one state dict, or a list
    of them (an ensemble)."""
    sds = [torch.load(p)["net"] for p in paths.split(",")]
    return sds[0] if len(sds) == 1 else sds


def fly_greedy(sd, start, n, workers, tmax=50):
    """Flights start..start+n flown greedily by `sd` (fly_chunk's: state dict(s) or a module) in
    `workers` processes, at most `tmax` decisions each; their records, by seed."""
    with mp.get_context("fork").Pool(workers) as pool:
        parts = pool.map(fly_chunk, [(c, sd, 0.0, 0.0, 0, False, tmax) for c in split(list(range(start, start + n)), workers)])
    return sorted([q for _, _, r in parts for q in r], key=lambda q: q["seed"])


def fly_summary(sd, start, n, workers, out=None, **tags):
    """fly_greedy's flights as one JSON-able summary (`tags` first: which net, which rule), their
    per-flight records written to `out` (`{"flights": [...]}`) when given."""
    t0 = time.time()
    recs = [{k: q[k] for k in ("seed", "family", "success", "fatal")} for q in fly_greedy(sd, start, n, workers)]
    if out:
        with open(out, "w") as f:
            json.dump({"flights": recs}, f)
    return {**tags, "seeds": [start, start + n], "success_rate": dp.sr(recs)[0], "per_family": dp.sr(recs)[1],
            "failed": sum(not q["success"] for q in recs), "failed_early": sum((not q["success"]) and any(q["fatal"][:4]) for q in recs),
            "fatal_choices": sum(sum(q["fatal"]) for q in recs), "decisions": sum(len(q["fatal"]) for q in recs), "s": round(time.time() - t0, 1)}


def fit_or_fly(fit, fly):
    """The `fit ...` / `fly ...` command line of the two-mode probes (depth_safety, arch_perfect):
    torch threads from env THREADS (default 1), then `fit(argv)` or `fly(argv)` on the rest."""
    torch.set_num_threads(int(os.environ.get("THREADS", "1")))
    (fit if sys.argv[1] == "fit" else fly)(sys.argv[2:])


def main():
    rounds, per_round, updates, val_n = (int(a) for a in sys.argv[1:5])
    rng = np.random.default_rng(1); torch.manual_seed(1)
    net = dp.Net(); opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    X, Y = [], []
    first = 0
    if os.environ.get("RESUME"):
        ck = torch.load(os.environ["RESUME"])
        net.load_state_dict(ck["net"]); opt.load_state_dict(ck["opt"]); first = ck["round"] + 1
        st = np.load(os.path.join(os.path.dirname(os.environ["RESUME"]), "states.npz"))
        X, Y = list(st["X"]), list(st["Y"])
        rng = np.random.default_rng(1000 + first)
        print(json.dumps({"resumed": os.environ["RESUME"], "next_round": first, "states": len(X)}), flush=True)
    pool = mp.get_context("fork").Pool(WORKERS)
    for rd in range(first, rounds):
        t0 = time.time()
        s0 = rd * per_round
        sd = None if rd == 0 else {k: v.clone() for k, v in net.state_dict().items()}
        parts = pool.map(fly_chunk, [(c, sd, 0.2, dp.SHARE, 1000 * rd + i, True) for i, c in enumerate(split(list(range(s0, s0 + per_round)), WORKERS))])
        recs = []
        for x, y, r in parts:
            base = len(X)
            for q in r:
                q["x0"] += base
            X += x; Y += y; recs += r
        n_spawn = 0
        if SPAWN > 0:  # the first decisions of more flights: the vehicle starts at rest, a state each flight visits once
            ss = list(range(SPAWN_START + rd * SPAWN, SPAWN_START + (rd + 1) * SPAWN))
            for x, y, _ in pool.map(fly_chunk, [(c, sd, 0.2, dp.SHARE, 7919 + 1000 * rd + i, True, SPAWN_T) for i, c in enumerate(split(ss, WORKERS))]):
                X += x; Y += y; n_spawn += len(x)
        tf = time.time()
        hs = {"failed": 0, "states_examined": 0, "relabelled": 0, "doomed": 0, "all_survive": 0, "own_action_survives": 0, "diverged": 0}
        if HINDSIGHT:
            failed = [q for q in recs if not q["success"]]
            hs["failed"] = len(failed)
            by_seed = {q["seed"]: q for q in failed}
            res = pool.map(hindsight_chunk, split([(q["seed"], q["actions"]) for q in failed], WORKERS))
            for rows_all, dv in res:
                hs["diverged"] += dv
                for seed, rows in rows_all:
                    q = by_seed[seed]
                    for t, surv in rows:
                        hs["states_examined"] += 1
                        surv = np.asarray(surv)
                        if not surv.any():
                            hs["doomed"] += 1
                            continue
                        if surv.all():
                            hs["all_survive"] += 1
                            continue
                        hs["own_action_survives"] += int(surv[q["actions"][t]])
                        hs["relabelled"] += 1
                        xw = X[q["x0"] + t]
                        yh = np.where(surv, 1000.0, np.minimum(Y[q["x0"] + t], 999.0)).astype(np.float32)
                        for _ in range(HREP):
                            X.append(xw); Y.append(yh)
        th = time.time()
        Xa, Ya = torch.from_numpy(np.stack(X)), np.stack(Y)
        ok = torch.from_numpy(Ya >= Ya.max(-1, keepdims=True) - 0.02)
        fl = np.floor(Ya)
        gap = torch.from_numpy(fl.max(-1, keepdims=True) - fl)  # model steps each action survives less than the best
        crit = np.flatnonzero(gap.numpy().max(-1) > 0)  # critical states: the expert's survival tiers differ
        alive = gap == 0
        torch.set_num_threads(WORKERS)
        for u in range(updates):
            if CRIT > 0 and len(crit):
                i = torch.from_numpy(np.concatenate([rng.integers(len(Xa), size=128 - CRIT), crit[rng.integers(len(crit), size=CRIT)]]))
            else:
                i = torch.from_numpy(rng.integers(len(Xa), size=128))
            q = net(Xa[i])
            loss, agree = set_cross_entropy(q, ok[i], 4.0)
            if CRIT > 0 and len(crit):
                qc, gc = q[-CRIT:], gap[i[-CRIT:]]
                l_alive, _ = set_cross_entropy(qc, alive[i[-CRIT:]], 1.0)
                regret = (torch.softmax(qc, -1) * gc / gc.max(-1, keepdim=True).values).sum(-1).mean()
                loss = loss + TIERW * (l_alive + regret)
            opt.zero_grad(); loss.backward(); opt.step()
        torch.set_num_threads(1)
        tu = time.time()
        if SAVE:
            os.makedirs(SAVE, exist_ok=True)
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "round": rd}, os.path.join(SAVE, f"round{rd}.pt"))
            np.savez(os.path.join(SAVE, "states.npz"), X=Xa.numpy(), Y=Ya)
        sd = {k: v.clone() for k, v in net.state_dict().items()}
        vparts = pool.map(fly_chunk, [(c, sd, 0.0, 0.0, 0, False) for c in split(list(range(900_100, 900_100 + val_n)), WORKERS)])
        vrec = sorted([q for _, _, r in vparts for q in r], key=lambda q: q["seed"])
        if SAVE:
            with open(os.path.join(SAVE, f"val_round{rd}.json"), "w") as f:
                json.dump([{k: q[k] for k in ("seed", "family", "success", "fatal")} for q in vrec], f)
        print(json.dumps({"round": rd, "states": len(Xa), "spawn_states": n_spawn, "critical_states": int(len(crit)), "train_flight_sr": dp.sr(recs)[0], "agree": round(float(agree), 3),
                          "val_sr": dp.sr(vrec), "val_failed": sum(not q["success"] for q in vrec),
                          "val_failed_early": sum((not q["success"]) and any(q["fatal"][:4]) for q in vrec),
                          "val_failed_no_fatal_last5": sum((not q["success"]) and sum(q["fatal"][-5:]) == 0 for q in vrec),
                          "val_fatal_choices": sum(sum(q["fatal"]) for q in vrec), "val_decisions": sum(len(q["actions"]) for q in vrec),
                          "hindsight": hs, "fly_s": round(tf - t0, 1), "hind_s": round(th - tf, 1), "upd_s": round(tu - th, 1), "val_s": round(time.time() - tu, 1)}), flush=True)


if __name__ == "__main__":
    print(json.dumps({k: os.environ.get(k) for k in ("HINDSIGHT", "BACK", "HREP", "WORKERS", "MARGIN", "SHARE", "CRIT", "TIERW", "NET", "RESUME", "SEEN", "SPAWN", "SPAWN_T")}), flush=True)
    main()
