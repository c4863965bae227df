"""Oracle v2: the oracle's tours from a routing solver (OR-Tools), an optional dependency.

``oracle_planner``'s plan (``jaxgen.baselines.oracle.plan_tours``) is a hand-written mTSP
heuristic. This module improves it with a solver made for the job: a min-max multi-vehicle
routing problem over the BFS distances between cells (one open route per agent from its own
start cell, every coverable cell visited once; the objective ``100 * longest route + total
length``), solved by OR-Tools' routing solver with guided local search from ``plan_tours``' routes
(so it is never longer than the heuristic's plan) under a time limit per map.

A makespan plan is not the best plan for every budget: it may give up early coverage for a
shorter longest route (at T = 25 a nearest-frontier walk covers more than it at n = 1). With
``budget`` (steps, or ``"tight"``: the map's ceil(1.3 LB)) the plan maximises the cells visited
within that many moves instead (a prize-collecting routing problem: every cell a disjunction whose
penalty outweighs any route length, each route at most ``budget`` moves), warm-started from the
makespan plan's routes cut at the budget; where the makespan plan fits in the budget it is kept.

A time-limited search depends on the machine's speed, so its plans are computed once per map
and kept (``RoutePlans``, saved as ``.npz``): evaluating from a saved set of plans gives the same
bits every time. The execution is the oracle's (``make_planner`` with the plan's ranks).

Install the solver with ``pip install 'jaxgen[oracle]'`` (``ortools``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import tempfile
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.baselines.oracle import oracle_planner, plan_tours, tour_problem
from jaxgen.baselines.planning import INF, make_planner
from jaxgen.env import GridCoverage, Knowledge
from jaxgen.policy import Policy

SPAN_COST = 100  # weight of the longest route against the total length in the objective
STATS = ("makespan", "heuristic_makespan", "solve_s", "planned_cells", "heuristic_cells")


def _ortools():
    try:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2
    except ImportError as error:  # an optional dependency
        raise ImportError(
            "oracle v2 needs OR-Tools: pip install 'jaxgen[oracle]' (or pip install ortools)"
        ) from error
    return pywrapcp, routing_enums_pb2


def route_lengths(dist: np.ndarray, routes: list[list[int]], starts: list[int]) -> list[int]:
    """Moves along each open route (cells, after its start cell) by the distances ``dist``."""
    paths = [[s, *r] for s, r in zip(starts, routes, strict=True)]
    return [int(sum(dist[a, b] for a, b in zip(p[:-1], p[1:], strict=True))) for p in paths]


def ranks_to_routes(rank: np.ndarray, starts: list[int], valid: np.ndarray) -> list[list[int]]:
    """Each agent's cells (start excluded) in rank order; every valid cell in one route (a cell
    that no rank covers goes to the end of the route of the agent with the lowest rank row)."""
    taken = np.zeros(valid.shape, bool)
    taken[starts] = True
    routes = []
    for a in range(len(starts)):
        order = [int(c) for c in np.argsort(rank[a], kind="stable") if rank[a, c] < INF]
        route = [c for c in order if valid[c] and not taken[c]]
        taken[route] = True
        routes.append(route)
    routes[0] += [int(c) for c in np.flatnonzero(valid & ~taken)]
    return routes


def routes_to_ranks(routes: list[list[int]], starts: list[int], num_cells: int) -> np.ndarray:
    """int32[n, C]: the cell's position along its agent's route (the start cell 0), INF elsewhere."""
    rank = np.full((len(starts), num_cells), INF, np.int32)
    for a, (start, route) in enumerate(zip(starts, routes, strict=True)):
        rank[a, start] = 0
        rank[a, route] = np.arange(1, len(route) + 1)
    return rank


class _OpenRoutes:
    """OR-Tools' routing model of open routes over BFS distances: one vehicle per agent from its
    start cell, ending anywhere (a free arc to a shared end node), the cells ``valid`` minus the
    starts as the other nodes, arc cost = moves, and a ``moves`` dimension of at most
    ``capacity`` per route. The two problems of this module add their objective to it."""

    def __init__(self, dist: np.ndarray, starts: list[int], valid: np.ndarray, capacity: int):
        pywrapcp, enums = _ortools()
        start_set = set(starts)
        cells = [int(c) for c in np.flatnonzero(valid) if c not in start_set]
        self.nodes = list(starts) + cells  # node k is cell nodes[k]; node len(nodes) the end
        self.node_of = {c: k for k, c in enumerate(self.nodes)}
        self.n, size = len(starts), len(self.nodes) + 1
        matrix = np.zeros((size, size), np.int64)
        matrix[:-1, :-1] = dist[np.ix_(self.nodes, self.nodes)]
        matrix[-1, :] = 10 * matrix.max() + 1  # nothing leaves the end
        matrix[:, -1] = 0  # open routes: ending anywhere is free
        self.manager = pywrapcp.RoutingIndexManager(size, self.n, list(range(self.n)),
                                                    [size - 1] * self.n)  # fmt: skip
        self.model = pywrapcp.RoutingModel(self.manager)
        transit = self.model.RegisterTransitMatrix(matrix.tolist())
        self.model.SetArcCostEvaluatorOfAllVehicles(transit)
        self.model.AddDimension(transit, 0, int(capacity), True, "moves")
        self.params = pywrapcp.DefaultRoutingSearchParameters()
        self.params.local_search_metaheuristic = enums.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH

    def solve(self, initial: list[list[int]], time_limit_s: float) -> list[list[int]] | None:
        """Guided local search from ``initial`` (cells) for ``time_limit_s`` s; None if OR-Tools
        finds no solution (or cannot read ``initial``)."""
        model, manager = self.model, self.manager
        self.params.time_limit.FromMilliseconds(max(int(1000 * time_limit_s), 1))
        model.CloseModelWithParameters(self.params)
        start_routes = [[self.node_of[c] for c in route] for route in initial]
        assignment = model.ReadAssignmentFromRoutes(start_routes, True)
        solution = (
            model.SolveFromAssignmentWithParameters(assignment, self.params) if assignment else None
        )
        if solution is None:
            return None
        routes = []
        for v in range(self.n):
            index, route = solution.Value(model.NextVar(model.Start(v))), []
            while not model.IsEnd(index):
                route.append(self.nodes[manager.IndexToNode(index)])
                index = solution.Value(model.NextVar(index))
            routes.append(route)
        return routes


def solve_routes(
    dist: np.ndarray,
    starts: list[int],
    valid: np.ndarray,
    initial: list[list[int]],
    time_limit_s: float,
) -> list[list[int]]:
    """Min-max open routes from ``starts`` through every ``valid`` cell (OR-Tools, guided local
    search from ``initial`` for ``time_limit_s`` seconds); the better of it and ``initial``."""
    problem = _OpenRoutes(
        dist, starts, valid, capacity=int(dist[np.ix_(valid, valid)].astype(np.int64).sum()) + 1
    )
    problem.model.GetDimensionOrDie("moves").SetGlobalSpanCostCoefficient(SPAN_COST)
    routes = problem.solve(initial, time_limit_s)
    if routes is None:
        return initial
    better = max(route_lengths(dist, routes, starts)) <= max(route_lengths(dist, initial, starts))
    return routes if better else initial


def cut_routes(
    dist: np.ndarray, routes: list[list[int]], starts: list[int], budget: int
) -> list[list[int]]:
    """Each route's longest prefix of at most ``budget`` moves."""
    out = []
    for start, route in zip(starts, routes, strict=True):
        moves, prev, kept = 0, start, []
        for c in route:
            moves += int(dist[prev, c])
            if moves > budget:
                break
            kept.append(c)
            prev = c
        out.append(kept)
    return out


