"""Moving obstacles in the env (``GridCoverage(moving_obstacles=k)``, issue 36): each rule by
hand, the invariants over random episodes (hypothesis), sensing and knowledge, bad input, and
k = 0 equal to the env before movers existed, bit for bit."""

import functools
import hashlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxgen.env import (
    FixedMaps,
    GridCoverage,
    MoverLayout,
    constants,
    from_ascii,
    grid,
    moving_map_env,
)

CORRIDOR = """
#####
S....
#####
"""


SHORT = """
####
S..#
####
"""


def _corridor_env(movers, rule="random", text=CORRIDOR):
    grid_map = from_ascii(text)
    h, w = grid_map.obstacles.shape
    return GridCoverage(
        h, w, 1, view_radius=1, moving_obstacles=movers, mover_rule=rule,
        map_generator=FixedMaps(grid_map),
    )  # fmt: skip


def _with_movers(state, cells, cycles=None, phase=None, heading=None):
    cells = jnp.asarray(cells, jnp.int32)
    m = cells.shape[0]
    cycles = cells[:, None] if cycles is None else jnp.asarray(cycles, jnp.int32)
    return state.replace(
        mover_positions=cells,
        mover_cycles=cycles,
        mover_lengths=jnp.full((m,), cycles.shape[1], jnp.int32),
        mover_phase=jnp.zeros((m,), jnp.int32) if phase is None else jnp.asarray(phase),
        mover_heading=jnp.ones((m,), jnp.int32) if heading is None else jnp.asarray(heading),
    )


RIGHT, UP = 3, 0


def test_a_move_into_a_movers_cell_is_blocked_like_a_collision():
    """Corridor (1, 0..2), the agent at (1, 0), walkers at (1, 1) and (1, 2): neither walker can
    move (walls, the agent's cell and target, each other), so the agent's move right is blocked:
    it stays, one collision, the collision penalty."""
    env = _corridor_env(2, text=SHORT)
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    assert state.positions.tolist() == [[1, 0]]
    state = _with_movers(state, [[1, 1], [1, 2]])
    for i in range(5):
        _, state, reward, *_, info = env.step(jax.random.key(i), state, jnp.array([RIGHT]), params)
        assert state.positions.tolist() == [[1, 0]]
        assert state.mover_positions.tolist() == [[1, 1], [1, 2]]
        assert bool(info["blocked"][0]) and int(state.collisions[0]) == i + 1
        expected = -params.collision_penalty - params.revisit_penalty
        np.testing.assert_allclose(reward, [expected], rtol=1e-6)


def test_agent_and_walker_never_swap_and_the_walker_never_enters_the_agents_target():
    """The agent at (1, 0) moves right into the walker's cell (1, 1) on every key: the walker
    either stays (the agent is blocked) or goes right to (1, 2) (the agent then enters
    (1, 1)); it never goes left into the agent's cell, and both outcomes happen."""
    env = _corridor_env(1)
    params = env.default_params
    _, start = env.reset(jax.random.key(0), params)
    start = _with_movers(start, [[1, 1]])
    outcomes = set()
    for i in range(40):
        s = start.replace(mover_key=jax.random.bits(jax.random.key(i), (2,), jnp.uint32))
        _, s, _, _, _, info = env.step(jax.random.key(0), s, jnp.array([RIGHT]), params)
        agent, mover = tuple(s.positions[0].tolist()), tuple(s.mover_positions[0].tolist())
        assert (agent, mover, bool(info["blocked"][0])) in {
            ((1, 0), (1, 1), True),
            ((1, 1), (1, 2), False),
        }
        outcomes.add(agent)
    assert outcomes == {(1, 0), (1, 1)}


def test_patrol_walks_its_cycle_and_reverses_where_the_agent_proposes_to_enter():
    """Cycle (1,1) (1,2) (1,3) (1,2), the mover at its last cell heading on to (1, 1) while the
    agent at (1, 0) proposes (1, 1): the mover stays and reverses, the agent enters (1, 1);
    then the mover walks back (1, 3), and turns at the cycle's ends as a closed walk."""
    env = _corridor_env(1, "patrol")
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    cycle = [[[1, 1], [1, 2], [1, 3], [1, 2]]]
    state = _with_movers(state, [[1, 2]], cycles=cycle, phase=[3], heading=[1])
    _, state, _, _, _, info = env.step(jax.random.key(0), state, jnp.array([RIGHT]), params)
    assert state.positions.tolist() == [[1, 1]] and not bool(info["blocked"][0])
    assert state.mover_positions.tolist() == [[1, 2]]
    assert state.mover_phase.tolist() == [3] and state.mover_heading.tolist() == [-1]
    path = []
    for _ in range(4):  # the agent now stays (up is a wall): phases 2, 1, 0 (blocked: (1,1)), ...
        _, state, *_ = env.step(jax.random.key(0), state, jnp.array([UP]), params)
        path.append((tuple(state.mover_positions[0].tolist()), int(state.mover_heading[0])))
    # 3 -> 2 is (1, 3); 2 -> 1 is (1, 2); 1 -> 0 is the agent's cell (1, 1): stay, reverse;
    # then 1 -> 2 with heading +1: (1, 3).
    assert path == [((1, 3), -1), ((1, 2), -1), ((1, 2), 1), ((1, 3), 1)]


