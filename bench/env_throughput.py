"""Environment throughput: jaxgen ``GridCoverage`` against jumanji's ``Cleaner``.

Measures env-steps/s and agent-steps/s of a batch of B environments stepped with uniformly random
actions (drawn inside the jitted loop by ``bench._common.random_actions``: one integer hash per
action, the same source for every peer, so the loop times the env and not threefry), for six
jaxgen paths (v1: the vmapped single-env step; v2: env v2's batch-native step, the batch axis
last) and two Cleaner paths:

  core               vmapped ``GridCoverage.step_core`` (moves, collisions, coverage, sensing)
  full               vmapped ``GridCoverage.step`` (core + observation)
  autoreset          vmapped ``AutoReset.step`` with one ``ResetPool`` shared by the batch
  v2-core            ``jaxgen.env.batch.step_core`` (the same rules, the same bits)
  v2-full            v2's core + ``BatchEnv.observe`` of the parts ``full`` checksums
                     (``window+hints``: the window, the hint features, the action mask)
  v2-autoreset       ``BatchEnv.step`` (core, observation, auto-reset from a ``BatchPool``)
  cleaner-raw        vmapped ``Cleaner.step`` (finished episodes keep stepping; same cost)
  cleaner-autoreset  vmapped ``AutoResetWrapper(Cleaner).step``

Each measurement compiles one jitted loop of S batch steps, S a traced argument (compile time is
recorded separately), calibrates S so that one call lasts at least ``--min-time`` seconds, times
``--repeats`` calls and reports the median. The configs of one (grid, agents) are timed together,
their repeats in interleaved rounds (``bench._common.time_interleaved``): the jaxgen / Cleaner
ratios and the per-env ratios between batch sizes (``batch_scaling``, the memory-cliff check)
are also given round by round, from timings taken side by side. The loop folds rewards, done flags and every
observation field into a checksum carried from step to step, and returns its whole carry (states
included), so XLA cannot drop the work being measured as dead code.

Usage (from the repository root): ``python -m bench.env_throughput [--quick] [--out FILE.json]``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from rich.console import Console
from rich.markup import escape

from bench._common import (
    BenchRun,
    Timing,
    at_least,
    bench_parser,
    compile_timed,
    peer_unavailable,
    print_table,
    random_actions,
    settings_from,
    si,
    time_interleaved,
    time_steps,
)
from jaxgen.env import AutoReset, BatchEnv, BatchPool, EnvParams, GridCoverage, constants
from jaxgen.env import batch as batch_core

V1_PATHS = ("core", "full", "autoreset")
V2_PATHS = ("v2-core", "v2-full", "v2-autoreset")
JAXGEN_PATHS = V1_PATHS + V2_PATHS
# v2-full computes the parts v1's full path checksums (obs.grid, obs.features, obs.action_mask)
V2_OBSERVATION = "window+hints"
CLEANER_PATHS = ("cleaner-raw", "cleaner-autoreset")
# (ratio name, jaxgen path, Cleaner path)
RATIOS = (
    ("core/Cleaner-raw", "core", "cleaner-raw"),
    ("full/Cleaner-raw", "full", "cleaner-raw"),
    ("autoreset/Cleaner-autoreset", "autoreset", "cleaner-autoreset"),
    ("v2-core/Cleaner-raw", "v2-core", "cleaner-raw"),
    ("v2-full/Cleaner-raw", "v2-full", "cleaner-raw"),
    ("v2-autoreset/Cleaner-autoreset", "v2-autoreset", "cleaner-autoreset"),
)
# (ratio name, minimum) checked at TARGET_CONFIG, on agent-steps/s.
TARGETS = (
    ("core/Cleaner-raw", 4.0),  # the speed issue's target (the earlier one was 10x)
    ("full/Cleaner-raw", 2.0),
    ("autoreset/Cleaner-autoreset", 20.0),
    ("v2-core/Cleaner-raw", 4.0),  # env v2's acceptance
    ("v2-full/Cleaner-raw", 2.0),
    ("v2-autoreset/Cleaner-autoreset", 20.0),
)
# Env v2's "no memory cliff": per env, B = 4096 at least 0.9x B = 1024 at 32x32 and 64x64, n = 16.
CLIFF = {"grids": ("32x32", "64x64"), "num_agents": 16, "batch": 4096, "vs_batch": 1024,
         "minimum": 0.9}  # fmt: skip
TARGET_CONFIG = {"height": 10, "width": 10, "num_agents": 3, "batch": 4096}


@dataclass(frozen=True)
class Settings:
    grids: tuple[int, ...]  # square grid sides
    agents: tuple[int, ...]
    batches: tuple[int, ...]
    repeats: int
    min_time: float  # seconds per timed call (one call = one repeat)
    long_call_s: float  # a config whose timed call lasts longer is timed once
    pool_size: int


FULL = Settings(
    grids=(10, 20, 32),
    agents=(1, 3, 5),
    batches=(1, 64, 1024, 4096),
    repeats=3,
    min_time=0.2,
    long_call_s=2.0,
    pool_size=256,
)
QUICK = dataclasses.replace(
    FULL, grids=(10,), agents=(1, 3), batches=(1, 64), repeats=2, min_time=0.03, pool_size=32
)
PACKAGES = ("jumanji", "flax", "numpy", "rich")


@struct.dataclass
class ScanCarry:
    """What one benchmark step hands the next: a key, the batch of states and the checksum."""

    key: jax.Array
    state: Any  # a batch of env states, leading axis B
    checksum: jax.Array  # () float32, everything the steps produced, folded in


# A batch step: (key, batched state, constants) -> (batched state, checksum increment).
BatchStep = Callable[..., tuple[Any, jax.Array]]


def total(*arrays: jax.Array) -> jax.Array:
    """The checksum a benchmark step folds into its carry: every array it read, summed."""
    return sum(jnp.sum(a.astype(jnp.float32)) for a in arrays)


def make_loop(batch_step: BatchStep) -> Callable[..., ScanCarry]:
    """``(carry, num_steps, *constants) -> carry``: ``num_steps`` (traced) batch steps.

    The step count is an argument (a ``fori_loop`` with a traced bound, i.e. an XLA while loop, as
    ``lax.scan`` lowers to) so that calibrating it to a target duration needs no recompile.
    """

    def loop(carry: ScanCarry, num_steps: jax.Array, *constants: Any) -> ScanCarry:
        def body(_: jax.Array, carry: ScanCarry) -> ScanCarry:
            key, key_step = jax.random.split(carry.key)
            state, checksum = batch_step(key_step, carry.state, *constants)
            return ScanCarry(key=key, state=state, checksum=carry.checksum + checksum)

        return jax.lax.fori_loop(0, num_steps, body, carry)

    return loop


# ---------------------------------------------------------------------- jaxgen


def jaxgen_batch_step(path: str, env: GridCoverage, batch: int) -> BatchStep:
    """Random actions for the batch, then one step of the given path (v1: vmapped; v2: the
    batch-native step on a ``BatchState``)."""
    if path in V2_PATHS:
        return v2_batch_step(path, env, batch)
    auto = AutoReset(env)

    def batch_step(key, state, params, pool):
        key_actions, key_env = jax.random.split(key)
        actions = random_actions(key_actions, (batch, env.num_agents), constants.NUM_ACTIONS)
        keys = jax.random.split(key_env, batch)
        if path == "core":
            step = jax.vmap(env.step_core, in_axes=(0, 0, 0, None))
            state, reward, terminated, truncated, _ = step(keys, state, actions, params)
            return state, total(reward, terminated, truncated)
        if path == "full":
            step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
            obs, state, reward, terminated, truncated, _ = step(keys, state, actions, params)
        elif path == "autoreset":
            step = jax.vmap(auto.step, in_axes=(0, 0, 0, None, None))
            obs, state, reward, terminated, truncated, _ = step(keys, state, actions, params, pool)
        else:
            raise ValueError(f"unknown jaxgen path {path!r}, expected one of {JAXGEN_PATHS}")
        checksum = total(reward, terminated, truncated, obs.grid, obs.features, obs.action_mask)
        return state, checksum

    return batch_step


def v2_batch_step(path: str, env: GridCoverage, batch: int) -> BatchStep:
    """Random actions for the batch, then one step of env v2's batch path (state batch-last)."""
    benv = BatchEnv(env, V2_OBSERVATION)

    def batch_step(key, state, params, pool):
        key_actions, key_env = jax.random.split(key)
        actions = random_actions(key_actions, (batch, env.num_agents), constants.NUM_ACTIONS)
        if path == "v2-autoreset":
            obs, state, reward, terminated, truncated, _ = benv.step(
                key_env, state, actions, params, pool
            )
        elif path in ("v2-core", "v2-full"):
            state, reward, terminated, truncated, _ = batch_core.step_core(
                benv.spec, state, actions.T, params
            )
            if path == "v2-core":
                return state, total(reward, terminated, truncated)
            obs = benv.observe(state, params)
        else:
            raise ValueError(f"unknown jaxgen path {path!r}, expected one of {JAXGEN_PATHS}")
        checksum = total(reward, terminated, truncated, obs.grid, obs.features, obs.action_mask)
        return state, checksum

    return batch_step


