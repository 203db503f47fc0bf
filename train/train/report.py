"""Markdown tables and plots for the evaluation commands (paper Tables 6 and 9, Figs. 9, 10, 13)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from train.common import read_csv

PAPER_TABLE_9 = [
    # policy, training time, execution frequency, success rate
    ("Straight", "-", "-", 0.0),
    ("Random", "-", "-", 0.002),
    ("DQN", "10.2 h", "15 Hz", 0.113),
    ("D3QN", "11.5 h", "15 Hz", 0.144),
    ("DRQN", "16.1 h", "15 Hz", 0.732),
    ("D3RQN", "16.0 h", "15 Hz", 0.996),
]

PAPER_TABLE_6 = [
    # policy, SR30, SR50, SR100, average steps when successful
    ("Random", 0.0, 0.0, 0.0, None),
    ("DQN", 0.612, 0.625, 0.629, 24.22),
    ("D3QN", 0.735, 0.738, 0.740, 23.95),
    ("RRT", 0.926, 0.968, 0.997, 39.68),
    ("D3RQN", 0.972, 0.973, 0.973, 22.31),
]


def _fmt(x, digits=3) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "-"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def table_9(ours: dict | Sequence[dict], families: Sequence[str]) -> str:
    """Paper Table 9 with our row(s) appended; per-family success rates in extra columns."""
    rows = [ours] if isinstance(ours, dict) else list(ours)
    fam_cols = " | ".join(f"SR {f}" for f in families)
    lines = [
        f"| Policy | Source | Training Time | Execution Frequency | Success Rate | {fam_cols} | Episodes |",
        "|---|---|---|---|---|" + "---|" * len(families) + "---|",
    ]
    blank = " | ".join("-" for _ in families)
    for name, tt, hz, sr in PAPER_TABLE_9:
        lines.append(f"| {name} | paper | {tt} | {hz} | {sr:.3f} | {blank} | 2000 |")
    for row in rows:
        per = " | ".join(_fmt(row["per_family"].get(f, {}).get("success_rate")) for f in families)
        tt = "-" if row.get("training_h") is None else f"{row['training_h']:.2f} h"
        if row.get("training_h") is not None and row.get("data_h"):
            tt += f" + {row['data_h']:.2f} h data"  # a fit on states another run flew
        hz = "-" if row.get("execution_hz") is None else f"{row['execution_hz']:.1f} Hz"
        if row.get("execution_hz") is not None and row.get("backend"):
            hz += f" ({row['backend']})"
        lines.append(f"| {row['policy']} | ours | {tt} | {hz} | {row['success_rate']:.3f} | {per} | {row['episodes']} |")
    return "\n".join(lines) + "\n"


def table_6(ours: Sequence[dict]) -> str:
    lines = [
        "| Policy | Source | SR (30 Steps) | SR (50 Steps) | SR (100 Steps) | AS | A* ratio | Plan time per path | Maps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, a, b, c, d in PAPER_TABLE_6:
        lines.append(f"| {name} | paper | {a:.3f} | {b:.3f} | {c:.3f} | {_fmt(d, 2)} | - | - | - |")
    for row in ours:
        lines.append(
            f"| {row['policy']} | ours | {row['sr30']:.3f} | {row['sr50']:.3f} | {row['sr100']:.3f} | "
            f"{_fmt(row['avg_steps'], 2)} | {_fmt(row['astar_ratio'], 3)} | {_plan_time(row)} | {row['episodes']} |"
        )
    return "\n".join(lines) + "\n"


def _plan_time(row: dict) -> str:
    ms = row.get("plan_ms_median")
    if ms is None:
        return "-"
    backend = row.get("plan_ms_backend")
    return f"{ms:.2f} ms ({backend})" if backend else f"{ms:.2f} ms"


def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if len(y) == 0:
        return y
    k = max(1, min(k, len(y)))
    c = np.cumsum(np.insert(y, 0, 0.0))
    out = np.empty_like(y, dtype=float)
    for n in range(len(y)):
        lo = max(0, n - k + 1)
        out[n] = (c[n + 1] - c[lo]) / (n + 1 - lo)
    return out


def learning_curve_png(curves: dict[str, Path], out: Path, title: str, smooth: int = 100) -> Path | None:
    """Fig. 9/13 style: smoothed episodic return and success rate against env steps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = {k: Path(v) for k, v in curves.items() if v is not None and Path(v).exists()}
    if not curves:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    validation = False
    for label, path in curves.items():
        cols = read_csv(path)
        # plan-imitate writes one validation row (mean over its maps) per point, plan-rl one row
        # (updates, val_sr30) per validation point: no smoothing
        point = "agreement" in cols or "val_sr30" in cols
        step = np.asarray(cols["step"] if "step" in cols else cols["updates"])
        marker = "o" if len(step) < 30 else None
        k = 1 if point else smooth
        validation = validation or point
        ret = cols.get("return", cols.get("val_return"))
        if ret is not None:
            axes[0].plot(step, _smooth(np.asarray(ret), k), label=label, marker=marker)
        success = cols.get("success", cols.get("val_sr30"))
        if success is not None:
            axes[1].plot(step, _smooth(np.asarray(success), k), label=label, marker=marker)
    xlabel = "gradient steps (validation maps)" if validation else "env steps"
    axes[0].set(xlabel=xlabel, ylabel="episodic return", title=title)
    axes[1].set(xlabel=xlabel, ylabel="success rate" + ("" if validation else f" ({smooth}-episode mean)"), ylim=(-0.02, 1.02))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def paired_outcomes(a: Sequence[dict], b: Sequence[dict]) -> dict:
    """Two evaluations of the same scenarios compared flight by flight (``flights`` of
    eval-avoid's results.json, matched by seed; refused where both name a different family for a
    seed, i.e. a different world): how many both, neither, only ``a`` and only
    ``b`` succeed, and McNemar's exact two-sided p on the discordant pairs. At 150 flights two
    rates 0.05 apart are often noise; the discordant pairs say whether they are."""
    from math import comb

    sa = {int(f["seed"]): bool(f["success"]) for f in a}
    sb = {int(f["seed"]): bool(f["success"]) for f in b}
    seeds = sorted(set(sa) & set(sb))
    if not seeds:
        raise ValueError("the two evaluations share no scenario seed: evaluate both on the same --seed-start and --episodes")
    # A world is (family, seed): eval-avoid gives flight k the family k % 3 counted from --seed-start, the
    # depth probes s % 3, so one seed can be two worlds (sessions 28-31 paired such files by seed alone).
    fa = {int(f["seed"]): f["family"] for f in a if "family" in f}
    fb = {int(f["seed"]): f["family"] for f in b if "family" in f}
    differ = [s for s in seeds if s in fa and s in fb and fa[s] != fb[s]]
    if differ:
        s0 = differ[0]
        raise ValueError(f"{len(differ)} of the {len(seeds)} shared seeds are different worlds (seed {s0}: family {fa[s0]!r} "
                         f"in one, {fb[s0]!r} in the other): fly both with the same family per seed (eval-avoid's "
                         "--seed-start and --families order)")
    both = sum(sa[s] and sb[s] for s in seeds)
    only_a = sum(sa[s] and not sb[s] for s in seeds)
    only_b = sum(sb[s] and not sa[s] for s in seeds)
    n = only_a + only_b
    p = min(1.0, 2.0 * sum(comb(n, k) for k in range(min(only_a, only_b) + 1)) / 2.0**n) if n else 1.0
    return {"flights": len(seeds), "both": both, "neither": len(seeds) - both - only_a - only_b,
            "only_a": only_a, "only_b": only_b, "mcnemar_p": p}


if __name__ == "__main__":  # python -m train.report A/results.json B/results.json
    import json
    import sys

    if len(sys.argv) != 3:
        raise SystemExit("usage: python -m train.report A/results.json B/results.json (two eval-avoid results of the same seeds)")
    ra, rb = (json.loads(Path(p).read_text()) for p in sys.argv[1:])
    print(json.dumps(paired_outcomes(ra["flights"], rb["flights"])))


def write_curve(rows: list[dict], folder: Path, title: str, y: str = "val_success_rate", count: str = "val_flights",
                unit: str = "validation flights") -> None:
    """``curve.csv`` and ``curve.png`` of an RL stage's validation points so far (one row per
    point: ``updates``, ``y`` and ``count``, the flights or maps each point flew)."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(folder / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot([r["updates"] for r in rows], [r[y] for r in rows], marker="o")
    ax.set(xlabel="gradient steps", ylabel=y.replace("_", " "), title=f"{title} ({rows[-1][count]} {unit} a point)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "curve.png", dpi=110)
    plt.close(fig)
