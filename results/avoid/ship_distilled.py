"""Ship session 33's distilled camera pipeline (encoder with its last 2 convs + FC fitted to a
perfect-perception trunk's features, and the D3RQN fitted on that trunk) into onnx-models/.

Run from the repository root, after eval-avoid flew the export on the held-out flights:
    .venv/bin/python results/avoid/ship_distilled.py EXPORT_DIR RESULTS_JSON
    .venv/bin/python results/avoid/ship_distilled.py curve results/avoid/d3rqn-imitate   # its Fig. 13
It copies the two ONNX files and their reference folders unchanged (same bytes as flown, the
sha256 in each card is checked) and fills what the probe's checkpoints could not carry: the
measured wall times (results/avoid/README.md, sessions 29-33), the recipe, the encoder it was
fine-tuned from (the previously shipped card) and the held-out evaluation.
"""
import hashlib
import json
import shutil
import sys
from pathlib import Path

MODELS = Path("onnx-models")
README = "results/avoid/README.md (sessions 29-33)"

# Measured wall times, seconds, 2 threads / 2 workers on the 2-core CPU (results/avoid/README.md).
POLICY_WALL = {"arm B's depth-DAgger states (depth_hindsight.py, sessions 29-30)": 4666,
               "frameconv trunk (arch_perfect.py fit frameconv, session 32)": 519,
               "Table 3 D3RQN on the frozen trunk (arch_perfect.py fit d3rqn_frame, session 32)": 1616}
ENCODER_WALL = {"FC MSE fit (distill_camera.py fit, session 32)": 215,
                "conv-8 cache collection, 600 flights (distill_camera.py TAIL=2 collect, session 33)": 1372,
                "convs 9-10 + FC MSE fit, 3,000 x 128 (distill_camera.py TAIL=2 fit, session 33)": 1077}
POLICY_RECIPE = [
    "RESUME=/work/runs/s29/seen1_conv/round2.pt HINDSIGHT=0 WORKERS=2 NET=conv SEEN=1 SPAWN=10000 SPAWN_T=4 "
    "results/avoid/probes/depth_hindsight.py 4 1500 20000 600  (arm B: 330,776 windows labelled by the visible-only expert)",
    "LR=1e-3 results/avoid/probes/arch_perfect.py fit frameconv ARM_B_STATES.npz 20000 frameconv.pt",
    "TRUNK=frameconv.pt ALLSTEPS=1 SURVW=10 LR=1e-3 results/avoid/probes/arch_perfect.py fit d3rqn_frame ARM_B_STATES.npz 3000 d3rqn_frame3k.pt",
    "results/avoid/probes/distill_camera.py checkpoints; python -m train export --init checkpoint --models encoder,avoid_policy",
]
ENCODER_RECIPE = [
    "distill_camera.py TAIL=2 collect: 600 flights of the frameconv student, seeds 300,000..300,599, 10 % random actions",
    "distill_camera.py TAIL=2 fit: MSE to the trunk's features of the frame's true depth scan, lr 3e-4, 3,000 x 128, last 40 flights held out",
]


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def main(export: str, results: str) -> None:
    src, res = Path(export), json.loads(Path(results).read_text())
    if res.get("episodes", 0) < 2000:
        raise SystemExit(f"{results}: {res.get('episodes')} flights; ship only on >= 2,000 held-out flights")
    old_encoder = json.loads((MODELS / "encoder.card.json").read_text())
    summary = {k: v for k, v in res.items() if k != "flights"}
    for name in ("encoder", "avoid_policy"):
        card = json.loads((src / f"{name}.card.json").read_text())
        if sha(src / f"{name}.onnx") != card["onnx"]["sha256"]:
            raise SystemExit(f"{src}/{name}.onnx does not match its card's sha256")
        shutil.copyfile(src / f"{name}.onnx", MODELS / f"{name}.onnx")
        shutil.rmtree(MODELS / f"{name}.ref")
        shutil.copytree(src / f"{name}.ref", MODELS / f"{name}.ref")
        t = card["training"]
        wall = POLICY_WALL if name == "avoid_policy" else ENCODER_WALL
        t["wall_s"] = float(sum(wall.values()))
        t["wall_s_parts"] = wall
        t["recipe"] = POLICY_RECIPE if name == "avoid_policy" else ENCODER_RECIPE
        t["measured_in"] = README
        flown = {**summary, "onnx": "onnx-models", "flown_as": f"{src} (byte-identical ONNX files)",
                 "results": "results/avoid/d3rqn-imitate/results.json (one line per flight)"}
        if name == "encoder":
            t["fine_tuned_from"] = {"checkpoint": "onnx-models/encoder.onnx (sessions 21-33)",
                                    "sha256": old_encoder["onnx"]["sha256"], "training": old_encoder["training"]}
            card["evaluation"] = {"feature_fit": {"held_out_mse_before": 0.0253, "held_out_mse": 0.0029,
                                                  "held_out_action_agreement_before": 0.726,
                                                  "held_out_action_agreement": 0.850,
                                                  "held_out": "last 40 of the 600 collection flights, 1,996 windows"},
                                  "with_avoid_policy": flown}
        else:
            card["evaluation"] = flown
        (MODELS / f"{name}.card.json").write_text(json.dumps(card, indent=2) + "\n")
        print(f"{name}: {card['onnx']['sha256'][:12]} wall {t['wall_s']:.0f} s")


def curve(folder: Path) -> Path:
    """Fig. 13 for this pipeline from FOLDER/curve.csv (values from the sessions' logs): the
    validation success rate of the DAgger rounds whose states the head is fitted on (arm B's
    ConvNet student on perfect scans, rounds 0-2 on 300 validation flights, round 3 on 600), and
    the head's training agreement with the expert's label sets over its 3,000 updates."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader((folder / "curve.csv").open()))
    rounds = [r for r in rows if r["stage"] == "dagger_round"]
    fit = [r for r in rows if r["stage"] == "head_fit"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot([int(r["step"]) for r in rounds], [float(r["validation_sr"]) for r in rounds], marker="o",
               label="DAgger student (perfect scans)")
    ax[0].set(xlabel="DAgger round (states: " + ", ".join(f"{int(r['states']) // 1000}k" for r in rounds) + ")",
              ylabel="validation success rate", title="states for the head", ylim=(0.9, 1.0))
    ax[0].set_xticks([int(r["step"]) for r in rounds])
    ax[1].plot([int(r["step"]) for r in fit], [float(r["train_agreement"]) for r in fit], marker="o",
               label="Table 3 D3RQN on the frozen trunk")
    ax[1].set(xlabel="gradient steps (batch 128)", ylabel="agreement with the expert (EMA)", title="head fit", ylim=(0.9, 1.0))
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    out = folder / "learning_curve.png"
    fig.savefig(out, dpi=110)
    return out


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "curve":
        print(curve(Path(sys.argv[2])))
    elif len(sys.argv) == 3:
        main(*sys.argv[1:3])
    else:
        raise SystemExit(__doc__)
