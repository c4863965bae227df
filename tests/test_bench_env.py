"""Smoke test of the environment throughput benchmark (``python -m bench.env_throughput --quick``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
JAXGEN_PATHS = ("core", "full", "autoreset", "v2-core", "v2-full", "v2-autoreset")
RATIOS = (
    "core/Cleaner-raw",
    "full/Cleaner-raw",
    "autoreset/Cleaner-autoreset",
    "v2-core/Cleaner-raw",
    "v2-full/Cleaner-raw",
    "v2-autoreset/Cleaner-autoreset",
)


@pytest.mark.slow
@pytest.mark.peers
def test_quick_benchmark_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "x.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench.env_throughput", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert str(out) in proc.stdout.replace("\n", "")

    result = json.loads(out.read_text())
    assert result["mode"] == "quick"
    assert result["metadata"]["jax"]
    assert result["metadata"]["cpu_count"] >= 1
    rows = result["rows"]
    for path in JAXGEN_PATHS:
        path_rows = [r for r in rows if r["path"] == path]
        assert path_rows, f"no rows for path {path!r}"
        for r in path_rows:
            for field in ("env_steps_per_s", "agent_steps_per_s"):
                value = r[field]
                assert isinstance(value, float) and math.isfinite(value) and value > 0, r
            assert r["agent_steps_per_s"] == pytest.approx(r["env_steps_per_s"] * r["num_agents"])
            assert r["compile_s"] > 0

    # The bench extra installs jumanji and what it imports (test_bench_peers checks that), so
    # the quick run must measure the Cleaner peer.
    assert result["cleaner_included"], result["cleaner_skipped_reason"]
    assert result["cleaner_skipped_reason"] is None
    names = {r["ratio"] for r in result["ratios"]}
    assert names == set(RATIOS)
    for r in result["ratios"]:
        assert math.isfinite(r["value"]) and r["value"] > 0, r
        assert len(r["value_per_round"]) == 2 and all(v > 0 for v in r["value_per_round"])
        low, high = min(r["value_per_round"]), max(r["value_per_round"])
        assert low * (1 - 1e-9) <= r["value"] <= high * (1 + 1e-9), r  # the mediant, see below
    # Batch scaling: B = 64 against B = 1 for every path, round by round from the same repeats.
    scaling = {(s["grid"], s["num_agents"], s["path"]): s for s in result["batch_scaling"]}
    assert len(scaling) == 2 * (len(JAXGEN_PATHS) + 2)  # n = 1, 3; jaxgen's paths and Cleaner's
    by_key = {(r["grid"], r["num_agents"], r["path"], r["batch"]): r for r in rows}
    for (grid, n, path), s in scaling.items():
        assert (s["batch"], s["vs_batch"]) == (64, 1)
        big, small = by_key[grid, n, path, 64], by_key[grid, n, path, 1]
        assert s["per_env_ratio"] == pytest.approx(
            big["env_steps_per_s"] / small["env_steps_per_s"]
        )
        assert len(s["per_env_ratio_per_round"]) == len(big["repeat_s"]) == len(small["repeat_s"])
        # With 2 rounds the median rate is their mean, and a ratio of sums lies between the
        # rounds' ratios (the mediant): a per-round ratio on another scale would fall outside.
        low, high = min(s["per_env_ratio_per_round"]), max(s["per_env_ratio_per_round"])
        assert low * (1 - 1e-9) <= s["per_env_ratio"] <= high * (1 + 1e-9), s
    # The target config (B=4096) is not part of --quick: reported, not hidden.
    assert [t["status"] for t in result["targets"]] == ["NOT MEASURED"] * len(RATIOS)
    assert result["cliff_targets"] == []  # neither is the memory cliff's (32x32 / 64x64, n = 16)


def test_cliff_checks_pick_the_cliff_configs_and_compare_with_the_minimum() -> None:
    from bench.env_throughput import CLIFF, cliff_checks

    def entry(grid, n, path, batch, vs, ratio):
        return {"grid": grid, "num_agents": n, "path": path, "batch": batch, "vs_batch": vs,
                "per_env_ratio": ratio, "per_env_ratio_per_round": [ratio]}  # fmt: skip

    scaling = [
        entry("32x32", 16, "v2-core", 4096, 1024, 0.95),
        entry("64x64", 16, "v2-full", 4096, 1024, 0.5),
        entry("10x10", 16, "v2-core", 4096, 1024, 0.1),  # not a cliff config
        entry("32x32", 8, "v2-core", 4096, 1024, 0.1),  # not the cliff's agent count
        entry("32x32", 16, "core", 1024, 64, 0.1),  # not the cliff's batches
    ]
    checks = cliff_checks(scaling)
    assert [(c["grid"], c["path"], c["met"]) for c in checks] == [
        ("32x32", "v2-core", True),
        ("64x64", "v2-full", False),
    ]
    assert all(c["minimum"] == CLIFF["minimum"] == 0.9 for c in checks)


def test_random_actions_uniform_and_keyed() -> None:
    """The benchmarks' cheap action source: in range, uniform, a function of the key only."""
    import jax
    import numpy as np

    from bench._common import random_actions

    a = np.asarray(random_actions(jax.random.key(0), (4096, 3), 4))
    assert a.shape == (4096, 3) and a.dtype == np.int32
    assert a.min() == 0 and a.max() == 3
    counts = np.bincount(a.ravel(), minlength=4)
    expected = a.size / 4
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < 16.3, f"counts {counts} (chi2 {chi2:.1f}, 3 dof, p=0.001 bound)"
    # Neighbouring agents and envs are not correlated: pairs (a[b, 0], a[b, 1]) are uniform too.
    pairs = np.bincount((4 * a[:, 0] + a[:, 1]), minlength=16)
    chi2_pairs = float(np.sum((pairs - 256) ** 2 / 256))
    assert chi2_pairs < 37.7, f"pair counts {pairs} (chi2 {chi2_pairs:.1f}, 15 dof, p=0.001)"
    again = np.asarray(random_actions(jax.random.key(0), (4096, 3), 4))
    other = np.asarray(random_actions(jax.random.key(1), (4096, 3), 4))
    assert np.array_equal(a, again)
    assert np.mean(a == other) < 0.3  # independent draws agree on about 1/4
    five = np.asarray(random_actions(jax.random.key(2), (10000,), 5))
    assert set(np.unique(five)) == {0, 1, 2, 3, 4}


