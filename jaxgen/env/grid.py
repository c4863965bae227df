"""Vectorised grid primitives: 4-neighbour dilation and BFS distance fields.

Everything here works on a single ``(H, W)`` grid; callers ``vmap`` over agents, maps or
environments. BFS is repeated dilation inside ``lax.while_loop`` (one array op per BFS
layer), never a Python loop over cells.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# Larger than any distance on a grid that fits in memory, small enough that `UNREACHED + 1`
# does not overflow int32.
UNREACHED = jnp.iinfo(jnp.int32).max // 2


def dilate(mask: jax.Array) -> jax.Array:
    """Cells that are in ``mask`` or 4-adjacent to a cell in it. ``mask``: bool[H, W]."""
    padded = jnp.pad(mask, 1)
    return (
        mask
        | padded[:-2, 1:-1]  # neighbour above
        | padded[2:, 1:-1]  # neighbour below
        | padded[1:-1, :-2]  # neighbour left
        | padded[1:-1, 2:]  # neighbour right
    )


def distance_field(passable: jax.Array, sources: jax.Array) -> jax.Array:
    """Multi-source BFS distance (4-neighbour moves) through ``passable`` cells.

    Args:
      passable: bool[H, W], cells a path may enter.
      sources: bool[H, W], cells at distance 0. A source need not be passable (the distance
        is defined from it; paths leave it through passable cells).
    Returns:
      int32[H, W]: the number of moves from the nearest source, ``UNREACHED`` where no path
      exists. (For the distances of a few cells only, ``distances_at`` stops earlier.)
    """
    sources = sources.astype(bool)
    passable = passable.astype(bool)

    def cond(carry):
        return carry[2]  # something new was reached in the last layer

    def body(carry):
        dist, reached, _, layer = carry
        grown = dilate(reached) & passable & ~reached
        dist = jnp.where(grown, layer + 1, dist)
        return dist, reached | grown, jnp.any(grown), layer + 1

    dist0 = jnp.where(sources, 0, UNREACHED).astype(jnp.int32)
    init = (dist0, sources, jnp.array(True), jnp.int32(0))
    dist, _, _, _ = jax.lax.while_loop(cond, body, init)
    return dist


def reachable(passable: jax.Array, sources: jax.Array) -> jax.Array:
    """bool[H, W]: passable cells connected to ``sources`` (sources included)."""
    return distance_field(passable, sources) < UNREACHED


def distances_at(
    passable: jax.Array,
    sources: jax.Array,
    cells: jax.Array,
    cells_valid: jax.Array,
    slack: int | None = None,
) -> jax.Array:
    """BFS distance from ``sources`` to a few ``cells`` only: int32[m] (``UNREACHED`` if none).

    Cheaper than ``distance_field`` when only m cells matter (an agent's neighbours): the loop
    carries the reached mask and m numbers instead of a whole distance field, and stops as soon as
    every valid cell is reached or nothing new is.

    Args:
      passable: bool[H, W].
      sources: bool[H, W], distance 0.
      cells: int32[m, 2] in-bounds cells (row, column).
      cells_valid: bool[m]; invalid cells report ``UNREACHED`` and do not delay the stop.
      slack: if given, also stop ``slack`` layers after the first cell is reached; cells farther
        than (nearest + slack) then report ``UNREACHED``. Callers that only need the nearest
        cells (an argmin, or distances relative to the nearest, clipped) lose nothing, and under
        ``vmap`` the loop no longer runs to the farthest neighbour of the worst env.
    """
    rows, cols = cells[:, 0], cells[:, 1]
    sources = sources.astype(bool)

    def cond(carry):
        _, dist, changed, layer = carry
        pending = changed & jnp.any(cells_valid & (dist >= UNREACHED))
        if slack is None:
            return pending
        nearest = jnp.min(jnp.where(cells_valid, dist, UNREACHED))
        return pending & ((nearest >= UNREACHED) | (layer < nearest + slack))

    def body(carry):
        reached, dist, _, layer = carry
        grown = dilate(reached) & passable & ~reached
        dist = jnp.where(grown[rows, cols] & (dist >= UNREACHED), layer + 1, dist)
        return reached | grown, dist, jnp.any(grown), layer + 1

    dist0 = jnp.where(sources[rows, cols], 0, UNREACHED).astype(jnp.int32)
    _, dist, _, _ = jax.lax.while_loop(cond, body, (sources, dist0, jnp.array(True), jnp.int32(0)))
    return jnp.where(cells_valid, dist, UNREACHED)
