"""Oracle v2 (``jaxgen.baselines.routing``): OR-Tools' min-max routes against an enumerated
optimum, the budget plans against the enumerated most cells, the rank <-> route conversions,
the saved plans, and the policy in the env.

Needs the ``oracle`` extra (OR-Tools): skipped without it; ``.ci/run`` installs it and runs these
(``-m oracle``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ROOM_WITH_PILLAR

pytest.importorskip("ortools")

from jaxgen.baselines import make_rollout, oracle_env  # noqa: E402
from jaxgen.baselines.oracle import distance_matrix  # noqa: E402
from jaxgen.baselines.planning import INF  # noqa: E402
from jaxgen.baselines.routing import (  # noqa: E402
    RoutePlans,
    budget_steps,
    cut_routes,
    lower_bound,
    nearest_routes,
    ranks_to_routes,
    route_lengths,
    routes_to_ranks,
    routing_oracle,
    simple_path_routes,
    solve_budget_routes,
    solve_routes,
)
from jaxgen.env import FixedMaps, GridCoverage, from_ascii  # noqa: E402

pytestmark = pytest.mark.oracle


def enumerated_optimum(dist: np.ndarray, starts: list[int], cells: list[int]) -> int:
    """The least longest route of two agents over every split of ``cells`` between them and
    every order (Held-Karp: the shortest open path from a start through each subset)."""
    k = len(cells)

    def shortest(start):  # shortest[mask]: the shortest open path from start through mask
        f = np.full((1 << k, k), INF, np.int64)
        for i in range(k):
            f[1 << i, i] = dist[start, cells[i]]
        for mask in range(1, 1 << k):
            for i in np.flatnonzero(f[mask] < INF):
                for j in range(k):
                    if not mask >> j & 1:
                        grown = mask | 1 << j
                        f[grown, j] = min(f[grown, j], f[mask, i] + dist[cells[i], cells[j]])
        return np.concatenate([[0], f[1:].min(axis=1)])

    first, second = shortest(starts[0]), shortest(starts[1])
    full = (1 << k) - 1
    return int(min(max(first[m], second[full ^ m]) for m in range(1 << k)))


MAP = """
....
S#..
S...
"""


def test_solver_finds_the_enumerated_optimum_from_a_bad_start():
    """A 3 x 4 map, two agents, 9 cells to visit: from the worst-balanced start (every cell on
    agent 0's route, in cell order) the solver reaches the optimum found by enumerating every
    assignment and order."""
    passable = ~np.asarray(from_ascii(MAP).obstacles)
    dist = np.asarray(jax.jit(distance_matrix)(passable))
    starts = [8, 4]  # (2, 0) and (1, 0)
    valid = passable.reshape(-1).copy()
    cells = [c for c in np.flatnonzero(valid) if c not in starts]
    bad = [cells, []]
    optimum = enumerated_optimum(dist, starts, cells)
    assert max(route_lengths(dist, bad, starts)) > optimum  # the start is not already optimal
    routes = solve_routes(dist, starts, valid, bad, time_limit_s=1.0)
    assert sorted(c for r in routes for c in r) == sorted(cells)  # every cell once
    assert max(route_lengths(dist, routes, starts)) == optimum


def enumerated_budget_optimum(passable: np.ndarray, starts: list[int], budget: int) -> int:
    """The most cells that walks of ``budget`` moves from ``starts`` visit together (start
    cells included), by enumerating every walk of every agent (4 moves a step, off-map and
    obstacle moves dropped; staying never helps)."""
    h, w = passable.shape

    def walks(cell, moves):
        if moves == 0:
            return [frozenset([cell])]
        r, c = divmod(cell, w)
        out = [frozenset([cell])]
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and passable[rr, cc]:
                out += [frozenset([cell]) | rest for rest in walks(rr * w + cc, moves - 1)]
        return list(set(out))

    best = [frozenset()]
    for start in starts:
        best = list({a | b for a in best for b in walks(start, budget)})
    return max(map(len, best))


@pytest.mark.parametrize(("starts", "budget"), [([8], 4), ([8], 7), ([8, 4], 3), ([0, 11], 4)])
def test_budget_solver_visits_the_enumerated_most_cells(starts, budget):
    """The 3 x 4 map: within ``budget`` moves per agent the budget solver's routes visit as many
    cells as the best walks found by enumeration (its model ignores collisions, as the
    enumeration does), and no route is longer than the budget."""
    passable = ~np.asarray(from_ascii(MAP).obstacles)
    dist = np.asarray(jax.jit(distance_matrix)(passable))
    valid = passable.reshape(-1).copy()
    cells = [c for c in np.flatnonzero(valid) if c not in starts]
    makespan = solve_routes(dist, starts, valid, [cells] + [[]] * (len(starts) - 1), 0.5)
    routes = solve_budget_routes(dist, starts, valid, makespan, budget, time_limit_s=0.5)
    assert max(route_lengths(dist, routes, starts)) <= budget
    visited = {c for r in routes for c in r} | set(starts)
    assert sum(map(len, routes)) == len(visited) - len(starts)  # no cell twice
    assert len(visited) == enumerated_budget_optimum(passable, starts, budget)


def test_budget_warm_starts_cut_and_nearest_routes_keep_the_budget():
    """``cut_routes`` keeps each route's longest prefix within the budget; ``nearest_routes``
    walks to the nearest unvisited cell (the agent with fewer moves first) within it."""
    passable = ~np.asarray(from_ascii(MAP).obstacles)
    dist = np.asarray(jax.jit(distance_matrix)(passable))
    valid = passable.reshape(-1).copy()
    starts = [8, 4]
    assert cut_routes(dist, [[9, 10, 11, 7], [0, 3]], starts, 3) == [[9, 10, 11], [0]]
    routes = nearest_routes(dist, starts, valid, 2)
    assert max(route_lengths(dist, routes, starts)) <= 2
    assert routes == [[9, 10], [0, 1]]  # agent 0 (8 -> 9 -> 10), agent 1 (4 -> 0 -> 1)


def test_host_lower_bound_and_tight_budget_match_the_protocol():
    """The plan's own LB (``routing.lower_bound``, numpy) equals the protocol's
    ``makespan_lower_bound`` on random maps; ``budget_steps("tight")`` is ceil(1.3 LB)."""
    from jaxgen.evaluate import makespan_lower_bound, tight_budget
    from jaxgen.experiments import MapFamily

    maps, _, _ = MapFamily().validation(6)
    rng = np.random.default_rng(0)
    for i in range(6):
        obstacles = np.asarray(maps.obstacles[i])
        passable = ~obstacles
        dist = np.asarray(jax.jit(distance_matrix)(passable))
        for n in (1, 3):
            first = int(rng.choice(np.flatnonzero(passable.reshape(-1))))
            valid = (dist[first] < INF) & passable.reshape(-1)
            others = rng.choice(np.flatnonzero(valid & (np.arange(valid.size) != first)), n - 1)
            starts = [first, *map(int, others)] if n > 1 else [first]
            if len(set(starts)) < n:
                continue
            starts_rc = np.stack(np.divmod(np.asarray(starts), obstacles.shape[1]), axis=1)
            lb = makespan_lower_bound(
                jnp.asarray(~valid.reshape(obstacles.shape)), jnp.asarray(starts_rc), valid.sum()
            )
            assert lower_bound(dist, starts, valid) == int(lb)
            assert budget_steps("tight", dist, starts, valid) == int(tight_budget(lb))
            assert budget_steps(25, dist, starts, valid) == 25


@pytest.mark.parametrize("budget", [0, -3, True, 2.5, "T25", "loose"])
def test_routing_oracle_refuses_a_bad_budget(budget):
    env = oracle_env(GridCoverage(5, 6, 2))
    with pytest.raises(ValueError, match="budget must be None, 'tight' or moves >= 1"):
        routing_oracle(env, RoutePlans(), budget=budget)


def test_ranks_and_routes_convert_both_ways():
    starts, num_cells = [0, 5], 9
    valid = np.ones(num_cells, bool)
    valid[4] = False
    routes = [[1, 2, 3], [6, 8, 7]]
    rank = routes_to_ranks(routes, starts, num_cells)
    assert rank[0, 0] == 0 and rank[1, 5] == 0 and rank[0, 3] == 3 and rank[1, 7] == 3
    assert rank[0, 6] == INF and rank[1, 4] == INF
    assert ranks_to_routes(rank, starts, valid) == routes
    # A valid cell no rank covers is appended to agent 0's route.
    rank[1, 7] = INF
    assert ranks_to_routes(rank, starts, valid) == [[1, 2, 3, 7], [6, 8]]


def test_routing_oracle_covers_the_map_and_its_saved_plans_replay(tmp_path):
    """In the env: the v2 oracle covers a 5 x 6 map with pillars; its plans are never longer
    than ``plan_tours``' and, saved and loaded, give the same episode without a solve."""
    grid_map = from_ascii(ROOM_WITH_PILLAR)
    grid_map = grid_map.replace(starts=jnp.zeros_like(grid_map.starts))
    h, w = grid_map.obstacles.shape
    env = oracle_env(GridCoverage(h, w, 2, map_generator=FixedMaps(grid_map)))
    plans = RoutePlans(time_limit_s=0.05)

    def episode(plans):
        rollout = jax.jit(make_rollout(env, routing_oracle(env, plans), 60))
        _, final, trace = rollout(jax.random.key(0), grid_map, env.default_params)
        return np.asarray(trace.coverage), np.asarray(final.positions)

    coverage, positions = episode(plans)
    assert coverage[-1] == 1.0 and plans.solves == 1 and len(plans.plans) == 1
    (key,) = plans.plans
    assert plans.stats[key]["makespan"] <= plans.stats[key]["heuristic_makespan"]
    assert plans.plans[key].shape == (2, h * w)
    path = tmp_path / "plans.npz"
    plans.save(path)
    loaded = RoutePlans.load(path)
    assert loaded.time_limit_s == 0.05 and list(loaded.plans) == [key]
    np.testing.assert_array_equal(loaded.plans[key], plans.plans[key])
    assert loaded.stats[key] == plans.stats[key]
    again, again_positions = episode(loaded)
    assert loaded.solves == 0  # the plan came from the file
    np.testing.assert_array_equal(again, coverage)
    np.testing.assert_array_equal(again_positions, positions)


def test_budget_plans_fit_their_budget_beat_the_cut_plan_and_replay(tmp_path):
    """In the env, with a budget too small for the makespan plan: the budget plan's routes fit
    in it, visit at least as many cells as the makespan plan cut at the budget, and the episode
    covers at least the planned cells by then; saved and loaded (also from a file of the three
    stats of before budget plans), the same episode without a solve."""
    grid_map = from_ascii(ROOM_WITH_PILLAR)
    grid_map = grid_map.replace(starts=jnp.zeros_like(grid_map.starts))
    h, w = grid_map.obstacles.shape
    env = oracle_env(GridCoverage(h, w, 2, map_generator=FixedMaps(grid_map)))
    plans, budget = RoutePlans(time_limit_s=0.05), 6

    def episode(plans):
        rollout = jax.jit(make_rollout(env, routing_oracle(env, plans, budget=budget), budget))
        _, _, trace = rollout(jax.random.key(0), grid_map, env.default_params)
        return np.asarray(trace.coverage)

    coverage = episode(plans)
    (key,) = [k for k in plans.plans if "-T" not in k]
    assert plans.stats[key]["makespan"] > budget  # the budget plan is needed
    stats = plans.stats[f"{key}-T{budget}"]
    assert stats["makespan"] <= budget and stats["planned_cells"] >= stats["heuristic_cells"]
    coverable = int(np.sum(~np.asarray(grid_map.obstacles)))
    assert coverage[-1] * coverable >= stats["planned_cells"] - 1e-6
    path = tmp_path / "plans.npz"
    plans.save(path)
    loaded = RoutePlans.load(path)
    assert loaded.stats == plans.stats
    np.testing.assert_array_equal(episode(loaded), coverage)
    assert loaded.solves == 0
    with np.load(path) as data:  # the format before budget plans: three stats, no NaN
        old = {k: data[k] for k in data.files if k not in ("planned_cells", "heuristic_cells")}
    np.savez(tmp_path / "old.npz", **old)
    assert RoutePlans.load(tmp_path / "old.npz").stats[key] == plans.stats[key]


def test_routing_oracle_refuses_an_env_that_does_not_know_the_map():
    with pytest.raises(ValueError, match="oracle_env"):
        routing_oracle(GridCoverage(5, 6, 2), RoutePlans())


@pytest.mark.slow
def test_oracle_study_with_v2_reruns_from_its_plans_to_the_same_numbers(tmp_path):
    """``studies.oracle --v2``: the oracle_v2 row, its paired differences and plan statistics;
    a second run reads every plan from the file (no solve) and writes the same rows."""
    import json

    from studies import oracle as oracle_study

    plans = tmp_path / "plans.npz"
    args = ["--quick", "--agents", "2", "--maps", "3", "--v2", str(plans), "--time-limit", "0.05"]
    docs = []
    for name in ("first.json", "second.json"):
        assert oracle_study.main([*args, "--out", str(tmp_path / name)]) == 0
        docs.append(json.loads((tmp_path / name).read_text()))
    (row,) = docs[0]["rows"]
    assert set(row["methods"]) == {"greedy", "greedy_split", "oracle", "oracle_v2"}
    stats = row["oracle_v2_plans"]
    assert (
        stats["plans"] == 3 and stats["planned_makespan_mean"] <= stats["plan_tours_makespan_mean"]
    )
    assert stats["planned_makespan_mean"] >= stats["lb_mean"]  # LB is a lower bound
    pairs = {(d["b"], d["budget"]): d for d in row["paired"]}
    assert set(pairs) == {(m, b) for m in ("greedy", "greedy_split", "oracle")
                          for b in ("T25", "T50", "T100", "tight")}  # fmt: skip
    for d in pairs.values():
        assert d["ci95"][0] <= d["mean"] <= d["ci95"][1]
    assert docs[1]["rows"][0]["methods"] == row["methods"]
    assert docs[1]["rows"][0]["paired"] == row["paired"]
    methods = row["methods"]
    for budget in ("T25", "T50", "T100", "tight"):  # the first oracle's plan is a candidate
        assert methods["oracle_v2"][f"coverage_{budget}"] >= methods["oracle"][f"coverage_{budget}"]
    choice = row["oracle_v2_choice"]
    assert set(choice["T25"]) == {"budget_plan", "makespan_plan", "oracle_plan"}
    assert set(choice["T200"]) == {"makespan_plan", "oracle_plan"}
    assert all(sum(c.values()) == 3 for c in choice.values())
    keys = RoutePlans.load(plans).plans
    assert len([k for k in keys if "-T" not in k]) == 3  # a makespan plan per map
    assert {k.rsplit("-T", 1)[0] for k in keys} == {k for k in keys if "-T" not in k}


def test_oracle_study_refuses_a_time_limit_other_than_its_plans_and_a_foreign_file(
    tmp_path, capsys
):
    from studies import oracle as oracle_study

    plans = tmp_path / "plans.npz"
    RoutePlans(time_limit_s=0.5).save(plans)
    with pytest.raises(SystemExit) as exit_info:
        oracle_study.main(["--quick", "--v2", str(plans), "--time-limit", "1.0"])
    assert exit_info.value.code == 2 and "differs from the 0.5 s" in capsys.readouterr().err
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(2))
    with pytest.raises(SystemExit) as exit_info:
        oracle_study.main(["--quick", "--v2", str(other)])
    assert exit_info.value.code == 2 and "not a RoutePlans file" in capsys.readouterr().err


