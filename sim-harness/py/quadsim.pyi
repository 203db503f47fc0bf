"""Typed stub of ``quadsim``, the simulator's Python face (``sim-harness/py/src/lib.rs``).

Every number here is computed in Rust (sim-harness, nav-core). maturin ships this file with the
module (with ``py.typed``). ``train/tests/test_quadsim_stub.py`` fails when the compiled module and
this stub disagree on a name or a parameter: change both together.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

EVAL_SEED_START: int
"""First held-out evaluation seed; training uses seeds below it (sim_harness::avoid_env)."""
SCAN_BAND_ROWS: tuple[int, int]
"""Image rows [first, end) of the depth scan's horizon band (sim_harness::avoid_env::SCAN_BAND_ROWS)."""
SCAN_CAP_M: float
"""Depth beyond this is one value in the depth scan, m; the scan is depth / this, in [0, 1]."""
SCAN_BINS: int
"""Bearing bins of the depth scan, left to right."""
DECISION_INTERVAL_S: float
"""Seconds between two avoidance decisions; an action is held this long, s (Table 8)."""
SUCCESS_DECISIONS: int
"""Decisions without a collision that make an avoidance flight a success (paper 4.2.2)."""
WINDOW: int
"""Feature vectors the recurrent policies see per decision, oldest first (Table 8)."""
FEATURES: int
"""Length of one encoder feature vector (Table 2, FC output)."""
IMAGE_WIDTH: int
"""Camera image width the encoder takes, px."""
IMAGE_HEIGHT: int
"""Camera image height the encoder takes, px."""
AVOID_ACTIONS: list[tuple[float, float]]
"""Table 4 in index order: (forward speed along body x, m/s; yaw rate about body z, rad/s), FRD,
positive yaw rate turns right (nav_core::avoid::AVOID_ACTIONS)."""
AVOID_ACTION_TABLE: list[dict[str, float]]
"""The same table as rows ``{"forward_mps", "yaw_rate_rps"}``, the field names of
nav_core::avoid::AvoidAction (what a model card's ``action_table`` carries, plus its index)."""
MISSION_HELD_OUT_SEED_START: int
"""First held-out mission seed (nav_core::mission); the final claims fly 5,000,000 .."""
MISSION_VALIDATION_SEED_START: int
"""First validation mission seed: where the arbitration's settings are chosen."""
MISSION_MARGIN_M: float
"""Default inflation of known footprints on a mission's map, m."""
GOAL_RADIUS_M: float
"""Default distance from the goal that ends a mission, m."""
MAP_HEIGHT: int
"""Planner map rows (Table 5), px."""
MAP_WIDTH: int
"""Planner map columns, px."""
MAP_CHANNELS: int
"""Planner observation channels: obstacles, goal, current position."""
PLAN_HEADINGS: list[tuple[float, float, float]]
"""The planner's headings in index order: (heading, deg clockwise from north; d_row, px; d_col, px)
per step (nav_core::plan::heading_delta; row 0 is north)."""
PLAN_STEP_PX: float
"""Planner step length, px (Table 5)."""
PLAN_GOAL_RADIUS_PX: float
"""A position this close to the goal has reached it, px."""
FAMILIES: tuple[str, ...]
"""The scenario families in seed order (sim_harness::world::Family::ALL)."""

def family_of_seed(seed: int) -> str:
    """The family seed ``seed`` selects when no family is fixed (what ``AvoidEnv(None).reset(seed)`` flies)."""

def astar(occupancy: npt.NDArray[np.uint8], start: tuple[float, float], goal: tuple[float, float]) -> list[int] | None:
    """Optimal heading sequence on the 12-heading lattice (px, row/col), or None if the goal is unreachable."""

def rrt(
    occupancy: npt.NDArray[np.uint8],
    start: tuple[float, float],
    goal: tuple[float, float],
    seed: int = 0,
    max_iterations: int = 5000,
    goal_bias: float = 0.1,
) -> list[int] | None:
    """RRT heading sequence on the same lattice, or None if it found no path in its budget."""

def heading_costs(occupancy: npt.NDArray[np.uint8], position: tuple[float, float], goal: tuple[float, float]) -> list[int | None]:
    """Per heading, steps to the goal when it is taken first and A* is followed after it (None: it collides or strands)."""

def heading_outcomes(occupancy: npt.NDArray[np.uint8], position: tuple[float, float], goal: tuple[float, float]) -> list[str]:
    """Per heading, what one step does on the known map: "reached", "collided" or "moved" (PlanEnv's step)."""

def choose_heading(
    occupancy: npt.NDArray[np.uint8],
    position: tuple[float, float],
    goal: tuple[float, float],
    q: list[float],
    visited: list[tuple[float, float]],
    rules: str = "all",
) -> tuple[int, str] | None:
    """The heading ``flightd plan`` flies from scores ``q`` under the named rules: (heading, chooser) or None."""

