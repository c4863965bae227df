"""The oracle (a centralised planner that knows the whole map): its plan and its runs."""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MAZE_LIKE, ROOM_WITH_PILLAR

from jaxgen.baselines import greedy_frontier, make_rollout, oracle_env, oracle_planner, plan_tours
from jaxgen.baselines.oracle import (
    INF,
    distance_matrix,
    nearest_neighbour_path,
    split_path,
    two_opt,
)
from jaxgen.env import FixedMaps, GridCoverage, from_ascii, grid


def _path_cost(dist, path):
    cells = [int(c) for c in path if c >= 0]
    return sum(int(dist[a, b]) for a, b in itertools.pairwise(cells)), cells


@functools.cache
def _map_and_dist(text):
    grid_map = from_ascii(text)
    passable = ~grid_map.obstacles
    return grid_map, passable, np.asarray(distance_matrix(passable))


@pytest.mark.parametrize("text", [ROOM_WITH_PILLAR, MAZE_LIKE])
def test_distance_matrix_rows_are_bfs_fields(text):
    grid_map, passable, dist = _map_and_dist(text)
    h, w = passable.shape
    for cell in (0, w + 1, h * w - 1):
        source = jnp.zeros((h * w,), bool).at[cell].set(True).reshape(h, w)
        np.testing.assert_array_equal(
            dist[cell], np.asarray(grid.distance_field(passable, source)).reshape(-1)
        )
    free = np.flatnonzero(np.asarray(passable).reshape(-1))
    between_free = dist[np.ix_(free, free)]
    np.testing.assert_array_equal(between_free, between_free.T)  # 4-neighbour moves: symmetric


@pytest.mark.parametrize("text", [ROOM_WITH_PILLAR, MAZE_LIKE])
def test_two_opt_keeps_the_cells_and_never_lengthens_the_path(text):
    grid_map, passable, dist = _map_and_dist(text)
    h, w = passable.shape
    start = jnp.int32((h - 1) * w)  # the bottom-left S
    valid = jnp.asarray(passable).reshape(-1)
    nn = np.asarray(nearest_neighbour_path(jnp.asarray(dist), valid, start))
    opt = np.asarray(two_opt(jnp.asarray(dist), jnp.asarray(nn)))
    nn_cost, nn_cells = _path_cost(dist, nn)
    opt_cost, opt_cells = _path_cost(dist, opt)
    assert nn_cells[0] == opt_cells[0] == int(start)  # the start stays first
    assert sorted(nn_cells) == sorted(opt_cells) == sorted(np.flatnonzero(valid).tolist())
    assert opt_cost <= nn_cost


def test_two_opt_undoes_a_crossing():
    # Cells on a line 0..4 visited as 0, 3, 2, 1, 4 (cost 3 + 1 + 1 + 3 = 8): one reversal gives
    # the straight path 0..4 (cost 4).
    line = np.abs(np.arange(5)[:, None] - np.arange(5)[None, :]).astype(np.int32)
    path = jnp.asarray([0, 3, 2, 1, 4, -1], jnp.int32)
    out = np.asarray(two_opt(jnp.asarray(line), path))
    assert out.tolist() == [0, 1, 2, 3, 4, -1]


@pytest.mark.parametrize("num_parts", [1, 2, 3])
def test_split_path_makes_at_most_n_consecutive_parts_minimising_the_largest(num_parts):
    line = np.abs(np.arange(7)[:, None] - np.arange(7)[None, :]).astype(np.int32)
    path = jnp.asarray([0, 1, 2, 3, 4, 5, 6, -1], jnp.int32)
    part = np.asarray(split_path(jnp.asarray(line), path, num_parts))
    assert part[0] == -1 and part[-1] == -1  # the start and the padding belong to no part
    labels = part[1:-1]
    assert labels[0] == 0 and np.all(np.diff(labels) >= 0) and labels.max() < num_parts

    def largest(labels):  # max over parts of (start -> first cell) + length along the path
        cost = []
        for p in np.unique(labels):
            cells = np.flatnonzero(labels == p) + 1
            cost.append(int(cells[0]) + int(cells[-1] - cells[0]))
        return max(cost)

    # Brute force over every cut into <= n consecutive parts of the 6 cells.
    best = min(
        largest(np.searchsorted(np.asarray(cuts), np.arange(6), side="right"))
        for k in range(num_parts)
        for cuts in itertools.combinations(range(1, 6), k)
    )
    assert largest(labels) == best


