"""Training throughput: jaxgen's Double DQN trainer against Stable-Baselines3's DQN (torch, CPU).

jaxgen: ``make_train(GridCoverage(10, 10, n), DQNConfig(num_envs=B))`` on the paper family, the
default config except ``num_envs`` (and a small ``total_env_steps``, which only sets how many
chunks ``train`` would run). For each (B, n) the script jits ``trainer.init`` and
``trainer.chunk`` and calls them as a training run does:

  1. ``init(key_a)``: compile + run (set-up and the acting-only warm-up scan);
  2. ``init(key_b)``, a new seed: run only (must not recompile);
  3. ``chunk(runner_a)``: compile + run;
  4. ``chunk(runner_b)``, the new seed's state, then ``chunk`` on the state it returns, and so
     on: ``--repeats`` timed chunks in all (each ends with ``jax.block_until_ready``); the median
     gives env-steps/s (B * chunk env steps / s) and agent-steps/s (n times that).

Compile time of a function is its first call minus its warm run time (tracing, lowering and XLA
compilation; the XLA part alone is also recorded, from ``jax.monitoring``). The new-seed calls
double as the recompile check: the jitted functions must hold one executable each
(``_cache_size() == 1``) and XLA must have compiled nothing during those calls. The same is
measured for S seeds vmapped (``jax.vmap(trainer.chunk)``, as ``run_training`` trains them), whose
env-steps/s are the total over seeds.

The peer, in the same run and before the jaxgen rows: ``bench.sb3_peer`` (SB3's
``DQN("MlpPolicy")``, defaults, ``learning_starts`` 100, on jaxgen's Gymnasium adapter or the
NumPy env, ``--sb3-env``). Ratios are jaxgen / SB3 env-steps/s; the target is jaxgen >= 100x SB3.
The two defaults do not do the same learning work per env step (jaxgen: 256 samples per 2
iterations of B envs; SB3: 32 samples every 4 steps), which the JSON records as
``samples_per_env_step``. So the run also measures, at n = 1, the rows of ``equal_batches``: B
envs with the minibatch scaled to SB3's samples per env step (``batch_size = s * train_every * B``,
s = 8 from SB3's defaults, or the measured peer's value), the comparison "at equal samples per env
step" that the speed issue's target names. Those rows make as many sampled transitions per env
step as SB3, in fewer, larger minibatches (one update per ``train_every`` steps of B envs, SB3 one
of 32 every 4 steps): equal learning work per env step in samples, not in gradient steps, and
this bench does not compare what the runs learn. Where a chunk's time goes: ``bench.train_profile``.

Usage (from the repository root): ``python -m bench.train_throughput [--quick] [--out FILE.json]``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console

from bench import sb3_peer
from bench._common import BenchRun, at_least, bench_parser, print_table, settings_from, si
from jaxgen.dqn import DQNConfig, make_train
from jaxgen.env import GridCoverage
from jaxgen.keys import train_key

SIDE = 10
# DQNConfig's default B, DeepGen's single agent
DEFAULT_CONFIG = {"num_envs": DQNConfig().num_envs, "num_agents": 1}
TARGET_RATIO = 100.0  # jaxgen training env-steps/s >= 100x SB3's
XLA_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
PACKAGES = ("flax", "optax", "numpy", "rich", "torch", "stable-baselines3", "gymnasium")


@dataclass(frozen=True)
class Settings:
    batches: tuple[int, ...]  # B
    agents: tuple[int, ...]  # n
    repeats: int  # timed chunks per config (after the compiling call)
    num_seeds: int  # S for the vmapped-seeds row at DEFAULT_CONFIG (0: not measured)
    equal_batches: tuple[int, ...]  # B of the n = 1 rows at SB3's samples per env step
    chunk_iterations: int | None  # None: DQNConfig's default (development runs only)
    sb3: sb3_peer.Settings


FULL = Settings(
    batches=(16, 64, 256),
    agents=(1, 3, 5),
    repeats=3,
    num_seeds=5,
    equal_batches=(64, 256),
    chunk_iterations=None,
    sb3=sb3_peer.FULL,
)
QUICK = dataclasses.replace(
    FULL,
    batches=(16,),
    agents=(1,),
    repeats=1,
    num_seeds=0,
    equal_batches=(64,),
    sb3=sb3_peer.QUICK,
)
# SB3 DQN's defaults: a minibatch of 32 every 4 env steps (gradient_steps 1); used when the peer
# is not measured (--no-sb3), otherwise the measured peer's own value (``sb3_samples``).
SB3_SAMPLES_PER_ENV_STEP = 32 / 4


def sb3_samples(sb3: dict[str, Any] | None) -> float:
    """SB3's sampled transitions per env step: the measured peer's, else its defaults'."""
    return SB3_SAMPLES_PER_ENV_STEP if sb3 is None else sb3["samples_per_env_step"]