def nearest_routes(
    dist: np.ndarray, starts: list[int], valid: np.ndarray, budget: int
) -> list[list[int]]:
    """Greedy routes of at most ``budget`` moves: the agent with the fewest moves so far goes to
    its nearest unvisited cell (lowest index first on ties) while that fits in its budget: the
    nearest-frontier walk with the whole map known, a second warm start of the budget plan."""
    n = len(starts)
    left = np.asarray(valid, bool).copy()
    left[starts] = False
    moves, at, routes, active = [0] * n, list(starts), [[] for _ in starts], list(range(n))
    while active and left.any():
        a = min(active, key=lambda i: (moves[i], i))
        d = np.where(left, dist[at[a]], INF)  # (INF: unreachable, never within the budget)
        c = int(np.argmin(d))
        if moves[a] + int(d[c]) > budget:
            active.remove(a)
            continue
        moves[a] += int(d[c])
        at[a] = c
        routes[a].append(c)
        left[c] = False
    return routes


SIMPLE_PATH_EXPANSIONS = 20_000  # cells the depth-first search may step into, per agent


def simple_path_routes(
    dist: np.ndarray,
    starts: list[int],
    valid: np.ndarray,
    budget: int,
    max_expansions: int = SIMPLE_PATH_EXPANSIONS,
) -> list[list[int]]:
    """Routes that are simple walks (each move to a 4-neighbour never visited before), agent
    by agent over the cells no earlier route takes: per agent the longest found by a
    depth-first search in Warnsdorff order (the neighbour with the fewest onward moves first,
    the lowest index on ties), stopped at ``budget`` moves (then the route visits budget + 1
    cells, the most any route can) or after ``max_expansions`` steps into a cell.

    The third warm start of the budget plan: at short budgets the longest simple walk is the
    best route and a local search from a prize-collecting start may not find it (at n = 1,
    T = 25 the budget plans visited 24.76 of at most 26 cells on held-out maps). Deterministic:
    no clock, no randomness. Hand-written (a bounded DFS; OR-Tools' routing model is what is
    improved from it)."""
    valid = np.asarray(valid, bool)
    taken = np.zeros(valid.shape, bool)
    taken[list(starts)] = True
    neighbours = {int(c): [int(v) for v in np.flatnonzero((dist[c] == 1) & valid)]
                  for c in np.flatnonzero(valid)}  # fmt: skip
    routes = []
    for start in starts:
        best = _longest_simple_walk(int(start), neighbours, taken, budget, max_expansions)
        taken[best] = True
        routes.append(best)
    return routes


