"""The evaluation harness: lower bound, metrics, statistics, map sets, evaluate_policy, reports."""

import functools
import json
import math
from dataclasses import asdict

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgen.baselines import Policy, Trace, make_rollout, random_walk
from jaxgen.env import GridCoverage, GridMap, from_ascii
from jaxgen.evaluate import (
    BUDGETS,
    ROW_KEYS,
    bootstrap_ci,
    build_map_set,
    cached_map_set,
    compare,
    covered_curve,
    episode_metrics,
    evaluate_policy,
    family_generator,
    heldout_key,
    load_map_set,
    lower_bound_from_state,
    make_map_set,
    map_set_name,
    map_set_sha256,
    markdown_table,
    paired_difference,
    plot_coverage,
    result_rows,
    save_map_set,
    tight_budget,
    train_key,
    write_json,
    write_markdown,
)

H, W, N_AGENTS, N_MAPS = 5, 7, 2, 24
POLICY = random_walk()  # one object, so the compiled harness is reused across tests


@functools.cache
def ascii_env_for(height: int, width: int, num_agents: int) -> GridCoverage:
    """One env per shape and agent count, so hand-built maps of one shape share a compilation."""
    return GridCoverage(height, width, num_agents)


def initial_state(text: str, num_agents: int):
    grid_map = from_ascii(text)
    env = ascii_env_for(*grid_map.obstacles.shape, num_agents)
    _, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    return state


# ---------------------------------------------------------------------------- lower bound


def test_lower_bound_corridor_distance_term():
    # One free row of 7 cells, 2 agents at the left end: ceil((7 - 2) / 2) = 3 < distance 5.
    state = initial_state(
        """
        SS.....
        #######
        """,
        2,
    )
    assert int(state.num_coverable) == 7
    assert int(lower_bound_from_state(state)) == 5
    assert int(tight_budget(lower_bound_from_state(state))) == 7  # ceil(6.5)


def test_lower_bound_open_room_cells_term():
    # 4x6 open room, 2 agents at the bottom-left: ceil((24 - 2) / 2) = 11 > distance 3 + 4 = 7.
    state = initial_state(
        """
        ......
        ......
        ......
        SS....
        """,
        2,
    )
    assert int(state.num_coverable) == 24
    assert int(lower_bound_from_state(state)) == 11
    assert int(tight_budget(jnp.int32(11))) == 15  # ceil(14.3)


def test_lower_bound_uses_repaired_map():
    # The right part is unreachable, so it becomes obstacles: F = 8, LB = max(7, 4) = 7
    # (on the unrepaired map F would be 12 and the cell term 11).
    state = initial_state(
        """
        S...#..
        ....#..
        """,
        1,
    )
    assert int(state.num_coverable) == 8
    assert int(lower_bound_from_state(state)) == 7


def test_lower_bound_all_covered_at_start():
    state = initial_state(
        """
        S######
        #######
        """,
        1,
    )
    assert int(state.num_coverable) == 1
    assert int(lower_bound_from_state(state)) == 0
    assert int(tight_budget(lower_bound_from_state(state))) == 1  # at least one step


def test_tight_budget_is_exact_integer_ceiling():
    lb = jnp.arange(0, 200, dtype=jnp.int32)
    expected = np.maximum([math.ceil(13 * int(x) / 10) for x in lb], 1)
    np.testing.assert_array_equal(np.asarray(tight_budget(lb)), expected)
    assert int(tight_budget(jnp.int32(10))) == 13  # float 1.3 * 10 would round up to 14


# ---------------------------------------------------------------------------- metrics


# F = 10 cells; 90% (9 cells) first after step 5, 100% first after step 8.
COVERED = np.array([1, 3, 5, 6, 8, 9, 9, 9, 10, 10, 10], np.int32)  # after t = 0..10 steps
OVERLAP = np.array([0, 0, 1, 0, 0, 1, 1, 0, 0, 2], np.int32)  # per step, 2 agents
COLLISIONS = np.array([0, 1, 0, 0, 0, 0, 2, 0, 0, 0], np.int32)