# ---------------------------------------------------------------------- timing helpers


class XlaCompileWatch:
    """Counts XLA compilations (and their seconds) while active, via ``jax.monitoring``."""

    def __init__(self) -> None:
        self.count, self.seconds, self._active = 0, 0.0, False
        jax.monitoring.register_event_duration_secs_listener(self._listen)

    def close(self) -> None:
        jax.monitoring.unregister_event_duration_listener(self._listen)

    def _listen(self, event: str, duration_secs: float, **_: Any) -> None:
        if self._active and event == XLA_COMPILE_EVENT:
            self.count += 1
            self.seconds += duration_secs

    def timed_call(self, fn: Callable, *args: Any) -> tuple[Any, float, int, float]:
        """(result, wall seconds, XLA compilations, XLA compile seconds) of a blocking call."""
        self.count, self.seconds, self._active = 0, 0.0, True
        try:
            start = time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            wall = time.perf_counter() - start
        finally:
            self._active = False
        return out, wall, self.count, self.seconds


def cache_size(jitted: Callable) -> int | None:
    """Executables a ``jax.jit`` function holds (None if this JAX does not tell)."""
    size = getattr(jitted, "_cache_size", None)
    return size() if callable(size) else None


def _nanmean(x: Any) -> float | None:
    """Mean of the finite entries (None if none is: no episode ended in the chunk)."""
    x = np.asarray(x, np.float64)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else None


def bench_config(
    num_envs: int,
    repeats: int,
    chunk_iterations: int | None,
    samples_per_env_step: float | None = None,
) -> DQNConfig:
    """The default DQNConfig with ``num_envs`` and a total just long enough for ``repeats`` + 1
    chunks (``chunk_iterations``: DQNConfig's default if None); with ``samples_per_env_step``,
    the minibatch is scaled to that many sampled transitions per env step."""
    changes: dict[str, Any] = (
        {} if chunk_iterations is None else {"chunk_iterations": chunk_iterations}
    )
    if samples_per_env_step is not None:
        default = DQNConfig()
        batch = samples_per_env_step * default.train_every * num_envs / default.updates_per_train
        if batch != int(batch):
            raise ValueError(
                f"{samples_per_env_step:g} samples per env step at B={num_envs} needs a "
                f"minibatch of {batch:g}: not a whole number"
            )
        changes["batch_size"] = int(batch)
    probe = DQNConfig(num_envs=num_envs, **changes)
    total = probe.warmup_env_steps + (repeats + 1) * probe.chunk_env_steps
    return dataclasses.replace(probe, total_env_steps=total)


# ---------------------------------------------------------------------- jaxgen


@dataclass
class ChunkCalls:
    """The times of one config's calls (see the module docstring), and what they left."""

    init_first_s: float
    init_run_s: float
    init_xla_s: float
    chunk_first_s: float
    chunk_xla_s: float
    times: list[float]  # the timed chunks
    new_seed_compiles: int  # XLA compilations during the new seed's init and chunks
    sizes: tuple[int | None, int | None]  # executables held by (init, chunk)
    metrics: Any  # the last chunk's metrics (on the host)


