"""Full env steps (observation included) against JAX grid worlds: XLand-MiniGrid and Navix.

Every path steps a batch of B environments with uniformly random actions
(``bench._common.random_actions``) and auto-resets finished episodes, inside one jitted loop timed
as in ``bench.env_throughput`` (same ``make_loop``: calibrated step count, median of the repeats,
a checksum of everything a consumer reads folded into the carry so nothing is dead code). The
repeats are taken in rounds, every path once per round (``bench._common.time_interleaved``), and
each target is also reported round by round, so a drift of the machine's speed between paths
does not move a ratio:

  jaxgen-window     ``AutoReset(GridCoverage).step`` on the paper's 10 x 10 map family (p = 0.2,
                    unknown map), n = 1; the consumer reads the egocentric window and the action
                    mask only (observation ``"window"``), so XLA drops the BFS hints and the
                    knowledge map.
  jaxgen-hints      the same env, the consumer reads the default observation of jaxgen's adapters
                    and ``jaxgen train`` variant rows: window + hints (two BFS per agent and step).
  jaxgen-grid       the same env, the paper's DDQN state only (the H x W x 7 knowledge map).
  v2-window, v2-hints, v2-grid
                    the same three on env v2's batch path (``jaxgen.env.BatchEnv``: the
                    batch-native core and observation, auto-reset from a pool), which computes
                    only the parts asked for.
  xminigrid         ``xminigrid.make("MiniGrid-Empty-8x8")`` with its ``GymAutoResetWrapper``;
                    observation: the agent's 7 x 7 egocentric view.
  navix             ``navix.make("Navix-Empty-8x8-v0")`` (its ``step`` auto-resets); observation:
                    its registered default (``symbolic``).

The peers' empty 8 x 8 rooms are smaller and simpler than jaxgen's 10 x 10 random maps; the
comparison is per env step, as the speed issue states it. Targets (env v2's issue): window-only
>= Navix, window + hints >= 2x XLand-MiniGrid, both at B = 4096 in the same run, checked for the v2
rows (and, for reference, for the vmapped v1 rows).

    python -m bench.grid_peers [--quick] [--batch 4096] [--out FILE.json]

(from the repository root; the peers come with ``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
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
    peer_unavailable,
    print_table,
    random_actions,
    rank_promotion_for,
    settings_from,
    si,
)
from bench.env_throughput import ScanCarry, make_loop, ratio_per_round, time_rows, total
from jaxgen.env import AutoReset, BatchEnv, make

PACKAGES = ("jaxlib", "xminigrid", "navix", "flax")
JAXGEN_PATHS = {"jaxgen-window": "window", "jaxgen-hints": "window+hints", "jaxgen-grid": "grid"}
# env v2's batch path (``jaxgen.env.BatchEnv``), the same observations
V2_PATHS = {"v2-window": "window", "v2-hints": "window+hints", "v2-grid": "grid"}
PEERS = ("xminigrid", "navix")  # names in bench._common.PEER_MODULES
# (name, numerator path, denominator path, minimum ratio of env-steps/s)
TARGETS = (
    ("v2-window / navix", "v2-window", "navix", 1.0),
    ("v2-hints / xminigrid", "v2-hints", "xminigrid", 2.0),
    ("jaxgen-window / navix", "jaxgen-window", "navix", 1.0),
    ("jaxgen-hints / xminigrid", "jaxgen-hints", "xminigrid", 2.0),
)
ENV_NAME = "Coverage-Paper-v0"


@dataclass(frozen=True)
class Settings:
    batch: int
    repeats: int
    min_time: float
    long_call_s: float
    pool_size: int


FULL = Settings(batch=4096, repeats=3, min_time=0.5, long_call_s=4.0, pool_size=1024)
QUICK = dataclasses.replace(FULL, batch=64, repeats=2, min_time=0.05, pool_size=32)


# ---------------------------------------------------------------------- jaxgen


def jaxgen_case(key: jax.Array, settings: Any, observation: str, num_agents: int = 1):
    """(loop, carry, constants) for jaxgen's auto-reset step of n agents (B = ``settings.batch``,
    a pool of ``settings.pool_size``), reading ``observation`` only (also ``bench.observation_cost``)."""
    env, params = make(ENV_NAME, num_agents=num_agents)
    auto = AutoReset(env)
    pool = jax.block_until_ready(
        jax.jit(auto.make_pool, static_argnums=2)(key, params, settings.pool_size)
    )
    batch = settings.batch

    def batch_step(key, state, params, pool):
        key_actions, key_env = jax.random.split(key)
        actions = random_actions(key_actions, (batch, num_agents), 4)
        keys = jax.random.split(key_env, batch)
        step = jax.vmap(auto.step, in_axes=(0, 0, 0, None, None))
        obs, state, reward, terminated, truncated, _ = step(keys, state, actions, params, pool)
        obs = obs.select(observation)  # what this consumer reads (the rest: empty arrays)
        return state, total(reward, terminated, truncated, *jax.tree.leaves(obs))

    index = jax.random.randint(jax.random.fold_in(key, 1), (batch,), 0, settings.pool_size)
    state = jax.tree.map(lambda x: x[index], pool.states)
    carry = ScanCarry(key=jax.random.fold_in(key, 2), state=state, checksum=jnp.float32(0))
    return make_loop(batch_step), carry, (params, pool)


def v2_case(key: jax.Array, settings: Any, observation: str, num_agents: int = 1):
    """(loop, carry, constants) for env v2's batch path (``BatchEnv.step``, auto-reset from a
    pool), computing ``observation`` only."""
    env, params = make(ENV_NAME, num_agents=num_agents)
    benv = BatchEnv(env, observation)
    pool = jax.block_until_ready(benv.make_pool(key, params, settings.pool_size))
    batch = settings.batch

    def batch_step(key, state, params, pool):
        key_actions, key_env = jax.random.split(key)
        actions = random_actions(key_actions, (batch, num_agents), 4)
        obs, state, reward, terminated, truncated, _ = benv.step(
            key_env, state, actions, params, pool
        )
        return state, total(reward, terminated, truncated, *jax.tree.leaves(obs))

    _, state = benv.reset(jax.random.fold_in(key, 1), params, pool, batch)
    carry = ScanCarry(key=jax.random.fold_in(key, 2), state=state, checksum=jnp.float32(0))
    return make_loop(batch_step), carry, (params, pool)


# ---------------------------------------------------------------------- peers


def xminigrid_case(key: jax.Array, settings: Settings):
    import xminigrid
    from xminigrid.wrappers import GymAutoResetWrapper

    env, env_params = xminigrid.make("MiniGrid-Empty-8x8")
    env = GymAutoResetWrapper(env)
    batch = settings.batch
    timestep = jax.jit(jax.vmap(env.reset, in_axes=(None, 0)))(
        env_params, jax.random.split(key, batch)
    )

    def batch_step(key, timestep, env_params):
        actions = random_actions(key, (batch,), env.num_actions(env_params))
        timestep = jax.vmap(env.step, in_axes=(None, 0, 0))(env_params, timestep, actions)
        return timestep, total(timestep.reward, timestep.last(), timestep.observation)

    carry = ScanCarry(key=jax.random.fold_in(key, 2), state=timestep, checksum=jnp.float32(0))
    return make_loop(batch_step), carry, (env_params,)


def navix_case(key: jax.Array, settings: Settings):
    import navix as nx

    env = nx.make("Navix-Empty-8x8-v0")
    batch = settings.batch
    num_actions = len(env.action_set)
    timestep = jax.jit(jax.vmap(env.reset))(jax.random.split(key, batch))

    def batch_step(key, timestep):
        actions = random_actions(key, (batch,), num_actions)
        timestep = jax.vmap(env.step)(timestep, actions)
        done = timestep.step_type > 0
        return timestep, total(timestep.reward, done, timestep.observation)

    carry = ScanCarry(key=jax.random.fold_in(key, 2), state=timestep, checksum=jnp.float32(0))
    return make_loop(batch_step), carry, ()


# ---------------------------------------------------------------------- run


def run_all(settings: Settings, run: BenchRun) -> list[dict[str, Any]]:
    """Builds and compiles every path, then times them in interleaved rounds
    (``bench._common.time_interleaved``): each round times every path once, so the paths of a
    round share the machine's conditions and ``check_targets`` can pair them round by round."""
    cases: list[tuple[str, Any]] = [
        (path, lambda key, obs=obs: jaxgen_case(key, settings, obs))
        for path, obs in JAXGEN_PATHS.items()
    ]
    cases += [
        (path, lambda key, obs=obs: v2_case(key, settings, obs)) for path, obs in V2_PATHS.items()
    ]
    cases += [("xminigrid", lambda key: xminigrid_case(key, settings)),
              ("navix", lambda key: navix_case(key, settings))]  # fmt: skip
    rows, timed = [], []
    for path, build in run.track(cases, lambda case: f"compile {case[0]}, B={settings.batch}"):
        missing = peer_unavailable(path) if path in PEERS else None
        row: dict[str, Any] = {"path": path, "batch": settings.batch, "num_agents": 1}
        if path in JAXGEN_PATHS or path in V2_PATHS:
            row["env"] = f"{ENV_NAME} (10x10, p=0.2, n=1)"
            row["observation"] = {**JAXGEN_PATHS, **V2_PATHS}[path]
        else:
            row["env"] = "MiniGrid-Empty-8x8" if path == "xminigrid" else "Navix-Empty-8x8-v0"
        rows.append(row)
        if missing is not None:
            row["skipped"] = missing
            continue
        with rank_promotion_for(peer=path in PEERS):
            loop, carry, constants_ = build(jax.random.key(0))
            compiled, compile_s = compile_timed(loop, carry, jnp.int32(1), *constants_)
        timed.append((row, compile_s, (compiled, carry, constants_)))
    run.console.print(f"timing {len(timed)} paths in {settings.repeats} interleaved rounds")
    time_rows(timed, settings)
    return rows