class JaxgenCase:
    """One (grid, agents) configuration: env, params and reset pools (v1's ``ResetPool``, v2's
    ``BatchPool`` of the same start states), built once per config."""

    def __init__(self, key: jax.Array, side: int, num_agents: int, pool_size: int):
        self.env = GridCoverage(side, side, num_agents)
        # Traced (passed to the chunk), as in a parameter sweep.
        self.params = jax.tree.map(jnp.asarray, self.env.default_params)
        make_pool = jax.jit(AutoReset(self.env).make_pool, static_argnums=2)
        self.pool = jax.block_until_ready(make_pool(key, self.params, pool_size))
        # The same start states in v2's layout, with the observation parts v2's paths compute
        # (what ``BatchEnv.make_pool`` would draw again from the same key).
        self.batch_pool = BatchPool(
            states=batch_core.batch_last(self.pool.states),
            observations=self.pool.observations.select(V2_OBSERVATION),
        )

    def initial_carry(self, key: jax.Array, batch: int, path: str = "core") -> ScanCarry:
        """B start states drawn from the pool (the same draw for every path; batch-last for
        the v2 paths)."""
        key_index, key_carry = jax.random.split(key)
        index = jax.random.randint(key_index, (batch,), 0, self.pool.size)
        state = jax.tree.map(lambda x: x[index], self.pool.states)
        if path in V2_PATHS:
            state = batch_core.batch_last(state)
        return ScanCarry(key=key_carry, state=state, checksum=jnp.float32(0))

    def constants(self, path: str = "core") -> tuple[EnvParams, Any]:
        return self.params, (self.batch_pool if path in V2_PATHS else self.pool)