def _jitted(trainer: Any, num_seeds: int) -> tuple[Callable, Callable, Any, Any]:
    """(init, donating chunk, keys of seed set a, keys of seed set b); vmapped if ``num_seeds``."""
    if num_seeds:
        init = jax.jit(jax.vmap(trainer.init))
        chunk = jax.jit(jax.vmap(trainer.chunk), donate_argnums=0)
        keys_a = jnp.stack([train_key(s) for s in range(num_seeds)])
        keys_b = jnp.stack([train_key(s) for s in range(num_seeds, 2 * num_seeds)])
    else:
        # Donating the carry, as run_training does: no copy of the replay buffer per call.
        init, chunk = jax.jit(trainer.init), jax.jit(trainer.chunk, donate_argnums=0)
        keys_a, keys_b = train_key(0), train_key(1)
    keys_a, keys_b = jax.block_until_ready((keys_a, keys_b))
    return init, chunk, keys_a, keys_b


def time_calls(
    watch: XlaCompileWatch, trainer: Any, num_seeds: int, repeats: int
) -> tuple[ChunkCalls, Any, Callable]:
    """Steps 1-4 of the module docstring: (their times, the last runner state, the jitted
    donating chunk function)."""
    init, chunk, keys_a, keys_b = _jitted(trainer, num_seeds)
    runner_a, init_first_s, _, init_xla_s = watch.timed_call(init, keys_a)
    runner, init_run_s, init_recompiles, _ = watch.timed_call(init, keys_b)
    _, chunk_first_s, _, chunk_xla_s = watch.timed_call(chunk, runner_a)
    del runner_a
    times, chunk_recompiles, metrics = [], 0, None
    for _ in range(repeats):  # the first one is the new seed's first chunk
        (runner, metrics), elapsed, compiles, _ = watch.timed_call(chunk, runner)
        times.append(elapsed)
        chunk_recompiles += compiles
    calls = ChunkCalls(
        init_first_s=init_first_s,
        init_run_s=init_run_s,
        init_xla_s=init_xla_s,
        chunk_first_s=chunk_first_s,
        chunk_xla_s=chunk_xla_s,
        times=times,
        new_seed_compiles=init_recompiles + chunk_recompiles,
        sizes=(cache_size(init), cache_size(chunk)),
        metrics=jax.device_get(metrics),
    )
    return calls, runner, chunk


def make_row(
    config: DQNConfig, num_agents: int, num_seeds: int, calls: ChunkCalls, family: str
) -> dict:
    """One result row from the calls' times (``family``: "batch sweep" or "equal samples")."""
    median_s = statistics.median(calls.times)
    seeds = max(num_seeds, 1)
    env_steps = seeds * config.chunk_env_steps / median_s
    sizes, metrics = calls.sizes, calls.metrics
    recompiled = calls.new_seed_compiles > 0 or any(s not in (1, None) for s in sizes)
    return {
        "grid": f"{SIDE}x{SIDE}",
        "family": family,
        "num_envs": config.num_envs,
        "batch_size": config.batch_size,
        "num_agents": num_agents,
        "seeds": seeds,
        "vmapped_seeds": bool(num_seeds),
        "config": config.to_dict(),
        "chunk_env_steps": config.chunk_env_steps,  # per seed
        "chunk_updates": config.chunk_iterations * config.updates_per_train,
        "warmup_env_steps": config.warmup_env_steps,
        "samples_per_env_step": config.batch_size
        * config.updates_per_train
        / (config.train_every * config.num_envs),
        "init_first_call_s": calls.init_first_s,
        "init_run_s": calls.init_run_s,
        "init_compile_s": calls.init_first_s - calls.init_run_s,
        "init_xla_compile_s": calls.init_xla_s,
        "chunk_first_call_s": calls.chunk_first_s,
        "chunk_compile_s": calls.chunk_first_s - median_s,
        "chunk_xla_compile_s": calls.chunk_xla_s,
        "repeats": len(calls.times),
        "repeat_s": calls.times,
        "median_s": median_s,
        "env_steps_per_s": env_steps,
        "agent_steps_per_s": env_steps * num_agents,
        "updates_per_s": seeds * config.chunk_iterations * config.updates_per_train / median_s,
        "recompile_check": {
            "init_cache_size": sizes[0],
            "chunk_cache_size": sizes[1],
            "xla_compiles_on_new_seed": calls.new_seed_compiles,
            "recompiled": recompiled,
        },
        "last_chunk": {
            "finite": bool(np.all(metrics.finite)),
            "env_steps": int(np.max(metrics.env_steps)),
            "episodes": int(np.sum(metrics.episodes)),
            "episode_coverage": _nanmean(metrics.episode_coverage),
            "loss": float(np.mean(metrics.loss)),
            "epsilon": float(np.mean(metrics.epsilon)),
        },
    }