def _walk_ok(dist, start, route, taken=()):
    cells = [start, *route]
    return (
        all(dist[a, b] == 1 for a, b in zip(cells, cells[1:], strict=False))
        and len(set(cells)) == len(cells)
        and not set(route) & set(taken)
    )


def test_simple_path_routes_find_the_longest_simple_walks_within_the_budget():
    """On an open 4 x 4 grid from a corner, 15 moves: a Hamiltonian walk (16 cells, the most);
    two agents: disjoint simple walks of the budget each; a spent search still returns a simple
    walk; on the 3 x 4 map with a wall, the enumerated most cells at n = 1."""
    open_grid = np.ones((4, 4), bool)
    dist = np.asarray(jax.jit(distance_matrix)(open_grid))
    valid = open_grid.reshape(-1)
    (route,) = simple_path_routes(dist, [0], valid, 15)
    assert len(route) == 15 and _walk_ok(dist, 0, route)
    first, second = simple_path_routes(dist, [0, 15], valid, 7)
    assert len(first) == len(second) == 7
    assert _walk_ok(dist, 0, first) and _walk_ok(dist, 15, second, taken=first + [0])
    (short,) = simple_path_routes(dist, [0], valid, 15, max_expansions=3)
    assert 1 <= len(short) <= 3 and _walk_ok(dist, 0, short)
    passable = ~np.asarray(from_ascii(MAP).obstacles)
    dist = np.asarray(jax.jit(distance_matrix)(passable))
    for budget in (4, 7):
        (route,) = simple_path_routes(dist, [8], passable.reshape(-1), budget)
        assert len(route) + 1 == enumerated_budget_optimum(passable, [8], budget)


