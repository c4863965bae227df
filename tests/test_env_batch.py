"""Env v2's batch-native core and observation (``jaxgen.env.batch``, ``jaxgen.env.batch_observe``)
equal the vmapped ``GridCoverage`` step and observation.

Kept until the old core is deleted: random episodes (actions drawn from -1..4, so invalid
actions are exercised too) on both knowledge modes, 1-6 agents, square, non-square and
multi-word (W > 32) grids, with and without waypoints; every step's state, reward, terminated,
truncated, info and observation (every part) must be the same bits.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgen.env import GridCoverage, RandomObstacles, batch_observe
from jaxgen.env import batch as core

# (height, width, agents, waypoints, view radius, knowledge[, obs_radius, movers, mover rule])
# Two cases in the fast pass (each compiles both cores); the rest under the slow marker.
_slow = pytest.mark.slow
CASES = [
    (7, 13, 6, 3, 2, "private"),
    (9, 40, 4, 2, 1, "shared"),  # 18 packed words: batch_observe's gathers (GATHER_WORDS)
    pytest.param((5, 40, 4, 2, 1, "shared"), marks=_slow),  # 10 words: its selects
    pytest.param((10, 10, 1, 0, 1, "private"), marks=_slow),
    pytest.param((10, 10, 3, 4, 1, "shared"), marks=_slow),
    pytest.param((6, 6, 5, 0, 0, "private"), marks=_slow),
    # a window wider than a word (obs_radius 17: S = 35), the wide path of batch_observe._window
    pytest.param((6, 40, 2, 1, 1, "private", 17), marks=_slow),
    # moving obstacles (issue 36): random walkers and patrols, both knowledge modes
    (8, 9, 3, 2, 1, "private", 4, 4, "random"),
    (8, 9, 2, 0, 2, "shared", 4, 3, "patrol"),
    pytest.param((9, 40, 4, 2, 1, "shared", 4, 5, "random"), marks=_slow),
    pytest.param((7, 13, 5, 1, 1, "private", 3, 6, "patrol"), marks=_slow),
]
BATCH, STEPS = 24, 30


def _episodes(height, width, n, k, radius, knowledge, obs_radius=4, movers=0, rule="random"):
    env = GridCoverage(
        height,
        width,
        n,
        num_waypoints=k,
        view_radius=radius,
        knowledge=knowledge,
        obs_radius=obs_radius,
        max_steps=12,  # truncation happens inside the 30 steps
        map_generator=RandomObstacles(height, width, min_reachable_cells=n + movers),
        moving_obstacles=movers,
        mover_rule=rule,
        patrol_reach=3,
    )
    params = env.default_params.replace(step_cost=0.01)
    keys = jax.random.split(jax.random.key(height * 100 + width + n), BATCH)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(1), (STEPS, BATCH, n), -1, 5)
    spec = core.CoreSpec.of(env)

    @jax.jit
    def run(states, actions):
        old_step = jax.vmap(env._step_core, in_axes=(None, 0, 0, None))

        old_observe = jax.vmap(env._observe, in_axes=(0, None))
        every_part = batch_observe.parts_of(None)

        def body(carry, a):
            old, new = carry
            old, *old_out = old_step(jax.random.key(0), old, a, params)
            new, *new_out = core.step_core(spec, new, a.T, params)
            old_out.append(old_observe(old, params))
            new_out.append(batch_observe.observe(spec, new, params, env.obs_radius, every_part))
            return (old, new), (old, core.batch_first(new, width), old_out, new_out)

        return jax.lax.scan(body, (states, core.batch_last(states)), actions)[1]

    return states, run(states, actions)


@pytest.mark.parametrize(
    "case",
    CASES,
    ids=lambda c: "{}x{}-n{}-k{}-r{}-{}".format(*c) + "".join(f"-{w}" for w in c[6:]),
)
def test_batch_core_equals_vmapped_step(case):
    states, (old, new, old_out, new_out) = _episodes(*case)
    # The conversion itself is exact.
    round_trip = core.batch_first(core.batch_last(states), case[1])
    jax.tree.map(np.testing.assert_array_equal, round_trip, states)
    # Every step's state, in EnvState layout.
    jax.tree.map(np.testing.assert_array_equal, new, old)
    reward, terminated, truncated, info, obs = old_out
    reward2, terminated2, truncated2, info2, obs2 = new_out
    jax.tree.map(np.testing.assert_array_equal, obs2, obs)  # every observation part
    np.testing.assert_array_equal(jnp.swapaxes(reward2, 1, 2), reward)
    np.testing.assert_array_equal(terminated2, terminated)
    np.testing.assert_array_equal(truncated2, truncated)
    assert set(info2) == set(info)
    for name in info:
        got = info2[name] if info2[name].ndim == 2 else jnp.swapaxes(info2[name], 1, 2)
        np.testing.assert_array_equal(got, info[name], err_msg=name)
    # The episodes did something: agents moved, were blocked, and some were truncated.
    assert np.any(np.asarray(old.positions[0]) != np.asarray(old.positions[-1]))
    assert np.any(np.asarray(info["blocked"]))
    assert np.any(np.asarray(truncated))
    if len(case) > 7:  # and the movers moved
        assert np.any(np.asarray(old.mover_positions[0]) != np.asarray(old.mover_positions[-1]))


def test_spec_is_hashable_and_equal_for_equal_envs():
    a = core.CoreSpec.of(GridCoverage(10, 10, 3))
    b = core.CoreSpec.of(GridCoverage(10, 10, 3))
    assert a == b and hash(a) == hash(b)
    assert a != core.CoreSpec.of(GridCoverage(10, 10, 3, knowledge="shared"))


def test_equal_envs_share_compiled_programs():
    from jaxgen.env import FixedMaps, GridMap
    from jaxgen.env import env as env_module

    # A configuration no other test uses, so that nothing compiled it before.
    a, b = GridCoverage(5, 9, 2, view_radius=3), GridCoverage(5, 9, 2, view_radius=3)
    shared = GridCoverage(5, 9, 2, view_radius=3, knowledge="shared")
    assert a == b and hash(a) == hash(b) and a != shared
    params = a.default_params
    before = env_module._reset_jit._cache_size()
    a.reset(jax.random.key(0), params)
    b.reset(jax.random.key(1), params)
    assert env_module._reset_jit._cache_size() == before + 1  # one program for both
    shared.reset(jax.random.key(0), params)
    assert env_module._reset_jit._cache_size() == before + 2
    # Map generators compare by value too (fixed maps by their bits).
    empty = GridMap(obstacles=np.zeros((6, 6), bool), starts=np.zeros((6, 6), bool))
    one_obstacle = np.zeros((6, 6), bool)
    one_obstacle[0, 3] = True
    wall = empty.replace(obstacles=one_obstacle)
    assert FixedMaps(empty) == FixedMaps(empty)
    assert FixedMaps(empty) != FixedMaps(wall)
    assert GridCoverage(6, 6, 2, map_generator=FixedMaps(empty)) != GridCoverage(6, 6, 2)
    assert RandomObstacles(6, 6) == RandomObstacles(6, 6) != RandomObstacles(6, 6, max_tries=3)


def test_observe_computes_only_the_parts_asked_for():
    env = GridCoverage(6, 6, 2, num_waypoints=2)
    params = env.default_params
    _, states = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(3), 4), params
    )
    spec, batch = core.CoreSpec.of(env), core.batch_last(states)
    old = jax.vmap(env.observe, in_axes=(0, None))(states, params)
    for name in ("hints", "grid", "window+split", "target"):
        parts = batch_observe.parts_of(name)
        got = batch_observe.observe(spec, batch, params, env.obs_radius, parts)
        want = old.select(name)
        jax.tree.map(np.testing.assert_array_equal, got, want)  # shapes of the dropped too
    assert batch_observe.parts_of("split+window") == ("window", "split")
    with pytest.raises(ValueError, match="observation must be one of"):
        batch_observe.parts_of("windows")


def test_batch_env_auto_resets_as_autoreset_does():
    """Given the same per-env keys, BatchEnv draws the same pool entries as the vmapped
    AutoReset, so its reset and step agree bit for bit across episode ends (max_steps = 5)."""
    from jaxgen.env import AutoReset, BatchEnv

    env = GridCoverage(6, 7, 2, num_waypoints=2, max_steps=5)
    params = env.default_params
    batch, steps = 8, 14
    auto, benv = AutoReset(env, "window+hints"), BatchEnv(env, "hints+window")
    assert benv == BatchEnv(env, "window+hints") and benv.parts == ("window", "hints")
    key = jax.random.key(5)
    pool, bpool = auto.make_pool(key, params, 6), benv.make_pool(key, params, 6)
    keys = jax.random.split(key, batch)
    old_obs, old = jax.vmap(auto.reset, in_axes=(0, None, None))(keys, params, pool)
    new_obs, new = benv.reset(keys, params, bpool, batch)
    jax.tree.map(np.testing.assert_array_equal, new_obs, old_obs)
    actions = jax.random.randint(jax.random.key(6), (steps, batch, 2), 0, 4)
    step = jax.jit(jax.vmap(auto.step, in_axes=(0, 0, 0, None, None)))
    ended = 0
    for t in range(steps):
        keys = jax.random.split(jax.random.fold_in(key, t), batch)
        old_obs, old, *old_out = step(keys, old, actions[t], params, pool)
        new_obs, new, *new_out = benv.step(keys, new, actions[t], params, bpool)
        jax.tree.map(np.testing.assert_array_equal, new_obs, old_obs)
        jax.tree.map(np.testing.assert_array_equal, benv.from_batch(new), old)
        jax.tree.map(np.testing.assert_array_equal, new_out, old_out)
        ended += int(np.sum(np.asarray(old_out[1] | old_out[2])))
    assert ended >= batch  # every env ended at least once (truncation at 5 steps)
    # One key draws all B entries at once (a different, cheaper stream); wrong key counts fail.
    _, one = benv.reset(key, params, bpool, batch)
    assert one.batch_size == batch
    with pytest.raises(ValueError, match="got 3 keys for a batch of 8"):
        benv.reset(jax.random.split(key, 3), params, bpool, batch)


@pytest.mark.slow  # compiles two trainers (about a minute)
def test_trainer_on_the_batch_path_trains_the_same_bits_as_on_v1():
    from jaxgen.dqn import DQNConfig, make_train

    env = GridCoverage(6, 6, 2, num_waypoints=2, max_steps=20)
    config = DQNConfig(
        num_envs=8, total_env_steps=8 * 30 * 2 * 2 + 16, chunk_iterations=30, buffer_size=256,
        batch_size=16, learning_starts=16, pool_size=8, hidden=(16,), observation="hints+split",
        train_every=2, epsilon_decay_steps=200,
    )  # fmt: skip
    runs = [
        jax.jit(make_train(env, config, batch_env=flag).train)(jax.random.key(3))
        for flag in (False, True)
    ]
    (old, old_metrics), (new, new_metrics) = runs
    jax.tree.map(np.testing.assert_array_equal, new.params, old.params)
    jax.tree.map(np.testing.assert_array_equal, new.buffer, old.buffer)
    jax.tree.map(np.testing.assert_array_equal, new.obs, old.obs)
    jax.tree.map(np.testing.assert_array_equal, core.batch_first(new.env_state, 6), old.env_state)
    for field in ("loss", "episode_coverage", "episodes", "q_mean"):
        np.testing.assert_array_equal(getattr(new_metrics, field), getattr(old_metrics, field))
    assert int(old_metrics.episodes.sum()) > 0  # episodes ended (resets from the pool happened)


def test_unrolled_threefry_is_jax_threefry_bit_for_bit():
    """``batch.threefry2x32`` (the walkers' hash, unrolled) equals jax's ``threefry2x32_p``."""
    from jax.extend.random import threefry2x32_p

    rng = np.random.default_rng(1)
    args = [jnp.asarray(rng.integers(0, 2**32, 4096, dtype=np.uint64).astype(np.uint32))
            for _ in range(4)]  # fmt: skip
    want = threefry2x32_p.bind(*args)
    got = jax.jit(core.threefry2x32)(*args)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