@functools.cache
def _oracle_run(text, num_agents, steps=120):
    grid_map = from_ascii(text)
    grid_map = grid_map.replace(starts=jnp.zeros_like(grid_map.starts))
    h, w = grid_map.obstacles.shape
    base = GridCoverage(h, w, num_agents, map_generator=FixedMaps(grid_map))
    env = oracle_env(base)
    rollouts = {
        "oracle": jax.jit(make_rollout(env, oracle_planner(env), steps)),
        "greedy": jax.jit(make_rollout(base, greedy_frontier(base), steps)),
    }
    return env, base, grid_map, rollouts


@pytest.mark.parametrize("num_agents", [1, 2, 3])
@pytest.mark.parametrize("text", [ROOM_WITH_PILLAR, MAZE_LIKE])
def test_every_coverable_cell_is_in_exactly_one_tour(text, num_agents):
    env, _, grid_map, _ = _oracle_run(text, num_agents)
    _, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    knowledge = env.agent_knowledge(state)
    assert bool(jnp.all(knowledge.seen))  # the oracle env: the whole map from t = 0
    rank = np.asarray(jax.jit(plan_tours)(knowledge))  # (n, H W); op by op it takes minutes
    in_tour = rank < INF
    free = ~np.asarray(grid_map.obstacles).reshape(-1)
    starts = np.asarray(state.positions[:, 0] * env.width + state.positions[:, 1])
    count = in_tour.sum(axis=0)
    # Every free cell no agent stands on is in exactly one tour; start cells (covered at t = 0)
    # in at most one; obstacles in none.
    others = free.copy()
    others[starts] = False
    assert np.all(count[others] == 1) and np.all(count[starts] <= 1) and np.all(count[~free] == 0)
    for r in rank:  # each tour's ranks are distinct
        ranks = r[r < INF]
        assert len(set(ranks.tolist())) == ranks.size


@pytest.mark.parametrize("num_agents", [1, 2])
@pytest.mark.parametrize("text", [ROOM_WITH_PILLAR, MAZE_LIKE])
def test_oracle_covers_everything_and_no_slower_than_greedy_here(text, num_agents):
    env, base, grid_map, rollouts = _oracle_run(text, num_agents)
    for seed in range(2):
        steps = {}
        for name, rollout in rollouts.items():
            e = env if name == "oracle" else base
            _, final, trace = rollout(jax.random.key(seed), grid_map, e.default_params)
            full = np.flatnonzero(np.asarray(trace.coverage) >= 1.0)
            assert full.size, (name, seed)
            steps[name] = int(full[0]) + 1
        assert steps["oracle"] <= steps["greedy"], (text, num_agents, seed, steps)


def test_oracle_planner_refuses_an_online_env():
    env = GridCoverage(6, 7, 2)
    with pytest.raises(ValueError, match="oracle_env"):
        oracle_planner(env)
    shared_but_blind = GridCoverage(6, 7, 2, knowledge="shared")
    with pytest.raises(ValueError, match="view_radius"):
        oracle_planner(shared_but_blind)