def test_a_loaded_budget_plan_is_upgraded_to_better_simple_walks_once():
    """A budget plan of a file from before the simple-walk start that visits fewer cells than
    the simple walks is replaced by them (counted in ``upgrades``; the stats follow); solving
    again changes nothing."""
    passable = ~np.asarray(from_ascii(MAP).obstacles)
    dist = np.asarray(jax.jit(distance_matrix)(passable))
    valid = passable.reshape(-1).copy()
    starts = [8]
    cells = [c for c in np.flatnonzero(valid) if c not in starts]
    rank = routes_to_ranks([cells], starts, dist.shape[0])
    plans = RoutePlans(time_limit_s=0.2)
    plans.solve(dist, rank, np.array(starts), valid, passable, budget=4)
    (key,) = [k for k in plans.plans if k.endswith("-T4")]
    plans.plans[key] = routes_to_ranks([[9]], starts, dist.shape[0])  # a poor plan: 2 cells
    plans.stats[key] = {**plans.stats[key], "planned_cells": 2.0, "makespan": 1.0}
    got = plans.solve(dist, rank, np.array(starts), valid, passable, budget=4)
    assert plans.upgrades == 1 and plans.stats[key]["planned_cells"] == 5
    route = [int(c) for c in np.argsort(got[0], kind="stable") if 0 < got[0, c] < INF]
    assert len(route) == 4 and _walk_ok(dist, 8, route)
    plans.solve(dist, rank, np.array(starts), valid, passable, budget=4)
    assert plans.upgrades == 1
