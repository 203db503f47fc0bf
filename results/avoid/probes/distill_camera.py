# usage: PYTHONPATH=train python results/avoid/probes/distill_camera.py collect POLICY.pt START N OUT.npz   (env WORKERS, NOISE, CAMERA=ENC.pt, TAIL=K)
#        PYTHONPATH=train python results/avoid/probes/distill_camera.py fit DATA.npz[,DATA2.npz] HEAD.pt STEPS OUT.pt   (env LR, HOLD, THREADS, BATCH, INIT=ENC.pt, KL=w; the collections' TAIL)
#        PYTHONPATH=train python results/avoid/probes/distill_camera.py fly ENC.pt HEAD.pt START N [OUT.json] (env WORKERS)
#        PYTHONPATH=train python results/avoid/probes/distill_camera.py checkpoints ENC.pt HEAD.pt OUT_DIR   (train checkpoints for `python -m train export`)
"""Perception distilled into the camera encoder: the policy is fitted on perfect features, and the
encoder's FC is refitted to produce those features from the camera image.

Session 32: Table 3's D3RQN, fitted on the per-frame features of a frozen depth-scan convolution trunk
(arch_perfect.py ARCH=d3rqn_frame, HEAD.pt), flies 0.978 on the 600 validation flights with perfect perception.
Those features are 256 sigmoid values per frame, the encoder's output shape. So the camera pipeline
can be: image -> the shipped encoder's convolutions (Table 2, frozen) -> its FC 10,240 -> 256 + sigmoid,
refitted so its output matches the trunk's features of the frame's true eye-level depth scan
(privileged, a training target only) -> the same D3RQN. At flight time it sees the camera image only.

`collect` flies POLICY.pt (an arch_perfect scan policy) on training seeds START.. (a random action with
probability NOISE, default 0.1, for states off its own path; with CAMERA=ENC.pt the camera pipeline of
ENC.pt's FC and POLICY.pt's D3RQN flies instead, for its own states), and stores per decision the frozen
convolutions' output of the camera frame (fp16, 10,240), the frame's 32-bin scan, and its flight and step.
`fit` fits the FC (from the shipped one) by mean squared error to HEAD.pt's trunk features of the
scans; the last HOLD flights (default 40) are held out and scored every 500 steps: feature error, and
the D3RQN's argmax on 5-frame windows of predicted features against the same windows of true
features; the FC with the lowest held-out error is kept. KL=w adds w x the KL divergence of the D3RQN's
action distribution on windows of predicted features from the one on true features (gradient through
the frozen D3RQN into the FC; batches of 64 windows), and keeps the FC whose held-out actions agree most.
TAIL=K (session 33) also fits the encoder's last K convolutions: `collect` then stores the output of the frozen
convolutions before them (K = 2: conv 8's, 256 x 15 x 20 per frame, fp16, in OUT.conv.npy beside OUT.npz; 4.5 GB for
29,000 frames), `fit` trains those K convolutions and the FC, and the fit's file carries them (`tail`, `convs_tail`).
Why: the FC alone, linear on the frozen convolutions, underfits (training and held-out errors equal).
`fly` flies the camera pipeline greedily (ENC.pt's FC on the shipped convolutions, HEAD.pt's D3RQN)
on flights START.. with the probes' family rule (depth_policy.family), so its records pair with the
scan policies' validation files; `fatal` marks choices the privileged expert's survival tiers call fatal."""
import json, os, sys, time
import multiprocessing as mp
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import arch_perfect as ap
import depth_hindsight as dh
import depth_policy as dp
import quadsim
from train.latency import torch_encoder_from_onnx
from train.vision import preprocess

SHIPPED = os.path.join(os.path.dirname(__file__), "..", "..", "..", "onnx-models", "encoder.onnx")


def shipped_encoder():
    """The shipped Table 2 encoder (its fp16-stored weights as fp32) in torch."""
    enc = torch_encoder_from_onnx(SHIPPED).eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc


def cut_of(tail):
    """Index into the encoder's Sequential of [Conv2d, ReLU] x 10 where its last `tail` convolutions begin."""
    if not 0 <= tail <= 10:
        raise SystemExit(f"TAIL={tail}: the encoder has 10 convolutions; give 0 (the FC alone) to 10")
    return 2 * (10 - tail)


def camera_encoder(path):
    """The shipped encoder with a `fit` file's FC (and, if it fitted them, its last convolutions) loaded."""
    enc, ck = shipped_encoder(), torch.load(path)
    enc.fc.load_state_dict(ck["fc"])
    if ck.get("tail", 0):
        enc.convs[cut_of(ck["tail"]):].load_state_dict(ck["convs_tail"])
    return enc, int(ck.get("tail", 0))


