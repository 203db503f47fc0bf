# usage: python results/avoid/probes/bench_bf16.py [THREADS]  (encoder fwd+bwd and inference s/image: fp32, bf16 autocast, channels-last)
import time, torch, json, sys
from train import networks
torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
torch.manual_seed(0)
enc = networks.he_init_encoder(networks.Encoder())
x = torch.rand(16, 3, 240, 320)
def run(mode, n=3, train=True):
    m = enc
    xx = x
    if "cl" in mode:
        m = enc.to(memory_format=torch.channels_last); xx = x.contiguous(memory_format=torch.channels_last)
    ts = []
    for i in range(n + 1):
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled="bf16" in mode):
            if train:
                z = m(xx); loss = z.float().sum()
            else:
                with torch.no_grad():
                    z = m(xx)
        if train:
            loss.backward()
        if i: ts.append(time.perf_counter() - t)
    return sorted(ts)[len(ts)//2] / len(x)
print(torch.__version__, torch.backends.mkldnn.is_available())
for mode in ["fp32", "bf16", "cl_fp32", "cl_bf16"]:
    print(json.dumps({"mode": mode, "train_s_per_img": round(run(mode), 4), "infer_s_per_img": round(run(mode, train=False), 4)}), flush=True)