def metrics_at(budget: int, lower_bound: int = 5):
    return episode_metrics(
        jnp.asarray(COVERED),
        jnp.asarray(OVERLAP),
        jnp.asarray(COLLISIONS),
        jnp.int32(10),
        2,
        jnp.int32(budget),
        jnp.int32(lower_bound),
    )


def test_covered_curve_from_trace_indices():
    # trace.coverage[t - 1] is the coverage after step t; the curve prepends t = 0.
    state = initial_state(
        """
        .....##
        S....##
        """,
        1,
    )
    assert int(state.num_coverable) == 10
    trace = Trace(
        coverage=jnp.asarray(COVERED[1:] / 10.0, jnp.float32),
        collisions=jnp.asarray(COLLISIONS),
        overlap=jnp.asarray(OVERLAP),
        waypoints_reached=jnp.zeros(10, jnp.int32),
        reward=jnp.zeros(10, jnp.float32),
    )
    np.testing.assert_array_equal(np.asarray(covered_curve(state, trace)), COVERED)


def test_metrics_on_hand_made_trace():
    m = metrics_at(10)
    assert int(m.steps_to_90) == 5 and bool(m.reached_90)
    assert int(m.steps_to_100) == 8 and bool(m.reached_100)
    assert float(m.coverage) == pytest.approx(100.0)
    assert float(m.overlap) == pytest.approx(5 / (2 * 10))
    assert int(m.collisions) == 3
    assert float(m.makespan_over_lb) == pytest.approx(8 / 5)


def test_metrics_censored_at_budget():
    m = metrics_at(6)
    assert int(m.steps_to_90) == 5 and bool(m.reached_90)
    assert int(m.steps_to_100) == 6 and not bool(m.reached_100)  # censored at T
    assert float(m.coverage) == pytest.approx(90.0)
    assert float(m.overlap) == pytest.approx(2 / (2 * 6))
    assert int(m.collisions) == 1
    assert math.isnan(float(m.makespan_over_lb))
    m = metrics_at(4)
    assert int(m.steps_to_90) == 4 and not bool(m.reached_90)
    assert float(m.coverage) == pytest.approx(80.0)


def test_metrics_vmap_over_budgets():
    budgets = jnp.array([4, 6, 8, 10], jnp.int32)
    batched = jax.vmap(metrics_at)(budgets)
    np.testing.assert_array_equal(np.asarray(batched.steps_to_100), [4, 6, 8, 8])
    np.testing.assert_array_equal(np.asarray(batched.reached_100), [False, False, True, True])


# ---------------------------------------------------------------------------- statistics


def test_bootstrap_ci_contains_mean_shrinks_and_is_deterministic():
    rng = np.random.default_rng(0)
    small = rng.normal(50.0, 10.0, 20)
    large = rng.normal(50.0, 10.0, 2000)
    key = jax.random.key(1)
    low_s, high_s = bootstrap_ci(small, key)
    low_l, high_l = bootstrap_ci(large, key)
    assert low_s <= small.mean() <= high_s
    assert low_l <= large.mean() <= high_l
    assert (high_l - low_l) < 0.3 * (high_s - low_s)
    assert bootstrap_ci(small, key) == (low_s, high_s)
    assert bootstrap_ci(small, jax.random.key(2)) != (low_s, high_s)
    # Vectorised over trailing axes: column j equals the 1-D CI of column j.
    table = np.stack([small, 2 * small], axis=1)
    low, high = bootstrap_ci(table, key)
    assert low.shape == (2,)
    np.testing.assert_allclose([low[0], high[0]], [low_s, high_s])
    np.testing.assert_allclose([low[1], high[1]], [2 * low_s, 2 * high_s])


def test_bootstrap_ci_over_seeds_and_bad_input():
    low, high = bootstrap_ci(np.array([81.0, 83.0, 80.5, 82.0, 84.0]), jax.random.key(0))
    assert 80.5 <= low <= high <= 84.0
    assert bootstrap_ci(np.array([3.0]), jax.random.key(0)) == (3.0, 3.0)
    with pytest.raises(ValueError, match="leading axis"):
        bootstrap_ci(np.zeros((0,)), jax.random.key(0))
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci(np.ones(3), jax.random.key(0), confidence=1.5)


