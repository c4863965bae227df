"""What each observation choice costs: the auto-reset env step when a consumer reads only it.

A consumer pays only for the fields it reads (``Observation.select``; inside ``jit`` XLA drops
the rest), so the step's price depends on the observation: ``window`` (no BFS), ``hints`` (two
BFS per agent), ``hints+target`` / ``hints+split`` (the ``+`` rows' observations: one / two
more), ``grid`` (the paper's knowledge map, no BFS). Every path steps B environments of the
paper family (``make("Coverage-Paper-v0", num_agents=n)``, unknown map, private knowledge)
with uniformly random actions (``bench._common.random_actions``) and auto-resets from one
``ResetPool``, in one jitted loop (``bench.grid_peers.jaxgen_case``) timed as in
``bench.env_throughput`` (same ``make_loop``: calibrated step count, median of the repeats, every
field of the selected observation folded into a checksum carried from step to step, so nothing
read is dead code); the observations of one n are timed in interleaved rounds
(``bench._common.time_interleaved``).
B defaults to the trainer's ``DQNConfig().num_envs`` (256): what a training run pays per env
step before acting and learning. Each row also gives its cost relative to ``window`` at the
same n, as the ratio of the medians and round by round (``time_vs_window_per_round``).

This bench found that ``split`` once cost ~47x ``hints`` at n = 1 (greedy_split's split of the
grid, two argsorts, was recomputed in every step; it is now ``EnvState.region_bits``, computed
at reset).

    python -m bench.observation_cost [--quick] [--agents 1 3 5] [--batch 256] [--out FILE.json]

(from the repository root).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    compile_timed,
    print_table,
    settings_from,
    si,
)
from bench.env_throughput import ratio_per_round, time_rows
from bench.grid_peers import jaxgen_case
from jaxgen.dqn import DQNConfig

PACKAGES = ("jaxlib", "flax")
OBSERVATIONS = ("window", "hints", "hints+target", "hints+split", "grid")


@dataclass(frozen=True)
class Settings:
    agents: tuple[int, ...]
    batch: int
    observations: tuple[str, ...]
    repeats: int
    min_time: float
    long_call_s: float
    pool_size: int


FULL = Settings(agents=(1, 3, 5), batch=DQNConfig().num_envs, observations=OBSERVATIONS,
                repeats=3, min_time=0.5, long_call_s=4.0, pool_size=1024)  # fmt: skip
QUICK = dataclasses.replace(FULL, agents=(1, 3), batch=16, repeats=1, min_time=0.05, pool_size=32)


def run_all(settings: Settings, run: BenchRun) -> list[dict[str, Any]]:
    """One row per (n, observation). The observations of one n are compiled first, then timed
    together in interleaved rounds (``bench._common.time_interleaved``), so each one's time
    against the window's is also given round by round (``time_vs_window_per_round``)."""
    configs = [(n, obs) for n in settings.agents for obs in settings.observations]
    rows: list[dict[str, Any]] = []
    pending: list[tuple[dict[str, Any], float, tuple[Any, Any, tuple[Any, ...]]]] = []

    for n, observation in run.track(configs, lambda c: f"n={c[0]} {c[1]}, B={settings.batch}"):
        if pending and pending[-1][0]["num_agents"] != n:
            time_rows(pending, settings)
            pending = []
        loop, carry, constants_ = jaxgen_case(jax.random.key(0), settings, observation, n)
        compiled, compile_s = compile_timed(loop, carry, jnp.int32(1), *constants_)
        row = {"num_agents": n, "observation": observation, "batch": settings.batch}
        rows.append(row)
        pending.append((row, compile_s, (compiled, carry, constants_)))
    if pending:
        time_rows(pending, settings)
    for row in rows:
        window = [r for r in rows if r["num_agents"] == row["num_agents"]
                  and r["observation"] == "window"]  # fmt: skip
        row["time_vs_window"] = (
            window[0]["env_steps_per_s"] / row["env_steps_per_s"] if window else None
        )
        row["time_vs_window_per_round"] = ratio_per_round(window[0], row) if window else None
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "observation_cost", quick="B = 16, n = 1 and 3, short timings")
    parser.add_argument("--agents", type=at_least(1), nargs="+", help="agent counts n")
    parser.add_argument("--batch", type=at_least(1), help="environments per batch")
    parser.add_argument("--repeats", type=at_least(1), help="timed repeats per path")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("agents", "batch", "repeats"))
    run = BenchRun("observation_cost", args.quick)
    rows = run_all(settings, run)
    print_table(
        run.console,
        f"Auto-reset env step reading one observation, B = {settings.batch}",
        ["n", "observation", "env-steps/s", "us/step", "time vs window", "compile s"],
        [[r["num_agents"], r["observation"], si(r["env_steps_per_s"]),
          f"{1e6 * settings.batch / r['env_steps_per_s']:.0f}",
          "-" if r["time_vs_window"] is None else f"{r['time_vs_window']:.2f}x",
          f"{r['compile_s']:.1f}"] for r in rows],
        numeric=("env-steps/s", "us/step", "time vs window", "compile s"),
    )  # fmt: skip
    finite = all(r["checksum"] is not None and math.isfinite(r["checksum"]) for r in rows)
    run.finish(args.out, {"rows": rows, "checksums_finite": finite}, settings=settings,
               packages=PACKAGES)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
