# usage: PYTHONPATH=train python results/avoid/probes/camera_dagger.py collect ONNX_DIR START N OUT.npz        (env SHARE, WORKERS)
#        PYTHONPATH=train python results/avoid/probes/camera_dagger.py fit ONNX_DIR STATES.npz[,MORE.npz] UPDATES OUT.pt  (env LR, SURVW, ANCHOR, SEED, THREADS)
#        PYTHONPATH=train python results/avoid/probes/camera_dagger.py export ONNX_DIR FIT.pt OUT_DIR
"""A DAgger round for the shipped camera pipeline's D3RQN head, on the camera encoder's own features.

The shipped head (session 32's `d3rqn_frame`) was fitted offline on perfect features of arm B's
windows, which a depth ConvNet student visited (session 30); the camera pipeline then reached it
through an encoder distilled to those features (session 33). So the head never saw the states the
camera pipeline itself visits, nor the camera encoder's features of them: 0.972 on the validation
worlds against its visible-only teacher's 0.993. arm B's states are lost (session 35), so this
round fits on the new states alone, from the shipped weights.

`collect` flies the shipped pair (onnxruntime, batch 1, as eval-avoid) on training seeds
START..START+N (keep them disjoint from arm B's 0..6,000 and spawn seeds 100,000.., the camera
collections 300,000.., validation 900,000.. and the held-out 1,000,000..; family `s % 3`), the
expert taking the action with probability SHARE (default 0.2, as in arm B), and labels every
decision with the visible-only expert's values (`expert_values(margin_m=0.5, seen_frames=1)`,
arm B's teacher). It stores each decision's encoder features (fp16), labels, flight and decision
index. `fit` continues the shipped head (weights read back from avoid_policy.onnx) with arm B's
loss: every frame of the 5-frame window scored against its own state's labels (set cross-entropy,
tolerance 0.02, critical weight 4, plus SURVW x the survival loss), batch 128, Adam at LR; ANCHOR
adds that weight x the KL from the shipped head's softmax on the same windows (keeps what the lost
states taught). A tenth of the flights (every flight index % 10 == 9) is held out; the checkpoint
kept is the one with the best held-out last-frame agreement (checked every 250 updates, and at 0).
`export` writes the kept head as avoid_policy.onnx beside a copy of the shipped encoder files, so
`python -m train eval-avoid --onnx OUT_DIR` flies it."""
import json, os, shutil, subprocess, sys, time
import multiprocessing as mp
from pathlib import Path

import numpy as np
import torch

import quadsim
from train.avoid_imitate import survival_loss
from train.eval_avoid import OnnxAvoid
from train.latency import _torch_policy_from_onnx
from train.plan_imitate import set_cross_entropy

FAM = ("forest", "dense", "urban")
WIN, MARGIN, SEEN, TOL = 5, 0.5, 1, 0.02
REPO = Path(__file__).resolve().parents[3]


def family(s):
    """Family of a training seed (below the validation and held-out ranges): `s % 3`, as the probes."""
    if s >= 900_000:
        raise SystemExit(f"seed {s}: collect on training seeds (< 900,000), not validation or held-out ones")
    return FAM[s % 3]


def _fly(args):
    folder, seeds, share, rseed = args
    torch.set_num_threads(1)
    models = OnnxAvoid(Path(folder), 1)
    rng = np.random.default_rng(rseed)
    F, Y, flight, pos, recs = [], [], [], [], []
    for s in seeds:
        env = quadsim.AvoidEnv(family(s))
        obs = env.reset(int(s))
        win, ok = None, False
        for t in range(50):
            f = models.encode(obs)
            win = np.repeat(f[None], WIN, 0) if win is None else np.concatenate([win[1:], f[None]])
            v = np.asarray(env.expert_values(margin_m=MARGIN, seen_frames=SEEN), np.float32)
            F.append(f.astype(np.float16)); Y.append(v); flight.append(s); pos.append(t)
            a = int(np.argmax(v)) if rng.random() < share else models.act(win)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                ok = bool(info.get("success", trunc and not term))
                break
        recs.append({"seed": int(s), "success": ok, "decisions": t + 1})
    return F, Y, flight, pos, recs


