"""``python -m train <command> [flags]``: one subcommand per entry point.

Each command lives in its own module with a ``main(argv)``; ``python -m train <command> --help``
lists its flags (one per field of the command's config dataclass).
"""

from __future__ import annotations

import importlib
import sys
from typing import Sequence

COMMANDS = {
    "collect": ("train.collect", "fly scripted/random policies in QuadAvoid-v0 and save camera images"),
    "encoder": ("train.train_encoder", "train the contrastive encoder (eq. 8) on collected images"),
    "encoder-refit": ("train.encoder_refit", "re-fit the encoder's FC on its frozen convs with eq. 8 + the auxiliary range-scan loss"),
    "avoid": ("train.avoid", "train the obstacle-avoidance D3RQN (or a baseline) on frozen encoder features"),
    "avoid-imitate": ("train.avoid_imitate", "train an avoidance policy by imitating the privileged lookahead expert (DART + DAgger)"),
    "eval-avoid": ("train.eval_avoid", "evaluate an avoidance policy on held-out flights (Table 9)"),
    "plan": ("train.plan", "train the global planner D3RQN (or a baseline) in QuadPlan-v0"),
    "plan-imitate": ("train.plan_imitate", "train a planner by imitating the A* optimum on many maps (DART + DAgger)"),
    "plan-rl": ("train.plan_rl", "fine-tune a planner by Algorithm 1 (double DQN on eq. 7, DQfD margin) toward flying without rules"),
    "plan-pipeline": ("train.plan_pipeline", "every stage of the shipped planner from an empty folder: imitation, fine-tunes, export, validation (TOML, resumable)"),
    "eval-plan": ("train.eval_plan", "evaluate a planner on held-out maps (Table 6)"),
    "export": ("train.export", "export encoder, avoidance policy and planner to ONNX with cards and references"),
    "bench": ("train.bench", "time encoder, contrastive step and Q-updates on this machine"),
    "avoid-pipeline": ("train.avoid_pipeline.run", "every stage of the shipped avoidance pair from an empty folder (TOML config, resumable)"),
    "avoid-compare": ("train.avoid_pipeline.compare", "fly two scan heads of a pipeline run (imitation, RL) on the same seeds, paired (McNemar)"),
    "eval-mission": ("train.eval_mission", "fly semi-known missions: planner only, avoidance only and the two fused, on the same missions"),
    "latency": ("train.latency", "flightd (arena, tract) vs onnxruntime vs PyTorch inference latency, one table, one run"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: python -m train <command> [flags]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
