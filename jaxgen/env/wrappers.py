"""Auto-reset from a pre-generated pool of start states.

jumanji's ``AutoResetWrapper`` calls ``reset`` (map generation included) on every step and selects
it where the episode ended; under ``vmap`` that runs the generator for every env on every step.
Here the start states *and their first observations* are generated once into a ``ResetPool``;
a finished env copies a random pool entry, so a step costs one gather and one select on top of
the raw step. Refresh the pool between jitted chunks to keep drawing new maps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxgen._jit import one_program_when_eager
from jaxgen._pytree import pytree_dataclass
from jaxgen.env.env import GridCoverage
from jaxgen.env.types import EnvParams, EnvState, GridMap, Observation, canonical_observation


@pytree_dataclass
class ResetPool:
    """Start states and their observations, leading axis P (pool size)."""

    states: EnvState
    observations: Observation

    @property
    def size(self) -> int:
        return self.states.time.shape[0]


@one_program_when_eager
def _take(tree, index):
    return jax.tree.map(lambda x: x[index], tree)


def _select(done, if_done, otherwise):
    return jax.tree.map(lambda a, b: jnp.where(done, a, b), if_done, otherwise)


class AutoReset:
    """Wraps ``GridCoverage`` so that finished episodes restart from a ``ResetPool``.

    ``step`` returns the observation of the *new* episode where one ended; the observation that
    ended the old one is ``info["final_observation"]`` and its state's coverage is
    ``info["coverage"]``. ``terminated`` and ``truncated`` are those of the step that ended.

    ``observation`` (e.g. ``"grid"``, see ``Observation.select``): the pool and ``step`` keep
    only the fields it names, so a pool or a replay buffer holds no bytes for the rest; None
    keeps every field.
    """

    def __init__(self, env: GridCoverage, observation: str | None = None):
        self.env = env
        if observation is not None:
            observation = canonical_observation(observation)
        self.observation = observation

    def select(self, obs: Observation) -> Observation:
        """``obs`` with only the fields of this wrapper's ``observation``."""
        return obs if self.observation is None else obs.select(self.observation)

    def make_pool(
        self,
        key: jax.Array,
        params: EnvParams,
        size: int,
        maps: GridMap | None = None,
        waypoints: jax.Array | None = None,
    ) -> ResetPool:
        """``size`` start states from the env's generator, or from ``maps`` (leading axis = size)."""
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"pool size must be an integer >= 1, got {size!r}")
        keys = jax.random.split(key, size)
        if maps is None:
            obs, states = jax.vmap(self.env.reset, in_axes=(0, None, None))(keys, params, waypoints)
        else:
            obs, states = jax.vmap(self.env.reset_to, in_axes=(0, 0, None, None))(
                keys, maps, params, waypoints
            )
        return ResetPool(states=states, observations=self.select(obs))

    def reset(
        self, key: jax.Array, params: EnvParams, pool: ResetPool
    ) -> tuple[Observation, EnvState]:
        del params
        index = jax.random.randint(key, (), 0, pool.size)
        return _take(pool.observations, index), _take(pool.states, index)

    def step(
        self,
        key: jax.Array,
        state: EnvState,
        actions: jax.Array,
        params: EnvParams,
        pool: ResetPool,
    ) -> tuple[Observation, EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
        key_step, key_reset = jax.random.split(key)
        obs, state, reward, terminated, truncated, info = self.env.step(
            key_step, state, actions, params
        )
        obs = self.select(obs)
        done = terminated | truncated
        reset_obs, reset_state = self.reset(key_reset, params, pool)
        info = dict(info, final_observation=obs)
        return (
            _select(done, reset_obs, obs),
            _select(done, reset_state, state),
            reward,
            terminated,
            truncated,
            info,
        )