def collect(argv):
    folder, start, n, out = argv[0], int(argv[1]), int(argv[2]), argv[3]
    share, workers = float(os.environ.get("SHARE", "0.2")), int(os.environ.get("WORKERS", "2"))
    seeds = list(range(start, start + n))
    family(seeds[-1])
    t0 = time.time()
    chunks = [seeds[i::workers * 8] for i in range(workers * 8)]
    F, Y, flight, pos, recs = [], [], [], [], []
    with mp.get_context("fork").Pool(workers) as pool:
        for k, (f, y, fl, p, r) in enumerate(pool.imap(_fly, [(folder, c, share, 9100 + i) for i, c in enumerate(chunks)])):
            F += f; Y += y; flight += fl; pos += p; recs += r
            print(json.dumps({"chunk": k + 1, "of": len(chunks), "states": len(F), "s": round(time.time() - t0, 1)}), flush=True)
    order = np.lexsort((np.asarray(pos), np.asarray(flight)))  # flights in seed order, decisions in time order
    np.savez(out, F=np.stack(F)[order], Y=np.stack(Y)[order], flight=np.asarray(flight, np.int64)[order], pos=np.asarray(pos, np.int16)[order])
    print(json.dumps({"onnx": folder, "seeds": [start, start + n], "share": share, "seen": SEEN, "states": len(F),
                      "flights_ok": sum(r["success"] for r in recs), "flights": len(recs), "s": round(time.time() - t0, 1), "out": out}), flush=True)


def windows(flight, pos):
    """[N, 5] row indices of each decision's window (oldest first), padded at a flight's start with
    its first decision, as the runtime and eval-avoid fill it; also the rows whose labels each frame gets."""
    n = len(flight)
    back = np.arange(WIN - 1, -1, -1)[None, :]
    idx = np.arange(n)[:, None] - np.minimum(back, pos.astype(np.int64)[:, None])
    if n and not (flight[idx] == flight[:, None]).all():
        raise SystemExit("states: a window crosses flights (decisions out of order)")
    return idx


def load_states(paths):
    parts = [np.load(p) for p in paths.split(",")]
    F = np.concatenate([p["F"] for p in parts]).astype(np.float32)
    Y = np.concatenate([p["Y"] for p in parts])
    flight = np.concatenate([p["flight"] for p in parts]); pos = np.concatenate([p["pos"] for p in parts])
    return F, Y, flight, pos


