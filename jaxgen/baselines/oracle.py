"""The oracle: a centralised team planner that knows the whole map at t = 0 (an upper reference).

It uses MORE INFORMATION than any online method (the true map and every agent's position from
the start, one plan for the team) and is reported as a reference, never as a competitor. It runs
in ``oracle_env(env)``: the same grid, agents, start rule and rules (moves, the collision rule,
coverage by standing on a cell), but shared knowledge with a sensing radius that spans the grid,
so the team's knowledge *is* the true map and what is covered.

The plan (``plan_tours``, once at t = 0, an mTSP heuristic on BFS distances):

1. the distance matrix D between all cells (one BFS per cell: O((H W)^2) memory per map, meant
   for the study's small grids);
2. a nearest-neighbour path through every coverable cell reachable from agent 0's start (the
   agents start next to each other), improved by 2-opt on the open path (first the best reversal
   for each i, passes until none improves, at most ``max_passes``);
3. the path cut into n consecutive segments that minimise the largest (distance from the start
   to the segment's first cell + the segment's length): a binary search on that makespan with a
   greedy cut (the segments are in path order; agent i takes segment i);
4. each agent's segment re-ordered as its own nearest-neighbour + 2-opt path from the agent's
   own start cell;
5. a second candidate: n routes grown at once (``parallel_nearest_neighbour``: the agent whose
   route would end earliest takes its nearest free cell), re-ordered the same way; the plan
   whose longest route is shorter is kept.

Execution (``make_planner``'s ``plan``): each agent heads for the lowest-ranked cell of its own
segment that is not covered yet (cells covered on the way are skipped), through shortest paths
that avoid the other agents, with the planners' unsticking; an agent whose segment is done helps
with the nearest uncovered cells (team matching).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxgen.baselines.planning import INF, make_planner
from jaxgen.env import GridCoverage, Knowledge, grid
from jaxgen.policy import Policy

MAX_PASSES = 20  # 2-opt passes (each tries every i); the study's maps converge in far fewer


def oracle_env(env: GridCoverage) -> GridCoverage:
    """``env`` with shared knowledge and a sensing radius of max(H, W) - 1: from t = 0 every
    agent knows the whole map, every agent's position and what the team has covered. Coverage
    and the collision rule are unchanged (a cell is covered only by standing on it)."""
    return GridCoverage(
        env.height,
        env.width,
        env.num_agents,
        num_waypoints=env.num_waypoints,
        view_radius=max(env.height, env.width) - 1,
        max_steps=env.max_steps,
        knowledge="shared",
        map_generator=env.map_generator,
        start=env.start,
        obs_radius=env.obs_radius,
        moving_obstacles=env.num_movers,
        mover_rule=env.mover_rule,
        patrol_reach=env.patrol_reach,
    )


def distance_matrix(passable: jax.Array) -> jax.Array:
    """int32[H W, H W]: BFS moves between every pair of cells (``grid.UNREACHED`` if none)."""
    h, w = passable.shape
    sources = jnp.eye(h * w, dtype=bool).reshape(h * w, h, w)
    fields = jax.vmap(grid.distance_field, in_axes=(None, 0))(passable, sources)
    return fields.reshape(h * w, h * w)


def nearest_neighbour_path(dist: jax.Array, valid: jax.Array, start: jax.Array) -> jax.Array:
    """int32[C + 1]: ``start``, then the valid cells in nearest-neighbour order, then -1 padding."""
    c = dist.shape[0]

    def visit(i, carry):
        visited, current, path = carry
        d = jnp.where(visited | ~valid, INF, dist[current])
        nxt = jnp.argmin(d).astype(jnp.int32)
        ok = d[nxt] < INF
        path = path.at[i + 1].set(jnp.where(ok, nxt, -1))
        return visited.at[nxt].set(visited[nxt] | ok), jnp.where(ok, nxt, current), path

    path = jnp.full((c + 1,), -1, jnp.int32).at[0].set(start)
    visited = jnp.zeros((c,), bool).at[start].set(True)
    _, _, path = jax.lax.fori_loop(0, c, visit, (visited, start, path))
    return path


def two_opt(dist: jax.Array, path: jax.Array, max_passes: int = MAX_PASSES) -> jax.Array:
    """2-opt on an open path with a fixed first cell (``path``: int32[C + 1], -1 padding).

    For each i in 1..m (m: the last real position) the best reversal of path[i..j], j >= i,
    is applied when it shortens the path; passes repeat until one changes nothing."""
    size = path.shape[0]
    m = jnp.sum(path >= 0) - 1  # index of the last real cell
    index = jnp.arange(size)

    def edge(a, b):  # cost of the edge a -> b, 0 past the end
        return jnp.where((a >= 0) & (b >= 0), dist[jnp.maximum(a, 0), jnp.maximum(b, 0)], 0)

    def improve_at(i, carry):
        path, changed = carry
        nxt = jnp.concatenate([path[1:], jnp.full((1,), -1, jnp.int32)])  # path[j + 1]
        before, first = path[i - 1], path[i]
        # delta of reversing path[i..j]: new edges (i-1 -> j) and (i -> j+1) for the old ones.
        delta = (edge(before, path) + edge(first, nxt)) - (edge(before, first) + edge(path, nxt))
        allowed = (index > i) & (index <= m) & (i <= m)
        delta = jnp.where(allowed, delta, 0)
        j = jnp.argmin(delta)
        better = delta[j] < 0
        flipped = jnp.where((index >= i) & (index <= j), path[jnp.clip(i + j - index, 0, size - 1)],
                            path)  # fmt: skip
        return jnp.where(better, flipped, path), changed | better

    def one_pass(carry):
        path, _, passes = carry
        path, changed = jax.lax.fori_loop(1, size, improve_at, (path, jnp.array(False)))
        return path, changed, passes + 1

    def cond(carry):
        _, changed, passes = carry
        return changed & (passes < max_passes)

    path, _, _ = jax.lax.while_loop(cond, one_pass, (path, jnp.array(True), jnp.int32(0)))
    return path


def split_path(dist: jax.Array, path: jax.Array, num_parts: int) -> jax.Array:
    """int32[C + 1]: the part (0..n-1) of each path position, -1 for padding and the start.

    Minimises the largest part cost (distance from the start to the part's first cell plus its
    length along the path) over cuts into consecutive parts: a binary search on that bound,
    each step a greedy scan that opens a new part when the bound would be exceeded."""
    size = path.shape[0]
    real = path >= 0
    start = path[0]
    safe = jnp.maximum(path, 0)
    step = jnp.where(real[1:], dist[safe[:-1], safe[1:]], 0)
    along = jnp.concatenate([jnp.zeros((1,), jnp.int32), jnp.cumsum(step)])  # cost to position
    approach = dist[start, safe]  # from the start to each position's cell

    def cut(bound):  # (parts used, part per position) of the greedy scan under ``bound``
        def scan(k, carry):
            part, first = carry
            over = (approach[first] + along[k] - along[first] > bound) & real[k]
            new_part = jnp.where(over, part[k - 1] + 1, jnp.maximum(part[k - 1], 0))
            first = jnp.where(over, k, first)
            label = jnp.where(real[k], new_part, -1)
            return part.at[k].set(label), first

        part = jnp.full((size,), -1, jnp.int32).at[1].set(jnp.where(real[1], 0, -1))
        part, _ = jax.lax.fori_loop(2, size, scan, (part, jnp.int32(1)))
        return jnp.max(part) + 1, part

    def bisect(carry):
        low, high = carry
        mid = (low + high) // 2
        fits = cut(mid)[0] <= num_parts
        return jnp.where(fits, low, mid + 1), jnp.where(fits, mid, high)

    total = along[jnp.sum(real) - 1] + jnp.max(jnp.where(real, approach, 0))
    low, _ = jax.lax.while_loop(lambda c: c[0] < c[1], bisect, (jnp.int32(0), total))
    return cut(low)[1]


def parallel_nearest_neighbour(dist: jax.Array, valid: jax.Array, starts: jax.Array) -> jax.Array:
    """int32[C]: the agent (0..n-1) each valid cell is given to, -1 for the others.

    n routes grow at once from the agents' ``starts``: repeatedly the agent whose route would
    end earliest after its nearest unassigned cell takes that cell (a min-max greedy)."""
    c, n = dist.shape[0], starts.shape[0]

    def give(_, carry):
        taken, current, cost, owner = carry
        d = jnp.where((taken | ~valid)[None, :], INF, dist[current])  # (n, C)
        nearest, gap = jnp.argmin(d, axis=1), jnp.min(d, axis=1)
        finish = jnp.where(gap < INF, cost + gap, INF)
        a = jnp.argmin(finish)
        ok, cell = finish[a] < INF, nearest[a]
        return (
            taken.at[cell].set(taken[cell] | ok),
            current.at[a].set(jnp.where(ok, cell, current[a])),
            cost.at[a].set(jnp.where(ok, finish[a], cost[a])),
            owner.at[cell].set(jnp.where(ok, a, owner[cell])),
        )

    taken = jnp.zeros((c,), bool).at[starts].set(True)
    init = (taken, starts, jnp.zeros((n,), jnp.int32), jnp.full((c,), -1, jnp.int32))
    return jax.lax.fori_loop(0, c, give, init)[3]


def _ranks(dist: jax.Array, own: jax.Array, starts: jax.Array, max_passes: int):
    """(int32[n, C] ranks, int32[n] planned route lengths): each agent's cells ordered as a
    nearest-neighbour + 2-opt path from its own start."""

    def route(cells, first):
        path = two_opt(dist, nearest_neighbour_path(dist, cells, first), max_passes)
        real = path >= 0
        safe = jnp.maximum(path, 0)
        length = jnp.sum(jnp.where(real[1:], dist[safe[:-1], safe[1:]], 0))
        order = jnp.arange(path.shape[0], dtype=jnp.int32)
        rank = jnp.full((dist.shape[0],), INF, jnp.int32).at[safe].min(jnp.where(real, order, INF))
        return jnp.where(cells, rank, INF), length

    return jax.vmap(route)(own, starts)


class TourProblem(NamedTuple):
    """What the tours are planned on (``tour_problem``): all over the flattened H W cells."""

    passable: jax.Array  # bool[H, W]
    dist: jax.Array  # int32[H W, H W], ``distance_matrix(passable)``
    starts: jax.Array  # int32[n], the agents' cells
    valid: jax.Array  # bool[H W], the passable cells reachable from agent 0's start


def tour_problem(knowledge: Knowledge) -> TourProblem:
    """The team's map at t = 0 (in ``oracle_env`` the whole map) as a ``TourProblem``."""
    w = knowledge.seen.shape[2]
    passable = ~knowledge.known_obstacle[0]
    dist = distance_matrix(passable)
    positions = knowledge.positions
    starts = (positions[:, 0] * w + positions[:, 1]).astype(jnp.int32)
    valid = (dist[starts[0]] < INF) & passable.reshape(-1)
    return TourProblem(passable, dist, starts, valid)


