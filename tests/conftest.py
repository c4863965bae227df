"""Shared test set-up: strict broadcasting, compiled programs freed before the mapping limit, helpers for ASCII maps."""

import os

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

    They are dropped only once the process holds more than half that many mappings: every later
    module that steps an env it already compiled would otherwise trace and lower it again (a
    persistent-cache hit still pays both; 929 hits in a cold fast pass). Where ``/proc`` is
    missing (not Linux) they are dropped after every module.
    """
    yield
    if _memory_mappings() > _MAX_MAPPINGS // 2:
        jax.clear_caches()


_MAX_MAPPINGS = 65530  # Linux's default vm.max_map_count


def _memory_mappings() -> int:
    try:
        with open(f"/proc/{os.getpid()}/maps", "rb") as maps:
            return sum(1 for _ in maps)
    except OSError:
        return _MAX_MAPPINGS


@pytest.fixture
def key():
    return jax.random.key(0)


def _compile_log_plugin(folder: str):
    """Per-test compile accounting (``JAXGEN_COMPILE_LOG=<folder>``): one JSON line per test with
    the seconds JAX spent tracing, lowering and compiling, and the persistent cache's hits and
    misses (JAX's own monitoring events). For finding where the suite's compile time goes."""
    import collections
    import json
    import pathlib

    from jax import monitoring

    tally = collections.Counter()
    by_function = collections.defaultdict(lambda: [0, 0.0])  # fun_name -> [compiles, seconds]

    def on_duration(event, secs, **kw):
        tally.update({event + ":s": secs})
        if event.endswith("backend_compile_duration"):
            entry = by_function[kw.get("fun_name", "?")]
            entry[0] += 1
            entry[1] += secs

    monitoring.register_event_listener(lambda event, **kw: tally.update([event]))
    monitoring.register_event_duration_secs_listener(on_duration)
    out = pathlib.Path(folder) / f"compiles-{os.getpid()}.jsonl"
    out.parent.mkdir(parents=True, exist_ok=True)

    class Plugin:
        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_protocol(self, item, nextitem):
            tally.clear()
            yield
            row = {"test": item.nodeid}
            row.update({k.rsplit("/", 1)[-1]: round(v, 3) for k, v in tally.items()})
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")

        def pytest_unconfigure(self, config):
            top = sorted(by_function.items(), key=lambda kv: -kv[1][1])
            with out.open("a") as f:
                f.write(
                    json.dumps({"by_function": [[k, n, round(s, 3)] for k, (n, s) in top]}) + "\n"
                )

    return Plugin()


def pytest_configure(config):
    folder = os.environ.get("JAXGEN_COMPILE_LOG")
    if folder:
        config.pluginmanager.register(_compile_log_plugin(folder), "jaxgen-compile-log")
