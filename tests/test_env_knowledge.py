"""Knowledge (private vs shared), observation contents, and the auto-reset wrapper."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import act, ascii_env, start

from jaxgen.env import AutoReset, GridCoverage, constants

U, D, L, R = constants.UP, constants.DOWN, constants.LEFT, constants.RIGHT
C = constants

# 5 x 7, two agents far apart at the bottom-left and bottom-right.
FIELD = """
.......
.......
..#....
.......
S.....S
"""


def test_initial_knowledge_is_own_view_only():
    env, params, _, state = start(FIELD, 2)
    assert np.asarray(state.positions).tolist() == [[4, 0], [4, 6]]
    seen = np.asarray(state.seen)
    expected0 = np.zeros((5, 7), bool)
    expected0[3:5, 0:2] = True  # 3x3 window clipped by the grid
    assert (seen[0] == expected0).all()
    assert seen[1].sum() == 4 and seen[1][3:5, 5:7].all()
    # Agent 0 knows its own cell is covered but not agent 1's start cell.
    assert bool(state.known_covered[0, 4, 0]) and not bool(state.known_covered[0, 4, 6])


def test_shared_knowledge_pools_views():
    env, params, _, state = start(FIELD, 2, knowledge="shared")
    seen = np.asarray(state.seen)
    assert (seen[0] == seen[1]).all() and seen[0].sum() == 8
    assert bool(state.known_covered[0, 4, 6])


def test_private_knowledge_remembers_stale_coverage():
    # Agent 0 sees (3, 2) uncovered, walks away; agent 1 covers it out of agent 0's view.
    env, params, _, state = start("S....\n.....\n....S", 2, view_radius=1)
    assert not bool(state.known_covered[0, 1, 1])
    _, state, *_ = act(env, state, params, [R, U])  # 0 -> (0,1); 1 (2,4) -> (1,4)
    assert bool(state.seen[0, 1, 1]) and not bool(state.known_covered[0, 1, 1])
    _, state, *_ = act(env, state, params, [L, L])  # 0 -> (0,0); 1 -> (1,3)
    _, state, *_ = act(env, state, params, [L, L])  # 0 blocked; 1 -> (1,2), out of 0's view
    # Agent 0 saw (1,2) uncovered at t=1; it is covered now, but agent 0 does not know it.
    assert bool(state.covered[1, 2]) and bool(state.seen[0, 1, 2])
    assert not bool(state.known_covered[0, 1, 2]) and bool(state.known_covered[1, 1, 2])
    _, state, *_ = act(env, state, params, [D, L])  # 0 -> (1,0); 1 -> (1,1) covers it in view of 0
    assert bool(state.covered[1, 1]) and bool(state.known_covered[0, 1, 1])
    assert not bool(state.known_covered[0, 1, 2])


def test_observation_window_channels():
    env, params, obs, state = start(FIELD, 2, obs_radius=2)
    grid = np.asarray(obs.grid[0])  # (5, 5, C), agent 0 at the window centre (2, 2)
    assert grid.shape == (5, 5, len(C.CHANNELS))
    # Below the agent and to its left is off-grid: obstacle channel, nothing else.
    assert grid[3:, :, C.CH_OBSTACLE].all() and grid[:, :2, C.CH_OBSTACLE].all()
    assert not grid[3:, :, C.CH_UNKNOWN].any()
    # The agent's own cell is known covered; its free neighbours known and uncovered.
    assert grid[2, 2, C.CH_COVERED] and not grid[2, 2, C.CH_UNKNOWN]
    assert not grid[1, 3, C.CH_COVERED] and not grid[1, 3, C.CH_UNKNOWN]
    # Two rows up is unknown.
    assert grid[0, 2, C.CH_UNKNOWN]
    assert not grid[..., C.CH_AGENT].any()  # agent 1 is out of view


def test_observation_sees_nearby_agent_and_masks_its_cell():
    env, params, obs, state = start(".....\nSS...", 2)
    mask = np.asarray(obs.action_mask)
    # Agent 0 at (1,0): up free, down/left off-grid, right occupied by agent 1 in view.
    assert mask[0].tolist() == [True, False, False, False]
    assert mask[1].tolist() == [True, False, False, True]
    r = env.obs_radius
    assert bool(obs.grid[0, r, r + 1, C.CH_AGENT]) and bool(obs.grid[1, r, r - 1, C.CH_AGENT])


def test_frontier_features_point_to_nearest_unknown():
    # A corridor: everything the agent knows is covered or a wall except towards the right.
    env, params, obs, state = start("#######\nS......\n#######", 1)
    steps = np.asarray(obs.features[0, :4])  # up, down, left, right
    assert steps.tolist() == [1.0, 1.0, 1.0, 0.0]
    assert float(obs.features[0, C.FEATURES.index("frontier_distance")]) == pytest.approx(
        1 / (3 + 7)
    )


def test_target_features_point_to_the_greedy_planners_cell_only():
    # Unknown cells at both ends, equally near: the frontier features mark both moves, the
    # target features only the move towards the first of them in row-major order (the left one).
    env, params, obs, state = start("#####\n..S..\n#####", 1)
    assert np.asarray(obs.features[0, C.FRONTIER_STEP]).tolist() == [1.0, 1.0, 0.0, 0.0]
    assert np.asarray(obs.target[0]).tolist() == [1.0, 1.0, 0.0, 1.0]
    # Nothing left to cover: no target, every move reads 1.
    env, params, obs, state = start("###\n#S#\n###", 1)
    assert np.asarray(obs.target[0]).tolist() == [1.0, 1.0, 1.0, 1.0]


def planner_episodes(env, policy, seed, steps=60, episodes=8):
    """(actions, obs.target, obs.split, whether each agent senses another) at every step of
    ``episodes`` episodes of ``policy``, as numpy arrays with leading (episode, step) axes."""
    params = env.default_params

    def episode(key):
        obs, state = env.reset(key, params)
        pstate = policy.init(key, env.agent_knowledge(state))

        def step(carry, k):
            obs, state, pstate = carry
            knowledge = env.agent_knowledge(state)
            actions, pstate = policy.act(k, knowledge, obs, pstate)
            trace = (actions, obs.target, obs.split, jnp.any(knowledge.sees_agent, axis=1))
            obs, state, *_ = env.step(k, state, actions, params)
            return (obs, state, pstate), trace

        _, trace = jax.lax.scan(step, (obs, state, pstate), jax.random.split(key, steps))
        return trace

    keys = jax.random.split(jax.random.key(seed), episodes)
    return tuple(map(np.asarray, jax.jit(jax.vmap(episode))(keys)))


def test_target_features_give_the_greedy_planners_move_when_alone():
    """Following ``Observation.target`` (ties by action order) is exactly greedy's move at
    n = 1, at every step of greedy episodes on paper-family maps."""
    from jaxgen.baselines import greedy_frontier

    env = GridCoverage(10, 10, 1, view_radius=1)
    actions, target, _, _ = planner_episodes(env, greedy_frontier(env, unstick_prob=0.0), 3)
    actions, target = actions[..., 0], target[..., 0, :]
    has_target = target.min(axis=-1) == 0.0
    assert has_target.mean() > 0.5  # most steps still have a cell to go to
    assert (np.argmin(target, axis=-1)[has_target] == actions[has_target]).all()


def test_split_features_give_greedy_splits_move_when_no_other_agent_is_in_view():
    """Following ``Observation.split`` (ties by action order) is exactly ``greedy_split``'s move
    for every agent at every step where it senses no other agent (then greedy_split plans as if
    alone), in greedy_split episodes of 3 agents on paper-family maps."""
    from jaxgen.baselines import greedy_split

    env = GridCoverage(10, 10, 3, view_radius=1)
    params = env.default_params
    actions, _, split, sees = planner_episodes(env, greedy_split(env, unstick_prob=0.0), 4)
    alone = (split.min(axis=-1) == 0.0) & ~sees  # a target and no other agent in view
    assert alone.mean() > 0.3
    assert (np.argmin(split, axis=-1)[alone] == actions[alone]).all()
    # The split target is not the plain nearest one for every agent: it carries the split.
    obs, _ = env.reset(jax.random.key(0), params)
    assert not np.array_equal(np.asarray(obs.split), np.asarray(obs.target))


def test_waypoint_features_and_channel():
    env, grid_map = ascii_env("S....\n.....\n.....", 1, num_waypoints=1)
    params = env.default_params
    obs, state = env.reset_to(jax.random.key(0), grid_map, params, jnp.array([[0, 3]]))
    feats = np.asarray(obs.features[0])
    # From (0,0) the waypoint (0,3) is reached by going right; down is 2 steps longer.
    assert feats[4:8].tolist() == [1.0, 1.0, 1.0, 0.0]
    r = env.obs_radius
    assert bool(obs.grid[0, r, r + 3, C.CH_WAYPOINT])
    for _ in range(3):
        obs, state, reward, *_ = act(env, state, params, [R])
    assert bool(state.waypoint_reached[0]) and bool(state.known_reached[0, 0])
    assert not bool(obs.grid[0, r, r, C.CH_WAYPOINT])
    assert float(obs.features[0, C.FEATURES.index("waypoint_distance")]) == 1.0


def test_waypoint_on_obstacle_is_dropped_once_sensed():
    env, grid_map = ascii_env("S.#..\n.....", 1, num_waypoints=1)
    params = env.default_params
    obs, state = env.reset_to(jax.random.key(0), grid_map, params, jnp.array([[0, 2]]))
    assert not bool(state.known_reached[0, 0])  # not in view yet
    obs, state, *_ = act(env, state, params, [R])
    assert bool(state.known_reached[0, 0]) and not bool(state.waypoint_reached[0])


def test_autoreset_restarts_from_pool_and_keeps_final_observation():
    env, grid_map = ascii_env("S.\n..", 1, max_steps=50)
    params = env.default_params
    auto = AutoReset(env)
    maps = jax.tree.map(lambda x: jnp.stack([x, x]), grid_map)
    pool = auto.make_pool(jax.random.key(1), params, 2, maps=maps)
    obs, state = auto.reset(jax.random.key(2), params, pool)
    for a in [R, D]:
        obs, state, reward, terminated, truncated, info = auto.step(
            jax.random.key(3), state, jnp.array([a]), params, pool
        )
    obs, state, reward, terminated, truncated, info = auto.step(
        jax.random.key(4), state, jnp.array([L]), params, pool
    )
    assert bool(terminated) and not bool(truncated)
    assert float(info["coverage"]) == 1.0
    # New episode from the pool: back at the start, time 0, only the start covered.
    assert int(state.time) == 0 and np.asarray(state.positions).tolist() == [[0, 0]]
    assert int(jnp.sum(state.covered)) == 1
    final = info["final_observation"]
    assert not np.array_equal(np.asarray(final.features), np.asarray(obs.features))


def test_autoreset_truncation_is_not_termination():
    env, grid_map = ascii_env("S...\n....", 1, max_steps=2)
    params = env.default_params
    auto = AutoReset(env)
    pool = auto.make_pool(
        jax.random.key(1), params, 1, maps=jax.tree.map(lambda x: x[None], grid_map)
    )
    _, state = auto.reset(jax.random.key(2), params, pool)
    _, state, _, terminated, truncated, _ = auto.step(
        jax.random.key(3), state, jnp.array([R]), params, pool
    )
    assert not bool(truncated)
    _, state, _, terminated, truncated, info = auto.step(
        jax.random.key(3), state, jnp.array([R]), params, pool
    )
    assert bool(truncated) and not bool(terminated) and int(state.time) == 0
    assert float(info["coverage"]) == pytest.approx(3 / 8)


@pytest.mark.parametrize("knowledge", ["private", "shared"])
def test_sees_agent_matches_the_view_masks(knowledge):
    env, params, _, state = start(".......\n.......\n.......\nSS..S.S", 4, knowledge=knowledge)
    for actions in ([U, U, L, U], [R, U, U, L], [U, R, L, D]):
        _, state, *_ = act(env, state, params, actions)
        pos = np.asarray(state.positions)
        in_view = np.asarray(env._in_view(state.positions))  # (n, H, W)
        expected = in_view[:, pos[:, 0], pos[:, 1]] & ~np.eye(4, dtype=bool)
        assert (np.asarray(env.agent_knowledge(state).sees_agent) == expected).all()


# 6 x 7: two agents at the bottom-left; most of the map is unsensed for the first steps.
SIX_BY_SEVEN = """
.......
...#...
.#...#.
.......
..#....
SS.....
"""


@pytest.mark.parametrize("knowledge, view_radius", [("private", 1), ("shared", 0)])
def test_observation_ignores_unseen_cells(knowledge, view_radius):
    """Flip one cell of the true map that no agent has sensed (obstacle <-> free, covered <->
    uncovered): every agent's observation and knowledge stay bit-equal. Flipping a sensed cell
    changes them (so the comparison can fail)."""
    env, params, _, state = start(
        SIX_BY_SEVEN, 2, knowledge=knowledge, view_radius=view_radius, num_waypoints=2
    )
    for actions in ([U, R], [R, U], [U, U]):
        _, state, *_ = act(env, state, params, actions)
    seen = np.asarray(state.seen).any(axis=0)
    rows, cols = np.nonzero(~seen)
    assert 10 < rows.size < 42  # some cells sensed, many not

    def flipped(row, col):
        cell = jnp.zeros(seen.shape, bool).at[row, col].set(True)
        return state.replace(obstacles=state.obstacles ^ cell, covered=state.covered ^ cell)

    def view(s):
        return env.observe(s, params), env.agent_knowledge(s)

    views = jax.jit(jax.vmap(lambda r, c: view(flipped(r, c))))  # one flipped cell each
    expected = jax.tree.map(np.asarray, view(state))
    changed = np.zeros(rows.size, bool)
    for leaf, got in zip(
        jax.tree.leaves(expected), jax.tree.leaves(views(rows, cols)), strict=True
    ):
        changed |= np.any((np.asarray(got) != leaf[None]).reshape(rows.size, -1), axis=1)
    assert not changed.any(), np.argwhere(~seen)[changed].tolist()
    # A cell agent 0 has sensed (not an agent's cell), flipped: agent 0's observation changes.
    occupied = {tuple(p) for p in np.asarray(state.positions).tolist()}
    row, col = next(
        (r, c) for r, c in np.argwhere(np.asarray(state.seen[0])).tolist() if (r, c) not in occupied
    )
    obs_sensed, _ = view(flipped(row, col))
    assert not np.array_equal(np.asarray(obs_sensed.grid[0]), np.asarray(expected[0].grid[0]))


def _window_reference(env, state, sees):
    """numpy: every agent's egocentric window and action mask from the state's boolean views."""
    r, h, w = env.obs_radius, env.height, env.width
    pos, wps = np.asarray(state.positions), np.asarray(state.waypoints)
    obstacles, seen = np.asarray(state.obstacles), np.asarray(state.seen)
    known_cov, reached = np.asarray(state.known_covered), np.asarray(state.known_reached)
    side = 2 * r + 1
    windows = np.zeros((env.num_agents, side, side, len(C.CHANNELS)), bool)
    for i in range(env.num_agents):
        for a in range(side):
            for b in range(side):
                rr, cc = pos[i, 0] - r + a, pos[i, 1] - r + b
                if not (0 <= rr < h and 0 <= cc < w):
                    windows[i, a, b, C.CH_OBSTACLE] = True
                    continue
                known_obstacle = seen[i, rr, cc] and obstacles[rr, cc]
                windows[i, a, b] = [
                    known_obstacle,
                    known_cov[i, rr, cc] and seen[i, rr, cc],
                    not seen[i, rr, cc],
                    any(sees[i, j] and tuple(pos[j]) == (rr, cc) for j in range(env.num_agents)),
                    not known_obstacle
                    and any(
                        not reached[i, k] and tuple(wps[k]) == (rr, cc) for k in range(len(wps))
                    ),
                ]
    nbr = windows[:, r + C.MOVES[:, 0], r + C.MOVES[:, 1]]  # (n, 4, C)
    return windows, ~nbr[..., C.CH_OBSTACLE] & ~nbr[..., C.CH_AGENT]


@pytest.mark.parametrize(
    ("height", "width", "agents", "radius"),
    [(5, 7, 3, 2), (6, 33, 2, 4), (3, 5, 2, 16)],
)
def test_window_and_action_mask_match_a_numpy_reference(height, width, agents, radius):
    """Every channel of every cell of the egocentric window, and the action mask, are what the
    state's boolean views say: off-grid cells, a grid wider than one packed word (33 columns),
    a window much wider than the grid (side 33 on 3 x 5), 3 agents and 3 waypoints."""
    env = GridCoverage(height, width, agents, num_waypoints=3, obs_radius=radius, view_radius=2)
    params = env.default_params
    obs, state = env.reset(jax.random.key(height * width + radius), params)
    rng = np.random.default_rng(radius)
    for t in range(8):
        sees = np.asarray(env._sees_agent(state.positions))
        windows, mask = _window_reference(env, state, sees)
        assert (np.asarray(obs.grid) == windows).all(), t
        assert (np.asarray(obs.action_mask) == mask).all(), t
        actions = rng.integers(0, 4, agents).astype(np.int32)
        obs, state, *_ = env.step(jax.random.key(t), state, actions, params)
