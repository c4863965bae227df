"""Training env-steps/s on env v2's batch path against v1's vmapped env, at the study's configs.

For the study's learned rows (``jaxgen reproduce``'s ``ReproduceConfig().dqn_config(n, method)``:
``ga_ddqn`` reads the paper's state, ``ga_ddqn+`` our ``hints+split`` variant), at each n, the
script builds ``make_train(env, config, batch_env=...)`` twice: v2 (``jaxgen.env.BatchEnv``, the
default) and v1 (the vmapped ``AutoReset`` path, kept for this comparison), and times training
iterations (``train_every`` env steps of B envs, refresh of the reset pool, the updates) after the
warm-up, in interleaved rounds (``bench._common.time_interleaved``: each round times both paths,
so the ratio is taken round by round on the same machine conditions). Both paths train the same
bits (``tests/test_env_batch.py``), so the ratio is the speed of the same computation.

Target (env v2's issue): training env-steps/s of the ``+`` rows and of the paper-state rows
>= 1.5x today's (v1) at the same config.

    python -m bench.train_v2 [--quick] [--agents 1 3 5] [--out FILE.json]

(from the repository root).
"""

from __future__ import annotations

import statistics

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
from jaxgen.dqn import make_train
from jaxgen.env import GridCoverage
from jaxgen.experiments.family import waypoints_for
from jaxgen.experiments.reproduce import ReproduceConfig

TARGET = 1.5
METHODS = ("ga_ddqn", "ga_ddqn+")  # the paper's state, our variant


def iterations(trainer):
    """(runner, num_iterations) -> runner: training iterations, the count traced."""

    def run(runner, num_iterations):
        return jax.lax.fori_loop(
            0, num_iterations, lambda _, r: trainer.iteration(r, None)[0], runner
        )

    return run


def case(study: ReproduceConfig, n: int, method: str, batch_env: bool):
    """((compiled loop, runner after warm-up, ()), env steps per iteration, compile s, config).

    The env is the study's for a GA row (k(n) waypoints, its knowledge mode); its waypoints are
    random per episode here (the study places each seed's W*: the same work per step)."""
    config = study.dqn_config(n, method)
    k = waypoints_for(n, study.env.height, study.env.width)
    env = GridCoverage(
        study.env.height, study.env.width, n, num_waypoints=k, knowledge=study.env.knowledge
    )
    trainer = make_train(env, config, study.map_family.params, batch_env=batch_env)
    runner = jax.block_until_ready(jax.jit(trainer.init)(jax.random.key(0)))
    compiled, compile_s = compile_timed(iterations(trainer), runner, jnp.int32(1))
    return (compiled, runner, ()), config.num_envs * config.train_every, compile_s, config


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "train_v2", quick="n = 1 only, short timings")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=[1, 3, 5])
    parser.add_argument("--repeats", type=at_least(1), default=3)
    parser.add_argument("--min-time", type=float, default=2.0)
    args = parser.parse_args(argv)
    if args.quick:
        args.agents, args.repeats, args.min_time = [1], 1, 0.2
    run = BenchRun("train_v2", args.quick)
    study = ReproduceConfig()
    rows = []
    configs = [(n, m) for n in args.agents for m in METHODS]
    for n, method in run.track(configs, lambda c: f"n={c[0]} {c[1]}: compile v1 and v2"):
        built = {flag: case(study, n, method, flag) for flag in (False, True)}
        cases = [built[False][0], built[True][0]]
        timed = time_interleaved(cases, repeats=args.repeats, min_time=args.min_time)
        per_iter = built[True][1]
        v1, v2 = (t.rate(per_iter) for t, _ in timed)
        per_round = [
            a / b
            for a, b in zip(timed[1][0].rates(per_iter), timed[0][0].rates(per_iter), strict=True)
        ]
        config = built[True][3]
        rows.append({
            "num_agents": n,
            "method": method,
            "observation": config.observation,
            "encoder": config.encoder,
            "num_envs": config.num_envs,
            "train_every": config.train_every,
            "v1_env_steps_per_s": v1,
            "v2_env_steps_per_s": v2,
            "ratio": v2 / v1,
            "ratio_per_round": per_round,
            "ratio_round_median": statistics.median(per_round),
            "compile_s": {"v1": built[False][2], "v2": built[True][2]},
            "met": v2 / v1 >= TARGET,
        })  # fmt: skip
    print_table(
        run.console,
        "Training env-steps/s, v2 batch path vs v1 (same config, same bits, interleaved)",
        ["n", "row", "observation", "v1", "v2", "v2 / v1", "per round", f">= {TARGET:g}x"],
        [[str(r["num_agents"]), r["method"], f"{r['observation']} [{r['encoder']}]",
          si(r["v1_env_steps_per_s"]), si(r["v2_env_steps_per_s"]), f"{r['ratio']:.2f}x",
          f"{min(r['ratio_per_round']):.2f}-{max(r['ratio_per_round']):.2f}x",
          "yes" if r["met"] else "NO"] for r in rows],
        numeric=("v1", "v2", "v2 / v1"),
    )  # fmt: skip
    settings = {"agents": args.agents, "repeats": args.repeats, "min_time": args.min_time}
    run.finish(args.out, {"settings": settings, "target": TARGET, "rows": rows},
               packages=("flax", "optax"))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
