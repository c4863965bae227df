"""Invariants over random maps, sizes, agent counts and action sequences; jit/vmap/seed invariance."""

import functools
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxgen.env import AutoReset, GridCoverage, Maze, Rooms, coverage

HORIZON = 12
# A few configurations (each one compile) cover non-square, tiny, shared and random starts.
CONFIGS = [
    dict(height=5, width=7, num_agents=3, knowledge="private"),
    dict(height=7, width=5, num_agents=2, knowledge="shared"),
    dict(height=2, width=3, num_agents=2, knowledge="private"),
    dict(height=6, width=6, num_agents=4, knowledge="private", start="random", num_waypoints=3),
    # Wider than one 32-cell word of the packed state, with a view box that straddles words.
    dict(height=3, width=40, num_agents=3, knowledge="private", view_radius=2, num_waypoints=2),
    # Tall and narrow, random starts (``test_sensing_equals_the_view_reference_on_a_tall_grid``
    # walks its agents to the top and bottom rows).
    dict(height=20, width=4, num_agents=3, knowledge="private", view_radius=2, start="random"),
]


@functools.cache
def rollout_fn(index):
    env = GridCoverage(**CONFIGS[index])

    def rollout(key, density, actions):
        params = env.default_params.replace(obstacle_density=density)
        obs, state = env.reset(key, params)

        def body(state, a):
            obs, state, reward, terminated, truncated, _ = env.step(key, state, a, params)
            return state, (state, obs, terminated, reward)

        _, (states, obs_seq, terminated, rewards) = jax.lax.scan(body, state, actions)
        return state, obs, states, obs_seq, terminated, rewards

    return env, jax.jit(rollout)


def random_episode(index, seed, density, data):
    """(env, init, obs0, states, obs_seq, terminated, rewards) of one HORIZON-step episode of
    CONFIGS[index] with hypothesis-drawn actions, on the host."""
    env, rollout = rollout_fn(index)
    n = env.num_agents
    actions = np.array(
        data.draw(st.lists(st.integers(0, 3), min_size=HORIZON * n, max_size=HORIZON * n)),
        np.int32,
    ).reshape(HORIZON, n)
    return env, *jax.device_get(rollout(jax.random.key(seed), jnp.float32(density), actions))


def view_mask(env, positions):
    """bool[n, H, W] cells within view of each agent (numpy reference)."""
    rows = np.arange(env.height)[None, :, None]
    cols = np.arange(env.width)[None, None, :]
    v = env.view_radius
    return (np.abs(rows - positions[:, 0, None, None]) <= v) & (
        np.abs(cols - positions[:, 1, None, None]) <= v
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    index=st.integers(0, len(CONFIGS) - 1),
    seed=st.integers(0, 2**31 - 1),
    density=st.floats(0.0, 0.45),
    data=st.data(),
)
def test_invariants_over_random_episodes(index, seed, density, data):
    env, init, obs0, states, obs_seq, terminated, _ = random_episode(index, seed, density, data)
    n = env.num_agents
    obstacles = init.obstacles
    assert int(init.num_coverable) == int((~obstacles).sum()) >= n
    seen_ref = view_mask(env, init.positions)
    if env.knowledge == "shared":
        seen_ref = np.broadcast_to(seen_ref.any(0, keepdims=True), seen_ref.shape)
    known_ref = np.where(seen_ref, init.covered[None], False)
    prev_cov = float(init.covered.sum())
    for t in range(HORIZON):
        s = jax.tree.map(lambda x, t=t: x[t], states)
        pos = s.positions
        assert ((pos >= 0) & (pos < np.array([[env.height, env.width]]))).all()
        assert not obstacles[pos[:, 0], pos[:, 1]].any()
        assert len({tuple(p) for p in pos.tolist()}) == n  # never share a cell
        assert (s.obstacles == obstacles).all()
        assert not (s.covered & obstacles).any()  # covered implies coverable
        cov = float(s.covered.sum())
        assert cov >= prev_cov  # coverage never decreases
        prev_cov = cov
        assert 0.0 <= float(coverage(s)) <= 1.0
        assert bool(terminated[t]) == bool((s.covered | obstacles).all())
        view = view_mask(env, pos)
        if env.knowledge == "shared":
            view = np.broadcast_to(view.any(0, keepdims=True), view.shape)
        seen_ref = seen_ref | view
        assert (s.seen == seen_ref).all()  # knowledge holds exactly what was in view
        # Known covered: the truth where in view now, the last belief elsewhere.
        known_ref = np.where(view, s.covered[None], known_ref)
        assert (s.known_covered == known_ref).all()
        assert not (s.known_covered & ~s.seen).any()
        assert not (s.known_covered & ~s.covered[None]).any()  # beliefs of coverage are true
        o = jax.tree.map(lambda x, t=t: x[t], obs_seq)
        r = env.obs_radius
        # The unknown channel at the window centre's neighbours agrees with the knowledge map.
        for i in range(n):
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = pos[i, 0] + dr, pos[i, 1] + dc
                if 0 <= rr < env.height and 0 <= cc < env.width:
                    assert o.grid[i, r + dr, r + dc, 2] == (not s.seen[i, rr, cc])
                    if o.action_mask[i, ((-1, 0), (1, 0), (0, -1), (0, 1)).index((dr, dc))]:
                        assert not obstacles[rr, cc] or not s.seen[i, rr, cc]
        assert np.isfinite(o.features).all()


