"""The env step with moving obstacles: k = 0 against k = 4 movers, side by side in one run.

Issue 36's speed target: the core step with k = 4 movers at least 0.7x the k = 0 step (10x10,
n = 3, B = 4096, random actions, the same bench run). Every row is one of env v2's batch paths
(what the trainer, the harness and the GA fitness step) or the vmapped v1 core, on one env
configuration:

  k0           ``GridCoverage(10, 10, 3)``: no movers (the env as before movers existed)
  k4           4 random walkers (``mover_rule="random"``)
  k4-patrol    4 patrol movers on cycles drawn at reset (``mover_rule="patrol"``)

and the paths (``bench.env_throughput``'s, the same loop and action source):

  v2-core       ``jaxgen.env.batch.step_core``: moves (movers first), collisions, coverage,
                sensing
  v2-autoreset  ``BatchEnv.step``: core, the ``window+hints`` observation, auto-reset
  core          vmapped ``GridCoverage.step_core`` (v1)

All rows of one path are timed in interleaved rounds (``bench._common.time_interleaved``), and the
k = 4 / k = 0 ratio is given round by round too.

    python -m bench.movers_throughput [--quick] [--agents 3] [--batch 4096] [--out FILE.json]

(from the repository root).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    compile_timed,
    print_table,
    si,
    time_interleaved,
)
from bench.env_throughput import V2_OBSERVATION, V2_PATHS, ScanCarry, jaxgen_batch_step, make_loop
from jaxgen.env import AutoReset, BatchPool, GridCoverage, RandomObstacles
from jaxgen.env import batch as batch_core

SIDE = 10
CONFIGS = {"k0": (0, "random"), "k4": (4, "random"), "k4-patrol": (4, "patrol")}
PATHS = ("v2-core", "v2-autoreset", "core")
TARGET = 0.7  # issue 36: core step with k = 4 >= 0.7x the k = 0 step
POOL = 256


def make_env(n: int, movers: int, rule: str) -> GridCoverage:
    generator = RandomObstacles(SIDE, SIDE, min_reachable_cells=n + movers)
    return GridCoverage(
        SIDE, SIDE, n, moving_obstacles=movers, mover_rule=rule, map_generator=generator
    )


def case(env: GridCoverage, path: str, batch: int, key: jax.Array):
    """(compiled loop, carry, constants) of one path on one env, for ``time_interleaved``."""
    params = jax.tree.map(jnp.asarray, env.default_params)
    pool = jax.jit(AutoReset(env).make_pool, static_argnums=2)(key, params, POOL)
    constants = (params, pool)
    index = jax.random.randint(jax.random.fold_in(key, 1), (batch,), 0, pool.size)
    state = jax.tree.map(lambda x: x[index], pool.states)
    if path in V2_PATHS:
        state = batch_core.batch_last(state)
        batch_pool = BatchPool(
            states=batch_core.batch_last(pool.states),
            observations=pool.observations.select(V2_OBSERVATION),
        )
        constants = (params, batch_pool)
    carry = ScanCarry(key=jax.random.fold_in(key, 2), state=state, checksum=jnp.float32(0))
    loop = make_loop(jaxgen_batch_step(path, env, batch))
    compiled, _ = compile_timed(loop, carry, jnp.int32(1), *constants)
    return compiled, carry, constants


def measure(n: int, batch: int, min_time: float, repeats: int, paths=PATHS) -> list[dict]:
    """One row per (path, config): env-steps/s, and per path each config's rate over k0's per
    round."""
    key = jax.random.key(0)
    envs = {name: make_env(n, m, rule) for name, (m, rule) in CONFIGS.items()}
    rows = []
    for path in paths:
        cases = [case(env, path, batch, key) for env in envs.values()]
        timed = time_interleaved(cases, repeats=repeats, min_time=min_time, long_call_s=10.0)
        base = timed[0][0].rates(batch)
        for name, (timing, _) in zip(envs, timed, strict=True):
            per_round = [a / b for a, b in zip(timing.rates(batch), base, strict=True)]
            rows.append({
                "path": path, "config": name, "movers": CONFIGS[name][0],
                "mover_rule": CONFIGS[name][1], "env_steps_per_s": timing.rate(batch),
                "vs_k0": timing.rate(batch) / timed[0][0].rate(batch),
                "vs_k0_per_round": per_round,
            })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "movers_throughput", quick="B=256, short timings (CI)")
    parser.add_argument("--agents", type=at_least(1), default=3)
    parser.add_argument("--batch", type=at_least(1), default=4096)
    parser.add_argument("--min-time", type=float, default=0.5)
    parser.add_argument("--repeats", type=at_least(1), default=5)
    args = parser.parse_args(argv)
    if args.quick:
        args.batch, args.min_time, args.repeats = 256, 0.05, 1
    run = BenchRun("movers_throughput", args.quick)
    rows = measure(args.agents, args.batch, args.min_time, args.repeats)
    print_table(
        run.console,
        f"Env step with movers at {SIDE}x{SIDE}, n={args.agents}, B={args.batch} (interleaved)",
        ["path", "config", "env-steps/s", "x k0", "x k0 per round (min-max)"],
        [[r["path"], r["config"], si(r["env_steps_per_s"]), f"{r['vs_k0']:.2f}x",
          f"{min(r['vs_k0_per_round']):.2f}-{max(r['vs_k0_per_round']):.2f}x"] for r in rows],
        numeric=("env-steps/s", "x k0"),
    )  # fmt: skip
    core = {r["config"]: r["vs_k0"] for r in rows if r["path"] == "v2-core"}
    met = all(core[c] >= TARGET for c in ("k4", "k4-patrol"))
    run.console.print(
        f"target: v2 core step with k = 4 >= {TARGET:g}x k = 0: random walkers {core['k4']:.2f}x,"
        f" patrols {core['k4-patrol']:.2f}x: {'met' if met else 'not met'}"
    )
    settings = {"grid": SIDE, "num_agents": args.agents, "batch": args.batch,
                "min_time": args.min_time, "repeats": args.repeats}  # fmt: skip
    fields = {"settings": settings, "rows": rows, "target_vs_k0": TARGET, "target_met": met}
    run.finish(args.out, fields)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