def measure_jaxgen(
    watch: XlaCompileWatch,
    num_agents: int,
    config: DQNConfig,
    num_seeds: int,
    repeats: int,
    family: str = "batch sweep",
) -> tuple[dict[str, Any], Any, Callable]:
    """One row (see the module docstring for the protocol), the last runner state and the jitted
    (donating) chunk function."""
    trainer = make_train(GridCoverage(SIDE, SIDE, num_agents), config)
    calls, runner, chunk = time_calls(watch, trainer, num_seeds, repeats)
    return make_row(config, num_agents, num_seeds, calls, family), runner, chunk


def run_jaxgen(
    settings: Settings, run: BenchRun, samples: float = SB3_SAMPLES_PER_ENV_STEP
) -> list[dict[str, Any]]:
    """The rows of every (B, n) at the default minibatch, S seeds vmapped at DEFAULT_CONFIG (if
    ``num_seeds``), then n = 1 at each B of ``equal_batches`` with ``samples`` sampled
    transitions per env step."""
    configs: list[tuple[int, int, int, float | None]] = [
        (b, n, 0, None) for n in settings.agents for b in settings.batches
    ]
    if settings.num_seeds:
        configs.append(
            (DEFAULT_CONFIG["num_envs"], DEFAULT_CONFIG["num_agents"], settings.num_seeds, None)
        )
    configs += [(b, 1, 0, samples) for b in settings.equal_batches]

    def describe(c: tuple[int, int, int, float | None]) -> str:
        return (
            f"B={c[0]} n={c[1]}"
            + (f" x{c[2]} seeds vmapped" if c[2] else "")
            + ("" if c[3] is None else f", {c[3]:g} samples/env step")
        )

    rows = []
    with contextlib.closing(XlaCompileWatch()) as watch:
        for b, n, seeds, per_step in run.track(configs, describe):
            config = bench_config(b, settings.repeats, settings.chunk_iterations, per_step)
            family = "batch sweep" if per_step is None else "equal samples"
            row, runner, chunk = measure_jaxgen(watch, n, config, seeds, settings.repeats, family)
            rows.append(row)
            del runner, chunk
    return rows


# ---------------------------------------------------------------------- comparison


def compute_ratios(rows: list[dict[str, Any]], sb3: dict[str, Any] | None) -> list[dict[str, Any]]:
    if sb3 is None:
        return []
    return [
        {
            "num_envs": r["num_envs"],
            "batch_size": r["batch_size"],
            "num_agents": r["num_agents"],
            "seeds": r["seeds"],
            "env_steps_ratio": r["env_steps_per_s"] / sb3["env_steps_per_s"],
            "agent_steps_ratio": r["agent_steps_per_s"] / sb3["env_steps_per_s"],
        }
        for r in rows
    ]


def _is_default(row: dict[str, Any]) -> bool:
    return (row["num_envs"], row["num_agents"]) == tuple(DEFAULT_CONFIG.values())


