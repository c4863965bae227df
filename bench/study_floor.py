"""The compute floor of the study's training: the least time ``jaxgen reproduce`` could train in here.

For every learned row of the study (``ReproduceConfig()``, the full study, or ``quick_config()``
with ``--config quick``) and each n, XLA's cost analysis of the compiled one-seed env step
(epsilon-greedy acting included: one Q forward per agent) and minibatch update gives their
floating-point operations; the row's training FLOPs are those times its iterations (warm-up, then
``num_chunks * chunk_iterations`` iterations of ``train_every`` env steps and ``updates_per_train``
updates) times its seeds. XLA counts a loop body once (the env's BFS loops), so these are lower
bounds; the network's matmuls, which dominate, are counted exactly (2 M N K each).

The floor is those FLOPs at the fastest float32 rate this machine's XLA reached on the network's
first-layer matmul alone, a ``(M x input) @ (input x width)`` GEMM at M = 1, 2 and 4 times the
training batch, measured in the same run (the best of ``--repeats`` calls of a jitted loop of
GEMMs, ``bench._common.time_steps`` calibrating each call to last ``min_time``): a training run does at least these FLOPs, nearly all of them in such matmuls, and its
other operations (elementwise, reductions, gathers) run far below a GEMM's rate. Evaluation, the GA and the baselines are left out, so the study's floor is above this
one. With ``--study RESULTS.json`` (a ``jaxgen reproduce`` results file of the same config) each
row's measured training time (``meta.training[...].run_s``) is put beside its floor.

    python -m bench.study_floor [--config full|quick] [--agents 1 3] [--study FILE] [--out FILE]

``--quick`` (CI): the quick study's n = 1 rows and a short GEMM timing.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    print_table,
    settings_from,
    si,
    time_steps,
)
from jaxgen.dqn import make_train
from jaxgen.experiments import Q_METHODS, ReproduceConfig, controllers, follower, quick_config

PACKAGES = ("jaxlib", "flax", "optax")
TARGET_S = {"full": 600.0, "quick": 180.0}  # the speed issue's wall-time targets (whole study)


@dataclass(frozen=True)
class Settings:
    config: str  # "full" or "quick": which study
    agents: tuple[int, ...] | None  # None: the study's own agent counts
    repeats: int  # timed GEMM loops per shape
    min_time: float  # seconds per timed GEMM loop


FULL = Settings(config="full", agents=None, repeats=5, min_time=0.3)
QUICK = Settings(config="quick", agents=(1,), repeats=2, min_time=0.03)


def study_config(name: str) -> ReproduceConfig:
    return quick_config() if name == "quick" else ReproduceConfig()


def row_flops(config: ReproduceConfig, method: str, n: int) -> dict[str, Any]:
    """FLOPs per env step and per update of one seed of row (method, n), from XLA's cost
    analysis of the compiled pieces, and the row's iteration counts."""
    spec = Q_METHODS[method]
    if spec.waypoints:
        k = config.ga_config(n).num_waypoints
        env = follower(config.env.height, config.env.width, n, k, config.env.knowledge)[0]
        waypoints = jnp.zeros((k, 2), jnp.int32)  # W*'s shape; its cells do not change FLOPs
    else:
        env, waypoints = (
            controllers(config.env.height, config.env.width, n, config.env.knowledge)[0],
            None,
        )
    dqn = config.dqn_config(n, method)
    trainer = make_train(env, dqn, config.map_family.params, waypoints)
    runner = jax.eval_shape(trainer.init, jax.random.key(0))

    def flops(fn) -> float:
        cost = jax.jit(fn).lower(runner, None).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        return float(cost["flops"])

    step, update = flops(trainer.env_step), flops(trainer.update)
    iterations = dqn.num_chunks * dqn.chunk_iterations
    per_seed = dqn.warmup_iterations * step + iterations * (
        dqn.train_every * step + dqn.updates_per_train * update
    )
    return {
        "method": method,
        "num_agents": n,
        "observation": dqn.observation,
        "hidden": list(dqn.hidden),
        "env_steps_per_seed": dqn.env_steps,
        "seeds": len(config.seeds),
        "flops_per_env_step": step / dqn.num_envs,
        "flops_per_update": update,
        "updates_per_seed": iterations * dqn.updates_per_train,
        "flops": per_seed * len(config.seeds),
        "first_layer": _first_layer(runner),
        "batch": dqn.batch_size,
    }


def _first_layer(runner) -> list[int]:
    """(input, width) of the Q-network's first Dense kernel (one seed's parameters)."""
    kernels = [
        leaf.shape
        for path, leaf in jax.tree_util.tree_leaves_with_path(runner.params)
        if jax.tree_util.keystr(path).endswith("['kernel']") and len(leaf.shape) == 2
    ]
    return list(kernels[0])


def gemm_rate(m: int, k: int, n: int, repeats: int, min_time: float) -> float:
    """Best float32 FLOP/s of (m x k) @ (k x n) GEMMs in a jitted loop (``time_steps``: the
    best of ``repeats`` calls of about ``min_time`` each). The operand takes the loop's carry
    (times 0) so that XLA cannot hoist the product out of the loop."""
    x = jax.random.uniform(jax.random.key(0), (m, k), jnp.float32)
    w = jax.random.normal(jax.random.key(1), (k, n), jnp.float32)

    def loop(acc, steps, x, w):
        def body(_, acc):
            return acc + jnp.sum(jnp.dot(x + acc * 0.0, w))

        return jax.lax.fori_loop(0, steps, body, acc)

    timing, _ = time_steps(jax.jit(loop), jnp.float32(0), x, w, repeats=repeats, min_time=min_time)
    return max(timing.rates(2.0 * m * k * n))