def check_targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each target's ratio of median rates, and its ratios round by round (min, median, max)."""
    by_path = {r["path"]: r for r in rows if "env_steps_per_s" in r}
    checks = []
    for name, top, bottom, minimum in TARGETS:
        check: dict[str, Any] = {"comparison": name, "ratio": None, "target": minimum, "met": None}
        if top in by_path and bottom in by_path:
            a, b = by_path[top], by_path[bottom]
            check["ratio"] = a["env_steps_per_s"] / b["env_steps_per_s"]
            check["met"] = check["ratio"] >= minimum
            per_round = ratio_per_round(a, b)  # both timed in the same rounds (run_all)
            check["round_ratios"] = per_round
            check["round_ratio_min_median_max"] = [
                min(per_round),
                statistics.median(per_round),
                max(per_round),
            ]
        checks.append(check)
    return checks


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "grid_peers", quick="B = 64, short timings")
    parser.add_argument("--batch", type=at_least(1), help="environments per batch")
    parser.add_argument("--repeats", type=at_least(1), help="timed repeats per path")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("batch", "repeats"))
    run = BenchRun("grid_peers", args.quick)
    rows = run_all(settings, run)
    checks = check_targets(rows)
    print_table(
        run.console,
        f"Full step with auto-reset and observation, B = {settings.batch} (env-steps/s)",
        ["path", "env", "observation", "env-steps/s", "compile s"],
        [[r["path"], r["env"], r.get("observation", "(its own)"),
          si(r["env_steps_per_s"]) if "env_steps_per_s" in r else r["skipped"],
          f"{r['compile_s']:.1f}" if "compile_s" in r else "-"] for r in rows],
    )  # fmt: skip
    print_table(
        run.console,
        "Targets (speed issue)",
        ["comparison", "ratio", "per round min / median / max", "target", "met"],
        [[c["comparison"], "-" if c["ratio"] is None else f"{c['ratio']:.2f}x",
          " / ".join(f"{x:.2f}x" for x in c.get("round_ratio_min_median_max", ())) or "-",
          f">= {c['target']:g}x", {None: "not measured", True: "yes", False: "NO"}[c["met"]]]
         for c in checks],
    )  # fmt: skip
    finite = all(math.isfinite(r["checksum"]) for r in rows if r.get("checksum") is not None)
    run.finish(args.out, {"rows": rows, "targets": checks, "checksums_finite": finite},
               settings=settings, packages=PACKAGES)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
