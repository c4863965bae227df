"""Gymnasium adapters: ``CoverageEnv`` (one env) and ``CoverageVectorEnv`` (B envs, one jitted call).

Install the extra: ``pip install 'jaxgen[gym]'``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from jaxgen.adapters._core import check_render_mode, make_core, render_rgb, resolve_env
from jaxgen.env import AutoReset, GridCoverage, constants, covered_cells
from jaxgen.env.types import Observation


def observation_space(env: GridCoverage, flatten: bool = False) -> spaces.Space:
    """The space of one team observation (leading agent axis n), as a Dict or one flat Box."""
    n, side = env.num_agents, 2 * env.obs_radius + 1
    grid = (n, side, side, len(constants.CHANNELS))
    if flatten:
        size = n * (side * side * len(constants.CHANNELS) + constants.NUM_FEATURES + 4)
        return spaces.Box(0.0, 1.0, (size,), np.float32)
    return spaces.Dict(
        {
            "grid": spaces.Box(0, 1, grid, np.uint8),
            "features": spaces.Box(0.0, 1.0, (n, constants.NUM_FEATURES), np.float32),
            "action_mask": spaces.Box(0, 1, (n, 4), np.int8),
        }
    )


def action_space(env: GridCoverage) -> spaces.Space:
    """``Discrete(4)`` for one agent, else ``MultiDiscrete([4] * n)`` (0 up, 1 down, 2 left, 3 right)."""
    if env.num_agents == 1:
        return spaces.Discrete(4)
    return spaces.MultiDiscrete(np.full((env.num_agents,), 4, np.int64))


def to_numpy(obs: Observation, flatten: bool) -> Any:
    """jaxgen ``Observation`` (any leading batch axes) -> the adapters' numpy observation."""
    grid = np.asarray(obs.grid, np.uint8)
    features = np.asarray(obs.features, np.float32)
    mask = np.asarray(obs.action_mask, np.int8)
    if flatten:
        lead = grid.shape[:-4]  # batch axes before (n, S, S, C)
        parts = [
            grid.reshape(*lead, grid.shape[-4], -1).astype(np.float32),
            features,
            mask.astype(np.float32),
        ]
        return np.concatenate(parts, axis=-1).reshape(*lead, -1)
    return {"grid": grid, "features": features, "action_mask": mask}


def _seed_key(rng: np.random.Generator) -> jax.Array:
    return jax.random.key(int(rng.integers(0, 2**63 - 1)))


def _counts(state: Any) -> jax.Array:
    """int32[3]: covered coverable cells, coverable cells, collisions (summed over agents)."""
    counts = [covered_cells(state), state.num_coverable, jnp.sum(state.collisions)]
    return jnp.stack(counts).astype(jnp.int32)


def _info(counts: jax.Array) -> dict[str, Any]:
    covered, coverable, collisions = (int(c) for c in np.asarray(counts))
    return {"coverage": covered / max(coverable, 1), "collisions": collisions}


def _reset_counted(core: Any) -> Any:
    def reset(key, params):
        key, key_reset = jax.random.split(key)
        obs, state = core._reset(key_reset, params, None)
        return key, obs, state, _counts(state)

    return reset


def _step_counted(core: Any) -> Any:
    def step(key, state, actions, params):
        key, key_step = jax.random.split(key)
        obs, state, reward, terminated, truncated, _ = core._step(key_step, state, actions, params)
        return key, obs, state, jnp.sum(reward), terminated, truncated, _counts(state)

    return step


