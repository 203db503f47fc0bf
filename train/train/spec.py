"""Shapes and action tables the models are trained with (paper, Tables 1-5 and 8).

These mirror ``firmware-runtime/nav-core`` (``avoid.rs``, ``plan.rs``); the exported model cards
carry them so the runtime can check that it drives the model it was built for.
"""

from __future__ import annotations

import math

IMAGE_HEIGHT = 240
"""Camera image height the encoder takes, px (Table 7: 3*240*320)."""
IMAGE_WIDTH = 320
"""Camera image width the encoder takes, px."""
FEATURES = 256
"""Length of one encoder feature vector (Table 2, FC output)."""
SCAN_BINS = 32
"""Bins of the privileged eye-level range scan (``QuadAvoidEnv.range_scan``): 10 image columns,
about 2.8 deg of the 90 deg view, each; the encoder's auxiliary target."""
SCAN_CAP_M = 15.0
"""Ranges beyond this are one value to the auxiliary loss, m: 7.5 s of flight at 2 m/s, more
than the expert's 4.8 s lookahead."""
WINDOW = 5
"""Observations the recurrent policies see per decision, oldest first (Tables 5 and 8)."""
DECISION_INTERVAL_S = 0.4
"""Seconds between two avoidance decisions; an action is held this long (Table 8)."""
SUCCESS_DECISIONS = 50
"""Decisions without a collision that make an avoidance flight a success (4.2.2)."""

AVOID_ACTIONS = (
    {"forward_mps": 2.0, "yaw_rate_rps": 0.0},
    {"forward_mps": 2.0, "yaw_rate_rps": 0.25},
    {"forward_mps": 2.0, "yaw_rate_rps": -0.25},
    {"forward_mps": 2.0, "yaw_rate_rps": 0.5},
    {"forward_mps": 2.0, "yaw_rate_rps": -0.5},
)
"""Table 4 in order. Forward speed along body x (FRD), m/s; yaw rate about body z (FRD, z down),
rad/s, positive turns right. The paper's Gazebo frame is FLU; the set is symmetric."""
AVOID_N_ACTIONS = len(AVOID_ACTIONS)

MAP_HEIGHT = 120
"""Planner map rows (Table 5: 120*160)."""
MAP_WIDTH = 160
"""Planner map columns."""
MAP_CHANNELS = 3
"""Planner observation channels: obstacles, goal, current position (3.2.2)."""
PLAN_N_ACTIONS = 12
"""Planner headings, 30 degrees apart (3.2.3)."""
PLAN_STEP_PX = 7.0
"""Planner step length, px (Table 5)."""
PLAN_FLIP_ROWS = tuple((6 - k) % PLAN_N_ACTIONS for k in range(PLAN_N_ACTIONS))
"""heading of an up-down mirrored map (rows reversed) that matches heading k of the original:
north <-> south, so 30 k degrees -> 180 - 30 k"""
PLAN_FLIP_COLS = tuple((PLAN_N_ACTIONS - k) % PLAN_N_ACTIONS for k in range(PLAN_N_ACTIONS))
"""heading of a left-right mirrored map (columns reversed) that matches heading k: east <-> west,
so 30 k degrees -> -30 k"""


def plan_headings() -> list[dict[str, float]]:
    """The 12 planner headings: 0 = north (-row), clockwise in 30-degree steps, like NED yaw."""
    out = []
    for k in range(PLAN_N_ACTIONS):
        theta = k * math.pi / 6.0
        out.append(
            {
                "heading_deg": 30.0 * k,
                "step_px": PLAN_STEP_PX,
                "d_row_px": round(-PLAN_STEP_PX * math.cos(theta), 6),
                "d_col_px": round(PLAN_STEP_PX * math.sin(theta), 6),
            }
        )
    return out