def test_paired_difference():
    rng = np.random.default_rng(1)
    b = rng.uniform(0.0, 100.0, 50)
    diff = paired_difference(b + 2.0, b, jax.random.key(0))
    assert diff.mean == pytest.approx(2.0)
    assert diff.ci == pytest.approx((2.0, 2.0))
    assert diff.num_pairs == 50
    a = b + rng.normal(1.0, 1.0, 50)
    a[3] = np.nan  # e.g. makespan/LB of a map that was not covered: dropped
    diff = paired_difference(a, b, jax.random.key(0))
    assert diff.num_pairs == 49
    assert diff.ci[0] <= diff.mean <= diff.ci[1]
    with pytest.raises(ValueError, match="same maps"):
        paired_difference(b, b[:10], jax.random.key(0))


# ---------------------------------------------------------------------------- map sets


@pytest.fixture(scope="module")
def small_set():
    maps, meta = build_map_set("random", H, W, 0.2, seed=0, num_maps=N_MAPS)
    return maps, meta


def test_map_set_round_trip_and_sha(tmp_path, small_set):
    maps, meta = small_set
    path = tmp_path / "set.npz"
    sha = save_map_set(path, maps, meta)
    assert sha == map_set_sha256(path)
    loaded, loaded_meta, loaded_sha = load_map_set(path, expected_sha256=sha)
    assert loaded_sha == sha
    np.testing.assert_array_equal(np.asarray(loaded.obstacles), np.asarray(maps.obstacles))
    np.testing.assert_array_equal(np.asarray(loaded.starts), np.asarray(maps.starts))
    assert loaded.obstacles.shape == (N_MAPS, H, W)
    for field in ("family", "height", "width", "density", "seed", "num_maps", "jaxgen_version"):
        assert loaded_meta[field] == meta[field]
    # Deterministic bytes: the same maps and metadata give the same hash.
    assert save_map_set(tmp_path / "again.npz", maps, meta) == sha
    with pytest.raises(ValueError, match="SHA-256"):
        load_map_set(path, expected_sha256="0" * 64)


def test_train_and_eval_streams_differ(small_set):
    maps, _ = small_set
    generator = family_generator("random", H, W)  # the generator build_map_set used
    params = GridCoverage(H, W, N_AGENTS).default_params
    train = make_map_set(train_key(0), generator, params, N_MAPS)
    evaluation = make_map_set(heldout_key(0), generator, params, N_MAPS)
    np.testing.assert_array_equal(np.asarray(evaluation.obstacles), np.asarray(maps.obstacles))
    same = np.all(np.asarray(train.obstacles)[:, None] == np.asarray(maps.obstacles)[None], (2, 3))
    assert not same.any()  # no training map equals any held-out map
    # Prefix-stable: the first 8 maps of a 24-map set are the 8-map set.
    prefix = make_map_set(heldout_key(0), generator, params, 8)
    np.testing.assert_array_equal(np.asarray(prefix.obstacles), np.asarray(maps.obstacles)[:8])