def measured_run_s(study: dict[str, Any] | None, method: str, n: int) -> float | None:
    if study is None:
        return None
    entry = study.get("meta", {}).get("training", {}).get(f"{method}-n{n}")
    return None if entry is None else float(entry["run_s"])


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "study_floor", quick="the quick study's n = 1 rows (CI)")
    parser.add_argument("--config", choices=("full", "quick"), help="which study (default: full)")
    parser.add_argument(
        "--agents", type=at_least(1), nargs="+", help="agent counts (default: the study's)"
    )
    parser.add_argument("--repeats", type=at_least(1), help="timed GEMM loops per shape")
    parser.add_argument("--study", type=Path, help="a jaxgen reproduce results.json of this config")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("config", "repeats"))
    if args.agents is not None:
        settings = dataclasses.replace(settings, agents=tuple(args.agents))
    study = None
    if args.study is not None:
        try:
            study = json.loads(args.study.read_text())
        except (OSError, ValueError) as error:
            print(f"study_floor: cannot read --study {args.study}: {error}", file=sys.stderr)
            return 2
        if study.get("meta", {}).get("config", {}).get("seeds") is None:
            print(f"study_floor: --study {args.study} is not a jaxgen reproduce results.json",
                  file=sys.stderr)  # fmt: skip
            return 2
    config = study_config(settings.config)
    agents = config.num_agents if settings.agents is None else settings.agents
    bad = [n for n in agents if n not in config.num_agents]
    if bad:
        print(f"study_floor: --agents {bad} not in the {settings.config} study's"
              f" {list(config.num_agents)}", file=sys.stderr)  # fmt: skip
        return 2
    run = BenchRun("study_floor", args.quick)
    jobs = [(m, n) for n in agents for m in config.q_methods]
    rows = [
        row_flops(config, m, n)
        for m, n in run.track(jobs, lambda job: f"cost analysis {job[0]} n={job[1]}")
    ]
    shapes = sorted({(r["batch"], *r["first_layer"]) for r in rows})
    gemms = []
    for batch, k, width in run.track(shapes, lambda s: f"GEMM {s[0]}x{s[1]} @ {s[1]}x{s[2]}"):
        for m in (batch, 2 * batch, 4 * batch):
            rate = gemm_rate(m, k, width, settings.repeats, settings.min_time)
            gemms.append({"m": m, "k": k, "n": width, "flops_per_s": rate})
    peak = max(g["flops_per_s"] for g in gemms)
    for r in rows:
        r["floor_s"] = r["flops"] / peak
        r["measured_run_s"] = measured_run_s(study, r["method"], r["num_agents"])
        if r["measured_run_s"]:
            r["measured_flops_per_s"] = r["flops"] / r["measured_run_s"]
    floor = sum(r["floor_s"] for r in rows)
    measured = [r["measured_run_s"] for r in rows]
    total_measured = sum(measured) if all(x is not None for x in measured) else None
    print_table(
        run.console,
        f"Training FLOPs of the {settings.config} study at {si(peak)}FLOP/s"
        " (the best first-layer GEMM rate here)",
        ["row", "obs", "env steps/seed", "seeds", "TFLOP", "floor s", "measured s", "of peak"],
        [[f"{r['method']} n={r['num_agents']}", r["observation"], si(r["env_steps_per_seed"]),
          r["seeds"], f"{r['flops'] / 1e12:.1f}", f"{r['floor_s']:.0f}",
          "-" if r["measured_run_s"] is None else f"{r['measured_run_s']:.0f}",
          "-" if r["measured_run_s"] is None else f"{r['floor_s'] / r['measured_run_s']:.0%}"]
         for r in rows],
        numeric=("TFLOP", "floor s", "measured s"),
    )  # fmt: skip
    target = TARGET_S[settings.config]
    whole = settings.agents is None
    run.console.print(
        f"Training floor {floor:.0f} s for {'the whole' if whole else 'these rows of the'}"
        f" {settings.config} study (target for the whole study: {target:.0f} s wall)"
        + ("" if total_measured is None else f"; measured training {total_measured:.0f} s")
    )
    fields = {
        "study": settings.config,
        "study_results": None if args.study is None else str(args.study),
        "study_commit": None if study is None else study["meta"].get("git_commit"),
        "target_s": target,
        "whole_study": whole,
        "peak_flops_per_s": peak,
        "gemms": gemms,
        "rows": rows,
        "training_floor_s": floor,
        "measured_training_s": total_measured,
        "floor_exceeds_target": floor > target,
        "note": "FLOPs from XLA's cost analysis (loop bodies counted once: lower bounds);"
        " floor = FLOPs at the best GEMM rate measured in this run; training only",
    }
    run.finish(args.out, fields, settings=settings, packages=PACKAGES)
    return 0


if __name__ == "__main__":
    sys.exit(main())
