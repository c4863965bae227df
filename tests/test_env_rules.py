"""Hand-built ASCII maps with hand-computed outcomes for every move, collision and reward rule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import act, ascii_env, start

from jaxgen.env import GridCoverage, GridMap, constants, coverage, from_ascii

U, D, L, R = constants.UP, constants.DOWN, constants.LEFT, constants.RIGHT


def positions(state):
    return np.asarray(state.positions).tolist()


def test_start_cells_nearest_corner_ties_row_major():
    grid_map = GridMap(obstacles=jnp.zeros((4, 5), bool), starts=jnp.zeros((4, 5), bool))
    env = GridCoverage(4, 5, 4)
    _, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    # Corner (3, 0); distance 1: (2, 0), (3, 1); distance 2: (1, 0) first in row-major order.
    assert positions(state) == [[3, 0], [2, 0], [3, 1], [1, 0]]
    assert bool(jnp.all(state.covered[3, :2])) and bool(state.covered[2, 0])
    assert int(jnp.sum(state.covered)) == 4


def test_start_cells_use_bfs_distance_around_obstacles():
    # (0, 0) is 2 cells from the corner as the crow flies but 6 moves away by BFS.
    grid_map = from_ascii("...\n##.\n..S")
    plain = GridMap(obstacles=grid_map.obstacles, starts=jnp.zeros_like(grid_map.starts))
    env = GridCoverage(3, 3, 4)
    _, state = env.reset_to(jax.random.key(0), plain, env.default_params)
    assert positions(state) == [[2, 0], [2, 1], [2, 2], [1, 2]]


def test_marked_start_cells_are_used():
    env, _, _, state = start("S....\n.....\n....S", 2)
    # Only the S cells; (0, 0) is 2 moves from the corner (2, 0), (2, 4) is 4 moves.
    assert positions(state) == [[0, 0], [2, 4]]


def test_unreachable_cells_become_obstacles():
    text = """
    ..#..
    ..#..
    S.#..
    """
    env, _, _, state = start(text, 1)
    assert int(state.num_coverable) == 6
    assert bool(jnp.all(state.obstacles[:, 2:]))
    assert float(coverage(state)) == pytest.approx(1 / 6)


def test_edge_and_obstacle_block_and_count_collisions():
    env, params, _, state = start("...\n.#.\nS..", 1)
    _, state, reward, *_ = act(env, state, params, [L])  # off the grid
    assert positions(state) == [[2, 0]] and int(state.collisions[0]) == 1
    _, state, *_ = act(env, state, params, [D])  # off the grid
    assert int(state.collisions[0]) == 2
    _, state, *_ = act(env, state, params, [R])  # free
    assert positions(state) == [[2, 1]] and int(state.collisions[0]) == 2
    _, state, *_ = act(env, state, params, [U])  # obstacle
    assert positions(state) == [[2, 1]] and int(state.collisions[0]) == 3
    p = params
    assert float(reward[0]) == pytest.approx(-p.collision_penalty - p.revisit_penalty)


def test_vertex_conflict_lower_index_wins():
    # Agents 0 (2,0) and 1 (2,2) both propose (2,1).
    env, params, _, state = start("...\n...\nS.S", 2)
    assert positions(state) == [[2, 0], [2, 2]]
    _, state, reward, *_ = act(env, state, params, [R, L])
    assert positions(state) == [[2, 1], [2, 2]]
    assert np.asarray(state.collisions).tolist() == [0, 1]
    assert float(reward[0]) == pytest.approx(params.coverage_reward)
    assert float(reward[1]) == pytest.approx(-params.collision_penalty - params.revisit_penalty)


def test_vertex_conflict_blocks_even_if_winner_is_blocked():
    # Agent 0 (2,0) and agent 2 (2,2) propose (2,1), which agent 1 occupies and does not leave
    # (it moves down off the grid). All three stay.
    env, params, _, state = start("...\n...\nSSS", 3)
    assert positions(state) == [[2, 0], [2, 1], [2, 2]]
    _, state, *_ = act(env, state, params, [R, D, L])
    assert positions(state) == [[2, 0], [2, 1], [2, 2]]
    assert np.asarray(state.collisions).tolist() == [1, 1, 1]


def test_swap_blocks_both():
    env, params, _, state = start("...\n...\nSS.", 2)
    _, state, *_ = act(env, state, params, [R, L])
    assert positions(state) == [[2, 0], [2, 1]]
    assert np.asarray(state.collisions).tolist() == [1, 1]


def test_chain_moves_in_line():
    env, params, _, state = start("....\nSSS.", 3)
    assert positions(state) == [[1, 0], [1, 1], [1, 2]]
    # Everyone moves right: the head enters a free cell, the others follow into vacated cells.
    _, state, reward, *_ = act(env, state, params, [R, R, R])
    assert positions(state) == [[1, 1], [1, 2], [1, 3]]
    assert np.asarray(state.collisions).tolist() == [0, 0, 0]
    # Only the head covered a new cell; followers step onto covered cells.
    new, revisit = params.coverage_reward, -params.revisit_penalty
    assert np.allclose(np.asarray(reward), [revisit, revisit, new])


def test_chain_blocked_at_head_blocks_everyone():
    env, params, _, state = start("...#\nSSS.", 3)
    _, state, *_ = act(env, state, params, [R, R, U])  # head (1,2) goes up... into free (0,2)
    assert positions(state) == [[1, 1], [1, 2], [0, 2]]
    env, params, _, state = start("..#\nSSS", 3)
    _, state, *_ = act(env, state, params, [R, R, R])  # head hits the edge
    assert positions(state) == [[1, 0], [1, 1], [1, 2]]
    assert np.asarray(state.collisions).tolist() == [1, 1, 1]


def test_rotation_of_four_agents_moves():
    # A 2x2 block rotating clockwise: no swap, every target is vacated.
    env, params, _, state = start("SS\nSS", 4)
    pos = positions(state)  # nearest the corner first: (1,0), (0,0), (1,1), (0,1)
    assert pos == [[1, 0], [0, 0], [1, 1], [0, 1]]
    # clockwise: (1,0)->(0,0) up, (0,0)->(0,1) right, (1,1)->(1,0) left, (0,1)->(1,1) down
    _, state, *_ = act(env, state, params, [U, R, L, D])
    assert positions(state) == [[0, 0], [0, 1], [1, 0], [1, 1]]
    assert int(jnp.sum(state.collisions)) == 0


def test_waypoint_reward_and_termination():
    env, grid_map = ascii_env("S..\n###", 1, num_waypoints=2)
    params = env.default_params
    waypoints = jnp.array([[0, 1], [0, 1]], jnp.int32)  # two waypoints on the same cell
    _, state = env.reset_to(jax.random.key(0), grid_map, params, waypoints)
    assert int(state.num_coverable) == 3
    _, state, reward, terminated, truncated, info = act(env, state, params, [R])
    assert float(reward[0]) == pytest.approx(2 * params.waypoint_reward + params.coverage_reward)
    assert np.asarray(state.waypoint_reached).tolist() == [True, True]
    assert not bool(terminated) and not bool(truncated)
    _, state, reward, terminated, truncated, info = act(env, state, params, [R])
    assert float(reward[0]) == pytest.approx(params.coverage_reward)
    assert bool(terminated) and not bool(truncated)
    assert float(info["coverage"]) == 1.0


def test_truncation_at_max_steps_and_step_cost():
    env, grid_map = ascii_env("S....\n#####", 1, max_steps=2)
    params = env.default_params.replace(step_cost=0.25)
    _, state = env.reset_to(jax.random.key(0), grid_map, params)
    _, state, reward, terminated, truncated, _ = act(env, state, params, [R])
    assert not bool(truncated)
    assert float(reward[0]) == pytest.approx(params.coverage_reward - 0.25)
    _, state, _, terminated, truncated, _ = act(env, state, params, [R])
    assert bool(truncated) and not bool(terminated) and int(state.time) == 2


def test_overlap_counts_steps_ending_on_covered_cells():
    env, params, _, state = start("S..\n###", 1)
    for a in [R, L, L, R, R]:  # new, old, blocked (old), old, new
        _, state, *_ = act(env, state, params, [a])
    assert int(state.overlap[0]) == 3 and int(state.collisions[0]) == 1
    assert float(coverage(state)) == 1.0


def test_covered_by_records_first_agent():
    env, params, _, state = start("...\nSS.", 2)
    _, state, *_ = act(env, state, params, [U, R])
    assert int(state.covered_by[0, 0]) == 0 and int(state.covered_by[1, 2]) == 1
    assert int(state.covered_by[1, 0]) == 0 and int(state.covered_by[0, 2]) == -1


def test_out_of_range_actions_raise_outside_jit_and_block_inside():
    env, params, _, state = start("...\nSS.", 2)
    with pytest.raises(ValueError, match="actions must be in 0..3"):
        env.step(jax.random.key(0), state, jnp.array([0, 7]), params)
    with pytest.raises(ValueError, match="shape"):
        env.step(jax.random.key(0), state, jnp.array([0, 1, 2]), params)
    _, jitted, *_ = jax.jit(env.step)(jax.random.key(0), state, jnp.array([U, 7]), params)
    assert positions(jitted) == [[0, 0], [1, 1]]
    assert np.asarray(jitted.collisions).tolist() == [0, 1]
