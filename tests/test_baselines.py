"""Baseline controllers on hand-built maps with known answers."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MAZE_LIKE, ROOM_WITH_PILLAR

from jaxgen.baselines import (
    assign_waypoints,
    greedy_frontier,
    make_rollout,
    random_walk,
    waypoint_follower,
    waypoints_only,
)
from jaxgen.env import FixedMaps, GridCoverage, constants, from_ascii
from jaxgen.testing import check_policy

CORRIDOR = """
S........
"""

# Two rooms joined at the bottom-left: agents must split to finish quickly.
SPLIT = """
.....#.....
.....#.....
.....#.....
SS.........
"""


def _pad(text):  # 1-row maps are too small for the env: add a wall row
    lines = text.strip().splitlines()
    return text if len(lines) > 1 else text.strip() + "\n" + "#" * len(lines[0])


@functools.cache
def _runner(text, num_agents, knowledge, steps, policy_name, num_waypoints=0):
    grid_map = from_ascii(_pad(text))
    # Protocol start cells (nearest the bottom-left corner): every map here has its S there.
    grid_map = grid_map.replace(starts=jnp.zeros_like(grid_map.starts))
    h, w = grid_map.obstacles.shape
    env = GridCoverage(
        h,
        w,
        num_agents,
        num_waypoints=num_waypoints,
        knowledge=knowledge,
        map_generator=FixedMaps(grid_map),
    )
    policy = {
        "greedy": greedy_frontier,
        "follower": waypoint_follower,
        "waypoints_only": waypoints_only,
        "random": lambda env: random_walk(),
    }[policy_name](env)
    rollout = jax.jit(make_rollout(env, policy, steps))
    return env, grid_map, rollout


def run(text, num_agents, policy="greedy", knowledge="private", steps=200, key=0, waypoints=None):
    k = 0 if waypoints is None else len(waypoints)
    env, grid_map, rollout = _runner(text, num_agents, knowledge, steps, policy, k)
    wp = None if waypoints is None else jnp.asarray(waypoints, jnp.int32).reshape(-1, 2)
    init, final, trace = rollout(jax.random.key(key), grid_map, env.default_params, wp)
    return env, init, final, jax.device_get(trace)


def steps_to_full(trace):
    full = np.flatnonzero(np.asarray(trace.coverage) >= 1.0)
    return int(full[0]) + 1 if full.size else None


def test_greedy_sweeps_a_corridor_optimally():
    env, init, final, trace = run(CORRIDOR, 1, steps=20)
    assert steps_to_full(trace) == 8  # 9 cells, start covered: 8 moves, no waste
    assert int(trace.collisions.sum()) == 0


@pytest.mark.parametrize("knowledge", ["private", "shared"])
@pytest.mark.parametrize("text", [CORRIDOR, ROOM_WITH_PILLAR, SPLIT, MAZE_LIKE])
@pytest.mark.parametrize("num_agents", [1, 2])
def test_greedy_reaches_full_coverage_on_connected_maps(text, num_agents, knowledge):
    for seed in range(3):
        env, init, final, trace = run(text, num_agents, knowledge=knowledge, steps=150, key=seed)
        assert float(trace.coverage[-1]) == 1.0, (text, num_agents, knowledge, seed)


def test_room_with_pillar_single_agent_is_near_optimal():
    env, init, final, trace = run(ROOM_WITH_PILLAR, 1, steps=100)
    free = int(init.num_coverable)  # 36 cells
    # A lawn-mower path needs F - 1 = 35 moves; greedy nearest-frontier may revisit a few cells.
    assert free == 36 and steps_to_full(trace) <= 45


def test_two_agents_split_the_rooms_faster_than_one():
    _, _, _, one = run(SPLIT, 1, knowledge="shared", steps=120)
    _, _, _, two = run(SPLIT, 2, knowledge="shared", steps=120)
    assert steps_to_full(two) < 0.75 * steps_to_full(one)


def test_shared_knowledge_agents_do_not_chase_one_cell():
    # In a corridor two agents with a shared map go to different frontier cells at once.
    text = "SS.......\n#########"
    env, init, final, trace = run(text, 2, knowledge="shared", steps=30)
    assert steps_to_full(trace) <= 8


def test_greedy_beats_random_walk():
    text = ROOM_WITH_PILLAR
    greedy = [float(run(text, 2, steps=40, key=s)[3].coverage[-1]) for s in range(3)]
    rand = [float(run(text, 2, "random", steps=40, key=s)[3].coverage[-1]) for s in range(3)]
    assert min(greedy) > max(rand)


def test_follower_visits_its_waypoints_first_in_order():
    # One agent at (5, 0), waypoints (0, 6) and (0, 0): its tour is nearest-first, so it goes
    # straight up to (0, 0) (5 moves), then along the top row to (0, 6) (6 more), sweeping later.
    env, init, final, trace = run(
        ROOM_WITH_PILLAR, 1, "follower", steps=100, waypoints=[[0, 6], [0, 0]]
    )
    reached = np.flatnonzero(np.asarray(trace.waypoints_reached))
    assert reached.tolist() == [4, 10]  # trace index t = after step t + 1
    assert bool(final.waypoint_reached.all()) and float(trace.coverage[-1]) == 1.0


def test_waypoints_only_stops_after_its_last_waypoint():
    # The follower's tour of the test above, (0, 0) at t = 4 and (0, 6) at t = 10, then the
    # agent stops: no cell is covered after its last waypoint, and it stays within one step of
    # (0, 6) (a stopped agent bumps the wall above it: a blocked move every step).
    env, init, final, trace = run(
        ROOM_WITH_PILLAR, 1, "waypoints_only", steps=60, waypoints=[[0, 6], [0, 0]]
    )
    reached = np.flatnonzero(np.asarray(trace.waypoints_reached))
    assert reached.tolist() == [4, 10]
    coverage = np.asarray(trace.coverage)
    assert np.all(coverage[10:] == coverage[10]) and coverage[10] < 1.0
    assert int(init.num_coverable) * float(coverage[10]) == pytest.approx(12)  # 1 + 5 + 6 cells
    assert np.asarray(final.positions).tolist() == [[0, 6]]
    assert np.all(np.asarray(trace.collisions)[11:] == 1)


def test_waypoints_only_without_waypoints_does_not_move_onto_new_cells():
    # No waypoint at all: the agent stops at t = 0; in a corridor it bumps the wall.
    env, init, final, trace = run(CORRIDOR, 1, "waypoints_only", steps=10, waypoints=[])
    assert np.all(np.asarray(trace.coverage) == np.asarray(trace.coverage)[0])


def test_follower_skips_a_waypoint_on_an_obstacle():
    env, init, final, trace = run(
        ROOM_WITH_PILLAR, 1, "follower", steps=100, waypoints=[[2, 3], [0, 6]]
    )
    assert not bool(final.waypoint_reached[0]) and bool(final.waypoint_reached[1])
    assert float(trace.coverage[-1]) == 1.0


def test_balanced_waypoint_assignment():
    positions = jnp.array([[9, 0], [9, 9]], jnp.int32)
    waypoints = jnp.array([[8, 0], [0, 9], [0, 0], [8, 9]], jnp.int32)
    agent, order = assign_waypoints(positions, waypoints)
    # Each agent gets 2; agent 0 takes the left column, agent 1 the right one, nearest first.
    assert np.asarray(agent).tolist() == [0, 1, 0, 1]
    assert np.asarray(order).tolist() == [0, 1, 1, 0]


def test_planners_only_read_knowledge():
    # Same knowledge, different true maps beyond the view: the first action must be identical.
    a = "S....\n.....\n....."
    b = "S....\n.....\n..###"
    env_a, init_a, _, _ = run(a, 1, steps=1)
    policy = greedy_frontier(env_a)
    for text in (a, b):
        grid_map = _runner(text, 1, "private", 1, "greedy")[1]
        obs, state = env_a.reset_to(jax.random.key(0), grid_map, env_a.default_params)
        knowledge = env_a.agent_knowledge(state)
        pstate = policy.init(jax.random.key(1), knowledge)
        actions, _ = jax.jit(policy.act)(jax.random.key(2), knowledge, obs, pstate)
        assert int(actions[0]) in (constants.UP, constants.RIGHT)
        if text == a:
            first = int(actions[0])
        else:
            assert int(actions[0]) == first


# 6 x 7, two agents at the bottom-left: most cells stay unsensed for the first steps.
CHECK_MAP = """
.......
...#...
.#...#.
.......
..#....
SS.....
"""


@pytest.mark.parametrize(
    "policy_name, knowledge, view_radius",
    [("random", "private", 1), ("greedy", "shared", 0), ("waypoints_only", "private", 1)],
)
def test_baselines_pass_check_policy(policy_name, knowledge, view_radius):
    # int32[n] in [0, 4), jit/vmap, same key same actions, blind to unsensed cells, one trace.
    # (The waypoint follower is checked in test_ga, with a GA plan.)
    grid_map = from_ascii(CHECK_MAP)
    k = 3 if policy_name == "waypoints_only" else 0
    env = GridCoverage(
        6, 7, 2, num_waypoints=k, knowledge=knowledge, view_radius=view_radius,
        map_generator=FixedMaps(grid_map),
    )  # fmt: skip
    policy = {"random": lambda env: random_walk(), "greedy": greedy_frontier,
              "waypoints_only": waypoints_only}[policy_name](env)  # fmt: skip
    check_policy(env, policy, grid_map)