def plan_tours(
    knowledge: Knowledge, max_passes: int = MAX_PASSES, problem: TourProblem | None = None
) -> jax.Array:
    """int32[n, H W]: each cell's rank in its agent's tour (``INF`` outside it), from the team's
    knowledge at t = 0 (in ``oracle_env`` that is the whole map); ``problem``: its
    ``tour_problem`` when the caller has it already.

    Two candidate plans, the one with the shorter longest route is kept: (a) one
    nearest-neighbour + 2-opt path from agent 0's start, cut by ``split_path``; (b) the parts of
    ``parallel_nearest_neighbour``. In both, each agent's part is then re-ordered from its own
    start (``_ranks``)."""
    n, h, w = knowledge.seen.shape
    _, dist, starts, valid = problem if problem is not None else tour_problem(knowledge)
    path = two_opt(dist, nearest_neighbour_path(dist, valid, starts[0]), max_passes)
    part = split_path(dist, path, n)
    agents = jnp.arange(n)[:, None]
    own_split = (
        jnp.zeros((n, h * w), bool)
        .at[agents, jnp.maximum(path, 0)[None, :]]
        .max((part[None, :] == agents) & (path >= 0)[None, :])
    )  # (n, H W): the cells of each agent's part
    own_parallel = parallel_nearest_neighbour(dist, valid, starts)[None, :] == agents
    rank_a, length_a = _ranks(dist, own_split, starts, max_passes)
    rank_b, length_b = _ranks(dist, own_parallel, starts, max_passes)
    return jnp.where(jnp.max(length_b) < jnp.max(length_a), rank_b, rank_a)


def oracle_planner(env: GridCoverage, unstick_prob: float = 0.5) -> Policy:
    """The oracle (module docstring): ``plan_tours`` at t = 0, executed by ``make_planner``.

    Raises:
      ValueError: ``env`` is not an oracle env (shared knowledge, sensing the whole grid).
    """
    if env.knowledge != "shared" or env.view_radius < max(env.height, env.width) - 1:
        raise ValueError(
            "oracle_planner needs oracle_env(env) (knowledge='shared', view_radius >="
            f" {max(env.height, env.width) - 1}), got knowledge={env.knowledge!r},"
            f" view_radius={env.view_radius}"
        )
    return make_planner(env, False, unstick_prob, name="oracle", plan=plan_tours)