def test_sensing_equals_the_view_reference_on_a_tall_grid():
    """Seen and known-covered maps equal the NumPy view reference over a long episode on a tall
    grid whose agents reach the top and bottom rows (fixed actions: everyone walks up, then
    down), where a view box is clipped by the grid's edge."""
    index = len(CONFIGS) - 1
    env, rollout = rollout_fn(index)
    n = env.num_agents
    steps = 2 * env.height
    up_down = np.array([0] * env.height + [1] * env.height, np.int32)  # MOVES: 0 up, 1 down
    actions = np.broadcast_to(up_down[:, None], (steps, n)).copy()
    actions[::3, 0] = 3  # agent 0 also drifts right
    init, _, states, _, _, _ = jax.device_get(rollout(jax.random.key(3), jnp.float32(0.0), actions))
    seen_ref = view_mask(env, init.positions)
    known_ref = np.where(seen_ref, init.covered[None], False)
    rows_visited = set()
    for t in range(steps):
        s = jax.tree.map(lambda x, t=t: x[t], states)
        view = view_mask(env, s.positions)
        seen_ref = seen_ref | view
        known_ref = np.where(view, s.covered[None], known_ref)
        np.testing.assert_array_equal(s.seen, seen_ref)
        np.testing.assert_array_equal(s.known_covered, known_ref)
        rows_visited |= set(s.positions[:, 0].tolist())
    assert {0, env.height - 1} <= rows_visited