def check_targets(rows: list[dict[str, Any]], sb3: dict[str, Any] | None) -> list[dict[str, Any]]:
    """jaxgen env-steps/s >= TARGET_RATIO x SB3's: default config, best single seed, best single
    seed at SB3's samples per env step (the issue's "equal samples"), S seeds."""
    single = [r for r in rows if not r["vmapped_seeds"]]
    default = [r for r in single if _is_default(r)]
    samples = sb3_samples(sb3)
    equal = [r for r in single if math.isclose(r["samples_per_env_step"], samples)]
    picks = [
        (f"default B={DEFAULT_CONFIG['num_envs']}, n=1", default[0] if default else None),
        ("best single-seed", max(single, key=lambda r: r["env_steps_per_s"], default=None)),
        (
            f"best at SB3's {samples:g} samples/env step",
            max(equal, key=lambda r: r["env_steps_per_s"], default=None),
        ),
    ]
    seeded = [r for r in rows if r["vmapped_seeds"]]
    if seeded:
        picks.append((f"{seeded[0]['seeds']} seeds vmapped (total)", seeded[0]))
    checks = []
    for name, row in picks:
        value = (
            None if row is None or sb3 is None else row["env_steps_per_s"] / sb3["env_steps_per_s"]
        )
        status = (
            "NOT MEASURED" if value is None else ("MET" if value >= TARGET_RATIO else "NOT MET")
        )
        checks.append(
            {
                "which": name,
                "num_envs": None if row is None else row["num_envs"],
                "batch_size": None if row is None else row["batch_size"],
                "num_agents": None if row is None else row["num_agents"],
                "seeds": None if row is None else row["seeds"],
                "jaxgen_env_steps_per_s": None if row is None else row["env_steps_per_s"],
                "sb3_env_steps_per_s": None if sb3 is None else sb3["env_steps_per_s"],
                "minimum": TARGET_RATIO,
                "value": value,
                "status": status,
            }
        )
    return checks


# ---------------------------------------------------------------------- output


def print_rows(console: Console, rows: list[dict[str, Any]], ratios: list[dict[str, Any]]) -> None:
    """The throughput table (with the ratios to SB3) and the compile-time table."""

    def identity(r: dict[str, Any]) -> tuple:
        return r["num_envs"], r["batch_size"], r["num_agents"], r["seeds"]

    ratio_of = {identity(r): r for r in ratios}

    def ratio(r: dict[str, Any], field: str) -> str:
        found = ratio_of.get(identity(r))
        return "-" if found is None else f"{found[field]:.1f}x"

    columns = (
        "B", "batch", "samples/step", "n", "S", "env-steps/s", "agent-steps/s", "upd/s",
        "/SB3 env", "/SB3 agent",
    )  # fmt: skip
    print_table(
        console,
        "DDQN training, 10x10 (S seeds; /SB3: jaxgen over SB3 env-steps/s)",
        columns,
        (
            (
                r["num_envs"],
                r["batch_size"],
                f"{r['samples_per_env_step']:g}",
                r["num_agents"],
                r["seeds"],
                si(r["env_steps_per_s"]),
                si(r["agent_steps_per_s"]),
                si(r["updates_per_s"]),
                ratio(r, "env_steps_ratio"),
                ratio(r, "agent_steps_ratio"),
            )
            for r in rows
        ),
        numeric=columns,
    )
    columns = ("B", "n", "S", "init comp", "init run", "chunk comp", "chunk run", "recompiled")
    print_table(
        console,
        "Seconds: compile (first call minus warm call), run (chunk: median)",
        columns,
        (
            (
                r["num_envs"],
                r["num_agents"],
                r["seeds"],
                f"{r['init_compile_s']:.1f}",
                f"{r['init_run_s']:.2f}",
                f"{r['chunk_compile_s']:.1f}",
                f"{r['median_s']:.2f}",
                "YES" if r["recompile_check"]["recompiled"] else "no",
            )
            for r in rows
        ),
        numeric=columns[:-1],
    )


