"""Smoke test of the training throughput benchmark (``bench/train_throughput.py --quick``)."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from jaxgen.dqn import DQNConfig

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "train_throughput.py"


def _positive_finite(value: object) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0


@pytest.mark.slow
def test_quick_benchmark_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "x.json"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert str(out) in proc.stdout.replace("\n", "")

    result = json.loads(out.read_text())
    assert result["mode"] == "quick"
    assert result["metadata"]["jax"]
    rows = result["rows"]
    assert [(r["num_envs"], r["num_agents"], r["seeds"]) for r in rows] == [(16, 1, 1)]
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
    assert "Recompile check passed" in proc.stdout

    have_sb3 = all(
        importlib.util.find_spec(name) is not None
        for name in ("stable_baselines3", "torch", "gymnasium")
    )
    if not have_sb3:
        assert not result["sb3_included"]
        assert result["sb3"] is None and result["ratios"] == []
        assert "SB3 peer not measured:" in proc.stdout and "not installed" in proc.stdout
        assert {t["status"] for t in result["targets"]} == {"NOT MEASURED"}
        return
    assert result["sb3_included"]
    assert _positive_finite(result["sb3"]["env_steps_per_s"])
    assert result["sb3"]["timed_steps"] == 1_000
    assert [_positive_finite(r["env_steps_ratio"]) for r in result["ratios"]] == [True]
    statuses = {t["which"]: t["status"] for t in result["targets"]}
    default = f"default B={DQNConfig().num_envs}, n=1"
    assert statuses[default] == "NOT MEASURED"  # not part of --quick
    assert statuses["best single-seed"] in ("MET", "NOT MET")
