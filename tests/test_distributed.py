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


@pytest.mark.parametrize("devices", [4, 8])
def test_sharded_results_match_one_device(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    env["PYTHONPATH"] = os.pathsep.join([str(CHECK.parent.parent), env.get("PYTHONPATH", "")])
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


def test_two_local_processes_form_one_runtime():
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    script = Path(__file__).resolve().parent / "_multihost_check.py"
    procs = []
    for pid in range(2):
        env = dict(
            os.environ,
            JAXGEN_COORDINATOR=f"localhost:{port}",
            JAXGEN_NUM_PROCESSES="2",
            JAXGEN_PROCESS_ID=str(pid),
        )
        env.pop("XLA_FLAGS", None)
        procs.append(
            subprocess.Popen(
                [sys.executable, str(script)],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )  # fmt: skip
        )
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
