"""Fitness functions of the GA: ``fitness_fn(key, population int32[P, k, 2]) -> float32[P]``.

Both score the whole population in one vmapped, jitted call and are MAXIMISED:
``f = alpha * Wc - beta * Wo`` with Wc a coverage share and Wo an overlap share.

* ``make_geometric_fitness``: a map-free surrogate, discs of Chebyshev radius r around waypoints.
* ``make_rollout_fitness``: the waypoint-following policy rolled through the env on M maps.

A fitness function is a ``FitnessFn``: callable, hashable by identity (so it can be a static
argument of ``jax.jit``), and carrying the grid shape, so that ``evolve`` can sample waypoints on
the whole grid when no free mask is given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.distributed import per_device
from jaxgen.env import EnvParams, GridCoverage, GridMap
from jaxgen.env.maps import MapGenerator
from jaxgen.ga.config import GAConfig
from jaxgen.policy import Policy, make_rollout

ScoreFn = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True, eq=False)
class FitnessFn:
    """A population fitness function plus what ``evolve`` needs to know about it.

    ``eq=False``: hashed and compared by identity, so jit caches by object, never by value.

    Attributes:
      name: for logs and benchmark tables.
      score: ``(key, population int32[P, k, 2]) -> float32[P]``, higher is better.
      height, width: the grid the waypoints live on.
      num_waypoints: the k it requires (the env's), or None if any k works.
      on_maps: for a rollout fitness on fixed maps, ``maps -> FitnessFn``: the same fitness on
        other fixed maps (same M; may be traced, e.g. each seed's training maps inside a
        ``vmap`` over seeds; no checks). None otherwise.
    """

    name: str
    score: ScoreFn
    height: int
    width: int
    num_waypoints: int | None = None
    on_maps: Callable[[GridMap], FitnessFn] | None = None

    def __call__(self, key: jax.Array, population: jax.Array) -> jax.Array:
        return self.score(key, population)


def _check_population(population: jax.Array, height: int, width: int, k: int | None) -> None:
    """Shape checks (always: shapes are static) and, for concrete populations, bounds checks."""
    shape = tuple(np.shape(population))
    if len(shape) != 3 or shape[-1] != 2 or (k is not None and shape[1] != k):
        want = f"(P, {k}, 2)" if k is not None else "(P, k, 2)"
        raise ValueError(f"population must have shape {want}, got {shape}")
    if not isinstance(population, jax.core.Tracer):
        values = np.asarray(population)
        bad = (
            (values[..., 0] < 0)
            | (values[..., 0] >= height)
            | (values[..., 1] < 0)
            | (values[..., 1] >= width)
        )
        if bad.any():
            raise ValueError(
                f"waypoints {values[bad][:4].tolist()} lie outside the {height}x{width} grid"
            )


def _checked(score: ScoreFn, height: int, width: int, k: int | None) -> ScoreFn:
    """Validates the population at the (possibly non-jitted) call, then runs the jitted ``score``.

    Under a caller's jit the population is traced: only its shape is checked and ``score`` is
    inlined.
    """

    def checked(key: jax.Array, population: jax.Array) -> jax.Array:
        _check_population(population, height, width, k)
        return score(key, population)

    return checked


def _check_weights(alpha: float, beta: float) -> tuple[float, float]:
    for name, value in (("alpha", alpha), ("beta", beta)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(alpha), float(beta)


# ---------------------------------------------------------------------- geometric


def disc_counts(waypoints: jax.Array, height: int, width: int, radius: int) -> jax.Array:
    """int32[H, W]: how many waypoints lie within Chebyshev distance ``radius`` of each cell.

    Args:
      waypoints: int32[k, 2] of one individual.
    """
    rows = jnp.arange(height, dtype=jnp.int32)[None, :, None]  # (1, H, 1)
    cols = jnp.arange(width, dtype=jnp.int32)[None, None, :]  # (1, 1, W)
    near = (jnp.abs(rows - waypoints[:, 0, None, None]) <= radius) & (
        jnp.abs(cols - waypoints[:, 1, None, None]) <= radius
    )  # (k, H, W)
    return jnp.sum(near, axis=0, dtype=jnp.int32)


def geometric_terms(
    waypoints: jax.Array, height: int, width: int, radius: int
) -> tuple[jax.Array, jax.Array]:
    """(Wc, Wo) of one individual on an empty ``height x width`` grid.

    Wc = share of cells within Chebyshev distance r of some waypoint (inside a (2r+1)^2 square,
    the shape an agent with view radius r senses). Wo = sum over cells of (count - 1)+, divided by
    H * W: the cells sensed more than once, counted with multiplicity, per grid cell. Discs are
    clipped at the grid edge.
    """
    counts = disc_counts(waypoints, height, width, radius)
    cells = height * width
    covered = jnp.sum(counts >= 1) / cells
    excess = jnp.sum(jnp.maximum(counts - 1, 0)) / cells
    return covered.astype(jnp.float32), excess.astype(jnp.float32)


def make_geometric_fitness(
    height: int, width: int, radius: int = 1, alpha: float = 1.0, beta: float = 0.5
) -> FitnessFn:
    """Map-free fitness: ``alpha * Wc - beta * Wo`` of the waypoints' discs (``geometric_terms``).

    Deterministic: the key is accepted for the shared signature and ignored.
    """
    for name, value, low in (("height", height, 1), ("width", width, 1), ("radius", radius, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    height, width, radius = int(height), int(width), int(radius)
    alpha, beta = _check_weights(alpha, beta)

    def one(waypoints: jax.Array) -> jax.Array:
        covered, excess = geometric_terms(waypoints, height, width, radius)
        return alpha * covered - beta * excess

    @jax.jit
    def score(key: jax.Array, population: jax.Array) -> jax.Array:
        del key
        return jax.vmap(one)(population.astype(jnp.int32)).astype(jnp.float32)  # (P,)

    return FitnessFn(f"geometric(r={radius})", _checked(score, height, width, None), height, width)


# ---------------------------------------------------------------------- rollout


def default_policy_factory() -> Callable[[GridCoverage], Policy]:
    """``jaxgen.baselines.waypoint_follower``, imported when first needed."""
    from jaxgen.baselines import waypoint_follower

    return waypoint_follower


def _fixed_maps(maps: GridMap, env: GridCoverage, num_maps: int | None) -> GridMap:
    obstacles = np.asarray(maps.obstacles)
    if obstacles.ndim != 3 or obstacles.shape[1:] != (env.height, env.width):
        raise ValueError(
            f"maps must have shape (M, {env.height}, {env.width}), got {obstacles.shape}"
        )
    if num_maps is not None and num_maps != obstacles.shape[0]:
        raise ValueError(f"num_maps={num_maps} but {obstacles.shape[0]} maps were given")
    for index in range(obstacles.shape[0]):  # host-side checks, once, at construction
        env.validate_map(jax.tree.map(lambda x, i=index: np.asarray(x)[i], maps))
    return jax.tree.map(jnp.asarray, maps)


def make_rollout_fitness(
    env: GridCoverage,
    policy_factory: Callable[[GridCoverage], Policy] | None = None,
    maps: GridMap | MapGenerator | None = None,
    num_maps: int | None = None,
    num_steps: int = 100,
    alpha: float = 1.0,
    beta: float = 0.5,
    params: EnvParams | None = None,
) -> FitnessFn:
    """Scores each waypoint plan by rolling a waypoint-following policy through ``env``.

    (A factory, longer than 60 lines: its argument checks, then the three small nested pure
    functions of the score, closed over the static env, maps and weights.)

    For each individual and each of M maps: one episode of ``num_steps`` steps with the plan as the
    env's waypoints. Wc = mean over maps of the final coverage (``trace.coverage[-1]``); Wo = mean
    over maps of the overlap share ``sum(trace.overlap) / (n * T)``; f = alpha * Wc - beta * Wo.

    Common random numbers: within one call every individual is scored on the same M maps with the
    same rollout keys (both derived from ``key`` only, never from the individual's index), so
    individuals are compared on equal terms, and scoring a sub-population with the same key gives
    the same numbers. A new key (the GA passes one per generation) draws new maps.

    Args:
      env: the environment; its ``num_waypoints`` must equal the plans' k.
      policy_factory: ``env -> Policy``; default ``jaxgen.baselines.waypoint_follower``.
      maps: None (draw from ``env.map_generator``), another ``MapGenerator`` (``key, params ->
        GridMap``), or fixed maps: a ``GridMap`` with a leading axis M, used every generation.
      num_maps: M for generated maps (default 16); for fixed maps it must match (or be None).
      num_steps: T, steps per rollout.
      alpha, beta: fitness weights, >= 0.
      params: env parameters (default ``env.default_params``); also passed to the generator.

    Returns:
      A ``FitnessFn``: ``(key, population int32[P, k, 2]) -> float32[P]``.
    """
    if not isinstance(env, GridCoverage):
        raise ValueError(f"env must be a GridCoverage, got {type(env).__name__}")
    if env.num_waypoints < 1:
        raise ValueError(f"env.num_waypoints must be >= 1 for rollout fitness, got {env!r}")
    alpha, beta = _check_weights(alpha, beta)
    params = env.default_params if params is None else params
    env.validate_params(params)
    policy = (policy_factory or default_policy_factory())(env)
    rollout = make_rollout(env, policy, num_steps)
    n, k = env.num_agents, env.num_waypoints

    if isinstance(maps, GridMap):
        fixed = _fixed_maps(maps, env, num_maps)
        num_maps = int(np.shape(fixed.obstacles)[0])
        generator = None
    else:
        fixed = None
        generator = env.map_generator if maps is None else maps
        shape = (getattr(generator, "height", None), getattr(generator, "width", None))
        if shape != (env.height, env.width):
            raise ValueError(
                f"maps makes {shape[0]}x{shape[1]} maps, env is {env.height}x{env.width}"
            )
        num_maps = 16 if num_maps is None else num_maps
        if (
            isinstance(num_maps, bool)
            or not isinstance(num_maps, (int, np.integer))
            or num_maps < 1
        ):
            raise ValueError(f"num_maps must be an integer >= 1, got {num_maps!r}")
        num_maps = int(num_maps)

    def one_map(key: jax.Array, grid_map: GridMap, waypoints: jax.Array) -> tuple[jax.Array, ...]:
        _, _, trace = rollout(key, grid_map, params, waypoints)
        overlap = jnp.sum(trace.overlap) / (n * num_steps)
        return trace.coverage[-1], overlap.astype(jnp.float32)

    def one(waypoints: jax.Array, map_batch: GridMap, keys: jax.Array) -> jax.Array:
        covered, overlap = jax.vmap(one_map, in_axes=(0, 0, None))(keys, map_batch, waypoints)
        return alpha * jnp.mean(covered) - beta * jnp.mean(overlap)  # (M,) -> ()

    def score_on(map_batch: GridMap | None, key: jax.Array, population: jax.Array) -> jax.Array:
        key_maps, key_roll = jax.random.split(key)
        if map_batch is None:
            map_keys = jax.random.split(key_maps, num_maps)
            map_batch = jax.vmap(generator, in_axes=(0, None))(map_keys, params)  # leading M
        keys = jax.random.split(key_roll, num_maps)  # (M,) one per map, shared by the population
        population = population.astype(jnp.int32)
        scores = jax.vmap(one, in_axes=(0, None, None))(population, map_batch, keys)  # (P,)
        return scores.astype(jnp.float32)

    name = f"rollout({policy.name}, M={num_maps}, T={num_steps})"
    score = jax.jit(lambda key, population: score_on(fixed, key, population))
    on_maps = None
    if generator is None:

        def on_maps(other: GridMap) -> FitnessFn:
            return FitnessFn(
                name, lambda key, pop: score_on(other, key, pop), env.height, env.width, k
            )

    return FitnessFn(
        name, _checked(score, env.height, env.width, k), env.height, env.width, k, on_maps
    )


# ---------------------------------------------------------------------- from a config


def make_fitness(
    config: GAConfig,
    *,
    env: GridCoverage | None = None,
    height: int | None = None,
    width: int | None = None,
    policy_factory: Callable[[GridCoverage], Policy] | None = None,
    maps: GridMap | MapGenerator | None = None,
    params: EnvParams | None = None,
) -> FitnessFn:
    """The fitness ``config.fitness`` names, with the config's weights, radius, M and T.

    Geometric needs ``height`` and ``width`` (or an ``env`` to take them from); rollout needs
    ``env`` with ``env.num_waypoints == config.num_waypoints``. With fixed ``maps``, M is their
    count.
    """
    if config.fitness == "geometric":
        height = env.height if height is None and env is not None else height
        width = env.width if width is None and env is not None else width
        if height is None or width is None:
            raise ValueError("geometric fitness needs height and width (or env)")
        return make_geometric_fitness(
            height, width, config.coverage_radius, config.alpha, config.beta
        )
    if env is None:
        raise ValueError("rollout fitness needs env")
    if env.num_waypoints != config.num_waypoints:
        raise ValueError(
            f"env.num_waypoints={env.num_waypoints} must equal"
            f" config.num_waypoints={config.num_waypoints}"
        )
    return make_rollout_fitness(
        env,
        policy_factory,
        maps,
        None if isinstance(maps, GridMap) else config.num_maps,
        config.rollout_steps,
        config.alpha,
        config.beta,
        params,
    )


# ---------------------------------------------------------------------- sharding


@dataclasses.dataclass(frozen=True, eq=False)
class _ShardedScore:
    fitness_fn: FitnessFn
    mesh: Any

    def __call__(self, key: jax.Array, population: jax.Array) -> jax.Array:
        # Per device, not a sharding constraint: the rollouts are data-dependent loops. The
        # fitness scores every individual on the same maps with the same key, so a slice gets
        # the same numbers as the whole population would.
        return per_device(self.fitness_fn, self.mesh, split=(False, True))(key, population)


def sharded_fitness(fitness_fn: FitnessFn, mesh: Any) -> FitnessFn:
    """``fitness_fn`` with its population split across ``mesh`` (P must divide by the devices).

    Use it in place of ``fitness_fn`` in ``jaxgen.ga.evolve``; the scores are the same numbers.
    """
    return FitnessFn(
        name=f"{fitness_fn.name}@{mesh.devices.size}dev",
        score=_ShardedScore(fitness_fn, mesh),
        height=fitness_fn.height,
        width=fitness_fn.width,
        num_waypoints=fitness_fn.num_waypoints,
    )
