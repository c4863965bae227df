"""Greedy nearest-frontier and waypoint-follower controllers (same knowledge as the agents).

Both plan on each agent's *known* map: cells it has not sensed are assumed free, known obstacles
and the agents it currently senses are avoided. Per agent and step:

1. two BFS distance fields from the agent, one avoiding the agents it sees and one ignoring them;
2. a target: its next assigned waypoint that it does not know to be reached and can reach
   (follower), otherwise a frontier cell (a cell it does not know to be covered). With shared
   knowledge, frontier targets are matched greedily over the whole team — repeatedly the globally
   nearest (agent, cell) pair — so no two agents chase the same cell; with private knowledge each
   agent takes its own nearest frontier cell (it cannot know the others' plans);
3. the first move of a shortest path to the target (a BFS from the target that stops once the
   agent's neighbours are reached), avoiding the agents it sees when that is possible;
   ``greedy_split`` (coordinated, no more information than the follower gets at t = 0): each
   agent first takes frontier cells of its own part of a balanced split of the grid.
4. an agent whose last move was blocked (it has not moved), or that is back where it was two
   steps ago (an A-B-A oscillation) while it senses another agent, takes a uniformly random allowed move with probability
   ``unstick_prob``. This breaks the symmetric deadlocks (two agents meeting head on in a
   corridor) and the livelocks (two agents whose avoid-each-other routes make their nearest
   targets flip every step, so they shuttle in step without ever being blocked) that a
   deterministic greedy falls into under the collision rules.
An agent with no target left makes a random allowed move.

``waypoints_only`` (the paper's GA column: agents visit W* in order and stop) is the follower
without step 2's frontier: an agent with no waypoint left stops. The env has no stay action, so a
stopped agent makes a move that covers nothing new: one it knows is blocked (a wall or a known
obstacle: it stays, and the env counts a blocked move), else one onto a neighbour it knows is
covered (so it steps back and forth between covered cells), else its first allowed move (only an
agent that never moved, with no waypoint and no covered neighbour).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from jaxgen.env import GridCoverage, Knowledge, Observation, constants, grid
from jaxgen.env.grid import split_regions
from jaxgen.policy import MoveHistory, Policy, masked_uniform, stuck_or_oscillating

INF = grid.UNREACHED


@struct.dataclass
class PlannerState:
    """Policy state of the planners.

    Attributes:
      history: where each agent was one and two moves ago (the unstick rule's blocked and
        A-B-A tests, ``jaxgen.policy.stuck_or_oscillating``).
      waypoint_agent: which agent each waypoint is assigned to (-1 when there are no agents).
      waypoint_order: the waypoint's place in its agent's visiting order.
      region: the split planner's part of the grid per agent (``split_regions``); shape
        (n, 0) for the other planners.
      rank: a planned visiting order per agent (``make_planner``'s ``plan``: the oracle's
        tours): the cell's place in the agent's own tour, ``INF`` for cells of other tours;
        shape (n, 0) for the planners without a plan.
    """

    history: MoveHistory
    waypoint_agent: jax.Array  # (k,) int32
    waypoint_order: jax.Array  # (k,) int32
    region: jax.Array  # (n, H * W) bool, or (n, 0)
    rank: jax.Array  # (n, H * W) int32, or (n, 0)


def assign_waypoints(positions: jax.Array, waypoints: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Balanced greedy tours: at most ceil(k / n) waypoints per agent.

    Repeatedly gives the globally nearest (agent, waypoint) pair — Manhattan distance from the end
    of the agent's tour so far, since the map is unknown at the start — to that agent.

    Returns:
      (waypoint_agent int32[k], waypoint_order int32[k]).
    """
    n, k = positions.shape[0], waypoints.shape[0]
    if k == 0:
        return jnp.zeros((0,), jnp.int32), jnp.zeros((0,), jnp.int32)
    capacity = math.ceil(k / n)

    def give(_, carry):
        tails, counts, agent, order = carry
        dist = jnp.sum(jnp.abs(tails[:, None, :] - waypoints[None, :, :]), axis=-1)  # (n, k)
        free = (counts < capacity)[:, None] & (agent < 0)[None, :]
        flat = jnp.argmin(jnp.where(free, dist, INF))
        a, w = flat // k, flat % k
        order = order.at[w].set(counts[a])
        agent = agent.at[w].set(a)
        counts = counts.at[a].add(1)
        tails = tails.at[a].set(waypoints[w])
        return tails, counts, agent, order

    init = (
        positions,
        jnp.zeros((n,), jnp.int32),
        -jnp.ones((k,), jnp.int32),
        jnp.zeros((k,), jnp.int32),
    )
    _, _, agent, order = jax.lax.fori_loop(0, k, give, init)
    return agent, order


