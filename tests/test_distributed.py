"""Sharded == one device, on forced host devices (a subprocess: the device count is fixed at start)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from jaxgen.distributed import initialize, make_mesh, shard_leading

CHECK = Path(__file__).resolve().parent / "_sharded_check.py"
ROOT = CHECK.parent.parent


# A subprocess with forced host devices running the env, the GA and training end to end: slow.
@pytest.mark.slow
@pytest.mark.parametrize("devices", [4, 8])
def test_sharded_results_match_one_device(devices):
    env = _repo_env(XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    proc = subprocess.run(
        [sys.executable, str(CHECK)], env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == devices
    assert out["env_sharded_devices"] == devices and out["env_equal"]  # same bits
    assert out["aot_roundtrip_devices"] == devices
    assert out["ga_best_equal"] and out["ga_scores_equal"]  # same bits per individual
    assert out["ga_mean_max_abs_diff"] <= 1e-6  # the population mean: a cross-device sum
    assert out["train_devices"] == min(devices, 4)
    assert out["train_max_abs_diff"] <= 1e-5  # float32 round-off of the partitioned program


def test_mesh_and_sharding_errors():
    with pytest.raises(ValueError, match="num_devices"):
        make_mesh(jax.device_count() + 1)
    mesh = make_mesh(1)
    assert shard_leading(jax.numpy.zeros((3, 2)), mesh).shape == (3, 2)
    with pytest.raises(ValueError, match="scalar"):
        shard_leading(jax.numpy.zeros(()), mesh)


def test_initialize_reads_the_environment(monkeypatch):
    for name in ("JAXGEN_COORDINATOR", "JAXGEN_NUM_PROCESSES", "JAXGEN_PROCESS_ID"):
        monkeypatch.delenv(name, raising=False)
    assert initialize() is False  # one host: nothing to do
    monkeypatch.setenv("JAXGEN_COORDINATOR", "localhost:1234")
    with pytest.raises(ValueError, match="needs all of"):
        initialize()
    monkeypatch.setenv("JAXGEN_NUM_PROCESSES", "2")
    monkeypatch.setenv("JAXGEN_PROCESS_ID", "2")
    with pytest.raises(ValueError, match="process_id < num_processes"):
        initialize()
    monkeypatch.setenv("JAXGEN_PROCESS_ID", "x")
    with pytest.raises(ValueError, match="must be integers"):
        initialize()


def _repo_env(**extra: str) -> dict[str, str]:
    """This environment with the repository importable (and ``extra`` variables) for a child."""
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    return dict(os.environ, PYTHONPATH=path, **extra)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _launch_hosts(cmd: list[str], num: int = 2) -> list[subprocess.Popen]:
    """``cmd`` as ``num`` processes of one multi-host run (localhost coordinator, no forced
    devices, the repository importable)."""
    base = _repo_env()
    base.pop("XLA_FLAGS", None)
    port = _free_port()
    return [
        subprocess.Popen(
            cmd,
            env=dict(
                base,
                JAXGEN_COORDINATOR=f"localhost:{port}",
                JAXGEN_NUM_PROCESSES=str(num),
                JAXGEN_PROCESS_ID=str(pid),
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for pid in range(num)
    ]


def test_two_local_processes_form_one_runtime():
    script = Path(__file__).resolve().parent / "_multihost_check.py"
    procs = _launch_hosts([sys.executable, str(script)])
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    results = sorted(
        line.split()[1:]
        for out, _ in outs
        for line in out.splitlines()
        if line.startswith("RESULT")
    )
    # each process holds 2 values (1s on process 0, 2s on process 1): the global sum is 6
    assert results == [["0", "2", "2", "6.0"], ["1", "2", "2", "6.0"]]


def _policy_leaves(path: Path) -> list:
    import numpy as np
    from flax import serialization

    payload = serialization.msgpack_restore(path.read_bytes())
    return [np.asarray(x) for x in jax.tree.leaves(payload["params"])]


@pytest.mark.slow
def test_jaxgen_train_on_two_hosts_equals_two_local_devices(tmp_path):
    """`jaxgen train` as two processes (one CPU device each) == one process on 2 forced devices."""
    # --keep-checkpoints: a finished run deletes them otherwise; kept to check they were written
    args = ["-m", "jaxgen", "train", "--agents", "1", "--seeds", "0", "1", "--train-steps",
            "18000", "--num-envs", "8", "--no-progress", "--keep-checkpoints"]  # fmt: skip
    procs = _launch_hosts([sys.executable, *args, "--out", str(tmp_path / "hosts")])
    forced = _repo_env(XLA_FLAGS="--xla_force_host_platform_device_count=2")
    local = subprocess.run([sys.executable, *args, "--devices", "2", "--out", str(tmp_path / "local")],
                           env=forced, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert local.returncode == 0, local.stderr[-2000:]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    assert "trained 2 seed(s)" in outs[0][0] and "trained" not in outs[1][0]  # process 0 reports
    for seed in (0, 1):
        a = _policy_leaves(tmp_path / "hosts" / f"policy-seed{seed}.msgpack")
        b = _policy_leaves(tmp_path / "local" / f"policy-seed{seed}.msgpack")
        assert len(a) == len(b) > 0
        assert all(x.shape == y.shape and (x == y).all() for x, y in zip(a, b, strict=True))
    hosts = json.loads((tmp_path / "hosts" / "training.json").read_text())
    local_summary = json.loads((tmp_path / "local" / "training.json").read_text())
    assert hosts["final_train_coverage"] == local_summary["final_train_coverage"]
    assert (tmp_path / "hosts" / "checkpoints").is_dir()  # orbax wrote them collectively


def test_two_hosts_both_stop_when_out_is_not_empty(tmp_path):
    """Process 0 refuses a non-empty --out; process 1 learns it and stops too (no hang)."""
    out = tmp_path / "taken"
    out.mkdir()
    (out / "something").write_text("x")
    cmd = [sys.executable, "-m", "jaxgen", "train", "--agents", "1", "--seeds", "0", "1",
           "--out", str(out)]  # fmt: skip
    procs = _launch_hosts(cmd)
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [2, 2], [err[-1500:] for _, err in outs]
    assert "is not empty" in outs[0][1]
    assert "process 0 could not prepare it" in outs[1][1]
    assert sorted(p.name for p in out.iterdir()) == ["something"]  # nothing written


def test_study_commands_refuse_host_variables(monkeypatch, capsys):
    from jaxgen.cli import main

    monkeypatch.setenv("JAXGEN_NUM_PROCESSES", "2")
    assert main(["ga", "--agents", "1"]) == 2
    assert "only `jaxgen train` runs on several hosts" in capsys.readouterr().err
    assert main(["train", "--agents", "1"]) == 2  # no --out
    assert "needs --out" in capsys.readouterr().err