# ---------------------------------------------------------------------- jumanji Cleaner


def cleaner_batch_step(env: Any, batch: int, num_agents: int) -> BatchStep:
    """Random actions for the batch, then one vmapped ``env.step`` (Cleaner, raw or wrapped)."""

    def batch_step(key, state):
        actions = random_actions(key, (batch, num_agents), 4)
        state, timestep = jax.vmap(env.step)(state, actions)
        obs = timestep.observation
        checksum = total(
            timestep.reward,
            timestep.last(),
            obs.grid,
            obs.agents_locations,
            obs.action_mask,
            obs.step_count,
        )
        return state, checksum

    return batch_step


class CleanerCase:
    """Cleaner with jumanji's ``RandomGenerator`` on the same grid and agent count."""

    def __init__(self, key: jax.Array, side: int, num_agents: int, pool_size: int):
        from jumanji.environments import Cleaner
        from jumanji.environments.routing.cleaner.generator import RandomGenerator
        from jumanji.wrappers import AutoResetWrapper

        self.num_agents = num_agents
        self.raw = Cleaner(generator=RandomGenerator(side, side, num_agents))
        self.autoreset = AutoResetWrapper(self.raw)
        # Start states: a pool of resets (one compile per config), gathered per batch size.
        keys = jax.random.split(key, pool_size)
        states, _ = jax.jit(jax.vmap(self.raw.reset))(keys)
        self.pool = jax.block_until_ready(states)

    def env(self, path: str) -> Any:
        return {"cleaner-raw": self.raw, "cleaner-autoreset": self.autoreset}[path]

    def initial_carry(self, key: jax.Array, batch: int) -> ScanCarry:
        key_index, key_state, key_carry = jax.random.split(key, 3)
        pool_size = self.pool.step_count.shape[0]
        index = jax.random.randint(key_index, (batch,), 0, pool_size)
        state = jax.tree.map(lambda x: x[index], self.pool)
        # Own keys per env, so the wrapper's resets differ across the batch.
        state = state.replace(key=jax.random.split(key_state, batch))
        return ScanCarry(key=key_carry, state=state, checksum=jnp.float32(0))


