"""``BatchEnv``: env v2's batch path, B environments reset and stepped at once with auto-reset.

The batch-native counterpart of ``AutoReset(GridCoverage)`` under ``vmap``: the state is a
``BatchState`` (batch axis last, ``jaxgen.env.batch``), the step is ``batch.step_core`` followed by
``batch_observe.observe`` of the requested observation parts only, and finished episodes restart
from a pool of start states (as ``jaxgen.env.AutoReset``: a pool entry is copied where an episode
ended; the observation that ended it is ``info["final_observation"]``).

Speed: at the study's sizes (10 x 10, n <= 5) this path is the faster one (training on hints
1.7-2.5x the vmapped v1 step); with many agents on large grids it is not yet (32 x 32, n = 16:
the full step 2.5x slower than ``jax.vmap(GridCoverage.step)``; ``docs/performance.md``).

``BatchEnv`` is a frozen, hashable value (its env compares by value and the observation name is
parsed once into a static parts tuple), and its methods are jitted with it static, so equal
``BatchEnv`` share compiled programs.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from jaxgen._pytree import pytree_dataclass
from jaxgen.env import batch_observe
from jaxgen.env.batch import BatchState, CoreSpec, batch_first, batch_last, step_core
from jaxgen.env.env import GridCoverage
from jaxgen.env.types import EnvParams, EnvState, GridMap, Observation
from jaxgen.env.wrappers import AutoReset


@pytree_dataclass
class BatchPool:
    """P start states (batch axis last) and their observations (leading P)."""

    states: BatchState
    observations: Observation

    @property
    def size(self) -> int:
        return self.states.batch_size


def _where_done(done: jax.Array, if_done, otherwise, batch_last_axis: bool):
    """Per env, ``if_done`` where ``done`` else ``otherwise`` (batch axis last or first)."""

    def select(a, b):
        shape = (*([1] * (b.ndim - 1)), -1) if batch_last_axis else (-1, *([1] * (b.ndim - 1)))
        return jnp.where(done.reshape(shape), a, b)

    return jax.tree.map(select, if_done, otherwise)


@dataclasses.dataclass(frozen=True)
class BatchEnv:
    """B copies of ``env`` stepped as one batch; ``observation`` names the parts to compute
    (``jaxgen.env.types.observation_parts``; None: every part)."""

    env: GridCoverage
    observation: str | None = None
    parts: tuple[str, ...] = dataclasses.field(init=False, compare=False)

    def __post_init__(self):
        parts = batch_observe.parts_of(self.observation)  # parsed once (ValueError if bad)
        object.__setattr__(self, "parts", parts)
        if self.observation is not None:  # one spelling, so equal observations compare equal
            object.__setattr__(self, "observation", "+".join(parts))

    @property
    def spec(self) -> CoreSpec:
        return CoreSpec.of(self.env)

    def make_pool(
        self,
        key: jax.Array,
        params: EnvParams,
        size: int,
        maps: GridMap | None = None,
        waypoints: jax.Array | None = None,
    ) -> BatchPool:
        """``size`` start states from the env's generator, or from ``maps`` (leading axis = size):
        ``AutoReset.make_pool``'s (same draws, same checks), the states in the batch layout."""
        pool = AutoReset(self.env, self.observation).make_pool(key, params, size, maps, waypoints)
        return BatchPool(states=batch_last(pool.states), observations=pool.observations)

    def to_batch(self, states: EnvState) -> BatchState:
        """A ``BatchState`` from a batch of ``EnvState`` (leading axis B)."""
        return batch_last(states)

    def from_batch(self, state: BatchState) -> EnvState:
        """The batch of ``EnvState`` (leading axis B) that ``state`` holds."""
        return batch_first(state, self.env.width)

    def observe(self, state: BatchState, params: EnvParams) -> Observation:
        return batch_observe.observe(self.spec, state, params, self.env.obs_radius, self.parts)

    def reset(
        self, key: jax.Array, params: EnvParams, pool: BatchPool, batch: int
    ) -> tuple[Observation, BatchState]:
        """``batch`` episodes drawn uniformly from the pool; ``key``: one key, or ``batch`` keys
        to draw as the vmapped ``AutoReset.reset`` does (the same entries)."""
        return _reset(self, key, params, pool, batch)

    def step(
        self,
        key: jax.Array,
        state: BatchState,
        actions: jax.Array,
        params: EnvParams,
        pool: BatchPool,
    ) -> tuple[Observation, BatchState, jax.Array, jax.Array, jax.Array, dict]:
        """One step of every env, finished ones restarted from ``pool``.

        Args:
          key: draws the pool entries of the envs that finish: one key, or B keys to draw them
            as the vmapped ``AutoReset.step`` with those keys does (the same entries, so the
            same bits as v1).
          actions: int32[B, n] (batch first, as a policy emits them).

        Returns:
          (obs (B, n, ...), state, reward float32[B, n], terminated bool[B], truncated bool[B],
          info) with info's ``coverage`` float32[B] (of the finished state), ``new_cells``,
          ``blocked``, ``waypoints_reached`` ([B, n]) and ``final_observation``.
        """
        return _step(self, key, state, actions, params, pool)


def _per_env(key: jax.Array) -> bool:
    """Whether ``key`` is a batch of keys (leading axis B) rather than one key."""
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key.ndim == 1
    return key.ndim == 2  # raw uint32 keys: (2,) one key, (B, 2) a batch


def _pool_index(key: jax.Array, pool: BatchPool, batch: int, reset_key_of=None) -> jax.Array:
    """int32[B]: the pool entry each env restarts from. One key draws all B at once; B keys
    draw one each, ``randint(reset_key_of(key_b), (), 0, P)``, as the vmapped
    ``AutoReset.reset`` / ``AutoReset.step`` do (the same bits as v1's per-env keys)."""
    if not _per_env(key):
        return jax.random.randint(key, (batch,), 0, pool.size)
    if key.shape[0] != batch:
        raise ValueError(f"got {key.shape[0]} keys for a batch of {batch} envs")
    reset_key_of = reset_key_of or (lambda k: k)
    return jax.vmap(lambda k: jax.random.randint(reset_key_of(k), (), 0, pool.size))(key)


def _take(pool: BatchPool, index: jax.Array) -> tuple[Observation, BatchState]:
    state = jax.tree.map(lambda x: x[..., index], pool.states)
    return jax.tree.map(lambda x: x[index], pool.observations), state


@functools.partial(jax.jit, static_argnums=(0, 4))
def _reset(benv: BatchEnv, key, params, pool: BatchPool, batch: int):
    del params
    return _take(pool, _pool_index(key, pool, batch))


@functools.partial(jax.jit, static_argnums=0)
def _step(benv: BatchEnv, key, state: BatchState, actions, params, pool: BatchPool):
    state, reward, terminated, truncated, info = step_core(benv.spec, state, actions.T, params)
    obs = benv.observe(state, params)
    done = terminated | truncated
    # v1's AutoReset.step splits each env's key into (step, reset) keys and draws from the second.
    index = _pool_index(key, pool, state.batch_size, lambda k: jax.random.split(k)[1])
    reset_obs, reset_state = _take(pool, index)
    info = {
        "coverage": info["coverage"],
        "new_cells": info["new_cells"].T,
        "blocked": info["blocked"].T,
        "waypoints_reached": info["waypoints_reached"].T,
        "final_observation": obs,
    }
    return (
        _where_done(done, reset_obs, obs, batch_last_axis=False),
        _where_done(done, reset_state, state, batch_last_axis=True),
        reward.T,
        terminated,
        truncated,
        info,
    )