def test_movers_are_sensed_now_and_never_remembered_as_static_obstacles():
    """A walker next to the agent is in the window's agent channel, the paper state's agent
    channel and the action mask, never in an obstacle channel or ``known_obstacle``; out of
    view it is in none of them."""
    env = _corridor_env(2)
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    state = _with_movers(state, [[1, 1], [1, 4]])  # (1, 4) is 4 columns away: out of view
    obs = env.observe(state, params)
    r = env.obs_radius
    window = np.asarray(obs.grid[0])
    assert window[r, r + 1, constants.CH_AGENT] and not window[r, r + 1, constants.CH_OBSTACLE]
    assert not window[r, r + 4, constants.CH_AGENT]
    paper = np.asarray(obs.map[0])
    assert paper[1, 1, constants.MAP_AGENT] and not paper[1, 4, constants.MAP_AGENT]
    assert not paper[1, 1, constants.MAP_OBSTACLE]
    assert obs.action_mask[0].tolist() == [False, False, False, False]  # walls, and the walker
    knowledge = env.agent_knowledge(state)
    assert knowledge.sees_mover.tolist() == [[True, False]]
    assert not bool(knowledge.known_obstacle[0, 1, 1])
    assert knowledge.dynamic_obstacles()[0].tolist()[1] == [False, True, False, False, False]


def test_bad_mover_input_is_refused_naming_the_value():
    with pytest.raises(ValueError, match="moving_obstacles=98 does not fit: the map has 100"):
        GridCoverage(10, 10, 3, moving_obstacles=98)  # 100 cells, 3 agents: at most 97
    with pytest.raises(ValueError, match="moving_obstacles=5 does not fit"):
        _corridor_env(5)  # 5 free cells, 1 agent: at most 4 movers
    with pytest.raises(ValueError, match="moving_obstacles must be an int >= 0, got -1"):
        GridCoverage(10, 10, 3, moving_obstacles=-1)
    with pytest.raises(ValueError, match="mover_rule must be one of"):
        GridCoverage(10, 10, 3, moving_obstacles=2, mover_rule="teleport")
    with pytest.raises(ValueError, match="patrol_reach must be >= 1, got 0"):
        GridCoverage(10, 10, 3, moving_obstacles=2, mover_rule="patrol", patrol_reach=0)


# ---------------------------------------------------------------- random episodes

_STEPS, _ENVS = 30, 6


def _rollouts(env, seed):
    params = env.default_params.replace(max_steps=1000)
    keys = jax.random.split(jax.random.key(seed), _ENVS)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(seed + 1), (_STEPS, _ENVS, env.num_agents), 0, 4)
    trace, obs, known_obstacle = _run(env, states, actions, params)
    first = jax.tree.map(lambda x: x[None], states)  # index t: the state after step t
    return jax.tree.map(lambda a, b: np.concatenate([a, b]), first, trace), obs, known_obstacle


@functools.partial(jax.jit, static_argnums=0)
def _run(env, states, actions, params):
    step = jax.vmap(env._step, in_axes=(None, 0, 0, None))
    knowledge = jax.vmap(env._agent_knowledge)

    def body(s, a):
        obs, s, *_ = step(jax.random.key(0), s, a, params)
        return s, (s, obs, knowledge(s).known_obstacle)

    return jax.lax.scan(body, states, actions)[1]


def _cells(a):
    return {tuple(c) for c in a.tolist()}