def _np_distance_field(passable: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Multi-source BFS on booleans in NumPy (4-neighbour moves), UNREACHED where no path."""
    from jaxgen.env import grid

    dist = np.where(sources, 0, grid.UNREACHED).astype(np.int64)
    reached, layer = sources.copy(), 0
    while True:
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= passable & ~reached
        if not grown.any():
            return dist
        layer += 1
        dist[grown] = layer
        reached |= grown


def _reference_move_hints(env, state) -> dict[str, np.ndarray]:
    """The observation's BFS hints as they were first written: per agent, a BFS from each
    target set to the cells the moves enter (``towards``), and the planners' targets as the
    first row-major cell among the nearest targets of a BFS from the agent (NumPy, booleans)."""
    from jaxgen.env import constants, grid

    h, w, n = env.height, env.width, env.num_agents
    regions = np.asarray(grid.split_regions(jnp.asarray(state.start_positions), h, w))
    regions = regions.reshape(n, h, w)
    out = {k: np.zeros((n, 4), np.float32) for k in ("frontier", "wp", "target", "split")}
    out["frontier_dist"], out["wp_dist"] = np.zeros(n, np.float32), np.zeros(n, np.float32)
    obstacles, all_seen = np.asarray(state.obstacles), np.asarray(state.seen)
    known_covered, positions = np.asarray(state.known_covered), np.asarray(state.positions)
    for i in range(n):
        seen, pos = all_seen[i], positions[i]
        open_ = ~(seen & obstacles)
        frontier = ~(known_covered[i] & seen) & open_
        wp_map = np.zeros((h, w), bool)
        for (r, c), reached in zip(
            np.asarray(state.waypoints), np.asarray(state.known_reached[i]), strict=True
        ):
            wp_map[r, c] |= not reached
        nbr = pos[None] + np.asarray(constants.MOVES)
        valid = (nbr[:, 0] >= 0) & (nbr[:, 0] < h) & (nbr[:, 1] >= 0) & (nbr[:, 1] < w)
        safe = np.clip(nbr, 0, [h - 1, w - 1])
        valid &= open_[safe[:, 0], safe[:, 1]]

        def towards(targets, valid=valid, safe=safe, open_=open_):
            d = _np_distance_field(open_, targets)[safe[:, 0], safe[:, 1]]
            d = np.where(valid, d, grid.UNREACHED)
            best = d.min()
            step = np.where(d >= grid.UNREACHED, 1.0, np.clip(d - best, 0, 2) / 2.0)
            far = best >= grid.UNREACHED
            dist = 1.0 if far else min(np.float32(best + 1.0) / np.float32(h + w), 1.0)
            return step.astype(np.float32), np.float32(dist)

        def nearest(targets, pos=pos, open_=open_):
            me = np.zeros((h, w), bool)
            me[pos[0], pos[1]] = True
            cost = np.where(targets, _np_distance_field(open_, me), grid.UNREACHED).reshape(-1)
            first = np.zeros(h * w, bool)
            if cost.min() < grid.UNREACHED:
                first[np.argmin(cost)] = True
            return first.reshape(h, w)

        out["frontier"][i], out["frontier_dist"][i] = towards(frontier)
        if env.num_waypoints > 0:
            out["wp"][i], out["wp_dist"][i] = towards(wp_map & open_)
        else:
            out["wp"][i], out["wp_dist"][i] = 1.0, 1.0
        target = nearest(frontier)
        out["target"][i] = towards(target)[0]
        own = nearest(frontier & regions[i])
        out["split"][i] = towards(own if own.any() else target)[0]
    return out


# The move hints (frontier, waypoints, greedy's and greedy_split's targets) against an
# independent NumPy formulation of their definitions, on random episodes.
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    index=st.integers(0, len(CONFIGS) - 1),
    seed=st.integers(0, 2**31 - 1),
    density=st.floats(0.0, 0.45),
    data=st.data(),
)
def test_move_hints_equal_a_bfs_from_each_target(index, seed, density, data):
    env, init, obs0, states, obs_seq, _, _ = random_episode(index, seed, density, data)
    steps = [(init, obs0)] + [
        jax.tree.map(lambda x, t=t: x[t], (states, obs_seq)) for t in range(HORIZON)
    ]
    for s, o in steps:
        ref = _reference_move_hints(env, s)
        np.testing.assert_array_equal(o.features[:, 0:4], ref["frontier"])
        np.testing.assert_array_equal(o.features[:, 4:8], ref["wp"])
        # (d + 1) / (H + W) from an integer d: equal up to float32 rounding of the division.
        np.testing.assert_allclose(o.features[:, 8], ref["frontier_dist"], rtol=1e-6)
        np.testing.assert_allclose(o.features[:, 9], ref["wp_dist"], rtol=1e-6)
        np.testing.assert_array_equal(o.target, ref["target"])
        np.testing.assert_array_equal(o.split, ref["split"])


def tree_equal(a, b):
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(leaves_a) == len(leaves_b) and all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(leaves_a, leaves_b, strict=True)
    )


@pytest.fixture(scope="module")
def small_env():
    return GridCoverage(5, 7, 3, num_waypoints=2)


@pytest.mark.slow  # op by op, the reset and step take minutes even on a 3 x 4 grid
def test_jit_equals_eager():
    env = GridCoverage(3, 4, 2, num_waypoints=1)  # tiny: op-by-op execution is slow
    params = env.default_params
    with jax.disable_jit():
        out_eager = env.reset(jax.random.key(3), params)
        step_eager = env.step(jax.random.key(4), out_eager[1], jnp.array([0, 3]), params)
    out_jit = jax.jit(env.reset)(jax.random.key(3), params)
    step_jit = jax.jit(env.step)(jax.random.key(4), out_jit[1], jnp.array([0, 3]), params)
    assert tree_equal(out_eager, out_jit)
    assert tree_equal(step_eager, step_jit)


def test_vmap_equals_per_item(small_env):
    env = small_env
    params = env.default_params
    keys = jax.random.split(jax.random.key(5), 4)
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(6), (4, 3), 0, 4)
    batched = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, states, actions, params)
    for i in range(4):  # the public methods run compiled single-env code
        single_obs, single_state = env.reset(keys[i], params)
        assert tree_equal(single_state, jax.tree.map(lambda x, i=i: x[i], states))
        single = env.step(keys[i], single_state, actions[i], params)
        assert tree_equal(single, jax.tree.map(lambda x, i=i: x[i], batched))


def test_same_key_same_bits_different_keys_differ(small_env):
    env = small_env
    params = env.default_params
    a = jax.jit(env.reset)(jax.random.key(7), params)
    b = jax.jit(env.reset)(jax.random.key(7), params)
    c = jax.jit(env.reset)(jax.random.key(8), params)
    assert tree_equal(a, b)
    assert not np.array_equal(np.asarray(a[1].obstacles), np.asarray(c[1].obstacles))


def test_new_values_do_not_recompile(small_env):
    env = small_env
    step = jax.jit(chex.assert_max_traces(env.step, n=1))
    reset = jax.jit(chex.assert_max_traces(env.reset, n=1))
    params = env.default_params
    _, state = reset(jax.random.key(0), params)
    step(jax.random.key(0), state, jnp.array([0, 1, 2]), params)
    # New keys, states, actions and *parameter values* reuse the compiled code.
    params2 = params.replace(obstacle_density=0.3, coverage_reward=2.0, max_steps=7)
    _, state2 = reset(jax.random.key(1), params2)
    step(jax.random.key(1), state2, jnp.array([3, 3, 3]), params2)


def test_new_maps_waypoints_and_pools_do_not_recompile(small_env):
    # reset_to (evaluation on given maps) and AutoReset.step (training) also compile once.
    env = small_env
    params = env.default_params
    reset_to = jax.jit(chex.assert_max_traces(env.reset_to, n=1))
    auto = AutoReset(env)
    auto_step = jax.jit(chex.assert_max_traces(auto.step, n=1))
    maps = jax.vmap(env.map_generator, in_axes=(0, None))(
        jax.random.split(jax.random.key(2)), params
    )
    for i, wp in enumerate([[[0, 0], [4, 6]], [[2, 3], [1, 5]]]):
        grid_map = jax.tree.map(lambda x, i=i: x[i], maps)
        _, state = reset_to(jax.random.key(i), grid_map, params, jnp.array(wp, jnp.int32))
        pool = auto.make_pool(jax.random.key(10 + i), params, 2)
        actions = jnp.array([i, 1, 2], jnp.int32)
        auto_step(jax.random.key(i), state, actions, params.replace(max_steps=1 + i), pool)


def test_density_sweep_is_a_vmap():
    env = GridCoverage(10, 10, 2)
    densities = jnp.array([0.0, 0.1, 0.3])
    params = jax.vmap(lambda d: env.default_params.replace(obstacle_density=d))(densities)
    keys = jax.random.split(jax.random.key(0), 64)
    _, states = jax.jit(jax.vmap(jax.vmap(env.reset, in_axes=(0, None)), in_axes=(None, 0)))(
        keys, params
    )
    mean_obstacles = np.asarray(states.obstacles.mean(axis=(1, 2, 3)))
    assert mean_obstacles[0] == 0.0
    assert mean_obstacles[0] < mean_obstacles[1] < mean_obstacles[2]


@pytest.mark.parametrize(
    "generator",
    [None, "maze", "rooms"],
)
def test_smoke_episode_per_generator(generator):
    h, w = 7, 11
    gen = {None: None, "maze": Maze(h, w), "rooms": Rooms(h, w, room_size=3)}[generator]
    env = GridCoverage(h, w, 2, map_generator=gen, num_waypoints=2)
    params = env.default_params

    @jax.jit
    def episode(key):
        obs, state = env.reset(key, params)

        def body(carry, key):
            obs, state = carry
            actions = jax.random.randint(key, (2,), 0, 4)
            obs, state, reward, *_ = env.step(key, state, actions, params)
            return (obs, state), reward

        (obs, state), rewards = jax.lax.scan(body, (obs, state), jax.random.split(key, 30))
        return obs, state, rewards

    obs, state, rewards = episode(jax.random.key(0))
    assert np.isfinite(np.asarray(rewards)).all()
    assert np.isfinite(np.asarray(obs.features)).all()
    assert int(state.num_coverable) >= 2 and 0 < float(coverage(state)) <= 1


def test_maze_is_perfect():
    # A perfect maze is a tree: on the free cells, edges = cells - 1 and everything is connected.
    for h, w in [(9, 13), (7, 7), (10, 8)]:
        env = GridCoverage(h, w, 1, map_generator=Maze(h, w))
        for seed in range(3):
            _, state = env.reset(jax.random.key(seed), env.default_params)
            free = ~np.asarray(state.obstacles)
            edges = (free[1:, :] & free[:-1, :]).sum() + (free[:, 1:] & free[:, :-1]).sum()
            assert edges == free.sum() - 1
            assert free.sum() == ((h + 1) // 2) * ((w + 1) // 2) * 2 - 1


def test_rooms_are_all_connected():
    h, w = 11, 16
    gen = Rooms(h, w, room_size=4)
    env = GridCoverage(h, w, 1, map_generator=gen)
    for seed in range(3):
        grid_map = jax.jit(gen)(jax.random.key(seed), env.default_params)
        _, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
        # Repair removed nothing: every free cell of the generated map is reachable.
        assert (np.asarray(state.obstacles) == np.asarray(grid_map.obstacles)).all()
        assert int(state.num_coverable) == gen.min_free_cells


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.0, 0.5), slack=st.integers(0, 2))
def test_distances_at_with_slack_keeps_the_nearest_cells_exact(seed, density, slack):
    from jaxgen.env import grid

    rng = np.random.default_rng(seed)
    passable = rng.random((6, 8)) >= density
    sources = rng.random((6, 8)) < 0.05
    cells = np.stack([rng.integers(0, 6, 4), rng.integers(0, 8, 4)], axis=1).astype(np.int32)
    valid = rng.random(4) < 0.8
    full = np.asarray(grid.distance_field(jnp.asarray(passable), jnp.asarray(sources)))
    exact = np.where(valid, full[cells[:, 0], cells[:, 1]], grid.UNREACHED)
    fast = np.asarray(
        _distances_at(jnp.asarray(passable), jnp.asarray(sources), cells, valid, slack)
    )
    nearest = exact.min()
    keep = exact <= nearest + slack  # within the slack: exact; beyond: reported unreached
    assert (fast[keep] == exact[keep]).all()
    assert (fast[~keep] == grid.UNREACHED).all()
    assert (
        np.asarray(_distances_at(jnp.asarray(passable), jnp.asarray(sources), cells, valid, None))
        == exact
    ).all()


@functools.partial(jax.jit, static_argnums=4)
def _distances_at(passable, sources, cells, valid, slack):
    from jaxgen.env import grid

    return grid.distances_at(passable, sources, cells, valid, slack=slack)


def _reference_distance_field(passable: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """BFS on booleans, one dilation per layer (the formulation before rows were bit-packed)."""
    from jaxgen.env import grid

    dist = np.where(sources, 0, grid.UNREACHED).astype(np.int64)
    reached, layer = sources.copy(), 0
    while True:
        grown = np.asarray(grid.dilate(jnp.asarray(reached))) & passable & ~reached
        if not grown.any():
            return dist
        layer += 1
        dist[grown] = layer
        reached |= grown


# Fixed shapes (one compile each) instead of hypothesis-drawn ones (one compile per draw): every
# width around the 32-cell word (one cell, one word, exactly one, spilling into a second, two,
# a third), every height and every radius appear; hypothesis draws the contents.
PACKED_SHAPES = [(1, 1, 0), (7, 5, 3), (2, 31, 1), (1, 32, 2), (7, 33, 0), (3, 64, 3), (2, 70, 2)]


@functools.partial(jax.jit, static_argnums=(6, 7))
def _packed_bfs(passable, sources, mask, targets, cells, valid, width, slack):
    """The packed BFS primitives on one draw, in one compiled program per shape."""
    from jaxgen.env import grid

    one_hot = grid.first_nearest_packed(
        grid.pack_bits(passable), grid.pack_bits(sources), grid.pack_bits(targets)
    )
    return (
        grid.unpack_rows(grid.pack_rows(mask), width),
        grid.distance_field(passable, sources),
        grid.reachable(passable, sources),
        grid.distances_at(passable, sources, cells, valid, slack=slack),
        grid.unpack_bits(one_hot, width),
    )


@pytest.mark.parametrize("height,width", [(h, w) for h, w, _ in PACKED_SHAPES])
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.0, 0.6))
def test_packed_bfs_equals_the_boolean_reference(height, width, seed, density):
    from jaxgen.env import grid

    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    sources = rng.random((height, width)) < 0.05
    mask = rng.random((height, width)) < 0.5
    # The greedy planner's target: the first row-major cell among the nearest reachable targets.
    targets = (rng.random((height, width)) < 0.2) & passable
    cells = np.stack([rng.integers(0, height, 4), rng.integers(0, width, 4)], 1).astype(np.int32)
    valid = rng.random(4) < 0.8
    unpacked, field, reach, fast, got = jax.device_get(
        _packed_bfs(passable, sources, mask, targets, cells, valid, width, None)
    )
    assert (unpacked == mask).all()
    expected = _reference_distance_field(passable, sources)
    assert (field == expected).all()
    assert (reach == (expected < grid.UNREACHED)).all()
    exact = np.where(valid, expected[cells[:, 0], cells[:, 1]], grid.UNREACHED)
    assert (fast == exact).all()
    cost = np.where(targets & (expected < grid.UNREACHED), expected, grid.UNREACHED).reshape(-1)
    first = np.zeros(height * width, bool)
    if cost.min() < grid.UNREACHED:
        first[np.argmin(cost)] = True
    assert (got == first.reshape(height, width)).all()


@functools.partial(jax.jit, static_argnums=(5, 6, 7))
def _packed_primitives(masks, rows, cols, mark, fill, height, width, radius):
    """Every packed-state primitive on one draw, in one compiled program per shape."""
    from jaxgen.env import grid

    packed = grid.pack_bits(masks)
    full = grid.full_bits(height, width)
    window = jax.vmap(lambda r, c: grid.window_bits(packed[0], r, c, radius + 1, width, fill))
    return dict(
        packed=packed,
        unpacked=grid.unpack_bits(packed, width),
        counts=grid.count_bits(packed),
        complement=grid.unpack_bits(~packed & full[None, None], width),
        complement_count=grid.count_bits(~packed[0, 0] & full),
        read=grid.read_bits(packed[0, 0], rows, cols),
        cells=grid.unpack_bits(grid.cell_bits(rows, cols, height, width), width),
        any=grid.unpack_bits(grid.any_bits(packed[0]), width),
        box=grid.unpack_bits(grid.box_bits(rows, cols, radius, height, width), width),
        marked=grid.unpack_bits(grid.marked_bits(rows, cols, mark, height, width), width),
        windows=window(rows[:2], cols[:2]),
    )


# The packed-state primitives of EnvState against their boolean definitions, at widths around the
# 32-cell word (PACKED_SHAPES) and with leading axes.
@pytest.mark.parametrize("height,width,radius", PACKED_SHAPES)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_packed_state_primitives_equal_their_boolean_definitions(height, width, radius, seed):
    rng = np.random.default_rng(seed)
    masks = rng.random((2, 3, height, width)) < 0.5
    rows = rng.integers(0, height, 5).astype(np.int32)
    cols = rng.integers(0, width, 5).astype(np.int32)
    mark = rng.random(5) < 0.5
    fill = np.array([True, False, True])
    out = jax.device_get(_packed_primitives(masks, rows, cols, mark, fill, height, width, radius))
    packed = out["packed"]
    assert packed.shape == (2, 3, height, -(-width // 32)) and packed.dtype == np.uint32
    assert (out["unpacked"] == masks).all()
    # Padding bits stay clear, so complements masked by full_bits and counts are exact.
    assert (out["counts"] == masks.sum((-2, -1))).all()
    assert (out["complement"] == ~masks).all()
    assert out["complement_count"] == (~masks[0, 0]).sum()
    assert (out["read"] == masks[0, 0, rows, cols]).all()
    one_hot = np.zeros((5, height, width), bool)
    one_hot[np.arange(5), rows, cols] = True
    assert (out["cells"] == one_hot).all()
    assert (out["any"] == masks[0].any(0)).all()
    r_grid, c_grid = np.arange(height)[None, :, None], np.arange(width)[None, None, :]
    expected = (np.abs(r_grid - rows[:, None, None]) <= radius) & (
        np.abs(c_grid - cols[:, None, None]) <= radius
    )
    assert (out["box"] == expected).all()
    # marked_bits is zeros.at[rows, cols].max(mark): repeated cells (5 draws on small grids) OR.
    marked = np.zeros((height, width), bool)
    np.logical_or.at(marked, (rows, cols), mark)
    assert (out["marked"] == marked).all()
    # window_bits is padding the unpacked grids with each channel's fill value, then slicing
    # (radius + 1: a window at least as wide as three cells, up to wider than the grid).
    size = 2 * (radius + 1) + 1
    padded = np.pad(masks[0], ((0, 0), (radius + 1,) * 2, (radius + 1,) * 2))
    border = np.pad(np.zeros((height, width), bool), radius + 1, constant_values=True)
    padded = np.where(border[None], fill[:, None, None], padded)  # (C, H + 2R, W + 2R)
    for i, (row, col) in enumerate(zip(rows[:2], cols[:2], strict=True)):
        want = padded[:, row : row + size, col : col + size].transpose(1, 2, 0)
        assert (out["windows"][i] == want).all()


def test_env_state_views_are_the_packed_masks_and_replace_packs_them():
    env = GridCoverage(4, 40, 2, view_radius=2)
    _, state = env.reset(jax.random.key(0), env.default_params)
    assert state.obstacle_bits.shape == (4, 2) and state.seen_bits.shape == (2, 4, 2)
    assert state.obstacles.shape == (4, 40) and state.seen.shape == (2, 4, 40)
    flipped = ~np.asarray(state.covered)
    other = state.replace(covered=flipped)
    assert (np.asarray(other.covered) == flipped).all()
    assert (np.asarray(other.obstacles) == np.asarray(state.obstacles)).all()
    # Batched states keep their leading axes in the views.
    _, batch = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(1), 3), env.default_params
    )
    assert batch.seen.shape == (3, 2, 4, 40) and coverage(batch).shape == (3,)


def test_region_bits_are_the_split_of_the_start_positions_for_the_whole_episode():
    """``EnvState.region_bits`` (what the ``split`` observation reads) is computed once at reset:
    it equals ``grid.split_regions`` of the start positions at every step, and ``replace`` with
    new start positions gives their split."""
    from jaxgen.env import grid

    env = GridCoverage(6, 35, 3)  # two words per row
    params = env.default_params
    _, state = env.reset(jax.random.key(3), params)

    def expected(starts):
        return np.asarray(grid.split_regions(jnp.asarray(starts), 6, 35)).reshape(3, 6, 35)

    def regions(s):
        return np.asarray(grid.unpack_bits(s.region_bits, 35))

    assert state.region_bits.shape == (3, 6, 2) and state.region_bits.dtype == jnp.uint32
    start = np.asarray(state.start_positions)
    for key in jax.random.split(jax.random.key(4), 5):
        actions = jax.random.randint(key, (3,), 0, 4)
        _, state, *_ = env.step(key, state, actions, params)
        assert (regions(state) == expected(start)).all()
    moved = np.array([[5, 34], [0, 17], [3, 0]], np.int32)
    other = state.replace(start_positions=moved)
    assert (regions(other) == expected(moved)).all()
    assert not (regions(other) == regions(state)).all()


def test_split_centre_is_the_rounded_mean_under_any_fusion():
    """``split_regions``' centre is ``jnp.mean`` of the positions rounded to float32, for every
    integer sum, and a split whose centre shares a row with cells (starts stacked in column 0,
    centre (3, 0)) equals the NumPy definition there: with the mean's multiplication contracted
    into ``row - centre`` (an FMA, XLA:CPU's older emitters) the centre's row moved off angle 0
    and cell (3, 0) went to the top agent's part."""
    from jaxgen.env import grid

    size = 9
    mean_position = jax.jit(grid._mean_position, static_argnums=1)
    for n in (1, 2, 3, 5, 6, 7, 16):
        for total in range(n * (size - 1) + 1):  # every sum of n coordinates in 0..size-1
            positions = np.zeros((n, 2), np.int32)
            positions[:, 0] = total // n
            positions[: total % n, 0] += 1
            mean = np.asarray(jnp.mean(jnp.asarray(positions, jnp.float32), axis=0))
            assert np.asarray(mean_position(positions, size)).tobytes() == mean.tobytes()
    starts = np.array([[4, 0], [3, 0], [2, 0]], np.int32)
    rows, cols = np.meshgrid(np.arange(5), np.arange(7), indexing="ij")
    angle = np.arctan2(-(rows.ravel() - 3.0), cols.ravel() - 0.0)  # the exact centre (3, 0)
    part = np.argsort(np.argsort(angle, kind="stable"), kind="stable") * 3 // 35
    agent_rank = np.argsort(np.argsort(np.arctan2(-(starts[:, 0] - 3.0), 0.0), kind="stable"))
    expected = part[None, :] == agent_rank[:, None]
    for split in (grid.split_regions, jax.jit(grid.split_regions, static_argnums=(1, 2))):
        assert (np.asarray(split(jnp.asarray(starts), 5, 7)) == expected).all()
    assert expected.reshape(3, 5, 7)[0, 3, 0]  # the centre's own cell: the lowest agent's part


def test_the_step_and_its_observation_sort_nothing():
    """Nothing in a step (observation included) sorts: XLA's CPU sort cost ~47x the rest of a
    ``hints+split`` step at B = 256 when the split was rebuilt per step (``bench.observation_cost``).
    The reset may sort (corner starts, the split of ``EnvState.region_bits``)."""
    env = GridCoverage(10, 10, 3, num_waypoints=4)
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    step = jax.make_jaxpr(lambda s, a: env.step(jax.random.key(1), s, a, params))
    text = str(step(state, jnp.zeros((3,), jnp.int32)))
    assert re.search(r"\bsort\[", text) is None
    reset = str(jax.make_jaxpr(lambda k: env.reset(k, params))(jax.random.key(0)))
    assert re.search(r"\bsort\[", reset) is not None  # the check can see a sort where one is
