"""A plain NumPy ``gymnasium.Env`` of single-agent grid coverage, for the Stable-Baselines3 peer.

It follows ``jaxgen.env.GridCoverage`` (the paper family, one agent) closely enough for a training
throughput comparison; it is not imported by the library and is not a second implementation to
keep in sync with it.

  Map: H x W (10 x 10), i.i.d. obstacles with probability ``obstacle_density`` (0.2), the
    bottom-left corner (row H-1, column 0) always free. As in ``RandomObstacles``, a draw whose
    free component around the corner holds fewer than half of the free cells is redrawn (up to
    64 tries, then an empty map); free cells cut off from the corner then become obstacles, so
    every free cell is coverable.
  Start: the bottom-left corner, covered at t = 0.
  Sensing: the cells within Chebyshev distance ``view_radius`` (1) of the agent, at reset and
    after every step; the agent remembers what it sensed.
  Actions: ``Discrete(4)``, 0 up, 1 down, 2 left, 3 right (row 0 is the top). A move off the grid
    or into an obstacle is blocked: the agent stays.
  Reward: ``+coverage_reward`` (1) for a newly covered cell, ``-revisit_penalty`` (0.05) for
    ending the step on an already covered cell (a blocked move included), ``-collision_penalty``
    (0.1) for a blocked move.
  Termination: ``terminated`` when every coverable cell is covered; ``truncated`` at
    ``max_steps`` (100) steps otherwise.
  Observation: float32[S * S * 3 + 2], S = 2 * obs_radius + 1 = 9: the agent's egocentric S x S
    window of (known obstacle, known covered, unknown), off-grid cells reading as known obstacles,
    flattened row-major, then the position (row / (H - 1), column / (W - 1)). jaxgen's observation
    has the same window with two more channels plus 13 features (S * S * 5 + 13 numbers).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)])  # up, down, left, right
CHANNELS = ("known_obstacle", "known_covered", "unknown")
MAX_TRIES = 64
MIN_REACHABLE_FRACTION = 0.5


def reachable(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """bool[H, W]: free cells 4-connected to ``start`` (itself free), by breadth-first search."""
    height, width = free.shape
    seen = np.zeros_like(free, dtype=bool)
    seen[start] = True
    queue = deque([start])
    while queue:
        row, col = queue.popleft()
        for d_row, d_col in MOVES:
            r, c = row + d_row, col + d_col
            if 0 <= r < height and 0 <= c < width and free[r, c] and not seen[r, c]:
                seen[r, c] = True
                queue.append((r, c))
    return seen


class NumpyGridCoverage(gym.Env):
    """Single-agent coverage of an unknown grid world; see the module docstring for the rules."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        height: int = 10,
        width: int = 10,
        obstacle_density: float = 0.2,
        max_steps: int = 100,
        view_radius: int = 1,
        obs_radius: int = 4,
        coverage_reward: float = 1.0,
        revisit_penalty: float = 0.05,
        collision_penalty: float = 0.1,
    ):
        if height < 2 or width < 2:
            raise ValueError(f"grid must be at least 2x2, got {height}x{width}")
        if not 0.0 <= obstacle_density < 1.0:
            raise ValueError(f"obstacle_density must be in [0, 1), got {obstacle_density!r}")
        if max_steps < 1 or view_radius < 0 or obs_radius < 1:
            raise ValueError(
                f"need max_steps >= 1, view_radius >= 0, obs_radius >= 1; got {max_steps}, "
                f"{view_radius}, {obs_radius}"
            )
        self.height, self.width = height, width
        self.obstacle_density = obstacle_density
        self.max_steps = max_steps
        self.view_radius, self.obs_radius = view_radius, obs_radius
        self.coverage_reward = coverage_reward
        self.revisit_penalty = revisit_penalty
        self.collision_penalty = collision_penalty
        self.start = (height - 1, 0)
        side = 2 * obs_radius + 1
        self.observation_space = spaces.Box(
            0.0, 1.0, shape=(side * side * len(CHANNELS) + 2,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(len(MOVES))

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.obstacles = self._draw_map()  # (H, W) bool, unreachable cells already obstacles
        self.num_coverable = int(np.sum(~self.obstacles))
        self.position = np.array(self.start)
        self.covered = np.zeros((self.height, self.width), bool)
        self.covered[self.start] = True
        self.seen = np.zeros((self.height, self.width), bool)
        self.time = 0
        self._sense()
        return self._observe(), {"coverage": self._coverage()}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in 0..{len(MOVES) - 1}, got {action!r}")
        row, col = self.position + MOVES[int(action)]
        inside = 0 <= row < self.height and 0 <= col < self.width
        blocked = not inside or bool(self.obstacles[row, col])
        if not blocked:
            self.position = np.array((row, col))
        cell = tuple(self.position)
        was_covered = bool(self.covered[cell])
        self.covered[cell] = True
        reward = (
            self.coverage_reward * (not was_covered)
            - self.revisit_penalty * was_covered
            - self.collision_penalty * blocked
        )
        self.time += 1
        self._sense()
        terminated = int(np.sum(self.covered)) == self.num_coverable
        truncated = not terminated and self.time >= self.max_steps
        info = {"coverage": self._coverage(), "blocked": blocked}
        return self._observe(), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------ internals

    def _draw_map(self) -> np.ndarray:
        free = np.ones((self.height, self.width), bool)
        for _ in range(MAX_TRIES):
            draw = self.np_random.random((self.height, self.width)) >= self.obstacle_density
            draw[self.start] = True
            component = reachable(draw, self.start)
            if component.sum() >= MIN_REACHABLE_FRACTION * draw.sum():
                free = component
                break
        return ~free

    def _sense(self) -> None:
        v = self.view_radius
        row, col = self.position
        self.seen[max(row - v, 0) : row + v + 1, max(col - v, 0) : col + v + 1] = True

    def _observe(self) -> np.ndarray:
        r = self.obs_radius
        channels = np.stack(
            [self.seen & self.obstacles, self.seen & self.covered, ~self.seen], axis=-1
        )  # (H, W, 3)
        padded = np.zeros((self.height + 2 * r, self.width + 2 * r, len(CHANNELS)), bool)
        padded[..., 0] = True  # off-grid reads as known obstacle, nothing else
        padded[r : r + self.height, r : r + self.width] = channels
        row, col = self.position
        window = padded[row : row + 2 * r + 1, col : col + 2 * r + 1]  # (S, S, 3), centred
        position = np.array((row / (self.height - 1), col / (self.width - 1)), dtype=np.float32)
        return np.concatenate([window.reshape(-1).astype(np.float32), position])

    def _coverage(self) -> float:
        return float(np.sum(self.covered)) / self.num_coverable
