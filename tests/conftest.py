"""Shared test set-up: strict broadcasting, small shared jit caches, helpers for ASCII maps."""

import jax
import jax.numpy as jnp
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

from jaxgen.env import FixedMaps, GridCoverage, from_ascii  # noqa: E402

# Hand-built maps shared by the planner tests (test_baselines, test_oracle).
ROOM_WITH_PILLAR = """
.......
.......
..###..
..###..
.......
S......
"""

MAZE_LIKE = """
.#.......
.#.#####.
.#.#...#.
...#.#.#.
####.#.#.
S....#...
"""


def ascii_env(text: str, num_agents: int, **kwargs):
    """(env, map) for a hand-built ASCII map."""
    grid_map = from_ascii(text)
    h, w = grid_map.obstacles.shape
    env = GridCoverage(h, w, num_agents, map_generator=FixedMaps(grid_map), **kwargs)
    return env, grid_map


def start(text: str, num_agents: int, key=0, **kwargs):
    """(env, params, obs, state) at t = 0 on an ASCII map."""
    env, grid_map = ascii_env(text, num_agents, **kwargs)
    params = env.default_params
    obs, state = env.reset_to(jax.random.key(key), grid_map, params)
    return env, params, obs, state


def act(env, state, params, actions, key=0):
    return env.step(jax.random.key(key), state, jnp.asarray(actions, jnp.int32), params)


@pytest.fixture
def key():
    return jax.random.key(0)