# Few shapes (each compiles once): the four rule x knowledge envs, many maps and keys.
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**30),
    rule=st.sampled_from(["random", "patrol"]),
    knowledge=st.sampled_from(["private", "shared"]),
)
def test_random_episodes_keep_every_mover_invariant(seed, rule, knowledge):
    """Agents and movers never share a cell and never swap; movers move only by their rule;
    coverage never decreases and counts only static free cells; the static map, and so every
    free cell's reachability, never changes; a mover's cell is never a known obstacle; an
    agent senses exactly the movers within its view."""
    env = GridCoverage(
        8, 9, 3, view_radius=1, knowledge=knowledge, moving_obstacles=4, mover_rule=rule,
        patrol_reach=3,
    )  # fmt: skip
    states, obs, known_obstacle = _rollouts(env, seed)
    t_max = states.time.shape[0]
    for e in range(_ENVS):
        obstacles = np.asarray(states.obstacles[0, e])
        free = ~obstacles
        reach = np.asarray(grid.reachable(jnp.asarray(free), jnp.asarray(free)))
        assert np.array_equal(reach, free)
        for t in range(t_max):
            agents, movers = states.positions[t, e], states.mover_positions[t, e]
            assert len(_cells(agents)) == 3 and len(_cells(movers)) == 4
            assert not _cells(agents) & _cells(movers)
            assert not obstacles[movers[:, 0], movers[:, 1]].any()
            assert np.array_equal(np.asarray(states.obstacles[t, e]), obstacles)
            covered = np.asarray(states.covered[t, e])
            assert not (covered & obstacles).any()
            if t == 0:
                continue
            old_a, old_m = states.positions[t - 1, e], states.mover_positions[t - 1, e]
            assert np.all(np.asarray(covered) >= np.asarray(states.covered[t - 1, e]))
            for i in range(3):  # no agent-mover swap
                for j in range(4):
                    assert not (
                        tuple(agents[i]) == tuple(old_m[j]) and tuple(movers[j]) == tuple(old_a[i])
                    )
            step = np.abs(movers - old_m).sum(axis=1)
            assert set(step.tolist()) <= {0, 1}
            if rule == "patrol":
                cycles, phase = states.mover_cycles[t, e], states.mover_phase[t, e]
                assert np.array_equal(cycles[np.arange(4), phase], movers)
                moved = step == 1
                old_h = states.mover_heading[t - 1, e]
                lengths = states.mover_lengths[t, e]
                expected = np.where(
                    moved, (states.mover_phase[t - 1, e] + old_h) % lengths,
                    states.mover_phase[t - 1, e],
                )  # fmt: skip
                assert np.array_equal(phase, expected)
                assert np.array_equal(states.mover_heading[t, e], np.where(moved, old_h, -old_h))
            # obs[t - 1] and known_obstacle[t - 1] are of the state after step t.
            ko = np.asarray(known_obstacle[t - 1, e])  # (n, H, W)
            assert not ko[:, movers[:, 0], movers[:, 1]].any()
            window = np.asarray(obs.grid[t - 1, e])  # (n, S, S, C)
            r = env.obs_radius
            gap = np.abs(movers[None, :, :] - agents[:, None, :]).max(axis=-1)  # (n, m)
            sensed = gap <= 1
            if knowledge == "shared":
                sensed = np.broadcast_to(sensed.any(axis=0), sensed.shape)
            for i in range(3):
                for j in range(4):
                    dr, dc = movers[j] - agents[i]
                    if abs(dr) <= r and abs(dc) <= r:  # in the window: marked iff sensed now
                        assert window[i, r + dr, r + dc, constants.CH_AGENT] == sensed[i, j]


# ---------------------------------------------------------------- k = 0 is today's env

# sha256 of random episodes' states (every field the env had before movers), observations,
# rewards, dones and info, made by the env at commit 158d722 (before movers existed) with
# jax 0.10.2: ``_digest`` below is the script that made them.
BEFORE_MOVERS = {
    "10-10-3-2-1-private-corner": "af53cf944278a4d944969fb814b71b7c7f2793bbc462d6f6d9fd439853a588b8",
    "7-13-5-0-2-shared-random": "1f807b222f9f3de951ab051e91e2892d0f8068b605893c10345824d0d817d53b",
    "6-40-2-1-1-private-corner": "726d84293f7564492da90068455f0a4106968aec4e89c42f2f0bfaea6d978407",
}
_OLD_FIELDS = (
    "obstacle_bits", "covered_bits", "covered_by", "positions", "start_positions", "region_bits",
    "seen_bits", "known_covered_bits", "waypoints", "waypoint_reached", "known_reached", "time",
    "collisions", "overlap", "num_coverable",
)  # fmt: skip


