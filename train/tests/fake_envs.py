"""Small stand-ins for QuadAvoid-v0 and QuadPlan-v0 with the same spaces and info keys.

They let the training loops, evaluators and collectors run end to end in a second without the
Rust simulator. They are not the simulator: tests that need the real one call require_quadsim().
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

YAW_RATES = (0.0, 0.25, -0.25, 0.5, -0.5)


class FakeAvoid(gym.Env):
    """A point flying at 2 m/s among random round trees; the image shades columns by ray distance."""

    metadata = {"render_modes": []}

    def __init__(self, family: str | None = None) -> None:
        self.family_arg = family
        self.observation_space = spaces.Box(0, 255, (240, 320, 3), np.uint8)
        self.action_space = spaces.Discrete(5)

    def _obs(self) -> np.ndarray:
        img = np.full((240, 320, 3), 180, np.uint8)
        img[120:] = 90
        for k, ang in enumerate(np.linspace(-0.6, 0.6, 16)):
            d = self._ray(self.yaw + ang)
            shade = int(np.clip(255 - 20 * d, 0, 255))
            img[60:200, k * 20 : (k + 1) * 20] = (shade // 3, shade // 2, shade // 4)
        return img

    def _ray(self, ang: float) -> float:
        best = 12.0
        for ox, oy, r in self.trees:
            dx, dy = ox - self.x, oy - self.y
            t = dx * math.cos(ang) + dy * math.sin(ang)
            if t > 0:
                perp = abs(-dx * math.sin(ang) + dy * math.cos(ang))
                if perp < r:
                    best = min(best, t)
        return best

    def range_scan(self, bins: int = 32) -> np.ndarray:
        """Ranges over a 90 deg view, left to right, one ray per bin centre (12 m: nothing hit)."""
        half = math.pi / 4
        return np.array([self._ray(self.yaw - half + (k + 0.5) * 2 * half / bins) for k in range(bins)], np.float32)

    def _nearest(self) -> float:
        return min(math.hypot(ox - self.x, oy - self.y) - r for ox, oy, r in self.trees)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        rng = np.random.default_rng(seed)
        self.family = self.family_arg or ("forest", "dense", "urban")[int(rng.integers(3))]
        n = {"forest": 25, "dense": 40, "urban": 15}[self.family]
        self.trees = [(float(rng.uniform(3, 45)), float(rng.uniform(-15, 15)), float(rng.uniform(0.3, 1.0))) for _ in range(n)]
        self.x, self.y, self.yaw, self.t = 0.0, 0.0, 0.0, 0
        return self._obs(), self._info(False)

    def _info(self, collision: bool) -> dict:
        return {
            "position_ned": np.array([self.x, self.y, -2.0]),
            "nearest_obstacle_m": self._nearest(),
            "collision": collision,
            "success": self.t >= 50 and not collision,
            "family": self.family,
            "decisions": self.t,
        }

    def step(self, action):
        self.yaw += YAW_RATES[int(action)] * 0.4
        self.x += 0.8 * math.cos(self.yaw)
        self.y += 0.8 * math.sin(self.yaw)
        self.t += 1
        d = self._nearest()
        collision = d < 0.0
        reward = d if d > 0.5 else -1.0
        truncated = self.t >= 50 and not collision
        return self._obs(), float(reward), collision, truncated, self._info(collision)


class FakePlan(gym.Env):
    """4 random rectangles on a 120x160 grid; 12 headings, 7 px steps; eq. 7 reward."""

    metadata = {"render_modes": []}

    def __init__(self, max_steps: int = 25) -> None:
        self.max_steps = max_steps
        self.observation_space = spaces.Box(0, 1, (3, 120, 160), np.float32)
        self.action_space = spaces.Discrete(12)

    def _free(self, p) -> bool:
        r, c = int(round(p[0])), int(round(p[1]))
        return 0 <= r < 120 and 0 <= c < 160 and self.occ[r, c] == 0

    def _obs(self) -> np.ndarray:
        obs = np.zeros((3, 120, 160), np.float32)
        obs[0] = self.occ
        for ch, (r, c) in ((1, self.goal), (2, self.pos)):
            r, c = int(round(r)), int(round(c))
            obs[ch, max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = 1.0
        return obs

    def _info(self, success: bool) -> dict:
        return {"position_px": np.array(self.pos), "goal_px": np.array(self.goal), "astar_steps": self.astar_steps, "success": success}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        rng = np.random.default_rng(seed)
        self.occ = np.zeros((120, 160), np.uint8)
        for _ in range(4):
            r, c = int(rng.integers(10, 100)), int(rng.integers(10, 140))
            self.occ[r : r + int(rng.integers(5, 20)), c : c + int(rng.integers(5, 20))] = 1
        while True:
            self.pos = (float(rng.integers(5, 115)), float(rng.integers(5, 155)))
            self.goal = (float(rng.integers(5, 115)), float(rng.integers(5, 155)))
            if self._free(self.pos) and self._free(self.goal) and math.dist(self.pos, self.goal) > 30:
                break
        self.astar_steps = max(1, math.ceil((math.dist(self.pos, self.goal) - 5) / 7))
        self.t = 0
        return self._obs(), self._info(False)

    def step(self, action):
        th = int(action) * math.pi / 6
        nxt = (self.pos[0] - 7 * math.cos(th), self.pos[1] + 7 * math.sin(th))
        d_curr = math.dist(self.pos, self.goal)
        self.t += 1
        pts = [(self.pos[0] + f * (nxt[0] - self.pos[0]), self.pos[1] + f * (nxt[1] - self.pos[1])) for f in np.linspace(0, 1, 8)]
        if not all(self._free(p) for p in pts):
            return self._obs(), -10.0, False, self.t >= self.max_steps, self._info(False)
        self.pos = nxt
        d_next = math.dist(nxt, self.goal)
        if d_next <= 5:
            return self._obs(), 10.0, True, False, self._info(True)
        return self._obs(), 3.0 * (d_curr - d_next - 7.0), False, self.t >= self.max_steps, self._info(False)


def register() -> None:
    if "FakeQuadAvoid-v0" not in gym.registry:
        gym.register("FakeQuadAvoid-v0", entry_point=FakeAvoid)
        gym.register("FakeQuadPlan-v0", entry_point=FakePlan)
