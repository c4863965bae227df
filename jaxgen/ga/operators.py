"""GA operators on ONE individual (or one pair): pure, unbatched, jittable; ``vmap`` them.

An individual is a waypoint plan ``int32[k, 2]`` of (row, column) cells. ``free_mask`` is
``bool[H, W]``, True on cells a waypoint may occupy (all True when the map is unknown, which is
the DeepGen setting: the plan is made before the agents see the map). Every operator takes
``key`` first and never reuses a key.

Contract: ``init_individual`` and ``repair`` return k distinct in-bounds cells on ``free_mask``
provided ``free_mask`` has at least k True cells (checked by ``evolve`` at its entry point; inside
jit the caller guarantees it). ``crossover`` and ``mutate`` may produce duplicates or obstacle
cells; ``repair`` fixes them, so a child is ``repair(mutate(crossover(a, b)))``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _to_cells(index: jax.Array, width: int) -> jax.Array:
    """Flat row-major cell indices int[...] -> int32[..., 2] (row, column)."""
    return jnp.stack([index // width, index % width], axis=-1).astype(jnp.int32)


def _clip_to_grid(cells: jax.Array, height: int, width: int) -> jax.Array:
    """int32[k, 2] clipped into the grid."""
    return jnp.clip(cells, 0, jnp.array([[height - 1, width - 1]], jnp.int32))


def init_individual(key: jax.Array, free_mask: jax.Array, num_waypoints: int) -> jax.Array:
    """k distinct cells drawn uniformly among the free cells (a uniform random k-subset).

    Args:
      key: PRNG key.
      free_mask: bool[H, W], cells a waypoint may occupy.
      num_waypoints: k (static).

    Returns:
      int32[k, 2] waypoints, in random order.
    """
    h, w = free_mask.shape
    # The top k of i.i.d. uniform scores is a uniform k-subset; blocked cells score below any.
    scores = jnp.where(free_mask.reshape(-1), jax.random.uniform(key, (h * w,)), -1.0)
    index = jax.lax.top_k(scores, num_waypoints)[1]  # (k,)
    return _to_cells(index, w)


def tournament_select(key: jax.Array, fitness: jax.Array, size: int) -> jax.Array:
    """Index of the fittest of ``size`` individuals drawn uniformly with replacement.

    Args:
      key: PRNG key.
      fitness: float32[P], higher is better; NaN counts as worst.
      size: contestants (static, >= 1).

    Returns:
      int32 scalar index into the population.
    """
    contenders = jax.random.randint(key, (size,), 0, fitness.shape[0])  # (size,)
    scores = fitness[contenders]
    scores = jnp.where(jnp.isnan(scores), -jnp.inf, scores)
    return contenders[jnp.argmax(scores)].astype(jnp.int32)


def crossover(key: jax.Array, a: jax.Array, b: jax.Array, rate: float | jax.Array) -> jax.Array:
    """Uniform crossover per waypoint: waypoint i comes from ``b`` with probability ``rate``.

    Args:
      key: PRNG key.
      a, b: int32[k, 2] parents.
      rate: probability in [0, 1] (may be traced).

    Returns:
      int32[k, 2] child (may hold duplicates; ``repair`` it).
    """
    take_b = jax.random.uniform(key, (a.shape[0],)) < rate  # (k,)
    return jnp.where(take_b[:, None], b, a).astype(jnp.int32)


def mutate(
    key: jax.Array,
    individual: jax.Array,
    rate: float | jax.Array,
    radius: int,
    free_mask: jax.Array,
    resample_prob: float | jax.Array = 0.1,
) -> jax.Array:
    """Mutates each waypoint independently with probability ``rate``.

    A mutated waypoint is resampled uniformly among the free cells with probability
    ``resample_prob``; otherwise it takes a local step: a uniform non-zero offset in
    ``[-radius, radius]^2`` (a Chebyshev step of at most ``radius`` cells), clipped into the grid.

    Args:
      key: PRNG key.
      individual: int32[k, 2].
      rate: mu in [0, 1], per-waypoint mutation probability (may be traced).
      radius: maximum step per axis (static, >= 1).
      free_mask: bool[H, W], cells a resampled waypoint may land on.
      resample_prob: in [0, 1], share of mutations that resample (may be traced).

    Returns:
      int32[k, 2], in bounds (may hold duplicates or obstacle cells; ``repair`` it).
    """
    k = individual.shape[0]
    h, w = free_mask.shape
    key_hit, key_kind, key_step, key_cell = jax.random.split(key, 4)
    hit = jax.random.uniform(key_hit, (k,)) < rate  # (k,)
    resample = jax.random.uniform(key_kind, (k,)) < resample_prob  # (k,)
    # A uniform offset of the (2r+1)^2 - 1 non-zero ones: skip the centre index.
    side = 2 * radius + 1
    flat = jax.random.randint(key_step, (k,), 0, side * side - 1)
    flat = flat + (flat >= (side * side) // 2)
    offset = jnp.stack([flat // side - radius, flat % side - radius], axis=-1)  # (k, 2)
    stepped = _clip_to_grid(individual + offset, h, w)
    scores = jnp.where(free_mask.reshape(1, -1), jax.random.uniform(key_cell, (k, h * w)), -1.0)
    fresh = _to_cells(jnp.argmax(scores, axis=-1), w)  # (k, 2)
    mutated = jnp.where(resample[:, None], fresh, stepped)
    return jnp.where(hit[:, None], mutated, individual).astype(jnp.int32)


def repair(key: jax.Array, individual: jax.Array, free_mask: jax.Array) -> jax.Array:
    """Puts every waypoint on a distinct free in-bounds cell, moving as few as possible.

    1. Clip into the grid.
    2. A waypoint on a blocked cell moves to the nearest free cell (Euclidean distance on the
       grid, ignoring walls; ties broken at random). A waypoint on a free cell stays.
    3. A waypoint on the same cell as an earlier one (lower index) is a duplicate: it is
       resampled to a uniformly random free cell no other waypoint uses.

    A valid individual (distinct free cells) is returned unchanged.

    Args:
      key: PRNG key.
      individual: int32[k, 2].
      free_mask: bool[H, W] with at least k True cells.

    Returns:
      int32[k, 2], k distinct cells on ``free_mask``.
    """
    k = individual.shape[0]
    h, w = free_mask.shape
    key_near, key_spare = jax.random.split(key)
    free = free_mask.reshape(-1)  # (HW,)
    cells = _clip_to_grid(individual.astype(jnp.int32), h, w)
    grid_rows = jnp.arange(h * w, dtype=jnp.int32) // w  # (HW,)
    grid_cols = jnp.arange(h * w, dtype=jnp.int32) % w
    sq_dist = (cells[:, 0:1] - grid_rows[None, :]) ** 2 + (cells[:, 1:2] - grid_cols[None, :]) ** 2
    # Squared distances are integers, so noise below 1/2 only breaks ties.
    noisy = sq_dist + 0.5 * jax.random.uniform(key_near, (k, h * w))  # (k, HW)
    nearest = jnp.argmin(jnp.where(free[None, :], noisy, jnp.inf), axis=-1)  # (k,)

    same = nearest[:, None] == nearest[None, :]  # (k, k)
    earlier = jnp.tril(jnp.ones((k, k), bool), -1)  # [i, j]: j < i
    duplicate = jnp.any(same & earlier, axis=1)  # (k,)
    used = jnp.zeros((h * w,), bool).at[nearest].max(~duplicate)
    spare_scores = jnp.where(free & ~used, jax.random.uniform(key_spare, (h * w,)), -1.0)
    spare = jax.lax.top_k(spare_scores, k)[1]  # (k,) distinct unused free cells, random order
    rank = jnp.maximum(jnp.cumsum(duplicate) - 1, 0)  # j-th duplicate takes the j-th spare cell
    index = jnp.where(duplicate, spare[rank], nearest)
    return _to_cells(index, w)