def collect_chunk(args):
    seeds, path, noise, rseed, camera, tail, part = args
    torch.set_num_threads(1)
    pol, rng = ap.load(path), np.random.default_rng(rseed)
    enc = camera_encoder(camera)[0] if camera else shipped_encoder()  # CAMERA: its pipeline flies (its own states, DAgger-style) with POLICY's D3RQN
    cut = cut_of(tail)
    C, Z, S, T = [], [], [], []
    for s in seeds:
        env = quadsim.AvoidEnv(dp.family(s))
        frame = env.reset(int(s))
        win = None
        for t in range(50):
            z = dp.scan(env)
            with torch.no_grad():
                c = enc.convs[:cut](preprocess(frame))
                C.append((c if tail else torch.flatten(c, 1))[0].half().numpy())  # TAIL 0: flat, as session 32's collections
                f = torch.sigmoid(enc.fc(torch.flatten(enc.convs[cut:](c), 1)))[0] if camera else torch.from_numpy(z.astype(np.float32))
            Z.append(z.astype(np.float32)); S.append(int(s)); T.append(t)
            win = f[None].repeat(dp.WIN, 1) if win is None else torch.cat([win[1:], f[None]])
            if rng.random() < noise:
                a = int(rng.integers(5))
            else:
                with torch.no_grad():
                    a = int((pol.q(win[None]) if camera else pol(win[None])).argmax())
            frame, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    if not tail:
        return np.stack(C), np.stack(Z), np.array(S), np.array(T)
    np.save(part, np.stack(C)); del C  # a worker's share of a conv cache of GBs goes to disk, not through the pool's pipe
    return part, np.stack(Z), np.array(S), np.array(T)


def collect(argv):
    path, start, n, out = argv[0], int(argv[1]), int(argv[2]), argv[3]
    workers, noise, camera = int(os.environ.get("WORKERS", "2")), float(os.environ.get("NOISE", "0.1")), os.environ.get("CAMERA")
    tail, t0 = int(os.environ.get("TAIL", "0")), time.time()
    cut_of(tail)
    with mp.get_context("fork").Pool(workers) as pool:
        parts = pool.map(collect_chunk, [(c, path, noise, start + i, camera, tail, f"{out}.part{i}.npy") for i, c in enumerate(dh.split(list(range(start, start + n)), workers))])
    Z, S, T = (np.concatenate([p[k] for p in parts]) for k in range(1, 4))
    o = np.lexsort((T, S)); Z, S, T = Z[o], S[o], T[o]  # flight by flight, step by step
    meta = dict(scan=Z, seed=S, t=T, policy=np.array(path), noise=np.array(noise), camera=np.array(camera or ""), tail=np.array(tail))
    if tail:  # the cache in flight order, block by block from the workers' files
        src = [np.load(p[0], mmap_mode="r") for p in parts]
        which = np.concatenate([np.full(len(p[2]), w) for w, p in enumerate(parts)])[o]
        row = np.concatenate([np.arange(len(p[2])) for p in parts])[o]
        conv_file = os.path.splitext(out)[0] + ".conv.npy"
        C = np.lib.format.open_memmap(conv_file, mode="w+", dtype=np.float16, shape=(len(S), *src[0].shape[1:]))
        for b in range(0, len(S), 1000):
            for w in range(len(src)):
                m = which[b:b + 1000] == w
                C[b + np.flatnonzero(m)] = src[w][row[b:b + 1000][m]]
        C.flush(); del C, src
        for p in parts:
            os.remove(p[0])
        np.savez(out, conv_file=np.array(os.path.abspath(conv_file)), **meta)
    else:
        C = np.concatenate([p[0] for p in parts])[o]
        np.savez(out, conv=C, **meta)
    print(json.dumps({"collected": len(S), "flights": n, "seeds": [start, start + n], "noise": noise, "policy": path, "camera": camera, "tail": tail, "s": round(time.time() - t0, 1)}), flush=True)


def windows(rows, S, T):
    """[N, 5] row indices of each row's 5-frame window (its flight's earlier rows, the first repeated, as the runtime pads)."""
    back = np.arange(dp.WIN - 1, -1, -1)[None, :]
    return rows[:, None] - np.minimum(back, T[rows][:, None])