def scenario_json(family: str, seed: int) -> str:
    """Scenario of ``family`` and ``seed`` as a JSON string (obstacles, spawn, bounds; m, local NED)."""

def render_spawn_view(
    family: str, seed: int, altitude_m: float = 1.5, randomise: bool = False
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
    """The view from the spawn at ``altitude_m`` (m above ground): (RGB uint8 HxWx3, depth float32 HxW, m)."""

class AvoidEnv:
    """Rust core of QuadAvoid-v0: one of Table 4's actions every ``decision_interval_s``."""

    def __init__(
        self,
        family: str | None = None,
        decision_interval_s: float = 0.4,
        altitude_m: float = 1.5,
        success_decisions: int = 50,
        reward_cap_m: float = 10.0,
        randomise: bool = False,
    ) -> None: ...
    def reset(self, seed: int) -> npt.NDArray[np.uint8]:
        """Starts the episode of ``seed``; the first frame, uint8 (240, 320, 3)."""
    def step(self, action: int) -> tuple[npt.NDArray[np.uint8], float, bool, bool, dict[str, Any]]:
        """Holds ``action`` for one decision: (frame, reward, terminated, truncated, info)."""
    def step_command(self, forward_mps: float, yaw_rate_rps: float) -> tuple[npt.NDArray[np.uint8], float, bool, bool, dict[str, Any]]:
        """Holds an explicit body-FRD command for one decision (a mission navigator's turn in place)."""
    def replay_blind(self, seed: int, actions: list[int]) -> tuple[bool, bool, int]:
        """Resets to ``seed`` and holds ``actions`` without rendering: (terminated, truncated, decisions)."""
    def expert_rollout(self, margin_m: float | None = None, horizon_decisions: int | None = None) -> tuple[bool, int]:
        """The privileged expert flies blind to the episode's end: (success, decisions)."""
    def frame(self) -> npt.NDArray[np.uint8]:
        """Current frame, uint8 (240, 320, 3)."""
    def depth(self) -> npt.NDArray[np.float32]:
        """Depth of the current view, float32 (240, 320), m along each pixel's ray (privileged)."""
    def range_scan(self, bins: int = 32) -> npt.NDArray[np.float32]:
        """Eye-level range scan of the current view, float32 (bins,), m, left to right (privileged)."""
    def depth_scan(self, bins: int = 32) -> npt.NDArray[np.float32]:
        """Depth scan of the current view, float32 (bins,) in [0, 1]: per bin the nearest depth over the
        band rows ``SCAN_BAND_ROWS``, capped at ``SCAN_CAP_M``, divided by it (privileged)."""
    def reset_scan(self, seed: int) -> npt.NDArray[np.float32]:
        """Starts the episode of ``seed`` without rendering the frame; its depth scan, float32 (32,)."""
    def step_scan(self, action: int) -> tuple[npt.NDArray[np.float32], float, bool, bool]:
        """Holds ``action`` for one decision without the RGB frame: (depth scan (32,), reward, terminated, truncated)."""
    def info(self) -> dict[str, Any]:
        """position_ned (m), yaw_rad, nearest_obstacle_m, collision, family, time_s (s)."""
    def expert_values(
        self,
        horizon_decisions: int | None = None,
        middle_decisions: int | None = None,
        margin_m: float | None = None,
        seen_frames: int | None = None,
        steady_motion: bool = False,
        clearance_cap_m: float | None = None,
        openness_weight: float | None = None,
        second_stage: int | None = None,
        known_always: bool = False,
        shift_closed: bool = False,
    ) -> list[float]:
        """The privileged expert's value of each Table 4 action in the current state (5 floats)."""
    def fence(self) -> tuple[float, float, float, float]:
        """The arena's inclusion fence: (north_min, north_max, east_min, east_max), m, local NED."""
    def kinematics(self) -> tuple[float, float, float, float, float, float]:
        """(north m, east m, v_north m/s, v_east m/s, yaw rad, yaw rate rad/s), local NED."""
    def family_for_seed(self, seed: int) -> str:
        """The family this env flies for ``seed`` (its fixed family, else ``family_of_seed(seed)``)."""

class AvoidBatch:
    """``n`` avoidance episodes stepped together on depth scans, no RGB (sim_harness::avoid_batch),
    in Rust threads with the GIL released: the reinforcement-learning env of the avoidance pipeline."""

    def __init__(
        self,
        n: int,
        family: str | None = None,
        threads: int = 0,
        decision_interval_s: float = 0.4,
        altitude_m: float = 1.5,
        success_decisions: int = 50,
        reward_cap_m: float = 10.0,
    ) -> None: ...
    def __len__(self) -> int: ...
    def reset(self, seeds: list[int], slots: list[int] | None = None) -> npt.NDArray[np.float32]:
        """Starts ``seeds[k]`` in slot ``slots[k]`` (all slots when None); every slot's scan, float32 (n, 32)."""
    def step(
        self, actions: list[int]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.bool_], npt.NDArray[np.float32]]:
        """One decision in every slot: (scans (n, 32), rewards (n,), terminated (n,), truncated (n,), min_obstacle_m (n,))."""
    def scans(self) -> npt.NDArray[np.float32]:
        """Every slot's current depth scan, float32 (n, 32)."""
    def expert_values(self, margin_m: float | None = None, seen_frames: int | None = None) -> npt.NDArray[np.float32]:
        """The expert's value of each Table 4 action in every slot, float32 (n, 5)."""
    def families(self) -> list[str | None]:
        """The scenario family of each slot's running episode."""