def _longest_simple_walk(start, neighbours, taken, budget, max_expansions) -> list[int]:
    """``simple_path_routes``' search for one agent (``taken``: cells it may not enter; left
    as it was found). Iterative (a stack of the cells still to try at each depth), so long
    budgets do not meet Python's recursion limit."""

    def options(c: int) -> list[int]:  # to try, the best last (popped first)
        free = [v for v in neighbours.get(c, ()) if not taken[v]]
        onward = {v: sum(not taken[u] for u in neighbours[v]) for v in free}
        return sorted(free, key=lambda v: (onward[v], v), reverse=True)

    best: list[int] = []
    path: list[int] = []
    stack = [options(start)]
    count = 0
    while stack and len(path) < budget and count < max_expansions:
        if not stack[-1]:  # every option of this depth tried: step back
            stack.pop()
            if path:
                taken[path.pop()] = False
            continue
        v = stack[-1].pop()
        count += 1
        taken[v] = True
        path.append(v)
        if len(path) > len(best):
            best = list(path)
        stack.append(options(v))
    for c in path:  # leave ``taken`` as it was found
        taken[c] = False
    return best


def lower_bound(dist: np.ndarray, starts: list[int], valid: np.ndarray) -> int:
    """The protocol's makespan lower bound from the plan's inputs (as
    ``jaxgen.evaluate.makespan_lower_bound``): max(ceil((F - n) / n), the farthest cell's distance
    to its nearest start). A host-side twin: the plan runs in a ``pure_callback`` and baselines
    sit below evaluate in the import layers; a test keeps the two (and ``tight_budget``) equal."""
    n, f = len(starts), int(valid.sum())
    farthest = int(dist[np.ix_(starts, np.flatnonzero(valid))].min(axis=0).max())
    return max(-(-(f - n) // n), farthest)


def budget_steps(budget: int | str, dist: np.ndarray, starts: list[int], valid: np.ndarray) -> int:
    """``budget`` in moves: an int as it is, ``"tight"`` the map's ceil(1.3 LB) (at least 1)."""
    if budget == "tight":
        return max((13 * lower_bound(dist, starts, valid) + 9) // 10, 1)
    return int(budget)


def solve_budget_routes(
    dist: np.ndarray,
    starts: list[int],
    valid: np.ndarray,
    initial: list[list[int]],
    budget: int,
    time_limit_s: float,
) -> list[list[int]]:
    """Open routes from ``starts`` of at most ``budget`` moves each that visit as many ``valid``
    cells as they can (then the shortest; OR-Tools, guided local search for ``time_limit_s``
    seconds from the best of ``initial`` cut at the budget, ``nearest_routes`` and
    ``simple_path_routes``); the better of it and that start. A start that visits the most
    cells any routes can (budget new cells per agent, or every cell) is returned as it is."""
    candidates = (
        cut_routes(dist, initial, starts, budget),
        nearest_routes(dist, starts, valid, budget),
        simple_path_routes(dist, starts, valid, budget),
    )
    initial = max(candidates, key=lambda routes: sum(map(len, routes)))  # the first on ties
    most = min(len(starts) * int(budget), int(np.asarray(valid, bool).sum()) - len(set(starts)))
    if sum(map(len, initial)) >= most:
        return initial
    problem = _OpenRoutes(dist, starts, valid, capacity=budget)  # each route <= budget moves
    penalty = len(starts) * int(budget) + 1  # one more cell outweighs any total length
    for k in range(len(starts), len(problem.nodes)):
        problem.model.AddDisjunction([problem.manager.NodeToIndex(k)], penalty)
    routes = problem.solve(initial, time_limit_s)
    if routes is None:
        return initial
    ok = max(route_lengths(dist, routes, starts)) <= budget
    better = ok and sum(map(len, routes)) >= sum(map(len, initial))
    return routes if better else initial


@dataclasses.dataclass
class RoutePlans:
    """Solved plans by map (the passable cells and the start cells), with per-map statistics.

    ``plans[key]``: int32[n, H W] ranks (``plan_tours``' convention); ``stats[key]``: the solver's
    longest route, the heuristic's, and the seconds it took (``STATS``; a budget plan, key
    ``<map key>-T<moves>``, has no heuristic longest route but the cells its routes visit and
    those of the makespan plan cut at the budget; the file holds NaN for a missing field).
    ``save`` / ``load`` keep them in one ``.npz`` (written to a temporary file, then renamed)."""

    time_limit_s: float = 1.0
    plans: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    stats: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    solves: int = 0  # plans solved by this object (not loaded)
    upgrades: int = 0  # loaded budget plans replaced by a better simple-walk start

    @staticmethod
    def key(passable: np.ndarray, starts: np.ndarray) -> str:
        data = np.packbits(np.asarray(passable, bool)).tobytes() + np.asarray(starts).tobytes()
        shape = np.asarray(passable).shape
        return f"{shape[0]}x{shape[1]}-n{len(starts)}-" + hashlib.sha256(data).hexdigest()[:24]

    def solve(self, dist, rank, starts, valid, passable, budget=None) -> np.ndarray:
        """Host side of ``routing_oracle``'s plan: the saved plan of this map (and budget), else
        a solve (the makespan plan first: a budget plan starts from it)."""
        starts = [int(s) for s in np.asarray(starts)]
        key = self.key(passable, np.asarray(starts))
        dist, valid = np.asarray(dist), np.asarray(valid, bool)
        if key not in self.plans:
            initial = ranks_to_routes(np.asarray(rank), starts, valid)
            t0 = time.perf_counter()
            routes = solve_routes(dist, starts, valid, initial, self.time_limit_s)
            seconds = time.perf_counter() - t0
            self.plans[key] = routes_to_ranks(routes, starts, dist.shape[0])
            self.stats[key] = {
                "makespan": max(route_lengths(dist, routes, starts)),
                "heuristic_makespan": max(route_lengths(dist, initial, starts)),
                "solve_s": round(seconds, 3),
            }
            self.solves += 1
        if budget is None:
            return self.plans[key]
        moves = budget_steps(budget, dist, starts, valid)
        if self.stats[key]["makespan"] <= moves:  # the makespan plan fits in the budget
            return self.plans[key]
        budget_key = f"{key}-T{moves}"
        if budget_key not in self.plans:
            full = ranks_to_routes(self.plans[key], starts, valid)
            t0 = time.perf_counter()
            routes = solve_budget_routes(dist, starts, valid, full, moves, self.time_limit_s)
            seconds = time.perf_counter() - t0
            self.plans[budget_key] = routes_to_ranks(routes, starts, dist.shape[0])
            self.stats[budget_key] = {
                "makespan": max(route_lengths(dist, routes, starts)),
                "solve_s": round(seconds, 3),
                "planned_cells": sum(map(len, routes)) + len(starts),
                "heuristic_cells": sum(map(len, cut_routes(dist, full, starts, moves)))
                + len(starts),
            }
            self.solves += 1
        else:
            self._upgrade(budget_key, dist, starts, valid, moves)
        return self.plans[budget_key]

    def _upgrade(self, budget_key, dist, starts, valid, moves) -> None:
        """A budget plan from a file of before ``simple_path_routes`` (a warm start of the budget
        solve since): replaced by the simple walks where they visit more cells (deterministic,
        so a file upgraded once replays the same bits)."""
        routes = simple_path_routes(dist, starts, valid, moves)
        cells = sum(map(len, routes)) + len(starts)
        if cells > self.stats[budget_key].get("planned_cells", np.inf):
            self.plans[budget_key] = routes_to_ranks(routes, starts, dist.shape[0])
            self.stats[budget_key].update(
                makespan=max(route_lengths(dist, routes, starts)), planned_cells=cells
            )
            self.upgrades += 1

    def save(self, path: str | os.PathLike) -> None:
        keys = sorted(self.plans)
        arrays: dict[str, Any] = {"keys": np.array(keys), "time_limit_s": self.time_limit_s}
        for name in STATS:
            arrays[name] = np.array([self.stats[k].get(name, np.nan) for k in keys], np.float64)
        for i, k in enumerate(keys):
            arrays[f"plan_{i}"] = self.plans[k].astype(np.int32)
        folder = os.path.dirname(os.path.abspath(path))
        with tempfile.NamedTemporaryFile(dir=folder, suffix=".npz", delete=False) as f:
            np.savez_compressed(f, **arrays)
        os.chmod(f.name, 0o644)  # (a temporary file is private to its owner)
        os.replace(f.name, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> RoutePlans:
        """Raises ValueError: ``path`` is not a file that ``save`` wrote."""
        with np.load(path) as data:
            if "keys" not in data or "time_limit_s" not in data:
                raise ValueError(f"{os.fspath(path)!r} is not a RoutePlans file (RoutePlans.save)")
            keys = [str(k) for k in data["keys"]]
            plans = {k: data[f"plan_{i}"] for i, k in enumerate(keys)}
            names = [name for name in STATS if name in data]  # files before budget plans: 3
            stats = {
                k: {name: float(data[name][i]) for name in names if np.isfinite(data[name][i])}
                for i, k in enumerate(keys)
            }
            return cls(float(data["time_limit_s"]), plans, stats)


def routing_plan(plans: RoutePlans, budget: int | str | None = None):
    """A ``make_planner`` plan: ``plan_tours`` in JAX, then OR-Tools on the host
    (``jax.pure_callback``, one map at a time under ``vmap``), or the saved plan of the map;
    ``budget``: the plan for that budget (``RoutePlans.solve``)."""
    solve = functools.partial(plans.solve, budget=budget)

    def plan(knowledge: Knowledge) -> jax.Array:
        n, h, w = knowledge.seen.shape
        problem = tour_problem(knowledge)  # one distance matrix for plan_tours and the solver
        rank = plan_tours(knowledge, problem=problem)
        out = jax.ShapeDtypeStruct((n, h * w), jnp.int32)
        return jax.pure_callback(
            solve, out, problem.dist, rank, problem.starts, problem.valid,
            problem.passable, vmap_method="sequential",
        )  # fmt: skip

    return plan


def routing_oracle(
    env: GridCoverage,
    plans: RoutePlans,
    unstick_prob: float = 0.5,
    budget: int | str | None = None,
) -> Policy:
    """Oracle v2: ``oracle_planner`` with its tours improved by OR-Tools (module docstring), in
    ``oracle_env(env)``; ``plans`` holds (and collects) the per-map plans. ``budget``: None (the
    makespan plan), moves (an int >= 1) or ``"tight"`` (each map's ceil(1.3 LB)): the plan that
    visits the most cells within that budget.

    Raises:
      ValueError: ``env`` is not an oracle env (as ``oracle_planner``), or ``budget`` is none
        of the above.
      ImportError: OR-Tools is not installed.
    """
    oracle_planner(env, unstick_prob)  # the same checks of the env and unstick_prob
    ok = budget is None or budget == "tight"
    ok = ok or (
        isinstance(budget, int | np.integer) and not isinstance(budget, bool) and budget >= 1
    )
    if not ok:
        raise ValueError(f"budget must be None, 'tight' or moves >= 1, got {budget!r}")
    _ortools()
    plan = routing_plan(plans, budget)
    return make_planner(env, False, unstick_prob, name="oracle_v2", plan=plan)
