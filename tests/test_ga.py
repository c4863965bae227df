"""The genetic algorithm (jaxgen.ga): operators, fitness, elitism, optimum finding, determinism."""

import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgen.baselines import random_walk, waypoint_follower
from jaxgen.env import FixedMaps, GridCoverage, GridMap, from_ascii
from jaxgen.ga import (
    FitnessFn,
    GAConfig,
    crossover,
    diversity,
    evolve,
    init_individual,
    make_fitness,
    make_geometric_fitness,
    make_rollout_fitness,
    mutate,
    repair,
    tournament_select,
)
from jaxgen.testing import check_policy

H, W = 5, 7
# 5x7 with holes: 25 free cells. Row 0 is the top.
HOLES = """
.#.....
.#.##..
.#...#.
...#.#.
##....S
"""
FREE = ~np.asarray(from_ascii(HOLES).obstacles)
NUM_KEYS = 256


def assert_valid(individuals: np.ndarray, free: np.ndarray) -> None:
    """Every individual (int[..., k, 2]): in bounds, on free cells, k distinct cells."""
    ind = np.asarray(individuals).reshape(-1, individuals.shape[-2], 2)
    h, w = free.shape
    assert ind.dtype == np.int32
    assert np.all((ind[..., 0] >= 0) & (ind[..., 0] < h) & (ind[..., 1] >= 0) & (ind[..., 1] < w))
    assert np.all(free[ind[..., 0], ind[..., 1]])
    flat = ind[..., 0] * w + ind[..., 1]
    assert all(len(set(row.tolist())) == ind.shape[1] for row in flat)


def keys(seed: int, count: int = NUM_KEYS) -> jax.Array:
    return jax.random.split(jax.random.key(seed), count)


# ---------------------------------------------------------------------- operators


@pytest.mark.parametrize("free", [FREE, np.ones((H, W), bool)], ids=["holes", "empty"])
def test_init_individual_distinct_free_and_uniform(free):
    k = 5
    pop = jax.jit(jax.vmap(init_individual, in_axes=(0, None, None)), static_argnums=2)(
        keys(0), jnp.asarray(free), k
    )
    assert pop.shape == (NUM_KEYS, k, 2)
    assert_valid(pop, free)
    cells, counts = np.unique(np.asarray(pop[..., 0] * W + pop[..., 1]), return_counts=True)
    assert len(cells) == free.sum()  # every free cell is drawn (expected ~55 times each)
    assert counts.min() > 0.4 * NUM_KEYS * k / free.sum()


def test_repair_fixes_garbage_and_keeps_valid_individuals():
    k = 8
    key_rows, key_cols = jax.random.split(jax.random.key(1))
    # Out of bounds, on obstacles, and crowded into a few cells (many duplicates).
    garbage = jnp.stack(
        [
            jax.random.randint(key_rows, (NUM_KEYS, k), -3, H + 3),
            jax.random.randint(key_cols, (NUM_KEYS, k), -3, 3),
        ],
        axis=-1,
    ).astype(jnp.int32)
    repair_all = jax.jit(jax.vmap(repair, in_axes=(0, 0, None)))
    fixed = repair_all(keys(2), garbage, jnp.asarray(FREE))
    assert_valid(fixed, FREE)
    again = repair_all(keys(3), fixed, jnp.asarray(FREE))
    np.testing.assert_array_equal(again, fixed)  # a valid individual is left alone


def test_repair_moves_an_obstacle_waypoint_to_the_nearest_free_cell():
    # (1, 3) is an obstacle; its free 4-neighbours (0, 3), (2, 3), (1, 2) are the nearest cells.
    ind = jnp.array([[1, 3], [4, 6]], jnp.int32)
    fixed = np.asarray(jax.vmap(repair, in_axes=(0, None, None))(keys(4, 64), ind, FREE))
    assert {tuple(c) for c in fixed[:, 0]} == {(0, 3), (2, 3), (1, 2)}
    assert np.all(fixed[:, 1] == [4, 6])


def test_crossover_takes_each_waypoint_from_a_parent():
    a = jnp.array([[0, 0], [0, 2], [0, 4], [0, 6]], jnp.int32)
    b = jnp.array([[4, 0], [4, 2], [4, 4], [4, 6]], jnp.int32)
    cross = jax.jit(jax.vmap(crossover, in_axes=(0, None, None, None)))
    np.testing.assert_array_equal(cross(keys(5, 8), a, b, 0.0)[0], a)
    np.testing.assert_array_equal(cross(keys(5, 8), a, b, 1.0)[0], b)
    child = np.asarray(cross(keys(6), a, b, 0.5))
    from_b = child[..., 0] == 4
    assert np.all((child == np.asarray(a)) | (child == np.asarray(b)))
    assert 0.4 < from_b.mean() < 0.6