class CoverageEnv(gym.Env):
    """One jaxgen env as a ``gymnasium.Env``; the team of n agents acts as one.

    Reward: the team reward (sum over agents). ``info`` has ``coverage`` (share of coverable cells
    covered) and ``collisions``. Keys come from ``reset(seed=...)`` through ``self.np_random``, so
    the same seed gives the same episode.

    Args:
      height, width, num_agents, num_waypoints, view_radius, knowledge, max_steps: as for
        ``GridCoverage`` (``max_steps`` is the truncation step T).
      density: obstacle density of the paper-family maps.
      flatten: one flat float32 Box observation (for MLP policies such as SB3's) instead of a Dict.
      render_mode: None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        height: int = 10,
        width: int = 10,
        num_agents: int = 1,
        num_waypoints: int = 0,
        view_radius: int = 1,
        knowledge: str = "private",
        max_steps: int = 100,
        density: float = 0.2,
        flatten: bool = False,
        render_mode: str | None = None,
    ):
        core, params = make_core(
            height, width, num_agents, num_waypoints, knowledge, max_steps, density, view_radius
        )
        self._setup(core, params, flatten, render_mode)

    @classmethod
    def from_name(
        cls, name: str, *, flatten: bool = False, render_mode: str | None = None, **overrides: Any
    ) -> CoverageEnv:
        """The env of a registered name (``jaxgen.make(name, **overrides)``; one agent unless
        ``num_agents`` says otherwise)."""
        overrides.setdefault("num_agents", 1)
        core, params = resolve_env(name, None, overrides)
        self = cls.__new__(cls)
        self._setup(core, params, flatten, render_mode)
        return self

    def _setup(self, core, params, flatten: bool, render_mode: str | None) -> None:
        check_render_mode(render_mode)
        self.core, self.params = core, params
        self.flatten = bool(flatten)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.core, self.flatten)
        self.action_space = action_space(self.core)
        # One jitted call per step: the key split, the step and the info counts together. (The
        # info read the state's boolean views op by op on the host, which unpacks the packed
        # rows eagerly and took 60% of a step.)
        self._reset = jax.jit(_reset_counted(core))
        self._step = jax.jit(_step_counted(core))
        self._state = None
        self._key = None

    def _actions(self, action: Any) -> jax.Array:
        actions = np.asarray(action, np.int64).reshape(-1)
        if actions.shape != (self.core.num_agents,) or (actions < 0).any() or (actions > 3).any():
            raise ValueError(
                f"action must be {self.core.num_agents} move(s) in 0..3, got {np.asarray(action)!r}"
            )
        return actions.astype(np.int32)  # jit takes numpy arrays as they are

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        key = _seed_key(self.np_random)
        self._key, obs, self._state, counts = self._reset(key, self.params)
        return to_numpy(obs, self.flatten), _info(counts)

    def step(self, action: Any):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._key, obs, self._state, reward, terminated, truncated, counts = self._step(
            self._key, self._state, self._actions(action), self.params
        )
        return (
            to_numpy(obs, self.flatten),
            float(reward),
            bool(terminated),
            bool(truncated),
            _info(counts),
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        return render_rgb(self._state)


class CoverageVectorEnv(gym.vector.VectorEnv):
    """B jaxgen envs stepped by one jitted, vmapped call, with same-step auto-reset.

    When an episode ends, the returned observation is the first one of the next episode (drawn
    from a pre-generated pool of ``pool_size`` start states, jaxgen's ``AutoReset``) and
    ``infos["final_obs"]`` / ``infos["_final_obs"]`` hold the last one (Gymnasium's same-step
    convention). Rewards are team rewards, float32[B].
    """

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 64,
        height: int = 10,
        width: int = 10,
        num_agents: int = 1,
        num_waypoints: int = 0,
        knowledge: str = "private",
        max_steps: int = 100,
        density: float = 0.2,
        flatten: bool = False,
        pool_size: int = 1024,
    ):
        core, params = make_core(
            height, width, num_agents, num_waypoints, knowledge, max_steps, density
        )
        self._setup(core, params, num_envs, flatten, pool_size)

    @classmethod
    def from_name(
        cls,
        name: str,
        *,
        num_envs: int = 64,
        flatten: bool = False,
        pool_size: int = 1024,
        **overrides: Any,
    ) -> CoverageVectorEnv:
        """B envs of a registered name (``jaxgen.make(name, **overrides)``; one agent unless
        ``num_agents`` says otherwise)."""
        overrides.setdefault("num_agents", 1)
        core, params = resolve_env(name, None, overrides)
        self = cls.__new__(cls)
        self._setup(core, params, num_envs, flatten, pool_size)
        return self

    def _setup(self, core, params, num_envs: int, flatten: bool, pool_size: int) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.core, self.params = core, params
        self.num_envs = num_envs
        self.flatten = bool(flatten)
        self.pool_size = pool_size
        self.single_observation_space = observation_space(self.core, self.flatten)
        self.single_action_space = action_space(self.core)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        auto = AutoReset(self.core)
        self._auto = auto
        b = num_envs

        def reset_all(key):
            key_pool, key_envs = jax.random.split(key)
            pool = auto.make_pool(key_pool, self.params, pool_size)
            obs, states = jax.vmap(auto.reset, in_axes=(0, None, None))(
                jax.random.split(key_envs, b), self.params, pool
            )
            return obs, states, pool

        def step_all(key, states, actions, pool):
            keys = jax.random.split(key, b)
            obs, states, reward, term, trunc, info = jax.vmap(
                auto.step, in_axes=(0, 0, 0, None, None)
            )(keys, states, actions, self.params, pool)
            coverage = jnp.mean(states.covered & ~states.obstacles, axis=(-2, -1))
            return (
                obs,
                states,
                jnp.sum(reward, -1),
                term,
                trunc,
                info["final_observation"],
                coverage,
            )

        self._reset_all = jax.jit(reset_all)
        self._step_all = jax.jit(step_all)
        self._states = self._pool = self._key = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        key = _seed_key(self.np_random)
        self._key, key_reset = jax.random.split(key)
        obs, self._states, self._pool = self._reset_all(key_reset)
        return to_numpy(obs, self.flatten), {}

    def step(self, actions: Any):
        if self._states is None:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions, np.int64).reshape(self.num_envs, self.core.num_agents)
        if (acts < 0).any() or (acts > 3).any():
            raise ValueError("actions must be moves in 0..3")
        self._key, key = jax.random.split(self._key)
        obs, self._states, reward, term, trunc, final, _ = self._step_all(
            key, self._states, jnp.asarray(acts, jnp.int32), self._pool
        )
        term, trunc = np.asarray(term), np.asarray(trunc)
        done = term | trunc
        infos: dict[str, Any] = {}
        if done.any():
            final_np = to_numpy(final, self.flatten)
            if self.flatten:
                infos["final_obs"] = np.array(
                    [final_np[i] if d else None for i, d in enumerate(done)], dtype=object
                )
            else:
                infos["final_obs"] = np.array(
                    [
                        {k: v[i] for k, v in final_np.items()} if d else None
                        for i, d in enumerate(done)
                    ],
                    dtype=object,
                )
            infos["_final_obs"] = done
        return to_numpy(obs, self.flatten), np.asarray(reward, np.float32), term, trunc, infos
