"""Throughput vs device count: env stepping and GA scoring sharded over a 1-D mesh.

Each device count runs in its own process with ``XLA_FLAGS=--xla_force_host_platform_device_count=D``
(the device count is fixed when JAX starts). On a CPU, forced host devices split the same cores,
so this measures the partitioning overhead and shows the curve; on a machine with D accelerators
the same code spreads the batch over them. From the repository root:

    python -m bench.device_scaling            # D = 1, 2, 4, 8; B = 4096 envs; P = 64 individuals
    python -m bench.device_scaling --quick    # D = 1, 2; B = 256; P = 8
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from bench._common import BenchRun, bench_parser, random_actions
from jaxgen.distributed import make_mesh, shard_leading
from jaxgen.env import GridCoverage
from jaxgen.evaluate import family_generator, make_map_set, train_key
from jaxgen.ga import GAConfig, make_fitness, sharded_fitness

ROOT = Path(__file__).resolve().parent.parent


def _env_rate(mesh, batch: int, steps: int) -> float:
    """Env-steps/s of B envs (sharded over ``mesh``) stepped ``steps`` times; second call timed."""
    env = GridCoverage(10, 10, 3)
    params = env.default_params

    @jax.jit
    def run(keys):
        _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def body(states, t):
            # One cheap hash per action (see bench._common.random_actions), not threefry per env;
            # step_core's dynamics are deterministic, so one (unused) key serves the batch.
            key = jax.random.fold_in(jax.random.key(3), t)
            actions = random_actions(key, (batch, 3))
            states, *_ = jax.vmap(env.step_core, in_axes=(None, 0, 0, None))(
                key, states, actions, params
            )
            return states, None

        states, _ = jax.lax.scan(body, states, np.arange(steps))
        return states.positions

    keys = shard_leading(jax.random.split(jax.random.key(0), batch), mesh)
    jax.block_until_ready(run(keys))
    t0 = time.perf_counter()
    jax.block_until_ready(run(keys))
    return batch * steps / (time.perf_counter() - t0)


def _ga_rate(mesh, population: int) -> float:
    """Individuals/s of the sharded rollout fitness (P individuals, 4 maps); second call timed."""
    params = GridCoverage(10, 10, 3).default_params
    ga_env = GridCoverage(10, 10, 3, num_waypoints=12)
    config = GAConfig(population_size=population, num_waypoints=12, num_maps=4, rollout_steps=44)
    maps = make_map_set(train_key(0), family_generator("random", 10, 10), params, 4)
    fitness = sharded_fitness(make_fitness(config, env=ga_env, maps=maps, params=params), mesh)
    population_cells = jax.random.randint(jax.random.key(1), (population, 12, 2), 0, 10)
    score = jax.jit(fitness)
    jax.block_until_ready(score(jax.random.key(2), population_cells))
    t0 = time.perf_counter()
    jax.block_until_ready(score(jax.random.key(2), population_cells))
    return population / (time.perf_counter() - t0)


def worker(batch: int, population: int, steps: int) -> dict:
    """One device count's row (this process's devices, set by XLA_FLAGS)."""
    mesh = make_mesh()
    env_rate = _env_rate(mesh, batch, steps)
    ga_rate = _ga_rate(mesh, population)
    return {
        "devices": jax.device_count(),
        "env_steps_per_s": env_rate,
        "agent_steps_per_s": env_rate * 3,
        "individuals_per_s": ga_rate,
    }


def run_devices(devices: list[int], batch: int, population: int, steps: int) -> list[dict]:
    rows = []
    for d in devices:
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={d}")
        cmd = [sys.executable, "-m", "bench.device_scaling", "--worker", str(batch),
               str(population), str(steps)]  # fmt: skip
        proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=1200)
        if proc.returncode:
            raise RuntimeError(f"device_scaling worker (D={d}) failed:\n{proc.stderr[-2000:]}")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row.update(batch=batch, population=population)
        rows.append(row)
        print(
            f"D={d}: env {row['env_steps_per_s']:,.0f} env-steps/s (B={batch}), GA"
            f" {row['individuals_per_s']:.1f} individuals/s (P={population})",
            flush=True,
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "device_scaling", quick="D = 1, 2; B = 256; P = 8")
    parser.add_argument("--worker", nargs=3, type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return 0
    run = BenchRun("device_scaling", args.quick)
    devices, batch, population, steps = (
        ([1, 2], 256, 8, 20) if args.quick else ([1, 2, 4, 8], 4096, 64, 50)
    )
    rows = run_devices(devices, batch, population, steps)
    base = rows[0]
    for row in rows:
        row["env_speedup"] = row["env_steps_per_s"] / base["env_steps_per_s"]
        row["ga_speedup"] = row["individuals_per_s"] / base["individuals_per_s"]
    fields = {"rows": rows, "note": "forced host devices share this machine's CPU cores"}
    run.finish(args.out, fields, packages=("jaxlib", "numpy"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