def print_recompile_check(console: Console, rows: list[dict[str, Any]]) -> None:
    recompiled = [r for r in rows if r["recompile_check"]["recompiled"]]
    if recompiled:
        console.print(
            f"[bold red]Recompile check FAILED: a new seed recompiled for {len(recompiled)} "
            "config(s) (see recompile_check in the JSON).",
            soft_wrap=True,
        )
        return
    checks = [r["recompile_check"] for r in rows]
    sizes = sorted({(c["init_cache_size"], c["chunk_cache_size"]) for c in checks}, key=str)
    console.print(
        f"Recompile check passed for all {len(rows)} configs: init and chunk called on a new "
        "seed's key / RunnerState compiled nothing (0 XLA compilations); executables held "
        f"(init, chunk): {', '.join(map(str, sizes))}.",
        soft_wrap=True,
    )


def print_targets(
    console: Console, rows: list[dict[str, Any]], sb3: dict | None, checks: list[dict]
) -> None:
    if sb3 is not None:
        reference = ([r for r in rows if _is_default(r)] or rows)[0]
        console.print(sb3_peer.summary(sb3), soft_wrap=True)
        console.print(
            f"jaxgen default: {reference['samples_per_env_step']:g} samples/env step at "
            f"B={reference['num_envs']}.",
            soft_wrap=True,
        )
    console.print(f"Target: jaxgen training env-steps/s >= {TARGET_RATIO:.0f}x SB3:")
    for c in checks:
        colour = {"MET": "green", "NOT MET": "bold red"}.get(c["status"], "yellow")
        where = (
            "config not in this run"
            if c["num_envs"] is None
            else f"B={c['num_envs']}, batch {c['batch_size']}, n={c['num_agents']}, S={c['seeds']}"
        )
        if c["value"] is None:
            console.print(f"  {c['which']} ({where}): [{colour}]{c['status']}[/{colour}]")
            continue
        measured = f"{si(c['jaxgen_env_steps_per_s'])} / {si(c['sb3_env_steps_per_s'])} = {c['value']:.1f}x"
        console.print(
            f"  {c['which']} ({where}): [{colour}]{c['status']}[/{colour}] ({measured})",
            soft_wrap=True,
        )


def add_dev_arguments(parser: Any) -> None:
    """``--repeats`` and ``--chunk-iterations`` (shared with bench.train_profile)."""
    parser.add_argument("--repeats", type=at_least(1), help="timed chunks per config")
    parser.add_argument(
        "--chunk-iterations",
        type=at_least(1),
        help="override DQNConfig.chunk_iterations (development only; not the benchmark)",
    )


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(
        __doc__, "train_throughput", quick="B=16, n=1, 1 timed chunk, SB3 1,000 steps"
    )
    add_dev_arguments(parser)
    parser.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 peer")
    sb3_peer.add_arguments(parser, prefix="sb3-")
    args = parser.parse_args(argv)
    peer = sb3_peer.settings_for(args.quick, args.sb3_steps, args.sb3_env, flag="--sb3-steps")
    settings = settings_from(args, QUICK, FULL, ("repeats", "chunk_iterations"))
    settings = dataclasses.replace(settings, sb3=peer)
    run = BenchRun("train_throughput", args.quick)
    sb3, skipped = sb3_peer.measure_or_skip(
        run, settings.sb3, "not measured: --no-sb3 given" if args.no_sb3 else None
    )
    rows = run_jaxgen(settings, run, sb3_samples(sb3))
    ratios = compute_ratios(rows, sb3)
    checks = check_targets(rows, sb3)
    wall = run.elapsed()
    print_rows(run.console, rows, ratios)
    print_recompile_check(run.console, rows)
    print_targets(run.console, rows, sb3, checks)
    fields = {
        "sb3_included": sb3 is not None,
        "sb3_skipped_reason": skipped,
        "rows": rows,
        "sb3": sb3,
        "ratios": ratios,
        "targets": checks,
    }
    run.finish(args.out, fields, settings=settings, packages=PACKAGES, wall_s=wall)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
