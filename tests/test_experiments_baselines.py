"""The baseline study: every method per n, sane ranges, LB <= greedy makespan, rows recomputed
independently, script."""

import json
import os
import subprocess
import sys
import zlib
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxgen.baselines import greedy_frontier, waypoint_follower
from jaxgen.env import EnvParams, GridCoverage
from jaxgen.evaluate import build_map_set, evaluate_policy
from jaxgen.experiments import MapFamily, run_baselines, waypoints_for
from jaxgen.experiments.baselines import BASELINE_METHODS
from jaxgen.ga import GAConfig

H, W, AGENTS, N_MAPS = 5, 7, (1, 2), 20
TINY_GA = GAConfig(population_size=4, generations=2, num_maps=2, rollout_steps=100)
ROOT = Path(__file__).resolve().parents[1]


def _run(cache_dir: Path):
    return run_baselines(
        AGENTS,
        N_MAPS,
        ga_config=TINY_GA,
        seed=0,
        progress=False,
        family=MapFamily(height=H, width=W),
        cache_dir=cache_dir,
    )


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("mapsets")


@pytest.fixture(scope="module")
def study(cache_dir):
    return _run(cache_dir)


@pytest.mark.slow  # shares the baseline study fixture (~1.5 min)
def test_every_method_for_every_n(study):
    assert [(r.method, r.num_agents) for r in study.results] == [
        (m, n) for m in BASELINE_METHODS for n in AGENTS
    ]
    assert len(study.map_set_sha256) == 64
    for result in study.results:
        assert result.num_maps == N_MAPS
        assert result.meta["map_set_sha256"] == study.map_set_sha256
        assert result.knowledge == "private"
        if result.method == "lower_bound":
            continue
        for name in result.budgets:
            coverage = result.per_map[name].coverage
            assert np.all((coverage >= 0) & (coverage <= 100)), (result.method, name)
            assert 0 <= result.summary[name].coverage_mean <= 100
    assert study.meta["num_waypoints"] == {str(n): waypoints_for(n, H, W) for n in AGENTS}
    assert set(study.ga_stages) == set(AGENTS)


@pytest.mark.slow  # shares the baseline study fixture (~1.5 min)
def test_greedy_beats_random_walk(study):
    for n in AGENTS:
        greedy = study.result("greedy", n).summary["T100"].coverage_mean
        walk = study.result("random_walk", n).summary["T100"].coverage_mean
        assert greedy >= walk, n


@pytest.mark.slow  # shares the baseline study fixture (~1.5 min)
def test_lower_bound_below_greedy_makespan_on_every_covered_map(study):
    for n in AGENTS:
        greedy = study.result("greedy", n)
        lb = study.result("lower_bound", n)
        np.testing.assert_array_equal(lb.lower_bound, greedy.lower_bound)
        for name in greedy.budgets:
            done = np.asarray(greedy.per_map[name].reached_100, bool)
            steps = np.asarray(greedy.per_map[name].steps_to_100)
            assert np.all(np.asarray(lb.lower_bound)[done] <= steps[done]), (n, name)
            # The LB rows: min(LB, T), makespan/LB 1 where LB fits in T, no coverage.
            rows = lb.per_map[name]
            assert np.all(rows.steps_to_100[done] <= steps[done])
            assert np.all(np.asarray(rows.makespan_over_lb)[np.asarray(rows.reached_100)] == 1)
            assert np.isnan(lb.summary[name].coverage_mean)
        assert lb.summary["T100"].makespan_over_lb == 1.0
        assert lb.meta["lb_mean"] == pytest.approx(float(np.mean(lb.lower_bound)))


@pytest.mark.slow  # shares the baseline study fixture (~1.5 min)
def test_rows_are_evaluate_policy_with_the_documented_maps_and_key(study):
    # Recomputed without the study's code: the first N held-out maps of seed 0 (build_map_set),
    # the shared key fold_in(fold_in(key(0), crc32("eval")), n), the follower on the reported
    # GA plan W* and the greedy planner. A wrong key, map set or plan changes the per-map numbers.
    maps, _ = build_map_set("random", H, W, 0.2, seed=0, num_maps=N_MAPS)
    params = EnvParams(obstacle_density=0.2, max_steps=100)
    for n in AGENTS:
        key = jax.random.fold_in(jax.random.fold_in(jax.random.key(0), zlib.crc32(b"eval")), n)
        (plan,) = np.asarray(study.ga_stages[n].best)  # one seed: W* is int32[k, 2]
        env_wp = GridCoverage(H, W, n, num_waypoints=len(plan))
        plain = GridCoverage(H, W, n)
        expected = {
            "ga": evaluate_policy(env_wp, waypoint_follower(env_wp), maps, params, key, plan),
            "greedy": evaluate_policy(plain, greedy_frontier(plain), maps, params, key),
        }
        for method, want in expected.items():
            got = study.result(method, n)
            for name in ("T100", "T25"):
                np.testing.assert_allclose(
                    got.per_map[name].coverage, want.per_map[name].coverage, rtol=1e-6,
                    err_msg=f"{method} n={n} {name}",
                )  # fmt: skip
            np.testing.assert_array_equal(got.lower_bound, want.lower_bound)


def test_waypoint_rule_and_validation():
    assert [waypoints_for(n) for n in (1, 2, 3, 4, 5)] == [4, 8, 12, 12, 12]
    assert waypoints_for(3, num_waypoints=5) == 5
    assert waypoints_for(2, num_waypoints={2: 7}) == 7
    with pytest.raises(ValueError, match="no entry"):
        waypoints_for(1, num_waypoints={2: 7})
    with pytest.raises(ValueError, match="num_waypoints"):
        waypoints_for(1, 5, 7, num_waypoints=0)
    with pytest.raises(ValueError, match="num_agents"):
        run_baselines((1, 1), 5, progress=False)
    with pytest.raises(ValueError, match="rollout"):
        run_baselines((1,), 5, ga_config=GAConfig(fitness="geometric"), progress=False)


@pytest.mark.slow
def test_script_quick(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "JAXGEN_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run(
        [sys.executable, "-m", "studies.heldout_baselines", "--quick", "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    for name in ("results.json", "table.md", "coverage.png", "per_map.npz"):
        assert (out / name).stat().st_size > 0, name
    document = json.loads((out / "results.json").read_text())
    assert len(document["meta"]["map_set_sha256"]) == 64
    assert {row["method"] for row in document["rows"]} == set(BASELINE_METHODS)
    assert document["meta"]["num_agents"] == [1, 2]
    assert "PAPER" in done.stdout
    # A second run into the same non-empty folder is refused without --force.
    again = subprocess.run(
        [sys.executable, "-m", "studies.heldout_baselines", "--quick", "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode == 2
    assert "--force" in again.stdout