@pytest.mark.slow
@pytest.mark.peers
def test_core_ceiling_sketch_agrees_with_jaxgen_and_reports_four_rates(tmp_path: Path) -> None:
    out = tmp_path / "ceiling.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench.core_ceiling", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    result = json.loads(out.read_text())
    assert result["sketch_mismatching_envs"] == 0  # same moves, coverage and knowledge as jaxgen
    rates = {r["step"]: r["env_steps_per_s"] for r in result["rows"]}
    assert set(rates) == {"jaxgen-core", "jaxgen-v2-core", "cleaner-raw", "packed-sketch"}
    assert all(math.isfinite(v) and v > 0 for v in rates.values())
    v2 = rates["jaxgen-v2-core"] / rates["cleaner-raw"]
    assert result["v2_vs_cleaner"] == pytest.approx(v2)
    assert result["target_vs_cleaner"] == 4.0
    assert result["target_met"] == (v2 >= 4.0)
    # Timed in interleaved rounds: one ratio to Cleaner per round, Cleaner's own is 1.
    rounds = {r["step"]: r["vs_cleaner_per_round"] for r in result["rows"]}
    assert len({len(v) for v in rounds.values()}) == 1 and rounds["cleaner-raw"] == [1.0] * len(
        rounds["cleaner-raw"]
    )