def _neighbours(position: jax.Array, height: int, width: int) -> tuple[jax.Array, jax.Array]:
    """(clipped neighbour cells int32[4, 2], inside-the-grid mask bool[4]) in action order."""
    nbr = position[None, :] + jnp.asarray(constants.MOVES)
    inside = (nbr[:, 0] >= 0) & (nbr[:, 0] < height) & (nbr[:, 1] >= 0) & (nbr[:, 1] < width)
    return jnp.clip(nbr, 0, jnp.array([[height - 1, width - 1]])), inside


def _first_move(
    position: jax.Array, target: jax.Array, passable: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(action, found): the first move of a shortest path from ``position`` to ``target``."""
    h, w = passable.shape
    nbr, inside = _neighbours(position, h, w)
    open_nbr = inside & passable[nbr[:, 0], nbr[:, 1]]
    source = jnp.zeros((h, w), bool).at[target[0], target[1]].set(True)
    # Only the nearest neighbours matter (argmin, ties by action order): stop at their layer.
    d = grid.distances_at(passable, source, nbr, open_nbr, slack=0)
    return jnp.argmin(d).astype(jnp.int32), jnp.min(d) < INF


def _stop_move(position: jax.Array, known_covered: jax.Array, allowed: jax.Array) -> jax.Array:
    """int32: the move of an agent that has stopped (module docstring, ``waypoints_only``): the
    first move it knows is blocked, else the first allowed one onto a cell it knows is covered,
    else its first allowed move."""
    h, w = known_covered.shape
    nbr, _ = _neighbours(position, h, w)
    onto_covered = allowed & known_covered[nbr[:, 0], nbr[:, 1]]
    pick = jnp.where(
        jnp.any(~allowed), ~allowed, jnp.where(jnp.any(onto_covered), onto_covered, allowed)
    )
    return jnp.argmax(pick).astype(jnp.int32)


class _Fields(struct.PyTreeNode):
    d_avoid: jax.Array  # (H, W) BFS distance avoiding the agents in view
    d_free: jax.Array  # (H, W) BFS distance ignoring agents
    passable_avoid: jax.Array  # (H, W)
    passable_free: jax.Array  # (H, W)


def _fields(position, known_obstacle, others) -> _Fields:
    h, w = known_obstacle.shape
    source = jnp.zeros((h, w), bool).at[position[0], position[1]].set(True)
    passable_free = ~known_obstacle
    passable_avoid = passable_free & ~others
    return _Fields(
        d_avoid=grid.distance_field(passable_avoid, source),
        d_free=grid.distance_field(passable_free, source),
        passable_avoid=passable_avoid,
        passable_free=passable_free,
    )


def _frontier_cost(fields: _Fields, frontier: jax.Array) -> jax.Array:
    """int32[H*W] cost of each frontier cell: paths that avoid agents first, through agents after."""
    h, w = frontier.shape
    cost = jnp.where(fields.d_avoid < INF, fields.d_avoid, fields.d_free + h * w)
    return jnp.where(frontier & (fields.d_free < INF), cost, INF).reshape(-1)


def _match(cost: jax.Array) -> jax.Array:
    """Greedy team matching on cost int32[n, C]: target cell per agent, -1 if none."""
    n = cost.shape[0]

    def pick(_, carry):
        cost, target = carry
        flat = jnp.argmin(cost)
        a, c = flat // cost.shape[1], flat % cost.shape[1]
        ok = cost[a, c] < INF
        target = target.at[a].set(jnp.where(ok, c, target[a]))
        cost = jnp.where(ok, cost.at[a, :].set(INF).at[:, c].set(INF), cost)
        return cost, target

    _, target = jax.lax.fori_loop(0, n, pick, (cost, -jnp.ones((n,), jnp.int32)))
    return target


def make_planner(
    env: GridCoverage,
    follow_waypoints: bool,
    unstick_prob: float = 0.5,
    name: str | None = None,
    split: bool = False,
    plan: Callable[[Knowledge], jax.Array] | None = None,
    then_frontier: bool = True,
) -> Policy:
    """Builds the greedy frontier (``follow_waypoints=False``) or the waypoint follower;
    ``split``: frontier cells of the agent's own part of ``split_regions`` come first (the
    coordinated ``greedy_split``); ``plan``: called once at t = 0 with the knowledge, gives
    int32[n, H * W] visiting ranks (``PlannerState.rank``); the uncovered cells of an agent's own
    tour come first, lowest rank first (the oracle, ``jaxgen.baselines.oracle``);
    ``then_frontier=False`` (follower only): an agent with no waypoint left stops (the module
    docstring, ``waypoints_only``) instead of going on as greedy frontier.

    (A factory of the nested pure ``init`` / ``act`` over the static env, hence longer than 60
    lines; the BFS helpers it calls are module-level functions.)"""
    if not 0.0 <= unstick_prob <= 1.0:
        raise ValueError(f"unstick_prob must be in [0, 1], got {unstick_prob!r}")
    if not then_frontier and not follow_waypoints:
        raise ValueError("then_frontier=False needs follow_waypoints=True (a follower that stops)")
    h, w, n = env.height, env.width, env.num_agents
    shared = env.knowledge == "shared"

    def init(key: jax.Array, knowledge: Knowledge) -> PlannerState:
        del key
        agent, order = assign_waypoints(knowledge.positions, knowledge.waypoints)
        region = split_regions(knowledge.positions, h, w) if split else jnp.zeros((n, 0), bool)
        rank = plan(knowledge) if plan is not None else jnp.zeros((n, 0), jnp.int32)
        return PlannerState(MoveHistory.start(knowledge), agent, order, region, rank)

    def waypoint_target(i, fields: _Fields, knowledge: Knowledge, state: PlannerState):
        # Only called when there are waypoints (k > 0).
        wp = knowledge.waypoints
        reachable = fields.d_free[wp[:, 0], wp[:, 1]] < INF
        mine = (state.waypoint_agent == i) & ~knowledge.known_reached[i] & reachable
        rank = jnp.where(mine, state.waypoint_order, INF)
        cell = wp[jnp.argmin(rank)]
        return cell[0] * w + cell[1], jnp.any(mine)

    def act(key: jax.Array, knowledge: Knowledge, obs: Observation, state: PlannerState):
        positions = knowledge.positions
        others = knowledge.dynamic_obstacles()  # (n, H, W): agents and movers it senses now
        fields = jax.vmap(_fields)(positions, knowledge.known_obstacle, others)
        frontier = ~knowledge.known_covered & ~knowledge.known_obstacle  # (n, H, W)
        cost = jax.vmap(_frontier_cost)(fields, frontier)  # (n, H*W)
        if split:  # another agent's part only once the own part has no reachable frontier
            cost = jnp.where(state.region | (cost >= INF), cost, cost + 4 * h * w)
        if plan is not None:  # the own tour in its order first (ranks < H W), then the nearest
            own = (state.rank < INF) & (cost < INF)
            cost = jnp.where(own, state.rank, jnp.where(cost < INF, cost + 4 * h * w, cost))
        if follow_waypoints and knowledge.waypoints.shape[0]:
            wp_cell, has_wp = jax.vmap(waypoint_target, in_axes=(0, 0, None, None))(
                jnp.arange(n), fields, knowledge, state
            )
        else:
            wp_cell, has_wp = jnp.zeros((n,), jnp.int32), jnp.zeros((n,), bool)
        cost = jnp.where(has_wp[:, None], INF, cost)
        if shared:
            frontier_cell = _match(cost)
        else:
            frontier_cell = jnp.where(jnp.min(cost, axis=1) < INF, jnp.argmin(cost, axis=1), -1)
        cell = jnp.where(has_wp, wp_cell, frontier_cell)
        has_target = cell >= 0
        target = jnp.stack([cell // w, cell % w], axis=1).astype(jnp.int32)
        target = jnp.where(has_target[:, None], target, positions)
        avoid = fields.d_avoid[jnp.arange(n), target[:, 0], target[:, 1]] < INF
        passable = jnp.where(avoid[:, None, None], fields.passable_avoid, fields.passable_free)
        planned, found = jax.vmap(_first_move)(positions, target, passable)
        key_random, key_unstick = jax.random.split(key)
        random_moves = masked_uniform(key_random, obs.action_mask)
        unstick = stuck_or_oscillating(knowledge, state.history) & jax.random.bernoulli(
            key_unstick, unstick_prob, (n,)
        )
        use_plan = has_target & found & ~unstick
        actions = jnp.where(use_plan, planned, random_moves)
        if not then_frontier:  # no waypoint left: stop (module docstring)
            actions = jnp.where(
                has_wp,
                actions,
                jax.vmap(_stop_move)(positions, knowledge.known_covered, obs.action_mask),
            )
        return actions, state.replace(history=state.history.advance(knowledge))

    default = "waypoint_follower" if follow_waypoints else "greedy_frontier"
    return Policy(name or default, init, act)


def greedy_frontier(env: GridCoverage, unstick_prob: float = 0.5) -> Policy:
    """Greedy nearest-frontier coverage (see the module docstring)."""
    return make_planner(env, follow_waypoints=False, unstick_prob=unstick_prob)


def greedy_split(env: GridCoverage, unstick_prob: float = 0.5) -> Policy:
    """Coordinated greedy frontier: each agent prefers the frontier cells of its own part of a
    balanced split of the grid (``split_regions``), built at t = 0 from the start positions and
    the grid size only, no more than the waypoint follower is given."""
    return make_planner(env, False, unstick_prob, name="greedy_split", split=True)


def waypoint_follower(env: GridCoverage, unstick_prob: float = 0.5) -> Policy:
    """Visits the agent's assigned waypoints in order, then continues as greedy frontier."""
    return make_planner(env, follow_waypoints=True, unstick_prob=unstick_prob)


def waypoints_only(env: GridCoverage, unstick_prob: float = 0.5) -> Policy:
    """Visits the agent's assigned waypoints in order, then stops (the paper's GA column; see
    the module docstring for what a stopped agent does in an env without a stay action)."""
    return make_planner(env, True, unstick_prob, name="waypoints_only", then_frontier=False)