def test_cached_map_set_builds_then_verifies(tmp_path):
    args = dict(family="random", height=H, width=W, density=0.2, seed=1, num_maps=N_MAPS)
    maps, meta, sha = cached_map_set(tmp_path, **args)
    name = map_set_name("random", H, W, 0.2, 1, N_MAPS)
    path, sidecar = tmp_path / f"{name}.npz", tmp_path / f"{name}.sha256"
    assert sidecar.read_text().split()[0] == sha == map_set_sha256(path)
    again, _, sha_again = cached_map_set(tmp_path, **args)
    assert sha_again == sha
    np.testing.assert_array_equal(np.asarray(again.obstacles), np.asarray(maps.obstacles))

    # A flipped byte: the hash differs from the sidecar; the file is neither reused nor replaced.
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="failed verification"):
        cached_map_set(tmp_path, **args)
    assert path.read_bytes() == bytes(data)

    # A wrong sidecar hash on an intact file.
    maps2, meta2, sha2 = cached_map_set(tmp_path, **{**args, "seed": 2})
    name2 = map_set_name("random", H, W, 0.2, 2, N_MAPS)
    (tmp_path / f"{name2}.sha256").write_text("ab" * 32 + "\n")
    with pytest.raises(ValueError, match="SHA-256"):
        cached_map_set(tmp_path, **{**args, "seed": 2})

    # A missing sidecar cannot be verified.
    (tmp_path / f"{name2}.sha256").unlink()
    with pytest.raises(ValueError, match="no sidecar"):
        cached_map_set(tmp_path, **{**args, "seed": 2})


def test_cached_map_set_rejects_mismatched_metadata(tmp_path, small_set):
    maps, meta = small_set  # seed 0, 24 maps, stored under the name of a seed-3 set
    name = map_set_name("random", H, W, 0.2, 3, N_MAPS)
    sha = save_map_set(tmp_path / f"{name}.npz", maps, meta)
    (tmp_path / f"{name}.sha256").write_text(f"{sha}  {name}.npz\n")
    with pytest.raises(ValueError, match="seed"):
        cached_map_set(tmp_path, "random", H, W, 0.2, seed=3, num_maps=N_MAPS)


def test_load_map_set_rejects_garbage_and_bad_shapes(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="unreadable or corrupted"):
        load_map_set(garbage)
    bad = tmp_path / "bad.npz"
    np.savez(bad, obstacles=np.zeros((3, H, W), bool), starts=np.zeros((3, H, W + 1), bool))
    with pytest.raises(ValueError, match="missing arrays"):
        load_map_set(bad)
    with pytest.raises(ValueError, match="one shape"):
        save_map_set(
            tmp_path / "x.npz",
            GridMap(obstacles=np.zeros((3, H, W), bool), starts=np.zeros((3, H, W + 1), bool)),
            {},
        )


# ---------------------------------------------------------------------------- harness


@pytest.fixture(scope="module")
def env():
    return GridCoverage(H, W, N_AGENTS)


@pytest.fixture(scope="module")
def result(env, small_set):
    maps, _ = small_set
    return evaluate_policy(
        env, POLICY, maps, env.default_params, jax.random.key(7), chunk_size=16, seed=7
    )


def test_evaluate_random_walk_ranges(result):
    assert result.budgets == BUDGETS
    assert result.num_maps == N_MAPS
    assert result.num_steps == max(100, int(result.tight_budget.max()))
    for name in BUDGETS:
        m = result.per_map[name]
        assert m.coverage.shape == (N_MAPS,)
        assert np.all((m.coverage >= 0) & (m.coverage <= 100))
        assert np.all(m.steps_to_90 <= m.budget) and np.all(m.steps_to_100 <= m.budget)
        assert np.all(m.steps_to_90 <= m.steps_to_100)
        assert np.all((m.overlap >= 0) & (m.overlap <= 1))
        s = result.summary[name]
        assert s.coverage_ci[0] <= s.coverage_mean <= s.coverage_ci[1]
    np.testing.assert_array_equal(result.per_map["tight"].budget, result.tight_budget)
    assert np.all(result.per_map["T25"].coverage <= result.per_map["T100"].coverage)
    assert result.meta["knowledge"] == "private" and result.meta["seed"] == 7


def test_per_map_coverage_is_the_exact_ratio_of_the_counts(result):
    # Recomputed on the host from integer counts (float64, then float32), so the same outcome
    # gives the same bits in any compiled program: here it equals the coverage curve's entry.
    rows = np.arange(result.num_maps)
    for name in BUDGETS:
        m = result.per_map[name]
        assert m.coverage.dtype == np.float32
        np.testing.assert_array_equal(m.coverage, result.coverage_curve[rows, m.budget])
    full = result.coverage_curve[:, -1] >= 100.0
    assert np.all(result.coverage_curve[full, -1] == np.float32(100.0))  # never 100.00001