def fit(argv):
    data, head_path, steps, out = argv[0], argv[1], int(argv[2]), argv[3]
    lr, hold = float(os.environ.get("LR", "1e-3")), int(os.environ.get("HOLD", "40"))
    torch.manual_seed(1); rng = np.random.default_rng(1)
    ds = [np.load(p) for p in data.split(",")]  # several collections (e.g. a camera-flown one after the first): the held-out flights are the first's last HOLD
    S = np.concatenate([d["seed"] for d in ds]); T = np.concatenate([d["t"] for d in ds])
    if len(np.unique(S)) != sum(len(np.unique(d["seed"])) for d in ds):
        raise SystemExit(f"{data}: the collections share flight seeds; collect each on its own seeds")
    tails = {int(d["tail"]) if "tail" in d else 0 for d in ds}
    if len(tails) != 1:
        raise SystemExit(f"{data}: the collections cache different layers (TAIL {sorted(tails)}); collect them with the same TAIL")
    tail = tails.pop()
    C = torch.from_numpy(np.concatenate([d["conv"] if "conv" in d else np.load(str(d["conv_file"]), mmap_mode="r") for d in ds]))  # one copy in memory, not two
    head = ap.load(head_path)
    scans = np.concatenate([d["scan"] for d in ds])
    with torch.no_grad():
        target = torch.cat([head.trunk.c(torch.from_numpy(z).reshape(-1, 1, dp.BINS)) for z in np.array_split(scans, 64)])
    held_seeds = np.unique(ds[0]["seed"])[-hold:]
    held = np.isin(S, held_seeds); fit_rows, held_rows = np.flatnonzero(~held), np.flatnonzero(held)
    if os.environ.get("INIT"):  # continue from an earlier fit's FC (and its convolutions, if it fitted the same tail)
        enc, init_tail = camera_encoder(os.environ["INIT"])
        if init_tail not in (0, tail):
            raise SystemExit(f"INIT={os.environ['INIT']} fitted the last {init_tail} convolutions, this cache the last {tail}; collect with TAIL={init_tail}, or INIT a fit of the FC alone")
    else:
        enc = shipped_encoder()
    fc, convs = enc.fc, enc.convs[cut_of(tail):]
    params = list(fc.parameters()) + list(convs.parameters())
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=lr); t0 = time.time()
    rows_per_step = int(os.environ.get("BATCH", "256" if not tail else "128"))

    def features(x):
        """Cached activations [..., *cache] -> sigmoid features [..., 256] through the fitted tail and FC."""
        lead = x.shape[:-3] if tail else x.shape[:-1]
        x = x.reshape(-1, *x.shape[len(lead):]).float()
        return torch.sigmoid(fc(torch.flatten(convs(x), 1))).reshape(*lead, -1)

    def state():
        return {"fc": fc.state_dict(), "tail": tail, "convs_tail": convs.state_dict()}

    def score():
        with torch.no_grad():
            pred = torch.cat([features(C[i]) for i in np.array_split(held_rows, max(1, len(held_rows) // 64))])
            full = torch.zeros_like(target); full[held_rows] = pred
            W = torch.from_numpy(windows(held_rows, S, T))
            a_true = head.q(target[W]).argmax(-1); a_pred = head.q(full[W]).argmax(-1)
        return {"held_mse": round(float(((pred - target[held_rows]) ** 2).mean()), 5), "held_action_agree": round(float((a_true == a_pred).float().mean()), 4)}

    best = {"step": 0, **score()}
    print(json.dumps(best), flush=True)
    torch.save({**state(), "data": data, "head": head_path, **best}, out)  # the start, kept unless a later step scores better
    kl = float(os.environ.get("KL", "0"))  # weight of the decision term; then a batch is BATCH // 4 windows of 5 frames (64 with TAIL 0, as in session 32)
    for p in head.parameters():
        p.requires_grad_(False)
    for u in range(steps):
        if kl:  # the D3RQN's action distribution on the predicted window against the one on the true window
            W = torch.from_numpy(windows(rng.choice(fit_rows, size=max(1, rows_per_step // 4)), S, T))
            pred = features(C[W])
            with torch.no_grad():
                p_true = torch.softmax(head.q(target[W]), -1)
            loss = kl * (p_true * (torch.log(p_true + 1e-9) - torch.log_softmax(head.q(pred), -1))).sum(-1).mean() + ((pred - target[W]) ** 2).mean()
        else:
            i = torch.from_numpy(rng.choice(fit_rows, size=rows_per_step))
            loss = ((features(C[i]) - target[i]) ** 2).mean()
        opt.zero_grad(); loss.backward(); opt.step()
        if (u + 1) % 500 == 0 or u + 1 == steps:
            sc = {"step": u + 1, **score()}
            print(json.dumps({**sc, "loss": round(float(loss.detach()), 5), "s": round(time.time() - t0, 1)}), flush=True)
            if (sc["held_action_agree"] > best["held_action_agree"]) if kl else (sc["held_mse"] < best["held_mse"]):  # keep the best FC on the held-out flights
                best = sc
                torch.save({**state(), "data": data, "head": head_path, **sc}, out)
    print(json.dumps({"fit": out, "rows": len(fit_rows), "held_rows": len(held_rows), "held_flights": hold, "steps": steps, "lr": lr, "tail": tail, "batch": rows_per_step, "kept": best}), flush=True)


def fly_chunk(args):
    seeds, enc_path, head_path = args
    torch.set_num_threads(1)
    enc, head = camera_encoder(enc_path)[0], ap.load(head_path)
    recs = []
    for s in seeds:
        env = quadsim.AvoidEnv(dp.family(s))
        frame = env.reset(int(s))
        win, succ, fatal, acts = None, False, [], []
        for t in range(50):
            with torch.no_grad():
                f = enc(preprocess(frame))[0]
            win = f[None].repeat(dp.WIN, 1) if win is None else torch.cat([win[1:], f[None]])
            with torch.no_grad():
                a = int(head.q(win[None]).argmax())
            v = np.asarray(env.expert_values(margin_m=dp.MARGIN), np.float32)
            frame, end, succ = dh.record_step(env, v, a, fatal, acts)
            if end:
                break
        recs.append({"seed": int(s), "family": dp.family(s), "success": succ, "fatal": fatal, "actions": acts})
    return recs


def fly(argv):
    enc_path, head_path, start, n = argv[0], argv[1], int(argv[2]), int(argv[3])
    out, workers, t0 = (argv[4] if len(argv) > 4 else None), int(os.environ.get("WORKERS", "2")), time.time()
    with mp.get_context("fork").Pool(workers) as pool:
        recs = sorted(sum(pool.map(fly_chunk, [(c, enc_path, head_path) for c in dh.split(list(range(start, start + n)), workers)]), []), key=lambda q: q["seed"])
    if out:
        with open(out, "w") as f:
            json.dump({"flights": recs}, f)
    print(json.dumps({"enc": enc_path, "head": head_path, "seeds": [start, start + n], "success_rate": dp.sr(recs)[0], "per_family": dp.sr(recs)[1],
                      "failed": sum(not q["success"] for q in recs), "fatal_choices": sum(sum(q["fatal"]) for q in recs),
                      "decisions": sum(len(q["fatal"]) for q in recs), "s": round(time.time() - t0, 1)}), flush=True)


def checkpoints(argv):
    """ENC.pt's FC on the shipped convolutions and HEAD.pt's D3RQN as `kind: encoder` and `kind: avoid_policy`
    train checkpoints (OUT_DIR/encoder/checkpoint.pt, OUT_DIR/avoid_policy/checkpoint.pt), so `python -m train export`
    writes the pair flightd and eval-avoid fly."""
    from train.common import save_checkpoint
    enc_path, head_path, out = argv[0], argv[1], argv[2]
    (enc, tail), head, fc = camera_encoder(enc_path), ap.load(head_path), torch.load(enc_path)
    how = {"probe": "results/avoid/probes/distill_camera.py", "fc": enc_path, "head": head_path, "kept": {k: fc.get(k) for k in ("step", "held_mse", "held_action_agree")}}
    save_checkpoint(os.path.join(out, "encoder", "checkpoint.pt"), {
        "kind": "encoder", "model": enc.state_dict(), "seed": 1, "step": fc.get("step"), "run_name": "distill_camera", "config": how,
        "method": "contrastive learning, eq. 8, then the last 3 convs and FC refitted for the avoidance decision (the shipped encoder); "
                  f"then {'the FC alone' if not tail else f'the FC and the last {tail} convs'} refitted by mean squared error to a perfect-perception policy's per-frame features of the "
                  "frame's true eye-level depth scan (privileged, a training target only; a stated deviation)"})
    save_checkpoint(os.path.join(out, "avoid_policy", "checkpoint.pt"), {
        "kind": "avoid_policy", "algo": "d3rqn", "model": head.q.state_dict(), "encoder": enc.state_dict(), "seed": 1,
        "step": torch.load(head_path).get("updates"), "run_name": "distill_camera", "config": how,
        "method": "imitation of the visible-only expert (set cross-entropy) on perfect features: a frozen depth-scan "
                  "convolution trunk's per-frame features (results/avoid/probes/arch_perfect.py d3rqn_frame; a stated deviation)"})
    print(json.dumps({"written": [os.path.join(out, k, "checkpoint.pt") for k in ("encoder", "avoid_policy")]}))


if __name__ == "__main__":
    torch.set_num_threads(int(os.environ.get("THREADS", "1")))
    {"collect": collect, "fit": fit, "fly": fly, "checkpoints": checkpoints}[sys.argv[1]](sys.argv[2:])