def fit(argv):
    folder, states, updates, out = argv[0], argv[1], int(argv[2]), argv[3]
    lr, survw, anchor, seed = float(os.environ.get("LR", "1e-4")), float(os.environ.get("SURVW", "10")), float(os.environ.get("ANCHOR", "0")), int(os.environ.get("SEED", "1"))
    torch.manual_seed(seed); rng = np.random.default_rng(seed)
    F, Y, flight, pos = load_states(states)
    W = windows(flight, pos)
    X = torch.from_numpy(F)
    ok = torch.from_numpy(Y >= Y.max(-1, keepdims=True) - TOL)
    fl = np.floor(Y); alive = torch.from_numpy(fl >= fl.max(-1, keepdims=True))
    held = (flight % 10) == 9
    tr_rows, he_rows = np.flatnonzero(~held), np.flatnonzero(held)
    net = _torch_policy_from_onnx(Path(folder) / "avoid_policy.onnx").train()
    ref = _torch_policy_from_onnx(Path(folder) / "avoid_policy.onnx").eval() if anchor else None
    Wt = torch.from_numpy(W)

    # The starting point is the shipped head: its Q on a few windows, in torch, against onnxruntime's.
    onnx = OnnxAvoid(Path(folder), 1)
    probe = np.linspace(0, len(F) - 1, 16).astype(np.int64)
    with torch.no_grad():
        got = net.eval()(X[Wt[probe]]).numpy()
    want = np.stack([onnx.q(F[W[r]]) for r in probe])
    diff = float(np.abs(got - want).max())
    if diff > 1e-3:
        raise SystemExit(f"{folder}/avoid_policy.onnx read back into torch differs from onnxruntime by {diff} (> 1e-3)")
    net.train()

    def held_agree():
        if not len(he_rows):
            return float("nan"), float("nan")
        net.eval()
        with torch.no_grad():
            a = []
            for c in np.array_split(he_rows, max(len(he_rows) // 512, 1)):
                q = net(X[Wt[c]])
                a.append(ok[c].gather(1, q.argmax(-1, keepdim=True)).float())
            crit = ~ok[he_rows].all(-1)
            agree = torch.cat(a)[:, 0]
        net.train()
        return float(agree.mean()), float(agree[crit].mean())

    opt = torch.optim.Adam(net.parameters(), lr=lr)
    t0 = time.time(); ema = None
    best = held_agree()
    print(json.dumps({"update": 0, "held_agree": round(best[0], 4), "held_critical_agree": round(best[1], 4),
                      "torch_vs_onnx_max_abs": diff, "states": len(F), "train": len(tr_rows), "held": len(he_rows)}), flush=True)
    torch.save({"model": net.state_dict(), "update": 0, "held_agree": best[0]}, out)
    for u in range(updates):
        i = tr_rows[rng.integers(len(tr_rows), size=128)]
        j = Wt[i]
        q, _ = net.q_steps(X[j])
        loss, agree = set_cross_entropy(q, ok[j], 4.0)
        if survw:
            loss = loss + survw * survival_loss(q, alive[j])
        if ref is not None:
            with torch.no_grad():
                p_ref = torch.softmax(ref.q_steps(X[j])[0], -1)
            loss = loss + anchor * torch.nn.functional.kl_div(torch.log_softmax(q, -1), p_ref, reduction="batchmean")
        opt.zero_grad(); loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        ema = float(agree) if ema is None else 0.98 * ema + 0.02 * float(agree)
        if (u + 1) % 250 == 0 or u + 1 == updates:
            h = held_agree()
            kept = bool(h[0] > best[0] or (np.isnan(best[0]) and u + 1 == updates))
            if kept:
                best = h
                torch.save({"model": net.state_dict(), "update": u + 1, "held_agree": h[0]}, out)
            print(json.dumps({"update": u + 1, "train_agree_ema": round(ema, 4), "loss": round(float(loss.detach()), 4), "held_agree": round(h[0], 4),
                              "held_critical_agree": round(h[1], 4), "kept": kept, "s": round(time.time() - t0, 1)}), flush=True)
    ck = torch.load(out)
    ck.update({"onnx": folder, "states": states, "lr": lr, "survw": survw, "anchor": anchor, "seed": seed, "updates": updates, "wall_s": round(time.time() - t0, 1)})
    torch.save(ck, out)
    print(json.dumps({"kept_update": ck["update"], "held_agree": round(ck["held_agree"], 4), "s": ck["wall_s"], "out": out}), flush=True)


def export(argv):
    from train.common import save_checkpoint
    from train.latency import torch_encoder_from_onnx
    folder, fitted, out = Path(argv[0]), argv[1], Path(argv[2])
    ck = torch.load(fitted)
    enc = torch_encoder_from_onnx(folder / "encoder.onnx")
    card = json.loads((folder / "avoid_policy.card.json").read_text())
    tmp = out / "ck" / "checkpoint.pt"
    save_checkpoint(str(tmp), {
        "kind": "avoid_policy", "algo": "d3rqn", "model": ck["model"], "encoder": enc.state_dict(), "seed": ck.get("seed", 1),
        "step": ck.get("update"), "run_name": "camera_dagger", "wall_s": ck.get("wall_s"),
        "config": {"probe": "results/avoid/probes/camera_dagger.py", "from": str(folder), "states": ck.get("states"),
                   "lr": ck.get("lr"), "survw": ck.get("survw"), "anchor": ck.get("anchor"), "kept_update": ck.get("update"),
                   "held_agree": ck.get("held_agree"), "previous_training": card.get("training")},
        "method": "the shipped head continued by one DAgger round on the camera encoder's features of its own flights, "
                  "labelled by the visible-only expert (set cross-entropy + survival loss)"})
    subprocess.run([sys.executable, "-m", "train", "export", "--init", "checkpoint", "--checkpoint", str(tmp),
                    "--models", "avoid_policy", "--out", str(out)], check=True, cwd=REPO)
    for name in ("encoder.onnx", "encoder.card.json"):
        shutil.copy2(folder / name, out / name)
    shutil.copytree(folder / "encoder.ref", out / "encoder.ref", dirs_exist_ok=True)
    print(json.dumps({"written": str(out)}))


if __name__ == "__main__":
    torch.set_num_threads(int(os.environ.get("THREADS", "2")))
    cmds = {"collect": collect, "fit": fit, "export": export}
    if len(sys.argv) < 2 or sys.argv[1] not in cmds:
        raise SystemExit(__doc__)
    cmds[sys.argv[1]](sys.argv[2:])
