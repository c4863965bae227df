"""Smoke tests of the training benchmarks: ``python -m bench.train_throughput --quick``,
``bench.train_profile --quick`` and ``bench.sb3_peer --quick``."""

from __future__ import annotations

import importlib.util
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from jaxgen.dqn import DQNConfig

ROOT = Path(__file__).resolve().parents[1]
HAVE_SB3 = all(
    importlib.util.find_spec(name) is not None
    for name in ("stable_baselines3", "torch", "gymnasium")
)


def _run(tmp_path: Path, name: str, timeout: int) -> tuple[subprocess.CompletedProcess, dict]:
    """``python -m bench.<name> --quick --out <tmp>/x.json`` from the repository root."""
    out = tmp_path / "x.json"
    proc = subprocess.run(
        [sys.executable, "-m", f"bench.{name}", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert str(out) in proc.stdout.replace("\n", "")
    return proc, json.loads(out.read_text())


def _positive_finite(value: object) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


@pytest.mark.slow
@pytest.mark.peers
def test_quick_benchmark_writes_json(tmp_path: Path) -> None:
    proc, result = _run(tmp_path, "train_throughput", timeout=600)

    assert result["mode"] == "quick"
    assert result["metadata"]["jax"]
    rows = result["rows"]
    # The batch sweep at B=16, then B=64 with the minibatch scaled to SB3's samples per env step.
    assert [(r["num_envs"], r["num_agents"], r["seeds"], r["family"]) for r in rows] == [
        (16, 1, 1, "batch sweep"),
        (64, 1, 1, "equal samples"),
    ]
    sb3_samples = result["sb3"]["samples_per_env_step"] if result["sb3"] else 8.0
    assert rows[1]["samples_per_env_step"] == sb3_samples
    assert rows[1]["batch_size"] == sb3_samples * DQNConfig().train_every * 64
    assert rows[0]["batch_size"] == DQNConfig().batch_size
    for r in rows:
        for field in ("env_steps_per_s", "agent_steps_per_s", "updates_per_s"):
            assert _positive_finite(r[field]), (field, r[field])
        assert r["agent_steps_per_s"] == pytest.approx(r["env_steps_per_s"] * r["num_agents"])
        assert r["repeats"] == 1
        for field in ("init_compile_s", "chunk_compile_s", "init_run_s", "median_s"):
            assert _positive_finite(r[field]), (field, r[field])
        assert not r["recompile_check"]["recompiled"], r["recompile_check"]
        assert r["recompile_check"]["xla_compiles_on_new_seed"] == 0
        assert r["last_chunk"]["finite"]
        # env-steps/s is B x the chunk's env steps over the median timed chunk.
        config = DQNConfig(num_envs=r["num_envs"])
        steps = config.chunk_iterations * config.train_every * r["num_envs"]
        assert r["chunk_env_steps"] == steps
        assert r["env_steps_per_s"] == pytest.approx(steps / statistics.median(r["repeat_s"]))
    assert "Recompile check passed" in proc.stdout

    if not HAVE_SB3:
        assert not result["sb3_included"]
        assert result["sb3"] is None and result["ratios"] == []
        assert "SB3 peer not measured:" in proc.stdout and "not installed" in proc.stdout
        assert {t["status"] for t in result["targets"]} == {"NOT MEASURED"}
        return
    assert result["sb3_included"]
    assert _positive_finite(result["sb3"]["env_steps_per_s"])
    assert result["sb3"]["timed_steps"] == 1_000
    assert [_positive_finite(r["env_steps_ratio"]) for r in result["ratios"]] == [True, True]
    statuses = {t["which"]: t["status"] for t in result["targets"]}
    # The best row at SB3's samples per env step is the faster of the two (both make 8 per step).
    equal = next(t for t in result["targets"] if t["which"].startswith("best at SB3's"))
    assert equal["jaxgen_env_steps_per_s"] == max(r["env_steps_per_s"] for r in rows)
    assert equal["status"] == ("MET" if equal["value"] >= 100 else "NOT MET")
    default = f"default B={DQNConfig().num_envs}, n=1"
    assert statuses[default] == "NOT MEASURED"  # not part of --quick
    assert statuses["best single-seed"] in ("MET", "NOT MET")


@pytest.mark.slow
def test_quick_profile_splits_the_chunk(tmp_path: Path) -> None:
    _, result = _run(tmp_path, "train_profile", timeout=600)
    assert result["mode"] == "quick"
    (row,) = result["rows"]
    assert (row["num_envs"], row["num_agents"]) == (16, 1)
    assert not row["recompile_check"]["recompiled"]
    profile = result["profile"]
    config = DQNConfig(num_envs=16)
    assert profile["env_steps_per_chunk"] == config.chunk_iterations * config.train_every
    # The chunk time is the fastest of the plain chunk's calls, and every part is a share of it.
    assert profile["chunk_s"] == min(profile["variant_repeat_s"]["chunk"])
    parts = {c["part"].strip(): c for c in profile["components"]}
    assert len(parts) == 8
    top = [c for c in profile["components"] if not c["part"].startswith(" ")]
    assert sum(c["per_chunk_s"] for c in top) == pytest.approx(profile["chunk_s"])
    for c in profile["components"]:
        assert c["share"] == pytest.approx(c["per_chunk_s"] / profile["chunk_s"])
        assert math.isfinite(c["per_chunk_s"])
    alone = [c for c in profile["components"] if c["how"] == "alone"]
    assert len(alone) == 4 and all(c["per_chunk_s"] > 0 for c in alone)


@pytest.mark.peers
def test_quick_sb3_peer_writes_json(tmp_path: Path) -> None:
    proc, result = _run(tmp_path, "sb3_peer", timeout=300)
    assert result["benchmark"] == "sb3_peer" and result["mode"] == "quick"
    assert result["settings"]["steps"] == 1_000 and result["settings"]["env"] == "adapter"
    if not HAVE_SB3:
        assert not result["sb3_included"] and result["sb3"] is None
        assert "not installed" in result["sb3_skipped_reason"]
        assert "SB3 peer not measured:" in proc.stdout
        return
    sb3 = result["sb3"]
    assert sb3["timed_steps"] == 1_000
    assert sb3["env_steps_per_s"] == pytest.approx(sb3["block_steps"] / sb3["median_s"])


@pytest.mark.slow
def test_quick_study_floor_counts_at_least_the_first_layer_and_divides_by_the_best_gemm(
    tmp_path: Path,
) -> None:
    from bench import study_floor
    from jaxgen.experiments import quick_config

    out = tmp_path / "floor.json"
    assert study_floor.main(["--quick", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    config = quick_config()
    assert result["study"] == "quick" and not result["whole_study"]
    rows = result["rows"]
    assert [(r["method"], r["num_agents"]) for r in rows] == [(m, 1) for m in config.q_methods]
    assert result["peak_flops_per_s"] == max(g["flops_per_s"] for g in result["gemms"])
    for r in rows:
        k, width = r["first_layer"]
        dqn = config.dqn_config(1, r["method"])
        if r["observation"] == "grid" and dqn.encoder == "multiscale":  # scales x S x S x 5
            assert k == dqn.num_scales * dqn.scale_size**2 * 5
        elif r["observation"] == "grid":  # the centred knowledge map: (2H - 1) x (2W - 1) x 7
            assert k == (2 * config.env.height - 1) * (2 * config.env.width - 1) * 7
        # Acting alone runs the first layer once per agent and env step; an update three times
        # (online and target Q of the batch) plus its gradient.
        assert r["flops_per_env_step"] >= 2 * k * width * r["num_agents"]
        assert r["flops_per_update"] >= 3 * 2 * r["batch"] * k * width
        least = r["seeds"] * (
            r["env_steps_per_seed"] * r["flops_per_env_step"]
            + r["updates_per_seed"] * r["flops_per_update"]
        )
        assert r["flops"] == pytest.approx(least, rel=1e-9)
        assert r["floor_s"] == pytest.approx(r["flops"] / result["peak_flops_per_s"])
    assert result["training_floor_s"] == pytest.approx(sum(r["floor_s"] for r in rows))


def test_study_floor_rejects_a_study_file_that_is_not_a_results_file(tmp_path: Path, capsys):
    from bench import study_floor

    bad = tmp_path / "results.json"
    bad.write_text('{"rows": []}')
    assert study_floor.main(["--quick", "--study", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a jaxgen reproduce results.json" in err[0]
    assert not (tmp_path / "x").exists()
    assert study_floor.main(["--quick", "--agents", "2", "--out", str(tmp_path / "x")]) == 2
    assert "not in the quick study's [1, 3, 5]" in capsys.readouterr().err