def test_harness_lower_bound_matches_per_map(env, small_set, result):
    maps, _ = small_set
    lower_bound = jax.jit(lower_bound_from_state)
    for i in range(4):
        grid_map = jax.tree.map(lambda x, i=i: x[i], maps)
        _, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
        assert int(lower_bound(state)) == int(result.lower_bound[i])


def test_lower_bound_below_random_walk_makespan(result):
    m = result.per_map["T100"]
    assert m.reached_100.any()
    assert np.all(m.steps_to_100[m.reached_100] >= result.lower_bound[m.reached_100])
    assert np.all(m.makespan_over_lb[m.reached_100] >= 1.0)
    assert np.all(np.isnan(m.makespan_over_lb[~m.reached_100]))


def test_evaluate_is_one_rollout_per_map_with_the_documented_keys(env, small_set, result):
    # Map i is rolled out with split(split(key)[0], N)[i] (the harness docstring), T_max steps:
    # per-map coverage after 25 / 50 / 100 steps, recomputed with make_rollout directly.
    maps, _ = small_set
    key_maps, _ = jax.random.split(jax.random.key(7))
    keys = jax.random.split(key_maps, N_MAPS)
    rollout = jax.jit(jax.vmap(make_rollout(env, POLICY, 100), in_axes=(0, 0, None)))
    _, _, trace = rollout(keys, jax.tree.map(jnp.asarray, maps), env.default_params)
    coverage = 100 * np.asarray(trace.coverage, np.float64)  # (N, 100), index t - 1
    for t in (25, 50, 100):
        got = result.per_map[f"T{t}"].coverage
        np.testing.assert_allclose(got, coverage[:, t - 1], rtol=1e-6, atol=1e-4, err_msg=str(t))
    assert len(np.unique(coverage[:, -1])) > 3  # the maps differ: a shuffled key would show


def test_evaluate_same_key_same_numbers_and_compare_is_a_minus_b(env, small_set, result):
    maps, _ = small_set
    params = env.default_params
    again = evaluate_policy(env, POLICY, maps, params, jax.random.key(7), chunk_size=16)
    other = evaluate_policy(env, POLICY, maps, params, jax.random.key(8), chunk_size=16)
    for name in BUDGETS:
        np.testing.assert_array_equal(again.per_map[name].coverage, result.per_map[name].coverage)
        np.testing.assert_equal(asdict(again.summary[name]), asdict(result.summary[name]))
    assert not np.array_equal(other.coverage_curve, result.coverage_curve)
    # The paired difference of two different runs, against the per-map differences by hand.
    for budget, metric in (("T100", "coverage"), ("T50", "steps_to_90")):
        a = getattr(result.per_map[budget], metric).astype(np.float64)
        b = getattr(other.per_map[budget], metric).astype(np.float64)
        assert np.mean(a - b) != 0
        diff = compare(result, other, jax.random.key(0), budget=budget, metric=metric)
        assert diff.mean == pytest.approx(np.mean(a - b), rel=1e-12)  # a - b, not b - a
        assert diff.num_pairs == N_MAPS and diff.ci[0] <= diff.mean <= diff.ci[1]


def test_evaluate_compiles_once_for_new_keys_maps_and_params(env, small_set):
    # A second evaluation with a new key, other maps and new parameter values reuses the
    # compiled harness: the policy is traced once (chex.assert_max_traces).
    maps, _ = small_set
    chex.clear_trace_counter()
    counted = Policy(
        "counted_walk",
        chex.assert_max_traces(POLICY.init, n=1),
        chex.assert_max_traces(POLICY.act, n=1),
    )
    first, second = (jax.tree.map(lambda x, i=i: x[8 * i : 8 * i + 8], maps) for i in (0, 1))
    budgets = ("T25", "T50")
    params = env.default_params
    evaluate_policy(env, counted, first, params, jax.random.key(1), budgets=budgets)
    other = params.replace(coverage_reward=2.0, collision_penalty=0.5)
    evaluate_policy(env, counted, second, other, jax.random.key(2), budgets=budgets)


