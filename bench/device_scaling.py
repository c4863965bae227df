"""Throughput vs device count: env stepping and GA scoring sharded over a 1-D mesh.

Each device count runs in its own process with ``XLA_FLAGS=--xla_force_host_platform_device_count=D``
(the device count is fixed when JAX starts). On a CPU, forced host devices split the same cores,
so this measures the partitioning overhead and shows the curve; on a machine with D accelerators
the same code spreads the batch over them.

    python bench/device_scaling.py            # D = 1, 2, 4, 8; B = 4096 envs; P = 64 individuals
    python bench/device_scaling.py --quick    # D = 1, 2; B = 256; P = 8
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def worker(batch: int, population: int, steps: int) -> dict:
    import jax
    import numpy as np

    from bench._common import random_actions
    from jaxgen.distributed import make_mesh, shard_leading, sharded_fitness
    from jaxgen.env import GridCoverage
    from jaxgen.evaluate import family_generator, make_map_set, train_key
    from jaxgen.ga import GAConfig, make_fitness

    mesh = make_mesh()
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
    env_rate = batch * steps / (time.perf_counter() - t0)

    ga_env = GridCoverage(10, 10, 3, num_waypoints=12)
    config = GAConfig(population_size=population, num_waypoints=12, num_maps=4, rollout_steps=44)
    maps = make_map_set(train_key(0), family_generator("random", 10, 10), params, 4)
    fitness = sharded_fitness(make_fitness(config, env=ga_env, maps=maps, params=params), mesh)
    population_cells = jax.random.randint(jax.random.key(1), (population, 12, 2), 0, 10)
    score = jax.jit(fitness)
    jax.block_until_ready(score(jax.random.key(2), population_cells))
    t0 = time.perf_counter()
    jax.block_until_ready(score(jax.random.key(2), population_cells))
    ga_rate = population / (time.perf_counter() - t0)
    return {
        "devices": jax.device_count(),
        "env_steps_per_s": env_rate,
        "agent_steps_per_s": env_rate * 3,
        "individuals_per_s": ga_rate,
    }


def run(devices: list[int], batch: int, population: int, steps: int) -> list[dict]:
    rows = []
    for d in devices:
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={d}")
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        cmd = [sys.executable, __file__, "--worker", str(batch), str(population), str(steps)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200)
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "bench" / "results" / "device_scaling.json"
    )
    parser.add_argument("--worker", nargs=3, type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return 0
    from bench._common import machine_metadata, write_json_atomic

    devices, batch, population, steps = (
        ([1, 2], 256, 8, 20) if args.quick else ([1, 2, 4, 8], 4096, 64, 50)
    )
    rows = run(devices, batch, population, steps)
    base = rows[0]
    for row in rows:
        row["env_speedup"] = row["env_steps_per_s"] / base["env_steps_per_s"]
        row["ga_speedup"] = row["individuals_per_s"] / base["individuals_per_s"]
    write_json_atomic(
        args.out,
        {
            "benchmark": "device_scaling",
            "mode": "quick" if args.quick else "full",
            "rows": rows,
            "note": "forced host devices share this machine's CPU cores",
            "metadata": machine_metadata(("jaxlib", "numpy")),
        },
    )
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
