"""A JaxMARL ``MultiAgentEnv`` over jaxgen's jitted step (``pip install 'jaxgen[jax]'``).

One agent per robot, named ``agent_0 .. agent_{n-1}``::

    from jaxgen.adapters.jaxmarl_env import JaxMARLCoverage

    env = JaxMARLCoverage("Coverage-Paper-v0", num_agents=3, observation="hints")
    obs, state = env.reset(key)                       # obs: {"agent_0": float32[d], ...}
    avail = env.get_avail_actions(state)              # {"agent_0": bool[4], ...}
    obs, state, rewards, dones, infos = env.step(key, state, actions)  # actions: {name: int}

* Observations: each agent's flat float32 vector of the env's observation choice
  (``observation``: ``grid`` = its knowledge map H x W x 7, ``window`` = its egocentric window,
  ``hints`` = the 13 shortest-path features, or a sum such as ``window+hints``; see
  ``jaxgen.adapters._core.flatten_observation``). Only the chosen parts are computed (XLA drops
  the rest). Every part is built from that agent's own knowledge.
* ``get_avail_actions``: the env's action mask (moves not known to be blocked).
* Rewards: each agent's own reward (``GridCoverage``'s reward terms).
* Dones: one flag for all agents (the team finishes together: every cell covered, or T steps),
  plus ``"__all__"``; JaxMARL's ``step`` then auto-resets. The reset draws a start state from a
  ``ResetPool`` built once at construction (``pool_size`` maps from ``pool_seed``), so resetting
  inside a ``lax.scan`` costs a gather, not a map generation.
* Infos: per-agent arrays of shape ``(n,)`` (JaxMARL's baselines reshape infos per actor):
  ``coverage`` (the team's, repeated), ``blocked``, ``new_cells``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from flax import struct
from jaxmarl.environments import spaces
from jaxmarl.environments.multi_agent_env import MultiAgentEnv, State

from jaxgen.adapters._core import (
    DEFAULT_OBSERVATION,
    flatten_observation,
    pooled_env,
    resolve_env,
)
from jaxgen.env import GridCoverage
from jaxgen.env.types import EnvParams, EnvState


@struct.dataclass
class CoverageState(State):
    """JaxMARL's ``State`` (``done``, ``step``) around jaxgen's ``EnvState``."""

    env_state: EnvState


class JaxMARLCoverage(MultiAgentEnv):
    """jaxgen's ``GridCoverage`` as a JaxMARL ``MultiAgentEnv``.

    Args:
      env: a registered name (``jaxgen.registered_environments()``) or a ``GridCoverage``.
      params: its ``EnvParams`` (default: the name's, or the env's defaults).
      observation: what each agent's observation holds (see the module docstring).
      pool_size, pool_seed: the reset pool: ``pool_size`` start states from ``pool_seed``.
      **overrides: ``jaxgen.make`` overrides (``num_agents``, ``knowledge``, ...) for a name.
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
        self._name = env if isinstance(env, str) else type(self).__name__
        core, params = resolve_env(env, params, overrides)
        pooled = pooled_env(core, params, observation, pool_size, pool_seed)
        self.core, self.params, self.observation, self.auto, self.pool, size = pooled
        super().__init__(self.core.num_agents)
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, (size,), jnp.float32) for a in self.agents
        }
        self.action_spaces = {a: spaces.Discrete(self.core.num_actions) for a in self.agents}

    def __repr__(self) -> str:
        return f"JaxMARLCoverage({self._name!r}, {self.core!r}, observation={self.observation!r})"

    @property
    def name(self) -> str:
        return self._name

    @property
    def agent_classes(self) -> dict:
        return {"agent": list(self.agents)}

    # The comprehensions over self.agents below only slice one batched array into JaxMARL's
    # per-agent dicts (its API); every computation runs on the (n, ...) arrays at once.
    def _obs_dict(self, obs) -> dict[str, jax.Array]:
        flat = flatten_observation(obs, self.observation)
        return {a: flat[i] for i, a in enumerate(self.agents)}

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array) -> tuple[dict[str, jax.Array], CoverageState]:
        obs, env_state = self.auto.reset(key, self.params, self.pool)
        state = CoverageState(done=jnp.bool_(False), step=jnp.int32(0), env_state=env_state)
        return self._obs_dict(obs), state

    def step_env(self, key: jax.Array, state: CoverageState, actions: dict):
        stacked = jnp.stack([jnp.asarray(actions[a], jnp.int32) for a in self.agents])
        obs, env_state, reward, terminated, truncated, info = self.core._step(
            key, state.env_state, stacked, self.params
        )
        done = terminated | truncated
        state = CoverageState(done=done, step=env_state.time, env_state=env_state)
        rewards = {a: reward[i] for i, a in enumerate(self.agents)}
        dones = {a: done for a in self.agents} | {"__all__": done}
        n = self.num_agents
        infos = {
            "coverage": jnp.full((n,), info["coverage"], jnp.float32),
            "blocked": info["blocked"],
            "new_cells": info["new_cells"],
        }
        return self._obs_dict(obs), state, rewards, dones, infos

    def get_obs(self, state: CoverageState) -> dict[str, jax.Array]:
        return self._obs_dict(self.core._observe(state.env_state, self.params))

    @partial(jax.jit, static_argnums=(0,))
    def get_avail_actions(self, state: CoverageState) -> dict[str, jax.Array]:
        mask = self.core._observe(state.env_state, self.params).action_mask
        return {a: mask[i] for i, a in enumerate(self.agents)}