def test_mutate_respects_rate_radius_and_bounds():
    ind = jnp.array([[0, 0], [2, 3], [4, 6], [0, 6]], jnp.int32)
    free = jnp.asarray(FREE)

    def run(rate, radius, resample):
        fn = jax.vmap(mutate, in_axes=(0, None, None, None, None, None))
        return np.asarray(jax.jit(fn, static_argnums=3)(keys(7), ind, rate, radius, free, resample))

    np.testing.assert_array_equal(run(0.0, 2, 0.5), np.broadcast_to(ind, (NUM_KEYS, 4, 2)))
    local = run(1.0, 2, 0.0)
    step = np.abs(local - np.asarray(ind)[None]).max(axis=-1)
    assert np.all(step <= 2) and np.all(local >= 0)
    assert np.all(local[..., 0] < H) and np.all(local[..., 1] < W)
    assert np.mean(step[:, 1] > 0) == 1.0  # an interior waypoint always moves (non-zero offset)
    fresh = run(1.0, 2, 1.0)
    assert np.all(FREE[fresh[..., 0], fresh[..., 1]])
    assert np.abs(fresh - np.asarray(ind)[None]).max() > 2  # resampling jumps anywhere


def test_children_are_valid_after_repair():
    k, free = 6, jnp.asarray(FREE)

    @jax.jit
    @jax.vmap
    def child(key):
        keys_ = jax.random.split(key, 5)
        a = init_individual(keys_[0], free, k)
        b = init_individual(keys_[1], free, k)
        c = crossover(keys_[2], a, b, 0.5)
        c = mutate(keys_[3], c, 0.7, 2, free, 0.2)
        return repair(keys_[4], c, free)

    assert_valid(child(keys(8)), FREE)


def test_tournament_select():
    fitness = jnp.array([0.1, 0.5, jnp.nan, 0.9, 0.2, 0.3, 0.0, 0.4])
    select = jax.jit(jax.vmap(tournament_select, in_axes=(0, None, None)), static_argnums=2)
    uniform = np.asarray(select(keys(9), fitness, 1))
    assert set(uniform.tolist()) == set(range(8))
    strong = np.asarray(select(keys(10), fitness, 16))
    assert np.mean(strong == 3) > 0.8 and not np.any(strong == 2)  # NaN never beats a number


# ---------------------------------------------------------------------- fitness


def test_geometric_fitness_hand_computed():
    fitness = make_geometric_fitness(H, W, radius=1, alpha=1.0, beta=0.5)
    pop = jnp.array(
        [
            [[0, 0], [4, 6]],  # two corner discs of 4 cells, disjoint: Wc = 8/35
            [[2, 2], [2, 3]],  # 9 + 9 cells, union 12, 6 cells counted twice
            [[2, 2], [2, 2]],  # the same disc twice: 9 cells, 9 extra
        ],
        jnp.int32,
    )
    expected = np.array([8, 12 - 0.5 * 6, 9 - 0.5 * 9]) / 35
    np.testing.assert_allclose(fitness(jax.random.key(0), pop), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="outside the 5x7 grid"):
        fitness(jax.random.key(0), pop.at[0, 0, 1].set(7))


def test_diversity_extremes():
    same = jnp.broadcast_to(jnp.array([[0, 0], [1, 1]], jnp.int32), (4, 2, 2))
    disjoint = jnp.arange(16, dtype=jnp.int32).reshape(4, 2, 2) % jnp.array([[[H, W]]])
    assert float(diversity(same, H, W)) == 0.0
    assert float(diversity(disjoint, H, W)) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def rollout_setup():
    """Env (5x7, 2 agents, k = 3) with the waypoint follower, rollout fitness on fixed maps."""
    grid_map = from_ascii(HOLES)
    maps = jax.tree.map(lambda x: jnp.stack([x, x.at[0, 3].set(True), jnp.zeros_like(x)]), grid_map)
    maps = GridMap(obstacles=maps.obstacles, starts=jnp.zeros_like(maps.starts))
    env = GridCoverage(H, W, 2, num_waypoints=3, max_steps=10, map_generator=FixedMaps(maps))
    fitness = make_rollout_fitness(env, maps=maps, num_steps=10, alpha=1.0, beta=0.5)
    pop = jax.vmap(init_individual, in_axes=(0, None, None))(keys(11, 4), jnp.asarray(FREE), 3)
    return env, maps, fitness, pop


