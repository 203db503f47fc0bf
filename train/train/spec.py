"""Shapes and action tables the models are trained with (paper, Tables 1-5 and 8).

Every fact the Rust side defines (``firmware-runtime/nav-core``: ``avoid.rs``, ``plan.rs``,
``raster.rs``) is read here from ``quadsim``, never copied: Table 4, the planner's 12 headings, the
decision constants and the image and map shapes. The exported model cards carry them so the runtime
can check that it drives the model it was built for. Only what training alone decides (the range
scan's bins and cap, the mirror maps of the headings) is defined here.
"""

from __future__ import annotations

try:
    import quadsim
except ImportError as exc:  # pragma: no cover - exercised only on a broken setup
    raise ImportError(
        "the Rust simulator module 'quadsim' is not installed in this Python; run "
        "`bash scripts/setup.sh` (it builds sim-harness/py with maturin into .venv)"
    ) from exc

IMAGE_HEIGHT: int = int(quadsim.IMAGE_HEIGHT)
"""Camera image height the encoder takes, px (Table 7: 3*240*320; nav_core::avoid::IMAGE_HEIGHT)."""
IMAGE_WIDTH: int = int(quadsim.IMAGE_WIDTH)
"""Camera image width the encoder takes, px."""
FEATURES: int = int(quadsim.FEATURES)
"""Length of one encoder feature vector (Table 2, FC output)."""
SCAN_BINS = 32
"""Bins of the privileged eye-level range scan (``QuadAvoidEnv.range_scan``): 10 image columns,
about 2.8 deg of the 90 deg view, each; the encoder's auxiliary target."""
SCAN_CAP_M = 15.0
"""Ranges beyond this are one value to the auxiliary loss, m: 7.5 s of flight at 2 m/s, more
than the expert's 4.8 s lookahead."""
WINDOW: int = int(quadsim.WINDOW)
"""Observations the recurrent policies see per decision, oldest first (Tables 5 and 8)."""
DECISION_INTERVAL_S: float = float(quadsim.DECISION_INTERVAL_S)
"""Seconds between two avoidance decisions; an action is held this long (Table 8)."""
SUCCESS_DECISIONS: int = int(quadsim.SUCCESS_DECISIONS)
"""Decisions without a collision that make an avoidance flight a success (4.2.2): a collision after
the last of them does not fail the flight, in eval-avoid and in the SITL harness alike."""

FAMILIES: tuple[str, ...] = tuple(quadsim.FAMILIES)
"""The scenario families in seed order (sim_harness::world::Family::ALL)."""
family_of_seed = quadsim.family_of_seed
"""``family_of_seed(seed) -> str``: the family a seed selects in an env that fixes none (sim_harness's
rule, read from quadsim). eval-avoid does not use it: its flight k flies ``--families[k % len]``."""

AVOID_ACTIONS: tuple[dict[str, float], ...] = tuple(dict(a) for a in quadsim.AVOID_ACTION_TABLE)
"""Table 4 in order, as nav_core::avoid::AVOID_ACTIONS holds it. Forward speed along body x (FRD),
m/s; yaw rate about body z (FRD, z down), rad/s, positive turns right. The paper's Gazebo frame is
FLU; the set is symmetric."""
AVOID_N_ACTIONS = len(AVOID_ACTIONS)


def _mirror_of(actions: tuple[dict[str, float], ...]) -> tuple[int, ...]:
    """Each action's left-right mirror in ``actions``: the same forward speed, the yaw rate negated."""
    out = []
    for a in actions:
        twin = [j for j, b in enumerate(actions) if b["forward_mps"] == a["forward_mps"] and b["yaw_rate_rps"] == -a["yaw_rate_rps"]]
        if len(twin) != 1:
            raise ValueError(f"avoidance action {a} has {len(twin)} mirror twins in Table 4; the table must be left-right symmetric")
        out.append(twin[0])
    return tuple(out)


AVOID_MIRROR: tuple[int, ...] = _mirror_of(AVOID_ACTIONS)
"""Table 4 under a left-right mirror: ``AVOID_MIRROR[a]`` is the action that flies ``a`` mirrored
(straight stays, each yaw rate swaps sign). With the scan's bearing bins reversed, a labelled window
maps to a window of the mirrored world (``fits.FitConfig.mirror``)."""

MAP_HEIGHT: int = int(quadsim.MAP_HEIGHT)
"""Planner map rows (Table 5: 120*160)."""
MAP_WIDTH: int = int(quadsim.MAP_WIDTH)
"""Planner map columns."""
MAP_CHANNELS: int = int(quadsim.MAP_CHANNELS)
"""Planner observation channels: obstacles, goal, current position (3.2.2)."""
PLAN_HEADINGS: tuple[tuple[float, float, float], ...] = tuple(tuple(map(float, h)) for h in quadsim.PLAN_HEADINGS)
"""The planner's headings as nav_core::plan computes them: (heading deg clockwise from north, d_row px,
d_col px) per step, row 0 north."""
PLAN_N_ACTIONS = len(PLAN_HEADINGS)
"""Planner headings, 30 degrees apart (3.2.3)."""
PLAN_STEP_PX: float = float(quadsim.PLAN_STEP_PX)
"""Planner step length, px (Table 5)."""
PLAN_FLIP_ROWS = tuple((PLAN_N_ACTIONS // 2 - k) % PLAN_N_ACTIONS for k in range(PLAN_N_ACTIONS))
"""heading of an up-down mirrored map (rows reversed) that matches heading k of the original:
north <-> south, so 30 k degrees -> 180 - 30 k"""
PLAN_FLIP_COLS = tuple((PLAN_N_ACTIONS - k) % PLAN_N_ACTIONS for k in range(PLAN_N_ACTIONS))
"""heading of a left-right mirrored map (columns reversed) that matches heading k: east <-> west,
so 30 k degrees -> -30 k"""


def plan_headings() -> list[dict[str, float]]:
    """The planner headings as model-card rows: 0 = north (-row), clockwise in 30-degree steps, like
    NED yaw; the displacements are nav_core's (f32), rounded to 1e-5 px (the runtime accepts 1e-4), so
    that sin(pi) in f32 is written 0.0."""
    return [
        {"heading_deg": deg, "step_px": PLAN_STEP_PX, "d_row_px": round(d_row, 5) + 0.0, "d_col_px": round(d_col, 5) + 0.0}
        for deg, d_row, d_col in PLAN_HEADINGS
    ]