# ---------------------------------------------------------------------- measurement


def measure(
    loop: Callable[..., ScanCarry],
    carry: ScanCarry,
    constants_: tuple[Any, ...],
    *,
    settings: Settings,
    batch: int,
    num_agents: int,
) -> dict[str, Any]:
    """Compiles ``loop``, times it and returns the throughput fields of a result row."""
    compiled, compile_s = compile_timed(loop, carry, jnp.int32(1), *constants_)
    timing, carry = time_steps(
        compiled,
        carry,
        *constants_,
        repeats=settings.repeats,
        min_time=settings.min_time,
        long_call_s=settings.long_call_s,
    )
    return timing_fields(timing, carry, compile_s, batch=batch, num_agents=num_agents)


def time_rows(entries: list[tuple[dict[str, Any], float, tuple[Any, Any, tuple[Any, ...]]]],
              settings: Any) -> None:  # fmt: skip
    """Times ``(row, compile_s, (compiled loop, carry, args))`` entries in interleaved rounds
    (``bench._common.time_interleaved``, the settings' repeats, min_time and long_call_s) and
    adds each row's throughput fields (``timing_fields``, its own "batch" and "num_agents")."""
    results = time_interleaved([case for *_, case in entries], repeats=settings.repeats,
                               min_time=settings.min_time, long_call_s=settings.long_call_s)  # fmt: skip
    for (row, compile_s, _), (timing, carry) in zip(entries, results, strict=True):
        row.update(timing_fields(timing, carry, compile_s, batch=row["batch"],
                                 num_agents=row["num_agents"]))  # fmt: skip


def ratio_per_round(top: dict[str, Any], bottom: dict[str, Any]) -> list[float]:
    """Round by round, ``top``'s env-steps/s over ``bottom``'s: two result rows timed in the same
    interleaved rounds (``time_rows``)."""

    def rates(row: dict[str, Any]) -> list[float]:
        return [row["batch"] * row["steps_per_call"] / t for t in row["repeat_s"]]

    return [a / b for a, b in zip(rates(top), rates(bottom), strict=True)]


def timing_fields(
    timing: Timing, carry: ScanCarry, compile_s: float, *, batch: int, num_agents: int
) -> dict[str, Any]:
    """The throughput fields of a result row, from a ``Timing`` and the loop's last carry."""
    env_steps = timing.rate(batch)
    checksum = float(carry.checksum)
    return {
        "steps_per_call": timing.steps_per_call,
        "repeats": len(timing.times),
        "repeat_s": list(timing.times),
        "median_s": timing.median_s,
        "calibration_calls": timing.calibration_calls,
        "calibration_s": timing.calibration_s,
        "compile_s": compile_s,
        "env_steps_per_s": env_steps,
        "agent_steps_per_s": env_steps * num_agents,
        "checksum": checksum if math.isfinite(checksum) else None,
    }


