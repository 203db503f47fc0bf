"""Assemble table.md (Table 9, the paper's rows and ours) from the rows' results.json.

Run from the repository root: .venv/bin/python train/research/make_table.py (reads and writes results/avoid/)
Each row folder holds the eval-avoid results.json it was scored by; the label says what the row is.
Also writes table-pipeline-validation.md: the rows made by avoid-pipeline, on its validation flights.
"""

import json
from pathlib import Path

from train.report import table_9

HERE = Path(__file__).resolve().parents[2] / "results" / "avoid"
ROWS = [
    ("straight", "Straight"),
    ("random", "Random"),
    ("dqn-s24", "DQN (fit only; the session-23 D3RQN's 144,541 states, encoder and fit recipe)"),
    ("dqn-s18", "DQN (fit only; the session-18 D3RQN's 172,714 states and encoder)"),
    ("dqn", "DQN (fit only; states of the D3RQN mirror run, session-10 encoder)"),
    ("d3qn-s25", "D3QN (fit only; the session-23 D3RQN's 144,541 states, encoder and fit recipe)"),
    ("d3qn", "D3QN (fit only; the session-10 mirror run's states and encoder)"),
    ("drqn-s25", "DRQN (fit only; the session-23 D3RQN's 144,541 states, encoder and fit recipe)"),
    ("drqn", "DRQN (fit only; the session-10 mirror run's states and encoder)"),
    ("d3rqn-imitate", "D3RQN (shipped; fitted on a perfect-perception DAgger student's 330,776 states over a decision-trained per-frame trunk, the camera encoder's last 2 convs + FC distilled to that trunk, +0.74 h encoder)"),
    ("d3rqn-imitate-s23", "D3RQN (sessions 23-33: 144,541 states of 3,600 flights refitted ~6 epochs at batch 128, encoder FC refitted for the decision; superseded)"),
    ("d3rqn-imitate-s18", "D3RQN (sessions 18-23: 172,714 states, session-16 encoder; superseded)"),
    ("d3rqn-imitate-s16", "D3RQN (session 16: 28,571 states, same encoder; superseded)"),
    ("d3rqn-imitate-s10", "D3RQN (session-10 encoder, superseded)"),
    ("baselines-enc120/dqn", "DQN (120-step encoder)"),
    ("baselines-enc120/d3qn", "D3QN (120-step encoder)"),
    ("baselines-enc120/drqn", "DRQN (120-step encoder)"),
    ("d3rqn-imitate-enc120", "D3RQN (120-step encoder, superseded)"),
]

# Table 9 by the pipeline (issue 45): every learned row made by the same avoid-pipeline command, only imitation.algo
# changed (the baselines --reuse the D3RQN run's dagger, trunk, images and encoder stages), all scored by the
# pipeline's validate stage (or eval-avoid with its arguments) on the same 600 validation flights 900,100..900,699.
# Validation, not held-out: the fresh held-out range 1,200,000.. is flown once the models are fixed.
PIPELINE_ROWS = [
    ("validation-s47/straight-900100-600.json", "Straight"),
    ("validation-s47/random-900100-600.json", "Random"),
    ("validation-s47/pipeline-dqn-900100-600.json", "DQN (avoid-pipeline, imitation.algo=dqn, rl.decisions=0)"),
    ("validation-s47/pipeline-d3qn-900100-600.json", "D3QN (avoid-pipeline, imitation.algo=d3qn, rl.decisions=0)"),
    ("validation-s47/pipeline-drqn-900100-600.json", "DRQN (avoid-pipeline, imitation.algo=drqn, rl.decisions=0)"),
    ("validation-s46/pipeline-900100-600.json", "D3RQN (avoid-pipeline, session 46's run, rl.decisions=0)"),
]

rows = []
for folder, label in ROWS:
    r = json.loads((HERE / folder / "results.json").read_text())
    rows.append({**r, "policy": label})
(HERE / "table.md").write_text(table_9(rows, ["forest", "dense", "urban"]))
print((HERE / "table.md").read_text())

rows = [{**json.loads((HERE / f).read_text()), "policy": label} for f, label in PIPELINE_ROWS if (HERE / f).exists()]
missing = [label for f, label in PIPELINE_ROWS if not (HERE / f).exists()]
text = table_9(rows, ["forest", "dense", "urban"])
if missing:
    text += "\nNot run yet: " + "; ".join(missing) + ".\n"
(HERE / "table-pipeline-validation.md").write_text(text)
print(text)