class FenceGuard:
    """The runtime's fence guard (nav_core::fence), the code flightd would fly."""

    def __init__(
        self,
        fence: tuple[float, float, float, float],
        margin_m: float | None = None,
        horizon_decisions: int | None = None,
        q_tolerance: float | None = None,
    ) -> None: ...
    def clearances_m(self, kin: tuple[float, float, float, float, float, float]) -> list[float]:
        """Per action, the clearance from the fence its best continuation keeps, m."""
    def choose(self, q: list[float], kin: tuple[float, float, float, float, float, float]) -> tuple[int, int, bool]:
        """The guarded choice for Q values ``q``: (action, policy's action, any_safe)."""

class PlanEnv:
    """Rust core of QuadPlan-v0: 12 headings on a 120 x 160 px known map."""

    def __init__(self, max_steps: int = 100, obstacles: int = 4, distance_unit_px: float = 1.0) -> None:
        """``distance_unit_px``: unit of eq. 7's distances (1: pixels; 7, the step length: steps;
        only the move term changes, +10 / -10 stay)."""
    def reset(self, seed: int) -> npt.NDArray[np.float32]:
        """Starts the episode of ``seed``; the observation, float32 (3, 120, 160)."""
    def step(self, action: int) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Takes heading ``action``: (obs, reward, terminated, truncated, info)."""
    def observation(self) -> npt.NDArray[np.float32]:
        """Observation, float32 (3, 120, 160)."""
    def occupancy(self) -> npt.NDArray[np.uint8]:
        """Occupancy, uint8 (120, 160), 1 = occupied."""
    def info(self) -> dict[str, Any]:
        """position_px, goal_px, astar_steps."""

def mission(seed: int) -> dict[str, Any] | None:
    """The mission of ``seed`` (nav_core::mission::generate, family seed % 3): ``scenario_json``
    (the world, goal set), ``family``, ``start_ned_m``, ``goal_ned_m``, ``unknown_on_path``,
    ``astar_known_steps``; None when the world allows no goal."""
def mission_toml(seed: int, scenario_file: str) -> str:
    """The mission file (TOML) of mission ``seed``, its known map read from ``scenario_file``."""
def mission_maps(
    scenario_json: str, margin_m: float = ...
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8], tuple[float, float, float]]:
    """(known occupancy, full occupancy at flight altitude, (north_max_m, east_min_m, m_per_px))."""

def astar_path_m(
    occupancy: npt.NDArray[np.uint8], frame: tuple[float, float, float], start: tuple[float, float], goal: tuple[float, float]
) -> tuple[list[tuple[float, float]], float] | None:
    """A* on a ``mission_maps`` grid in its frame, start/goal (north, east) m: (waypoints m, goal last; length m) or None."""

class Navigator:
    """The arbitration rule between the global path and the avoidance policy (nav_core::mission)."""

    def __init__(
        self,
        goal: tuple[float, float],
        path: list[tuple[float, float]],
        q_tolerance: float | None = None,
        lookahead_m: float | None = None,
        track_time_s: float | None = None,
        clear_decisions: int | None = None,
        replan_off_path_m: float | None = None,
        goal_radius_m: float | None = None,
        turn_in_place_rad: float | None = None,
        replan_on_clear: bool | None = None,
    ) -> None: ...
    def set_path(self, path: list[tuple[float, float]]) -> None:
        """Replaces the path (a re-plan)."""
    def decide(self, position: tuple[float, float], yaw_rad: float, q: list[float] | None = None) -> dict[str, Any]:
        """One decision: action, turn_in_place, forward_mps, yaw_rate_rps (what to fly), path_action, mode, event,
        waypoint, replan, goal_distance_m, off_path_m."""
    def path(self) -> list[tuple[float, float]]:
        """The current path's waypoints (north, east), m."""
    def counts(self) -> tuple[int, int]:
        """(re-plans, avoid take-overs) so far."""
    def config(self) -> dict[str, Any]:
        """The settings in force."""
