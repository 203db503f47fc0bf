# usage: PYTHONPATH=train SEEN=1 python results/avoid/probes/head_dagger.py HEAD.pt START N OUT.npz   (env SHARE, WORKERS, SPAWN, SPAWN_T)
#   then: INIT=HEAD.pt TRUNK=... ALLSTEPS=1 SURVW=10 python results/avoid/probes/arch_perfect.py fit d3rqn_frame ARM_B.npz,OUT.npz UPDATES NEW.pt
"""A DAgger round for the perfect-perception D3RQN head (arch_perfect.py d3rqn_frame), not shipped as such.

Session 32's head was fitted offline on arm B's windows, which a ConvNet student visited (session 30).
It flies 0.978 on the validation worlds against its visible-only teacher's 0.993, so the head's own
states are missing from its data. This flies the fitted head (module, frozen trunk inside) on
training seeds START..START+N (keep them disjoint from arm B's 0..6,000, its spawn seeds 100,000..,
the camera collections 300,000.., validation 900,000.. and the held-out 1,000,000..), the expert
taking the action with probability SHARE (default 0.2, as in arm B), and labels every visited window
with the expert's values (SEEN=1: the visible-only expert, arm B's teacher). SPAWN=n also flies n
flights (seeds START + N ..) for their first SPAWN_T decisions only. Writes OUT.npz with X, Y in
arm B's format, so arch_perfect.py's fit takes both files (comma-separated). No rendering beyond the
depth image, no encoder pass: the camera pipeline reuses the distilled encoder, whose features are
the same frozen trunk's."""
import json, os, sys, time
import multiprocessing as mp
import numpy as np
sys.path.insert(0, os.path.dirname(__file__))
import arch_perfect as ap
import depth_hindsight as dh
import depth_policy as dp


def collect(head, start, n, out):
    if dp.SEEN is None:
        raise SystemExit("set SEEN (1: the visible-only expert that labelled arm B), or SEEN= is the privileged expert by choice")
    m = ap.load(head)
    if not hasattr(m, "trunk"):
        raise SystemExit(f"{head}: arch {type(m).__name__}, need a fitted d3rqn_frame (or mlp_frame) head")
    share, workers = float(os.environ.get("SHARE", "0.2")), int(os.environ.get("WORKERS", "2"))
    spawn, spawn_t = int(os.environ.get("SPAWN", "0")), int(os.environ.get("SPAWN_T", "4"))
    t0 = time.time()
    X, Y, recs = [], [], []
    with mp.get_context("fork").Pool(workers) as pool:
        jobs = [(c, m, 0.0, share, 7000 + i, True) for i, c in enumerate(dh.split(list(range(start, start + n)), workers))]
        if spawn:
            jobs += [(c, m, 0.0, share, 8000 + i, True, spawn_t) for i, c in enumerate(dh.split(list(range(start + n, start + n + spawn)), workers))]
        for k, (x, y, r) in enumerate(pool.map(dh.fly_chunk, jobs)):
            X += x; Y += y
            if k < workers:
                recs += r
    np.savez(out, X=np.stack(X).astype(np.float32), Y=np.stack(Y).astype(np.float32))
    print(json.dumps({"head": head, "seeds": [start, start + n], "spawn": spawn, "share": share, "seen": dp.SEEN,
                      "states": len(X), "flight_sr": dp.sr(recs)[0], "s": round(time.time() - t0, 1), "out": out}), flush=True)


if __name__ == "__main__":
    import torch
    torch.set_num_threads(1)
    if len(sys.argv) != 5:
        raise SystemExit(__doc__)
    collect(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
