"""A PettingZoo ``ParallelEnv`` over jaxgen's jitted step: one PettingZoo agent per robot.

Install the extra: ``pip install 'jaxgen[pettingzoo]'``.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jaxgen.adapters._core import check_render_mode, make_core, render_rgb, resolve_env
from jaxgen.env import constants
from jaxgen.env import env as env_module


class CoverageParallelEnv(ParallelEnv):
    """n agents ``agent_0 .. agent_{n-1}``; each observes its own egocentric window, features and
    action mask (what jaxgen's ``Observation`` holds for it) and gets its own reward.

    All agents end together: ``terminations`` are True once every coverable cell is covered,
    ``truncations`` once ``max_steps`` steps have passed; then ``agents`` is empty.
    """

    metadata = {
        "name": "jaxgen_coverage_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        height: int = 10,
        width: int = 10,
        num_agents: int = 3,
        num_waypoints: int = 0,
        knowledge: str = "private",
        max_steps: int = 100,
        density: float = 0.2,
        render_mode: str | None = None,
    ):
        core, params = make_core(
            height, width, num_agents, num_waypoints, knowledge, max_steps, density
        )
        self._setup(core, params, render_mode)

    @classmethod
    def from_name(
        cls, name: str, *, render_mode: str | None = None, **overrides: Any
    ) -> CoverageParallelEnv:
        """The env of a registered name (``jaxgen.make(name, **overrides)``)."""
        core, params = resolve_env(name, None, overrides)
        self = cls.__new__(cls)
        self._setup(core, params, render_mode)
        return self

    def _setup(self, core, params, render_mode: str | None) -> None:
        check_render_mode(render_mode)
        self.core, self.params = core, params
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(core.num_agents)]
        self.agents: list[str] = []
        # The compiled entry points without GridCoverage's checks (this adapter checks itself).
        self._reset = functools.partial(env_module._reset_jit, core)
        self._step = functools.partial(env_module._step_jit, core)
        self._state = None
        self._rng = np.random.default_rng()

    @functools.cache  # noqa: B019 - PettingZoo wants the same space object
    def observation_space(self, agent: str) -> spaces.Space:
        side = 2 * self.core.obs_radius + 1
        return spaces.Dict(
            {
                "grid": spaces.Box(0, 1, (side, side, len(constants.CHANNELS)), np.uint8),
                "features": spaces.Box(0.0, 1.0, (constants.NUM_FEATURES,), np.float32),
                "action_mask": spaces.Box(0, 1, (4,), np.int8),
            }
        )

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(4)

    def _observations(self, obs) -> dict[str, dict[str, np.ndarray]]:
        grid = np.asarray(obs.grid, np.uint8)
        features = np.asarray(obs.features, np.float32)
        mask = np.asarray(obs.action_mask, np.int8)
        return {
            a: {"grid": grid[i], "features": features[i], "action_mask": mask[i]}
            for i, a in enumerate(self.possible_agents)
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        key = jax.random.key(int(self._rng.integers(0, 2**63 - 1)))
        self._key, key_reset = jax.random.split(key)
        obs, self._state = self._reset(key_reset, self.params, None)
        self.agents = list(self.possible_agents)
        return self._observations(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if self._state is None or not self.agents:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions are missing for {missing}")
        acts = np.array([int(actions[a]) for a in self.possible_agents], np.int32)
        if (acts < 0).any() or (acts > 3).any():
            raise ValueError(f"actions must be moves in 0..3, got {acts.tolist()}")
        self._key, key = jax.random.split(self._key)
        # ``acts`` goes in as numpy: jit takes it as it is (no eager device op).
        obs, self._state, reward, terminated, truncated, info = self._step(
            key, self._state, acts, self.params
        )
        reward = np.asarray(reward, np.float64)
        term, trunc = bool(terminated), bool(truncated)
        blocked = np.asarray(info["blocked"])
        observations = self._observations(obs)
        rewards = {a: float(reward[i]) for i, a in enumerate(self.possible_agents)}
        terminations = {a: term for a in self.possible_agents}
        truncations = {a: trunc for a in self.possible_agents}
        infos = {a: {"blocked": bool(blocked[i])} for i, a in enumerate(self.possible_agents)}
        if term or trunc:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        return render_rgb(self._state)

    def state(self) -> np.ndarray:
        """The global state (obstacles, covered, agent positions) as a uint8 (3, H, W) array."""
        s = self._state
        agents = np.zeros((self.core.height, self.core.width), np.uint8)
        pos = np.asarray(s.positions)
        agents[pos[:, 0], pos[:, 1]] = 1
        return np.stack(
            [np.asarray(s.obstacles, np.uint8), np.asarray(s.covered, np.uint8), agents]
        )