@pytest.mark.slow
@pytest.mark.peers
def test_grid_peers_quick_measures_every_path_and_checks_both_targets(tmp_path):
    from bench import grid_peers

    out = tmp_path / "grid_peers.json"
    assert grid_peers.main(["--quick", "--batch", "8", "--repeats", "2", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    paths = [r["path"] for r in doc["rows"]]
    assert paths == [
        "jaxgen-window", "jaxgen-hints", "jaxgen-grid", "v2-window", "v2-hints", "v2-grid",
        "xminigrid", "navix",
    ]  # fmt: skip
    assert all(r["env_steps_per_s"] > 0 for r in doc["rows"]), doc["rows"]
    assert all(len(r["repeat_s"]) == 2 for r in doc["rows"])  # every path timed in both rounds
    assert [t["comparison"] for t in doc["targets"]] == [
        "v2-window / navix",
        "v2-hints / xminigrid",
        "jaxgen-window / navix",
        "jaxgen-hints / xminigrid",
    ]
    assert all(t["ratio"] > 0 and t["met"] in (True, False) for t in doc["targets"])
    rows = {r["path"]: r for r in doc["rows"]}
    pairs = [("v2-window", "navix"), ("v2-hints", "xminigrid"),
             ("jaxgen-window", "navix"), ("jaxgen-hints", "xminigrid")]  # fmt: skip
    for t, (top, bottom) in zip(doc["targets"], pairs, strict=True):
        # Round r's ratio is the two paths' rates in that round: (steps / s) over (steps / s).
        a, b = rows[top], rows[bottom]
        want = [
            (a["steps_per_call"] / ta) / (b["steps_per_call"] / tb)
            for ta, tb in zip(a["repeat_s"], b["repeat_s"], strict=True)
        ]
        assert t["round_ratios"] == pytest.approx(want)
        low, mid, high = t["round_ratio_min_median_max"]
        assert low <= mid <= high and low == pytest.approx(min(want))


@pytest.mark.slow
@pytest.mark.peers
def test_rejax_peer_quick_trains_both_learners_at_equal_work(tmp_path):
    from bench import rejax_peer

    out = tmp_path / "rejax_peer.json"
    argv = ["--quick", "--env-steps", "8192", "--out", str(out)]
    assert rejax_peer.main(argv) == 0
    doc = json.loads(out.read_text())
    rows = {r["learner"]: r for r in doc["rows"]}
    assert set(rows) == {"jaxgen DDQN", "rejax DQN"}
    assert rows["jaxgen DDQN"]["env_steps"] == rows["rejax DQN"]["env_steps"] == 8192
    assert all(r["env_steps_per_s"] > 0 for r in rows.values())
    assert doc["target"]["ratio"] > 0 and doc["target"]["target"] == 1.5


@pytest.mark.slow
def test_observation_cost_quick_times_every_observation_against_the_window(tmp_path):
    from bench import observation_cost

    out = tmp_path / "observation_cost.json"
    argv = ["--quick", "--agents", "2", "--batch", "8", "--repeats", "2", "--out", str(out)]
    assert observation_cost.main(argv) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert [r["observation"] for r in rows] == list(observation_cost.OBSERVATIONS)
    assert all(r["num_agents"] == 2 and r["env_steps_per_s"] > 0 for r in rows), rows
    assert doc["checksums_finite"] and all(r["checksum"] != 0 for r in rows)
    window = rows[0]
    assert window["time_vs_window"] == 1.0
    for r in rows[1:]:
        assert r["time_vs_window"] == pytest.approx(
            window["env_steps_per_s"] / r["env_steps_per_s"]
        )
        # Timed in the window's rounds: 2 ratios, and the median ratio (of 2, their mean's) lies
        # between them (the mediant).
        per_round = r["time_vs_window_per_round"]
        assert len(per_round) == 2 and all(v > 0 for v in per_round)
        assert min(per_round) * (1 - 1e-9) <= r["time_vs_window"] <= max(per_round) * (1 + 1e-9)
    assert window["time_vs_window_per_round"] == [1.0, 1.0]


@pytest.mark.slow
def test_movers_throughput_quick_times_every_path_and_config(tmp_path: Path) -> None:
    out = tmp_path / "movers.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench.movers_throughput", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    result = json.loads(out.read_text())
    rows = {(r["path"], r["config"]): r for r in result["rows"]}
    assert set(rows) == {(p, c) for p in ("v2-core", "v2-autoreset", "core")
                         for c in ("k0", "k4", "k4-patrol")}  # fmt: skip
    assert all(
        math.isfinite(r["env_steps_per_s"]) and r["env_steps_per_s"] > 0 for r in rows.values()
    )
    for (path, config), r in rows.items():  # k0's own ratio is 1, round by round
        base = rows[path, "k0"]["env_steps_per_s"]
        assert r["vs_k0"] == pytest.approx(r["env_steps_per_s"] / base)
        if config == "k0":
            assert r["vs_k0_per_round"] == [1.0] * len(r["vs_k0_per_round"])
    core = [rows["v2-core", c]["vs_k0"] for c in ("k4", "k4-patrol")]
    assert result["target_vs_k0"] == 0.7 and result["target_met"] == all(v >= 0.7 for v in core)
