# usage: python results/avoid/probes/depth_refit.py STATES_NPZ UPDATES VAL_FLIGHTS [INIT.pt]  (env HID, BATCH, LR, SEED, TOL: label set tolerance, default 0.02,
#   NET=mlp|conv|frameconv, ROWS: the first ROWS states only, OUT: save the fitted net; VAL_FLIGHTS 0 only fits)
"""Offline refit of the perfect-perception student (depth_policy.py) on a run's saved states
(its SAVE folder's states.npz): does a wider net or more updates on the same DAgger states fly
better? Same set cross-entropy (0.02 label set, critical weight 4); flies the same validation
flights (900,100..) as depth_policy. With INIT and UPDATES 0 it flies a saved round's net."""
import json, os, sys, time
import numpy as np, torch
sys.path.insert(0, os.path.dirname(__file__))
import depth_policy as dp
from train.plan_imitate import set_cross_entropy

def main():
    path, updates, val_n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    seed, batch, lr = int(os.environ.get("SEED", "1")), int(os.environ.get("BATCH", "128")), float(os.environ.get("LR", "1e-3"))
    rng = np.random.default_rng(seed); torch.manual_seed(seed)
    net = dp.Net(); opt = torch.optim.Adam(net.parameters(), lr=lr)
    if len(sys.argv) > 4:
        net.load_state_dict(torch.load(sys.argv[4])["net"])
    rows = int(os.environ["ROWS"]) if os.environ.get("ROWS") else None  # the first ROWS states only (a round's prefix)
    d = np.load(path); Xa = torch.from_numpy(d["X"][:rows]); Ya = d["Y"][:rows]
    tol = float(os.environ.get("TOL", "0.02"))
    ok = torch.from_numpy(Ya >= Ya.max(-1, keepdims=True) - tol)
    t0 = time.time(); agree = float("nan")
    for u in range(updates):
        i = torch.from_numpy(rng.integers(len(Xa), size=batch))
        loss, agree = set_cross_entropy(net(Xa[i]), ok[i], 4.0)
        opt.zero_grad(); loss.backward(); opt.step()
    tu = time.time()
    if os.environ.get("OUT"):
        torch.save({"net": net.state_dict(), "updates": updates}, os.environ["OUT"])
    if val_n == 0:
        print(json.dumps({"states": len(Xa), "net": os.environ.get("NET", "mlp"), "updates": updates, "agree_last_batch": round(float(agree), 3),
                          "fatal_train": round(dp.fatal(net, Xa, Ya), 4), "upd_s": round(tu - t0, 1)}), flush=True)
        return
    _, _, vrec = dp.fly(range(900_100, 900_100 + val_n), net, rng, label=False)
    print(json.dumps({"states": len(Xa), "hid": dp.HID, "tol": tol, "updates": updates, "batch": batch, "lr": lr, "init": sys.argv[4] if len(sys.argv) > 4 else None,
                      "agree_last_batch": round(float(agree), 3), "fatal_train": round(dp.fatal(net, Xa, Ya), 4), "val_sr": dp.sr(vrec), "diag": dp.diag(vrec),
                      "upd_s": round(tu - t0, 1), "val_s": round(time.time() - tu, 1)}), flush=True)

if __name__ == "__main__":
    main()
