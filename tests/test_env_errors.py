"""Bad input: clear ValueErrors naming the value and what is allowed."""

import jax
import jax.numpy as jnp
import pytest

from jaxgen.env import (
    AutoReset,
    FixedMaps,
    GridCoverage,
    GridMap,
    Maze,
    RandomObstacles,
    Rooms,
    from_ascii,
    make_generator,
)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(height=1, width=5, num_agents=1), "height must be >= 2, got 1"),
        (dict(height=5, width=0, num_agents=1), "width must be >= 2, got 0"),
        (dict(height=5, width=5, num_agents=0), r"num_agents must be in \[1, 25\], got 0"),
        (dict(height=5, width=5, num_agents=26), r"num_agents must be in \[1, 25\], got 26"),
        (dict(height=5, width=5, num_agents=1, view_radius=-1), "view_radius must be >= 0"),
        (dict(height=5, width=5, num_agents=1, max_steps=0), "max_steps must be >= 1, got 0"),
        (dict(height=5, width=5, num_agents=1, knowledge="telepathy"), "knowledge must be one of"),
        (dict(height=5, width=5, num_agents=1, start="middle"), "start must be one of"),
        (dict(height=5, width=5, num_agents=1, num_waypoints=-2), "num_waypoints must be in"),
        (dict(height=5, width=5, num_agents=1, obs_radius=0), "obs_radius must be >= 1"),
        (dict(height=5.0, width=5, num_agents=1), "height must be an integer"),
    ],
)
def test_constructor_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridCoverage(**kwargs)


def test_generator_shape_and_capacity_must_fit():
    with pytest.raises(ValueError, match="map_generator makes 6x6 maps, env is 5x5"):
        GridCoverage(5, 5, 1, map_generator=Maze(6, 6))
    with pytest.raises(ValueError, match=r"num_agents=8 exceeds the free cells .* \(7 for Maze\)"):
        GridCoverage(3, 3, 8, map_generator=Maze(3, 3))
    with pytest.raises(ValueError, match="for Rooms"):
        GridCoverage(5, 5, 24, map_generator=Rooms(5, 5, room_size=2))
    few = FixedMaps(from_ascii("S.#\n.##"))
    with pytest.raises(ValueError, match=r"\(1 for FixedMaps\)"):
        GridCoverage(2, 3, 2, map_generator=few)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("\n\n", "empty"),
        ("S..\n..", "ragged: row 1 has 2 cells, row 0 has 3"),
        ("S.x\n...", r"row 0 uses 'x'; allowed are '#', '.', 'S'"),
        ("...\n...", "no start cell 'S'"),
        ("S..", "height must be an integer >= 2, got 1"),
    ],
)
def test_ascii_parser_rejects_bad_maps(text, match):
    with pytest.raises(ValueError, match=match):
        from_ascii(text)


def test_too_few_start_cells_for_agents():
    grid_map = from_ascii("S...\n...S")
    env = GridCoverage(2, 4, 3)
    with pytest.raises(ValueError, match="map has 2 start cells 'S', fewer than num_agents=3"):
        env.reset_to(jax.random.key(0), grid_map, env.default_params)


def test_map_shape_must_match_env():
    env = GridCoverage(4, 4, 1)
    grid_map = from_ascii("S...\n....")
    with pytest.raises(ValueError, match=r"map must be 4x4 .* got \(2, 4\)"):
        env.reset_to(jax.random.key(0), grid_map, env.default_params)


def test_waypoints_must_fit():
    env = GridCoverage(4, 4, 1, num_waypoints=2)
    grid_map = GridMap(obstacles=jnp.zeros((4, 4), bool), starts=jnp.zeros((4, 4), bool))
    params = env.default_params
    with pytest.raises(ValueError, match=r"waypoints must have shape \(2, 2\), got \(1, 2\)"):
        env.reset_to(jax.random.key(0), grid_map, params, jnp.array([[0, 0]]))
    with pytest.raises(ValueError, match=r"waypoints \[\[4, 0\]\] lie outside the 4x4 grid"):
        env.reset_to(jax.random.key(0), grid_map, params, jnp.array([[0, 0], [4, 0]]))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("obstacle_density", 1.0, r"obstacle_density must be in \[0, 1\)"),
        ("obstacle_density", -0.1, r"obstacle_density must be in \[0, 1\)"),
        ("max_steps", 0, "max_steps must be >= 1"),
    ],
)
def test_params_out_of_range(field, value, match):
    env = GridCoverage(4, 4, 1)
    params = env.default_params.replace(**{field: value})
    with pytest.raises(ValueError, match=match):
        env.reset(jax.random.key(0), params)


def test_generator_arguments():
    with pytest.raises(
        ValueError, match="unknown map family 'caves'; allowed: random, maze, rooms"
    ):
        make_generator("caves", 5, 5)
    with pytest.raises(ValueError, match="room_size must be an integer >= 1, got 0"):
        Rooms(5, 5, room_size=0)
    with pytest.raises(ValueError, match=r"min_reachable_fraction must be in \[0, 1\], got 2"):
        RandomObstacles(5, 5, min_reachable_fraction=2)
    with pytest.raises(ValueError, match=r"maps must have shape \(N, H, W\)"):
        FixedMaps(GridMap(obstacles=jnp.zeros((5,), bool), starts=jnp.zeros((5,), bool)))


def test_pool_size_must_be_positive():
    env = GridCoverage(4, 4, 1)
    with pytest.raises(ValueError, match="pool size must be an integer >= 1, got 0"):
        AutoReset(env).make_pool(jax.random.key(0), env.default_params, 0)