def _describe(config: tuple[int, int, int, str]) -> str:
    side, n, batch, path = config
    return f"{side}x{side} n={n} B={batch} {path:<17}"


def run_matrix(settings: Settings, with_cleaner: bool, run: BenchRun) -> list[dict[str, Any]]:
    """One row per (grid, agents, batch, path). The configs of one (grid, agents) are compiled
    first, then timed together in interleaved rounds (``bench._common.time_interleaved``), so
    the ratios between paths and between batch sizes (``compute_ratios``, ``batch_scaling``)
    compare timings taken side by side, round by round."""
    paths = JAXGEN_PATHS + (CLEANER_PATHS if with_cleaner else ())
    configs = [
        (side, n, batch, path)
        for side in settings.grids
        for n in settings.agents
        for batch in settings.batches
        for path in paths
    ]
    key = jax.random.key(0)
    rows: list[dict[str, Any]] = []
    cases: dict[tuple[str, int, int], Any] = {}
    pending: list[tuple[dict[str, Any], float, tuple[Any, Any, tuple[Any, ...]]]] = []
    for side, n, batch, path in run.track(configs, _describe):
        env_name = "jaxgen" if path in JAXGEN_PATHS else "cleaner"
        key, key_case, key_carry = jax.random.split(key, 3)
        case_key = (env_name, side, n)
        if case_key not in cases:
            if pending and (pending[-1][0]["height"], pending[-1][0]["num_agents"]) != (side, n):
                time_rows(pending, settings)  # the previous (grid, agents) is compiled: time it
                pending = []
            # Keep the jaxgen and Cleaner cases of the current (grid, agents) only: their
            # pools are built (and compiled) once, then reused for every batch size.
            cases = {k: v for k, v in cases.items() if k[1:] == (side, n)}
            case_cls = JaxgenCase if env_name == "jaxgen" else CleanerCase
            cases[case_key] = case_cls(key_case, side, n, settings.pool_size)
        case = cases[case_key]
        if env_name == "jaxgen":
            batch_step = jaxgen_batch_step(path, case.env, batch)
            constants_ = case.constants(path)
            carry = case.initial_carry(key_carry, batch, path)
        else:
            batch_step = cleaner_batch_step(case.env(path), batch, n)
            constants_ = ()
            carry = case.initial_carry(key_carry, batch)
        compiled, compile_s = compile_timed(make_loop(batch_step), carry, jnp.int32(1), *constants_)
        row = {
            "grid": f"{side}x{side}",
            "height": side,
            "width": side,
            "num_agents": n,
            "batch": batch,
            "path": path,
            "env": env_name,
        }
        rows.append(row)
        pending.append((row, compile_s, (compiled, carry, constants_)))
    if pending:
        time_rows(pending, settings)
    return rows