def test_rollout_fitness_population_equals_per_individual(rollout_setup):
    _, _, fitness, pop = rollout_setup
    assert "waypoint_follower" in fitness.name and fitness.num_waypoints == 3
    key = jax.random.key(12)
    together = np.asarray(fitness(key, pop))
    # Each individual scored on its own (a population of copies of it: same shape, no recompile).
    alone = [float(fitness(key, jnp.broadcast_to(pop[i], pop.shape))[0]) for i in range(3)]
    np.testing.assert_allclose(together[:3], alone, rtol=1e-6, atol=1e-7)
    assert together.shape == (4,) and np.all(np.isfinite(together))
    assert np.all((together >= -0.5) & (together <= 1.0))
    assert len(set(together.tolist())) > 1  # plans are told apart


def test_follower_of_a_ga_plan_passes_check_policy(rollout_setup):
    # The controller the rollout fitness scores plans with, following one GA individual.
    env, maps, _, pop = rollout_setup
    grid_map = jax.tree.map(lambda x: x[0], maps)
    check_policy(env, waypoint_follower(env), grid_map, waypoints=pop[0])


def test_rollout_fitness_rejects_wrong_k(rollout_setup):
    env, maps, fitness, pop = rollout_setup
    with pytest.raises(ValueError, match=r"shape \(P, 3, 2\)"):
        fitness(jax.random.key(0), pop[:, :2])
    with pytest.raises(ValueError, match="num_waypoints must be 3"):
        evolve(jax.random.key(0), fitness, GAConfig(population_size=4, num_waypoints=2))
    with pytest.raises(ValueError, match="num_maps=5 but 3 maps"):
        make_rollout_fitness(env, maps=maps, num_maps=5)
    with pytest.raises(ValueError, match="env.num_waypoints=3 must equal"):
        make_fitness(GAConfig(num_waypoints=4), env=env)


def test_evolve_with_rollout_fitness_on_generated_maps(rollout_setup):
    env = rollout_setup[0]
    # Maps drawn from the env's generator per generation, any Policy (here the random walk).
    fitness = make_rollout_fitness(env, lambda e: random_walk(), None, num_maps=2, num_steps=5)
    config = GAConfig(population_size=4, num_waypoints=3, generations=2, elite=1, tournament_size=2)
    result = evolve(jax.random.key(13), fitness, config, jnp.asarray(FREE))
    assert_valid(result.state.population, FREE)
    assert_valid(result.best[None], FREE)
    assert float(result.best_fitness) == float(np.max(result.history.generation_best))
    assert np.all(np.diff(np.asarray(result.history.best)) >= 0)


# ---------------------------------------------------------------------- the GA loop