@pytest.mark.slow
def test_oracle_study_quick_writes_its_table(tmp_path):
    import json

    from studies import oracle as oracle_study

    out = tmp_path / "oracle.json"
    assert oracle_study.main(["--quick", "--agents", "2", "--maps", "4", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["benchmark"] == "oracle" and doc["stream"] == "validation"
    assert "MORE INFORMATION" in doc["oracle_information"]
    (row,) = doc["rows"]
    assert row["num_agents"] == 2 and row["of"] == 4 and 0 <= row["common_maps"] <= 4
    assert set(row["methods"]) == {"greedy", "greedy_split", "oracle"}
    for name, m in row["methods"].items():
        assert 0.0 <= m["coverage_T100"] <= 100.0 and 0.0 <= m["finished_T200"] <= 1.0, name
        if row["common_maps"]:
            assert m["makespan_over_lb_common"] >= 1.0, name  # LB is a lower bound


@pytest.mark.slow
def test_hint_followers_study_quick(tmp_path):
    import json

    from studies import hint_followers

    out = tmp_path / "hf.json"
    assert hint_followers.main(["--quick", "--maps", "4", "--ddqn", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert [r["policy"] for r in rows] == [
        "greedy_frontier", "hint_order", "hint_reverse", "hint_random", "target_order",
    ]  # fmt: skip
    assert rows[0]["minus_greedy"] == 0.0 and rows[0]["ci"] == [0.0, 0.0]
    # At n = 1 following the target features is greedy's move, so the same coverage per map.
    assert rows[-1]["minus_greedy"] == 0.0 and rows[-1]["ci"] == [0.0, 0.0]
    for r in rows:
        assert 0.0 < r["coverage_T100"] <= 100.0
        assert r["ci"][0] <= r["minus_greedy"] <= r["ci"][1]
    (ddqn,) = doc["ddqn"]
    assert ddqn["maps_traced"] == 4 and 0.0 <= ddqn["on_path_share"] <= 1.0
    steps = [b["steps"] for b in ddqn["by_distance"]]
    assert sum(steps) > 0 and all(s >= 0 for s in steps)


def test_committed_oracle_v2_covers_at_least_as_much_as_every_planner_beside_it():
    """Over the committed held-out run (``studies/results/oracle_v2_heldout.json``): at every n
    and on every budget of the study (T25, T50, T100, tight), oracle v2's mean coverage is at
    least every other row's of that run (greedy, greedy_split and the first oracle, on the same
    maps, starts and keys)."""
    import json
    from pathlib import Path

    path = Path(__file__).parents[1] / "studies/results/oracle_v2_heldout.json"
    doc = json.loads(path.read_text())
    assert doc["stream"] == "heldout" and [r["num_agents"] for r in doc["rows"]] == [1, 2, 3, 4, 5]
    for row in doc["rows"]:
        methods = row["methods"]
        assert set(methods) == {"greedy", "greedy_split", "oracle", "oracle_v2"}
        for budget in ("coverage_T25", "coverage_T50", "coverage_T100", "coverage_tight"):
            best_other = max(m[budget] for name, m in methods.items() if name != "oracle_v2")
            assert methods["oracle_v2"][budget] >= best_other, (row["num_agents"], budget)


def test_oracle_study_merges_runs_of_different_agent_counts(tmp_path):
    """``studies.oracle --merge``: rows of runs made for different n joined in order of n, their
    plans files joined; runs of other maps, or with an n in two runs, are refused (exit 2)."""
    import json

    from jaxgen.baselines import RoutePlans
    from studies import oracle as study

    def run(name, agents, plans, **change):
        path = tmp_path / f"{name}.npz"
        RoutePlans(0.5, plans, {k: {"makespan": 3.0, "solve_s": 0.1} for k in plans}).save(path)
        doc = {"benchmark": "oracle", "mode": "full", "budgets": list(study.BUDGETS),
               "stream": "heldout", "map_set_sha256": "abc", "oracle_v2_time_limit_s": 0.5,
               "wall_s": 10.0 * len(agents), "metadata": {"git_commit": name},
               "oracle_v2_plans_file": str(path),
               "rows": [{"num_agents": n} for n in agents], **change}  # fmt: skip
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))
        return str(tmp_path / f"{name}.json")

    plan = np.arange(6, dtype=np.int32).reshape(1, 6)
    a = run("a", [3, 1], {"m1": plan})
    b = run("b", [2], {"m2": plan + 1, "m1": plan})
    out, plans_out = tmp_path / "ab.json", tmp_path / "ab.npz"
    assert study.main(["--merge", a, b, "--out", str(out), "--v2", str(plans_out)]) == 0
    doc = json.loads(out.read_text())
    assert [r["num_agents"] for r in doc["rows"]] == [1, 2, 3] and doc["wall_s"] == 20.0
    assert [m["agents"] for m in doc["merged_from"]] == [[3, 1], [2]]
    joined = RoutePlans.load(plans_out)
    assert set(joined.plans) == {"m1", "m2"} and np.array_equal(joined.plans["m2"], plan + 1)
    for bad in (run("c", [1], {}), run("d", [4], {}, stream="validation")):
        with pytest.raises(SystemExit) as exit_info:
            study.main(["--merge", a, bad, "--out", str(tmp_path / "x.json")])
        assert exit_info.value.code == 2
    clash = run("e", [4], {"m1": plan + 2})
    with pytest.raises(SystemExit):
        study.main(["--merge", a, clash, "--out", str(out), "--v2", str(plans_out)])
    # --replace: a rerun of n = 1 with newer plans replaces a's n = 1 row and its plan
    rerun = run("f", [1], {"m1": plan + 3})
    with pytest.raises(SystemExit):  # without --replace: n = 1 is in two runs
        study.main(["--merge", a, b, rerun, "--out", str(out), "--v2", str(plans_out)])
    assert study.main(["--merge", a, b, rerun, "--out", str(out), "--v2", str(plans_out),
                       "--replace"]) == 0  # fmt: skip
    doc = json.loads(out.read_text())
    assert [r["num_agents"] for r in doc["rows"]] == [1, 2, 3]
    assert [m["agents"] for m in doc["merged_from"]] == [[3], [2], [1]]
    assert [m["metadata"]["git_commit"] for m in doc["merged_from"]] == ["a", "b", "f"]
    assert np.array_equal(RoutePlans.load(plans_out).plans["m1"], plan + 3)


def _gap_closed_over_committed_files():
    import json
    from pathlib import Path

    from studies import gap_closed as study

    root = Path(__file__).parents[1]
    full, oracle = (json.loads((root / p).read_text()) for p in (study.STUDY, study.ORACLE))
    return study, root, full, oracle, study.gap_closed(full, oracle, "ga_ddqn+")


def test_committed_oracle_v2_is_at_least_every_row_of_the_full_study_on_the_studys_budgets():
    """``studies.gap_closed`` over the committed files: the oracle run is of the full study's
    1000 held-out maps and episodes (greedy and greedy_split equal in both, or it raises);
    oracle v2's coverage is at least every online row of Table 1 (learned rows included) at
    every n at T = 100 and on the tight budget (the budgets the study compares on), and at
    least every planner's at T = 25 and 50 too; the committed ``gap_closed.json`` is what the
    study computes now."""
    import json

    study, root, full, oracle, found = _gap_closed_over_committed_files()
    assert len(found["rows"]) == 5 * len(study.BUDGETS)
    assert {"ga_ddqn+", "ddqn", "ga_ddqn", "greedy", "random_walk"} <= set(found["online_rows"])
    for row in found["rows"]:
        key = (row["num_agents"], row["budget"])
        if row["budget"] in ("T100", "tight"):
            assert row["oracle_v2"] >= row["best_online"], key
        assert row["oracle_v2"] >= max(row["greedy_split"], row["best_planner"]), key
        if row["share_of_gap_closed"] is not None:
            share = (row["ga_ddqn+"] - row["greedy_split"]) / (
                row["oracle_v2"] - row["greedy_split"]
            )
            assert row["share_of_gap_closed"] == share
    committed = json.loads((root / "studies/results/gap_closed.json").read_text())
    assert committed["rows"] == json.loads(json.dumps(found["rows"]))
    other = json.loads(json.dumps(oracle))
    other["rows"][0]["methods"]["greedy"]["coverage_T100"] += 1.0
    with pytest.raises(ValueError, match="not the same episodes"):
        study.gap_closed(full, other, "ga_ddqn+")


def test_committed_oracle_v2_is_at_least_every_row_of_the_full_study_on_every_budget():
    """The issue's acceptance as stated: oracle v2 >= every online row at every n and budget
    (T = 25 and 50 included). (At n = 1, T = 25 it was below the paper-state ddqn, 31.42 vs
    31.99%, until its budget plans started from the longest simple walks: 32.99%.)"""
    *_, found = _gap_closed_over_committed_files()
    short = [(r["num_agents"], r["budget"], r["best_online_row"]) for r in found["rows"]
             if not r["oracle_v2_at_least_every_online_row"]]  # fmt: skip
    assert not short, short