def batch_scaling(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (grid, agents, path), each batch's env-steps/s per env over the smallest batch's
    (1.0: no loss per env from a larger batch; below 1: a cliff), as the ratio of the median
    rates and round by round (the batches of one (grid, agents) are timed interleaved)."""
    groups: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["grid"], r["num_agents"], r["path"]), []).append(r)
    out = []
    for (grid, n, path), group in groups.items():
        group = sorted(group, key=lambda r: r["batch"])
        base = group[0]
        for r in group[1:]:
            out.append({
                "grid": grid, "num_agents": n, "path": path, "batch": r["batch"],
                "vs_batch": base["batch"],
                "per_env_ratio": r["env_steps_per_s"] / base["env_steps_per_s"],
                "per_env_ratio_per_round": ratio_per_round(r, base),
            })  # fmt: skip
    return out


def cliff_checks(scaling: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The memory-cliff target (``CLIFF``) for every path measured at its configs."""
    checks = []
    for s in scaling:
        if (s["grid"] in CLIFF["grids"] and s["num_agents"] == CLIFF["num_agents"]
                and (s["batch"], s["vs_batch"]) == (CLIFF["batch"], CLIFF["vs_batch"])):  # fmt: skip
            checks.append({**{k: s[k] for k in ("grid", "num_agents", "path", "batch", "vs_batch")},
                           "per_env_ratio": s["per_env_ratio"], "minimum": CLIFF["minimum"],
                           "met": bool(s["per_env_ratio"] >= CLIFF["minimum"])})  # fmt: skip
    return checks


def compute_ratios(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """jaxgen / Cleaner agent-steps/s for every (grid, agents, batch) measured on both."""
    by_key = {(r["grid"], r["num_agents"], r["batch"], r["path"]): r for r in rows}
    ratios = []
    for grid, n, batch in sorted(
        {(r["grid"], r["num_agents"], r["batch"]) for r in rows},
        key=lambda g: (int(g[0].split("x")[0]), g[1], g[2]),
    ):
        for name, ours, theirs in RATIOS:
            a, b = by_key.get((grid, n, batch, ours)), by_key.get((grid, n, batch, theirs))
            if a is None or b is None:
                continue
            ratios.append(
                {
                    "grid": grid,
                    "num_agents": n,
                    "batch": batch,
                    "ratio": name,
                    "jaxgen_path": ours,
                    "cleaner_path": theirs,
                    "value": a["agent_steps_per_s"] / b["agent_steps_per_s"],
                    # Same agents and batch (agent-steps ratio = env-steps ratio), both timed
                    # in the same rounds (``run_matrix``).
                    "value_per_round": ratio_per_round(a, b),
                }
            )
    return ratios


def check_targets(ratios: list[dict[str, Any]]) -> list[dict[str, Any]]:
    cfg = TARGET_CONFIG
    grid = f"{cfg['height']}x{cfg['width']}"
    found = {
        r["ratio"]: r["value"]
        for r in ratios
        if (r["grid"], r["num_agents"], r["batch"]) == (grid, cfg["num_agents"], cfg["batch"])
    }
    checks = []
    for name, minimum in TARGETS:
        value = found.get(name)
        status = "NOT MEASURED" if value is None else ("MET" if value >= minimum else "NOT MET")
        checks.append(
            {
                "grid": grid,
                "num_agents": cfg["num_agents"],
                "batch": cfg["batch"],
                "ratio": name,
                "minimum": minimum,
                "value": value,
                "status": status,
            }
        )
    return checks


# ---------------------------------------------------------------------- output


def print_results(
    console: Console,
    rows: list[dict[str, Any]],
    ratios: list[dict[str, Any]],
    checks: list[dict[str, Any]],
) -> None:
    print_table(
        console,
        "Env throughput (median of repeats)",
        ("grid", "n", "B", "path", "env-steps/s", "agent-steps/s", "compile s"),
        (
            (
                r["grid"],
                r["num_agents"],
                r["batch"],
                r["path"],
                si(r["env_steps_per_s"]),
                si(r["agent_steps_per_s"]),
                f"{r['compile_s']:.2f}",
            )
            for r in rows
        ),
        numeric=("n", "B", "env-steps/s", "agent-steps/s", "compile s"),
    )
    if ratios:
        table: dict[tuple[str, int, int], dict[str, float]] = {}
        for r in ratios:
            table.setdefault((r["grid"], r["num_agents"], r["batch"]), {})[r["ratio"]] = r["value"]
        names = [name for name, _, _ in RATIOS]
        headers = [f"{ours}/{theirs.removeprefix('cleaner-')}" for _, ours, theirs in RATIOS]
        print_table(
            console,
            "jaxgen / Cleaner, agent-steps/s (column: jaxgen path / Cleaner path)",
            ("grid", "n", "B", *headers),
            (
                (*k, *(f"{v[name]:.2f}x" if name in v else "-" for name in names))
                for k, v in table.items()
            ),
            numeric=("n", "B", *headers),
        )
    cfg = TARGET_CONFIG
    console.print(
        f"Target checks at {cfg['height']}x{cfg['width']}, {cfg['num_agents']} agents, "
        f"B={cfg['batch']} (agent-steps/s):"
    )
    for c in checks:
        measured = "config not in this run" if c["value"] is None else f"measured {c['value']:.2f}x"
        colour = {"MET": "green", "NOT MET": "bold red"}.get(c["status"], "yellow")
        console.print(
            f"  {c['ratio']} >= {c['minimum']:.0f}x: "
            f"[{colour}]{c['status']}[/{colour}] ({measured})",
            soft_wrap=True,
        )


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(
        __doc__, "env_throughput", quick="10x10, n in {1, 3}, B in {1, 64}, short timings"
    )
    parser.add_argument("--repeats", type=at_least(1), help="timed repeats per config")
    parser.add_argument("--min-time", type=float, help="minimum seconds per timed repeat")
    parser.add_argument("--no-cleaner", action="store_true", help="skip the jumanji Cleaner peer")
    parser.add_argument(
        "--grids", type=at_least(2), nargs="+", help="square grid sides (default: mode's)"
    )
    parser.add_argument(
        "--agents", type=at_least(1), nargs="+", help="agent counts (default: mode's)"
    )
    parser.add_argument(
        "--batches", type=at_least(1), nargs="+", help="batch sizes (default: mode's)"
    )
    args = parser.parse_args(argv)
    settings = settings_from(
        args, QUICK, FULL, ("repeats", "min_time", "grids", "agents", "batches")
    )
    run = BenchRun("env_throughput", args.quick)
    console = run.console
    skipped = "not measured: --no-cleaner given" if args.no_cleaner else peer_unavailable("jumanji")
    if skipped is not None and not args.quick and not args.no_cleaner:
        console.print(f"[bold red]Cleaner peer {escape(skipped)}; it is required outside --quick.")
        return 2
    with_cleaner = skipped is None
    if not with_cleaner:
        console.print(f"[yellow]Cleaner peer {escape(skipped)}: the ratios and target checks are not measured.",
                      soft_wrap=True)  # fmt: skip
    rows = run_matrix(settings, with_cleaner, run)
    ratios = compute_ratios(rows)
    checks = check_targets(ratios)
    scaling = batch_scaling(rows)
    wall = run.elapsed()
    print_results(console, rows, ratios, checks)
    if scaling:
        print_table(
            console,
            "Per env vs the smallest batch (env-steps/s ratio; below 1x: a larger batch costs)",
            ("grid", "n", "path", "B", "vs B", "ratio", "per round min-max"),
            [(s["grid"], s["num_agents"], s["path"], s["batch"], s["vs_batch"],
              f"{s['per_env_ratio']:.2f}x",
              f"{min(s['per_env_ratio_per_round']):.2f}-{max(s['per_env_ratio_per_round']):.2f}x")
             for s in scaling],
            numeric=("n", "B", "vs B", "ratio"),
        )  # fmt: skip
    cliff = cliff_checks(scaling)
    for c in cliff:
        colour, status = ("green", "MET") if c["met"] else ("bold red", "NOT MET")
        console.print(f"  no memory cliff, {c['path']} {c['grid']} n={c['num_agents']}: B={c['batch']}"
                      f" per env >= {c['minimum']}x B={c['vs_batch']}: [{colour}]{status}[/{colour}]"
                      f" ({c['per_env_ratio']:.2f}x)", soft_wrap=True)  # fmt: skip
    fields = {
        "cleaner_included": with_cleaner,
        "cleaner_skipped_reason": skipped,
        "rows": rows,
        "ratios": ratios,
        "targets": checks,
        "batch_scaling": scaling,
        "cliff_targets": cliff,
    }
    run.finish(args.out, fields, settings=settings, packages=PACKAGES, wall_s=wall)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