def brute_force_optimum(fitness: FitnessFn, k: int) -> float:
    combos = np.array(list(itertools.combinations(range(H * W), k)))
    pop = np.stack([combos // W, combos % W], axis=-1).astype(np.int32)
    return float(np.max(fitness(jax.random.key(0), jnp.asarray(pop))))


def test_geometric_ga_nears_the_optimum_and_elitism_keeps_the_best():
    fitness = make_geometric_fitness(H, W, radius=1, alpha=1.0, beta=1.0)
    optimum = brute_force_optimum(fitness, 4)  # 30/35: four 3x3 discs placed without overlap
    assert optimum == pytest.approx(30 / 35)
    config = GAConfig(
        population_size=16, num_waypoints=4, generations=32, fitness="geometric", beta=1.0
    )
    results = jax.vmap(lambda key: evolve(key, fitness, config))(keys(14, 8))
    best = np.asarray(results.best_fitness)
    assert np.mean(np.isclose(best, optimum)) >= 0.5
    assert np.all(best >= optimum - 3.5 / 35)
    history = results.history
    assert history.best.shape == (8, 33)
    # Elitism with a deterministic fitness: the generation's top score never drops.
    assert np.all(np.diff(np.asarray(history.generation_best), axis=1) >= 0)
    np.testing.assert_array_equal(history.best, history.generation_best)
    assert np.all(np.asarray(history.generation_best) >= np.asarray(history.mean))
    assert len({np.asarray(b).tobytes() for b in results.best}) > 1  # keys differ, W* differ
    rescored = fitness(jax.random.key(0), results.best)
    np.testing.assert_allclose(rescored, best, rtol=1e-6)
    assert np.all(history.diversity[:, -1] < history.diversity[:, 0])  # the population converges


TARGETS = jnp.array([[0, 0], [4, 6], [2, 3]], jnp.int32)


def _toy_score(key, population):
    """Minus the sum over targets of the Manhattan distance to the nearest waypoint (optimum 0)."""
    del key
    d = jnp.sum(jnp.abs(population[:, :, None, :] - TARGETS[None, None, :, :]), axis=-1)
    return -jnp.sum(jnp.min(d, axis=1), axis=-1).astype(jnp.float32)  # (P,)


def test_toy_ga_finds_the_targets_and_is_deterministic():
    traced = chex.assert_max_traces(_toy_score, n=2)  # init + scan body, one compilation only
    toy = FitnessFn("toy", traced, H, W)
    config = GAConfig(population_size=16, num_waypoints=3, generations=16, fitness="geometric")
    first = evolve(jax.random.key(15), toy, config)
    assert float(first.best_fitness) == 0.0
    assert {tuple(c) for c in np.asarray(first.best).tolist()} == {(0, 0), (4, 6), (2, 3)}
    again = evolve(jax.random.key(15), toy, config)
    other = evolve(jax.random.key(16), toy, config)  # no retrace: assert_max_traces
    chex.assert_trees_all_equal(first, again)
    assert not np.array_equal(first.state.population, other.state.population)
    jitted = jax.jit(evolve, static_argnames=("fitness_fn", "config"))
    chex.assert_trees_all_equal(jitted(jax.random.key(15), toy, config), first)
    masked = evolve(jax.random.key(17), toy, config, FREE)  # a traced mask: no retrace either
    assert_valid(masked.state.population, FREE)


# ---------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(population_size=1), r"population_size must be >= 2, got 1"),
        (dict(population_size=8.0), "population_size must be an integer"),
        (dict(num_waypoints=0), r"num_waypoints must be >= 1, got 0"),
        (dict(generations=0), r"generations must be >= 1, got 0"),
        (dict(mutation_rate=1.5), r"mutation_rate must be in \[0.0, 1.0\], got 1.5"),
        (dict(mutation_rate=-0.1), r"mutation_rate must be in \[0.0, 1.0\]"),
        (dict(crossover_rate=2), r"crossover_rate must be in \[0.0, 1.0\]"),
        (dict(resample_prob=float("nan")), r"resample_prob must be in \[0.0, 1.0\]"),
        (dict(tournament_size=0), r"tournament_size must be in \[1, 64\], got 0"),
        (dict(population_size=4, tournament_size=5), r"tournament_size must be in \[1, 4\]"),
        (dict(elite=-1), r"elite must be in \[0, 63\], got -1"),
        (dict(population_size=4, tournament_size=2, elite=4), r"elite must be in \[0, 3\]"),
        (dict(mutation_radius=0), r"mutation_radius must be >= 1, got 0"),
        (dict(alpha=-1.0), r"alpha must be >= 0.0, got -1.0"),
        (dict(beta=-0.5), r"beta must be >= 0.0, got -0.5"),
        (dict(alpha=True), "alpha must be a number"),
        (dict(fitness="exact"), "fitness must be one of"),
        (dict(coverage_radius=-1), r"coverage_radius must be >= 0, got -1"),
        (dict(num_maps=0), r"num_maps must be >= 1, got 0"),
        (dict(rollout_steps=0), r"rollout_steps must be >= 1, got 0"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GAConfig(**kwargs)


def test_config_is_hashable_and_normalised():
    assert hash(GAConfig(alpha=1)) == hash(GAConfig(alpha=1.0))
    assert GAConfig().replace(elite=0).elite == 0


def test_evolve_rejects_too_many_waypoints():
    fitness = make_geometric_fitness(H, W)
    with pytest.raises(ValueError, match=r"num_waypoints must be in \[1, 35\] \(H \* W\), got 36"):
        evolve(jax.random.key(0), fitness, GAConfig(num_waypoints=36))
    with pytest.raises(ValueError, match=r"num_waypoints must be in \[1, 25\] \(free cells"):
        evolve(jax.random.key(0), fitness, GAConfig(num_waypoints=26), FREE)
    with pytest.raises(ValueError, match="free_mask is 7x5 but fitness_fn scores 5x7"):
        evolve(jax.random.key(0), fitness, GAConfig(num_waypoints=2), FREE.T)
    with pytest.raises(ValueError, match="grid shape is unknown"):
        evolve(jax.random.key(0), _toy_score, GAConfig(num_waypoints=2))
