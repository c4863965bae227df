"""Shared test set-up: strict broadcasting, compiled programs freed per module, helpers for ASCII maps."""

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


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drops JAX's compiled programs after each test module.

    Every compiled XLA:CPU executable holds about 18 memory mappings (its code and data sections)
    for as long as a jit cache keeps it, and the module-level jits with the env as a static
    argument keep one per distinct env for the life of the process. One pytest process compiling
    a few thousand programs reached the kernel's limit of 65530 mappings per process
    (``vm.max_map_count``): LLVM then failed with "Cannot allocate memory" and the process
    aborted (CI, in tests/test_experiments_hybrid.py). Programs a later module needs again come
    back from the persistent compilation cache that scripts/test keeps.
    """
    yield
    jax.clear_caches()


@pytest.fixture
def key():
    return jax.random.key(0)