def _digest(h, w, n, k, r, knowledge, start):
    env = GridCoverage(
        h, w, n, num_waypoints=k, view_radius=r, knowledge=knowledge, start=start, max_steps=15,
        moving_obstacles=0,
    )  # fmt: skip
    params = env.default_params
    keys = jax.random.split(jax.random.key(3), 4)
    obs, s = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(5), (25, 4, n), -1, 5)
    step = jax.jit(jax.vmap(env._step, in_axes=(None, 0, 0, None)))
    digest = hashlib.sha256()

    def add(obs, s):
        for name in _OLD_FIELDS:
            digest.update(np.asarray(getattr(s, name)).tobytes())
        for leaf in jax.tree.leaves(obs):
            digest.update(np.asarray(leaf).tobytes())

    add(obs, s)
    for a in actions:
        obs, s, reward, terminated, truncated, info = step(jax.random.key(0), s, a, params)
        add(obs, s)
        for x in (reward, terminated, truncated, *[info[key] for key in sorted(info)]):
            digest.update(np.asarray(x).tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("case", sorted(BEFORE_MOVERS))
def test_no_movers_is_the_env_before_movers_bit_for_bit(case):
    if jax.__version__ != "0.10.2":
        pytest.skip(f"digests made with jax 0.10.2; this is {jax.__version__} (random bits differ)")
    h, w, n, k, r, knowledge, start = case.split("-")
    got = _digest(int(h), int(w), int(n), int(k), int(r), knowledge, start)
    assert got == BEFORE_MOVERS[case]


# ---------------------------------------------------------------- map files with movers

PATROL_MAP = """
######
S....#
#.##.#
#M...#
######
patrol: 3,1 3,2 3,3 3,4 2,4 1,4 2,4 3,4 3,3 3,2
"""


def test_a_moving_map_places_its_movers_and_patrols_its_cycle():
    """The map file's ``M`` cell is the mover's start and its patrol line its cycle; agents
    start on ``S`` only; the mover walks the cycle step by step while nothing blocks it."""
    env = moving_map_env(PATROL_MAP, num_agents=1)
    assert (env.num_movers, env.mover_rule) == (1, "patrol")
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    assert state.positions.tolist() == [[1, 0]] and state.mover_positions.tolist() == [[3, 1]]
    cycle = [[3, 1], [3, 2], [3, 3], [3, 4], [2, 4], [1, 4], [2, 4], [3, 4], [3, 3], [3, 2]]
    for t in range(1, 6):  # the agent stays (up is a wall): the mover is never blocked
        _, state, *_ = env.step(jax.random.key(0), state, jnp.array([UP]), params)
        assert state.mover_positions.tolist() == [cycle[t]]
    random_map = PATROL_MAP.split("patrol")[0]
    walker = moving_map_env(random_map, num_agents=1)
    assert (walker.num_movers, walker.mover_rule) == (1, "random")


@pytest.mark.parametrize(
    "text, match",
    [
        (PATROL_MAP.replace("3,3 3,4 2,4", "3,3 2,3 2,4"), r"patrol 0 runs through an obstacle"),
        (PATROL_MAP.replace("patrol: 3,1", "patrol: 3,2 3,1"), r"patrol 0: cells \(3, 2\)"),
        (PATROL_MAP.split("patrol")[0] + "patrol: 3,2 3,3\n",
         r"begins at \(3, 2\), not at its mover's cell \(3, 1\)"),
        (PATROL_MAP + "patrol: 3,1 3,2\n", r"2 patrol lines for 1 mover cells 'M'"),
        (PATROL_MAP.replace("patrol: 3,1", "patrol: 3;1"), r"expected 'patrol: r,c r,c"),
    ],
)  # fmt: skip
def test_bad_moving_maps_are_refused_naming_the_cell(text, match):
    with pytest.raises(ValueError, match=match):
        moving_map_env(text)


def test_a_layout_is_refused_off_fixed_maps_and_on_a_start_cell():
    layout = MoverLayout(((1, 1),))
    with pytest.raises(ValueError, match="mover_layout needs fixed maps"):
        GridCoverage(5, 6, 1, mover_layout=layout)
    grid_map = from_ascii(CORRIDOR)
    with pytest.raises(ValueError, match=r"mover 0 starts on a start cell 'S' at \(1, 0\)"):
        GridCoverage(3, 5, 1, map_generator=FixedMaps(grid_map),
                     mover_layout=MoverLayout(((1, 0),)))  # fmt: skip
    with pytest.raises(ValueError, match=r"mover 0 starts on an obstacle at cell \(0, 0\)"):
        GridCoverage(3, 5, 1, map_generator=FixedMaps(grid_map),
                     mover_layout=MoverLayout(((0, 0),)))  # fmt: skip


def test_pictures_draw_movers_as_grey_squares_with_a_legend_entry():
    from jaxgen.env import render

    env = _corridor_env(1)
    _, state = env.reset(jax.random.key(0), env.default_params)
    state = _with_movers(state, [[1, 3]])
    fig = render.render(state, legend=True)
    ax = fig.axes[0]
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)

    def pixel(row, col):
        x, y = ax.transData.transform((col, row))  # the cell's centre
        return pixels[int(round(pixels.shape[0] - y)), int(round(x))]

    assert np.all(np.abs(pixel(1, 3) - 0.45 * 255) < 12)  # the mover's grey square
    assert np.all(pixel(1, 2) > 225)  # its free, uncovered neighbour stays white
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "moving obstacle" in labels
    _, static = GridCoverage(3, 5, 1, map_generator=FixedMaps(from_ascii(CORRIDOR))).reset(
        jax.random.key(0), env.default_params
    )
    static_fig = render.render(static, legend=True)
    assert "moving obstacle" not in [
        t.get_text() for t in static_fig.axes[0].get_legend().get_texts()
    ]
