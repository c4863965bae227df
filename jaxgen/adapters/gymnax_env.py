"""A gymnax ``Environment`` over jaxgen's jitted step, for one agent (``pip install 'jaxgen[jax]'``).

For single-agent JAX RL code written against gymnax (PureJaxRL, rejax, ...)::

    from jaxgen.adapters.gymnax_env import GymnaxCoverage

    env = GymnaxCoverage("Coverage-Paper-v0", observation="hints")
    params = env.default_params
    obs, state = env.reset(key, params)                 # obs: float32[d]
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

* ``num_agents`` must be 1 (multi-agent code: ``jaxgen.adapters.jaxmarl_env``).
* Observation: the flat float32 vector of the observation choice (``grid``, ``window``,
  ``hints`` or a sum; ``jaxgen.adapters._core.flatten_observation``); only those parts are
  computed. ``info["action_mask"]`` holds the moves not known to be blocked.
* gymnax's ``step`` auto-resets; the reset draws a start state from a ``ResetPool`` built once at
  construction (``pool_size`` maps from ``pool_seed`` under the construction params: a different
  ``obstacle_density`` passed later changes no map, the rewards and T do apply).
* ``params`` is jaxgen's ``EnvParams``; T is ``params.max_steps``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

from jaxgen.adapters._core import (
    DEFAULT_OBSERVATION,
    flatten_observation,
    pooled_env,
    resolve_env,
)
from jaxgen.env import GridCoverage
from jaxgen.env.types import EnvParams, EnvState


class GymnaxCoverage(environment.Environment):
    """jaxgen's ``GridCoverage`` (one agent) as a gymnax ``Environment``.

    Args:
      env: a registered name (``jaxgen.registered_environments()``) or a ``GridCoverage`` with
        one agent.
      params: its ``EnvParams`` (default: the name's, or the env's defaults).
      observation: ``grid``, ``window``, ``hints`` or a sum such as ``window+hints``.
      pool_size, pool_seed: the reset pool.
      **overrides: ``jaxgen.make`` overrides for a name (``num_agents`` defaults to 1 here).
    """

    def __init__(
        self,
        env: GridCoverage | str = "Coverage-Paper-v0",
        params: EnvParams | None = None,
        *,
        observation: str = DEFAULT_OBSERVATION,
        pool_size: int = 1024,
        pool_seed: int = 0,
        **overrides,
    ):
        if isinstance(env, str):
            overrides.setdefault("num_agents", 1)
        self._name = env if isinstance(env, str) else type(self).__name__
        core, params = resolve_env(env, params, overrides)
        if core.num_agents != 1:  # checked before the pool is drawn
            raise ValueError(
                f"GymnaxCoverage is single-agent: num_agents must be 1, got"
                f" {core.num_agents} (use jaxgen.adapters.jaxmarl_env for teams)"
            )
        pooled = pooled_env(core, params, observation, pool_size, pool_seed)
        self.core, self._params, self.observation, self.auto, self.pool, self._size = pooled

    def __repr__(self) -> str:
        return f"GymnaxCoverage({self._name!r}, {self.core!r}, observation={self.observation!r})"

    @property
    def default_params(self) -> EnvParams:
        return self._params

    @property
    def name(self) -> str:
        return self._name

    @property
    def num_actions(self) -> int:
        return self.core.num_actions

    def _flat(self, obs) -> jax.Array:
        return flatten_observation(obs, self.observation)[0]

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        obs, state = self.auto.reset(key, params, self.pool)
        return self._flat(obs), state

    def step_env(self, key: jax.Array, state: EnvState, action, params: EnvParams):
        actions = jnp.reshape(jnp.asarray(action, jnp.int32), (1,))
        obs, state, reward, terminated, _, info = self.core._step(key, state, actions, params)
        info = {"coverage": info["coverage"], "action_mask": obs.action_mask[0]}
        return self._flat(obs), state, reward[0], terminated, info

    def is_truncated(self, state: EnvState, params: EnvParams) -> jax.Array:
        return state.time >= params.max_steps

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        return jnp.all(state.covered | state.obstacles)

    def observe(self, key, state: EnvState, action, params: EnvParams) -> jax.Array:
        del key, action
        return self._flat(self.core._observe(state, params))

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(self.core.num_actions)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (self._size,), jnp.float32)
