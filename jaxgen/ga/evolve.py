"""The genetic algorithm loop: evosax-style ``init / ask / tell`` and a one-scan ``evolve``.

Sign convention: jaxgen MAXIMISES fitness (evosax minimises).

One generation (``next_generation`` = ``ask`` + fitness + ``tell``):
  1. the ``elite`` fittest individuals of the current population are copied unchanged;
  2. each of the other P - elite children is ``repair(mutate(crossover(a, b)))`` of two parents
     picked by independent tournaments;
  3. the whole new population, elites included, is scored with a fresh key. For a noisy fitness
     (rollouts on maps drawn per generation) elites are thus re-scored on the same maps as their
     rivals (common random numbers) rather than keeping an old, possibly lucky, score.

Best so far: ``state.best`` is the best-ever individual and ``state.best_fitness`` its fitness as
scored in the generation it was found; it is replaced only by a strictly higher score. For a
deterministic fitness this is the true best ever, and elitism makes the generation's top score
non-decreasing too. For a noisy fitness the best-ever score is an optimistic (max-of-noisy)
estimate, and with maps drawn anew each generation, scores of different generations were taken on
different maps: one generation of easy maps can set a record that better plans scored later on
harder maps never beat, freezing ``best`` early. Fixed training maps (a ``GridMap`` with a leading
axis M for ``make_rollout_fitness``) make scores comparable across generations; either way,
re-score ``result.best`` on held-out maps before reporting it.

The state holds no key: every function takes ``key`` first and splits it where used. One
argument order everywhere: ``key, state, fitness_fn, config, free_mask`` (each function takes
the ones it needs): ``init(key, fitness_fn, config)``, ``ask(key, state, config, free_mask)``,
``tell(state, population, fitness)``, ``next_generation(key, state, fitness_fn, config)``,
``evolve(key, fitness_fn, config)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxgen._checks import is_concrete
from jaxgen.ga.config import GAConfig
from jaxgen.ga.fitness import FitnessFn, ScoreFn
from jaxgen.ga.operators import crossover, init_individual, mutate, repair, tournament_select


@struct.dataclass
class GAState:
    """Population and best-so-far of one GA run. P = population size, k = waypoints.

    Attributes:
      population: the current generation's waypoint plans.
      fitness: their scores (as scored in this generation).
      best: best-ever individual.
      best_fitness: its score when it was found (-inf before any scoring).
      generation: 0 for the initial population, +1 per ``tell``.
    """

    population: jax.Array  # (P, k, 2) int32
    fitness: jax.Array  # (P,) float32
    best: jax.Array  # (k, 2) int32
    best_fitness: jax.Array  # () float32
    generation: jax.Array  # () int32


@struct.dataclass
class GAHistory:
    """Per-generation statistics (the data of the paper's Figure 5), index 0 = initial population.

    Attributes:
      best: best-ever fitness after each generation (non-decreasing).
      generation_best: the generation's top score.
      mean: the generation's mean score.
      diversity: mean over ordered pairs of distinct individuals of the share of one's waypoint
        cells that the other does not use: 1 when no two individuals share a cell, 0 when all are
        the same plan. Order-invariant (a plan is a set of cells).
    """

    best: jax.Array  # (G + 1,) float32
    generation_best: jax.Array  # (G + 1,) float32
    mean: jax.Array  # (G + 1,) float32
    diversity: jax.Array  # (G + 1,) float32


@struct.dataclass
class GAResult:
    """What ``evolve`` returns.

    Attributes:
      best: W*, the best-ever individual.
      best_fitness: its fitness when found.
      history: per-generation statistics, G + 1 entries.
      state: the final GA state (to continue with ``next_generation``).
    """

    best: jax.Array  # (k, 2) int32
    best_fitness: jax.Array  # () float32
    history: GAHistory
    state: GAState


@struct.dataclass
class EvolveCarry:
    """Carry of the generation scan."""

    key: jax.Array
    state: GAState


# ---------------------------------------------------------------------- validation


def resolve_free_mask(
    config: GAConfig, fitness_fn: ScoreFn, free_mask: jax.Array | None
) -> jax.Array:
    """``free_mask`` as bool[H, W] (all True if None), checked against the config and fitness.

    The grid shape comes from ``free_mask`` or else from ``fitness_fn.height / .width`` (every
    ``FitnessFn`` has them).

    Raises:
      ValueError: no grid shape is known, shapes disagree, the fitness needs another k,
        k > H * W, or (for a concrete mask) k > its free cells.
    """
    if not isinstance(config, GAConfig):
        raise ValueError(f"config must be a GAConfig, got {type(config).__name__}")
    k = config.num_waypoints
    fn_shape = (getattr(fitness_fn, "height", None), getattr(fitness_fn, "width", None))
    if free_mask is None:
        if None in fn_shape:
            raise ValueError(
                "the grid shape is unknown: pass free_mask or a fitness_fn with height and width"
            )
        free_mask = jnp.ones(fn_shape, bool)
    free_mask = jnp.asarray(free_mask, bool)
    if free_mask.ndim != 2:
        raise ValueError(f"free_mask must have shape (H, W), got {free_mask.shape}")
    h, w = free_mask.shape
    if None not in fn_shape and fn_shape != (h, w):
        raise ValueError(f"free_mask is {h}x{w} but fitness_fn scores {fn_shape[0]}x{fn_shape[1]}")
    needed_k = getattr(fitness_fn, "num_waypoints", None)
    if needed_k is not None and needed_k != k:
        raise ValueError(f"num_waypoints must be {needed_k} for this fitness_fn, got {k}")
    if k > h * w:
        raise ValueError(f"num_waypoints must be in [1, {h * w}] (H * W), got {k}")
    if is_concrete(free_mask):
        free = int(np.sum(np.asarray(free_mask)))
        if k > free:
            raise ValueError(
                f"num_waypoints must be in [1, {free}] (free cells of free_mask), got {k}"
            )
    return free_mask


# ---------------------------------------------------------------------- init / ask / tell


def _record_best(state: GAState) -> GAState:
    """Updates best-ever from ``state.fitness`` (strictly better only; NaN never wins)."""
    fitness = jnp.where(jnp.isnan(state.fitness), -jnp.inf, state.fitness)
    top = jnp.argmax(fitness)
    better = fitness[top] > state.best_fitness
    return state.replace(
        best=jnp.where(better, state.population[top], state.best),
        best_fitness=jnp.where(better, fitness[top], state.best_fitness),
    )


def init(
    key: jax.Array, fitness_fn: ScoreFn, config: GAConfig, free_mask: jax.Array | None = None
) -> GAState:
    """Random initial population (``init_individual``), scored: generation 0."""
    free_mask = resolve_free_mask(config, fitness_fn, free_mask)
    key_pop, key_fit = jax.random.split(key)
    keys = jax.random.split(key_pop, config.population_size)
    population = jax.vmap(init_individual, in_axes=(0, None, None))(
        keys, free_mask, config.num_waypoints
    )  # (P, k, 2)
    fitness = jnp.asarray(fitness_fn(key_fit, population), jnp.float32)
    state = GAState(
        population=population,
        fitness=fitness,
        best=population[0],
        best_fitness=jnp.float32(-jnp.inf),
        generation=jnp.int32(0),
    )
    return _record_best(state)


def ask(key: jax.Array, state: GAState, config: GAConfig, free_mask: jax.Array) -> jax.Array:
    """The next population (unscored): elites first, then P - elite repaired children.

    Args:
      key: PRNG key.
      state: current state (its fitness drives elitism and tournaments).
      config: GA settings.
      free_mask: bool[H, W] (see ``resolve_free_mask``).

    Returns:
      int32[P, k, 2].
    """
    num_children = config.population_size - config.elite
    fitness = jnp.where(jnp.isnan(state.fitness), -jnp.inf, state.fitness)
    key_select, key_cross, key_mutate, key_repair = jax.random.split(key, 4)
    parents = jax.vmap(tournament_select, in_axes=(0, None, None))(
        jax.random.split(key_select, 2 * num_children), fitness, config.tournament_size
    ).reshape(num_children, 2)
    pop = state.population
    children = jax.vmap(crossover, in_axes=(0, 0, 0, None))(
        jax.random.split(key_cross, num_children),
        pop[parents[:, 0]],
        pop[parents[:, 1]],
        config.crossover_rate,
    )
    children = jax.vmap(mutate, in_axes=(0, 0, None, None, None, None))(
        jax.random.split(key_mutate, num_children),
        children,
        config.mutation_rate,
        config.mutation_radius,
        free_mask,
        config.resample_prob,
    )
    children = jax.vmap(repair, in_axes=(0, 0, None))(
        jax.random.split(key_repair, num_children), children, free_mask
    )  # (P - elite, k, 2)
    if config.elite == 0:
        return children
    elite_index = jax.lax.top_k(fitness, config.elite)[1]  # ties: lower index first
    return jnp.concatenate([pop[elite_index], children], axis=0)


def tell(state: GAState, population: jax.Array, fitness: jax.Array) -> GAState:
    """Adopts a scored population as the next generation and updates best-ever."""
    state = state.replace(
        population=population,
        fitness=jnp.asarray(fitness, jnp.float32),
        generation=state.generation + 1,
    )
    return _record_best(state)


def next_generation(
    key: jax.Array,
    state: GAState,
    fitness_fn: ScoreFn,
    config: GAConfig,
    free_mask: jax.Array | None = None,
) -> GAState:
    """One generation: ``ask``, score with a fresh key, ``tell``."""
    free_mask = resolve_free_mask(config, fitness_fn, free_mask)
    key_ask, key_fit = jax.random.split(key)
    population = ask(key_ask, state, config, free_mask)
    return tell(state, population, fitness_fn(key_fit, population))


# ---------------------------------------------------------------------- statistics


def diversity(population: jax.Array, height: int, width: int) -> jax.Array:
    """float32 scalar, see ``GAHistory.diversity``. O(P * k), no P x P matrix.

    With c = per-cell use count over the population, the shared cells summed over ordered pairs
    i != j are sum(c^2) - P * k (each plan's cells are distinct).
    """
    p, k = population.shape[0], population.shape[1]
    index = (population[..., 0] * width + population[..., 1]).reshape(-1)  # (P * k,)
    counts = jnp.zeros((height * width,), jnp.float32).at[index].add(1.0)
    shared = (jnp.sum(counts * counts) - p * k) / (p * (p - 1) * k)
    return (1.0 - shared).astype(jnp.float32)


def _stats(state: GAState, height: int, width: int) -> GAHistory:
    fitness = jnp.where(jnp.isnan(state.fitness), -jnp.inf, state.fitness)
    return GAHistory(
        best=state.best_fitness,
        generation_best=jnp.max(fitness),
        mean=jnp.mean(state.fitness),
        diversity=diversity(state.population, height, width),
    )


# ---------------------------------------------------------------------- evolve


def _evolve(
    key: jax.Array, fitness_fn: ScoreFn, config: GAConfig, free_mask: jax.Array
) -> GAResult:
    h, w = free_mask.shape
    key_init, key_run = jax.random.split(key)
    state = init(key_init, fitness_fn, config, free_mask)

    def generation(carry: EvolveCarry, _: None) -> tuple[EvolveCarry, GAHistory]:
        key, key_gen = jax.random.split(carry.key)
        state = next_generation(key_gen, carry.state, fitness_fn, config, free_mask)
        return EvolveCarry(key=key, state=state), _stats(state, h, w)

    carry, history = jax.lax.scan(
        generation, EvolveCarry(key=key_run, state=state), None, length=config.generations
    )
    history = jax.tree.map(
        lambda first, rest: jnp.concatenate([first[None], rest]), _stats(state, h, w), history
    )
    final = carry.state
    return GAResult(best=final.best, best_fitness=final.best_fitness, history=history, state=final)


_evolve_jit = jax.jit(_evolve, static_argnames=("fitness_fn", "config"))


def evolve(
    key: jax.Array,
    fitness_fn: FitnessFn | ScoreFn,
    config: GAConfig,
    free_mask: jax.Array | None = None,
) -> GAResult:
    """Runs the GA for ``config.generations`` generations as one ``lax.scan``; returns W*.

    Validates its inputs (``resolve_free_mask``), then runs compiled code (cached per
    ``fitness_fn`` object and config). It can itself be wrapped in
    ``jax.jit(evolve, static_argnames=("fitness_fn", "config"))`` or vmapped over keys.

    Args:
      key: PRNG key; the same key gives the same result bit for bit.
      fitness_fn: ``(key, population int32[P, k, 2]) -> float32[P]``, maximised; hashable (a
        ``FitnessFn`` is, by identity).
      config: GA settings (static).
      free_mask: bool[H, W] cells waypoints may occupy; None = the whole grid (the map unknown).

    Returns:
      ``GAResult`` with W* (``best``, int32[k, 2]), its fitness, and a history of G + 1 entries
      (index 0: the initial population).
    """
    free_mask = resolve_free_mask(config, fitness_fn, free_mask)
    return _evolve_jit(key, fitness_fn, config, free_mask)