def test_evaluate_rejects_bad_input(env, small_set):
    maps, _ = small_set
    params = env.default_params
    wrong = GridMap(obstacles=jnp.zeros((4, H + 1, W), bool), starts=jnp.zeros((4, H + 1, W), bool))
    with pytest.raises(ValueError, match=r"\(4, 6, 7\).*\(N, 5, 7\)"):
        evaluate_policy(env, POLICY, wrong, params, jax.random.key(0))
    with pytest.raises(ValueError, match="waypoints must have shape"):
        evaluate_policy(env, POLICY, maps, params, jax.random.key(0), waypoints=jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match="unknown budget"):
        evaluate_policy(env, POLICY, maps, params, jax.random.key(0), budgets=("T0",))
    full = GridMap(obstacles=jnp.ones((2, H, W), bool), starts=jnp.zeros((2, H, W), bool))
    with pytest.raises(ValueError, match="fewer candidate start cells"):
        evaluate_policy(env, POLICY, full, params, jax.random.key(0))


def test_evaluate_waypoints_shared_equals_per_map_and_chunking(small_set):
    # Shared waypoints in chunks of 16 (the last one padded) == the same waypoints given per map,
    # all maps in one chunk: per-map keys do not depend on the chunking.
    maps, _ = small_set
    env = GridCoverage(H, W, N_AGENTS, num_waypoints=2)
    params = env.default_params
    shared = jnp.array([[0, 6], [2, 3]], jnp.int32)
    key = jax.random.key(4)
    with pytest.raises(ValueError, match="outside the 5x7 grid"):
        evaluate_policy(env, POLICY, maps, params, key, waypoints=jnp.array([[0, 7], [1, 1]]))
    with pytest.raises(ValueError, match=r"\(2, 2\).*\(24, 2, 2\)"):
        evaluate_policy(env, POLICY, maps, params, key, waypoints=jnp.zeros((5, 2, 2), jnp.int32))
    a = evaluate_policy(
        env, POLICY, maps, params, key, waypoints=shared, budgets=("T25",), chunk_size=16
    )
    per_map = jnp.broadcast_to(shared[None], (N_MAPS, 2, 2))
    b = evaluate_policy(env, POLICY, maps, params, key, waypoints=per_map, budgets=("T25",))
    assert a.meta["chunk_size"] == 16 and b.meta["chunk_size"] == N_MAPS
    assert a.meta["waypoints"] == "shared" and b.meta["waypoints"] == "per_map"
    assert a.num_steps == 25
    np.testing.assert_array_equal(a.coverage_curve, b.coverage_curve)


# ---------------------------------------------------------------------------- reports


def test_reports(tmp_path, result):
    rows = result_rows(result)
    assert [r["budget"] for r in rows] == list(BUDGETS)
    assert all(tuple(r) == ROW_KEYS for r in rows)

    path = write_json(tmp_path / "out" / "result.json", result, meta={"note": "test"})
    document = json.loads(path.read_text())
    assert document["meta"] == {"note": "test"}
    assert len(document["rows"]) == len(BUDGETS)
    first = document["results"][0]
    for field in ("map_set_sha256", "seed", "jaxgen_version", "jax_version", "wall_time_s"):
        assert field in first["meta"]
    assert first["knowledge"] == "private"
    assert len(first["per_map"]["T100"]["coverage"]) == N_MAPS
    assert document["rows"][0]["coverage_mean"] == pytest.approx(rows[0]["coverage_mean"])

    text = markdown_table([result, result])
    table = [line for line in text.splitlines() if line.startswith("| random_walk |")]
    assert len(table) == 2 * len(BUDGETS)
    assert "| random_walk | 2 | T100 | 100 |" in text and "| tight |" in text
    assert "knowledge: private" in text
    md = write_markdown(tmp_path / "result.md", result, title="Random walk")
    assert md.read_text().startswith("# Random walk")

    png = plot_coverage(tmp_path / "coverage.png", result, title="random walk")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
