"""The makespan lower bound of the protocol (docs/protocol.md) and the tight budget derived from it.

For a map with F coverable cells (start cells included) and n agents,

    LB = max(ceil((F - n) / n), max over coverable cells c of dist(c, nearest start cell)),

where dist is the BFS distance (4-neighbour moves through coverable cells). The first term holds
because the n start cells are covered at t = 0 and each step covers at most n new cells; the second
because the farthest cell needs at least that many moves from any start. Both are computed on the
env's repaired map and start positions, i.e. on ``initial_state`` after ``reset_to``.

The tight budget is ``T_tight = ceil(1.3 * LB)``, computed in integers as ``(13 * LB + 9) // 10``
(in floating point ``1.3 * 10`` is ``13.000000000000002`` and would round up to 14), and at least
1 step so that per-step rates are defined on the degenerate maps with F == n (LB = 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxgen.env import grid
from jaxgen.env.types import EnvState


def makespan_lower_bound(
    obstacles: jax.Array, start_positions: jax.Array, num_coverable: jax.Array
) -> jax.Array:
    """LB of one map (pure jnp; ``vmap`` it over maps).

    Args:
      obstacles: bool[H, W], the repaired map (every free cell is coverable).
      start_positions: int32[n, 2], distinct start cells (row, column).
      num_coverable: int32[], F.

    Returns:
      int32[], the makespan lower bound in steps.
    """
    h, w = obstacles.shape
    n = start_positions.shape[0]
    cells_term = (jnp.maximum(num_coverable - n, 0) + n - 1) // n  # ceil((F - n) / n)
    starts = jnp.zeros((h, w), bool).at[start_positions[:, 0], start_positions[:, 1]].set(True)
    coverable = ~obstacles
    dist = grid.distance_field(coverable, starts)  # (H, W)
    # After repair every coverable cell is reachable; the mask only guards against UNREACHED.
    distance_term = jnp.max(jnp.where(coverable & (dist < grid.UNREACHED), dist, 0))
    return jnp.maximum(cells_term, distance_term).astype(jnp.int32)


def lower_bound_from_state(state: EnvState) -> jax.Array:
    """LB of an episode's start state (``initial_state`` of a rollout); int32[]."""
    return makespan_lower_bound(state.obstacles, state.start_positions, state.num_coverable)


def tight_budget(lower_bound: jax.Array) -> jax.Array:
    """T_tight = max(ceil(1.3 * LB), 1) in exact integer arithmetic; same shape as the input."""
    lower_bound = jnp.asarray(lower_bound, jnp.int32)
    return jnp.maximum((13 * lower_bound + 9) // 10, 1).astype(jnp.int32)
