"""Where one training chunk's time goes: env steps, acting, pool refresh, replay, updates.

At the default config (B = ``DQNConfig().num_envs``, n = 1; ``--quick``: B = 16) the script first
measures the throughput row as ``bench.train_throughput`` does (same protocol, same row), then
profiles the chunk on the runner state that left, in place by difference: the env-step side (the
chunk with ``train_every`` doubled, i.e. twice the env steps for the same updates, minus the
chunk) and the updates (``updates_per_train`` doubled minus the chunk), fastest of ``--repeats``
interleaved calls each; the env-step side is then split into parts timed alone in jitted loops
(the slope over the loop length, ``_per_step_s``): the trainer's ``BatchEnv.step``, acting (Q forward +
epsilon-greedy), the reset-pool refresh (one ``env.reset`` per env step) and the replay add.

Usage (from the repository root): ``python -m bench.train_profile [--quick] [--out FILE.json]``.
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

from bench._common import BenchRun, bench_parser, compile_timed, print_table, settings_from
from bench.train_throughput import (
    DEFAULT_CONFIG,
    SIDE,
    XlaCompileWatch,
    add_dev_arguments,
    bench_config,
    measure_jaxgen,
)
from jaxgen.dqn import DQNConfig, Transition, make_train
from jaxgen.dqn import buffer as replay
from jaxgen.env import BatchEnv, GridCoverage, constants

PACKAGES = ("flax", "optax", "numpy", "rich")


@dataclass(frozen=True)
class Settings:
    num_envs: int  # B
    num_agents: int  # n
    repeats: int  # timed chunks of the row; interleaved calls per chunk variant
    min_time: float  # seconds per timed call of the component loops
    chunk_iterations: int | None  # None: DQNConfig's default (development runs only)


FULL = Settings(
    num_envs=DEFAULT_CONFIG["num_envs"],
    num_agents=DEFAULT_CONFIG["num_agents"],
    repeats=3,
    min_time=0.3,
    chunk_iterations=None,
)
QUICK = dataclasses.replace(FULL, num_envs=16, repeats=1, min_time=0.05)


# ---------------------------------------------------------------------- timing


def _timed(fn: Callable, *args: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def _per_step_s(step: Callable, carry: Any, *consts: Any, min_time: float) -> float:
    """Seconds per ``step(carry, *consts) -> carry`` in a jitted loop of a traced length N.

    The slope (T(N) - T(0)) / N, medians of 3 calls each, with N calibrated so that the N steps
    last about ``min_time``: unlike ``bench._common.time_steps`` this removes a call's fixed cost,
    here mostly copying a large carry (the replay buffer) into the loop.
    """

    def loop(carry, num_steps, *consts):
        return jax.lax.fori_loop(0, num_steps, lambda _, c: step(c, *consts), carry)

    compiled, _ = compile_timed(loop, carry, jnp.int32(1), *consts)

    def call(steps: int) -> float:
        start = time.perf_counter()
        jax.block_until_ready(compiled(carry, jnp.int32(steps), *consts))
        return time.perf_counter() - start

    call(1)  # warm-up
    fixed = statistics.median(call(0) for _ in range(3))
    steps = 1
    while True:
        work = call(steps) - fixed
        if work >= min_time or steps >= 1_000_000:
            break
        steps = min(1_000_000, steps * max(2, math.ceil(min_time / max(work, 1e-4))))
    timed = statistics.median(call(steps) for _ in range(3))
    return (timed - statistics.median(call(0) for _ in range(3))) / steps


def _variant_times(
    variants: dict[str, Callable], runner: Any, repeats: int
) -> dict[str, list[float]]:
    """Seconds per call of each (donating) chunk function, calls interleaved so that load drift
    hits every variant alike; each variant runs on its own copy of ``runner``, after one untimed
    call (its compile)."""
    states = {}
    for name, fn in variants.items():
        states[name], _ = jax.block_until_ready(fn(jax.tree.map(jnp.copy, runner)))
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            (states[name], _), elapsed = _timed(fn, states[name])
            times[name].append(elapsed)
    return times


# ---------------------------------------------------------------------- the parts timed alone
# Acting and the pool refresh are the trainer's own pieces (``Trainer.act``,
# ``Trainer.refresh_pool``), timed alone; the env step is the trainer's env path, env v2's
# ``BatchEnv.step`` of B envs, with random actions (the trainer's ``env_step`` also acts and adds
# to the replay buffer, which are timed as their own parts).


def _env_step_fn(env: GridCoverage, b: int, n: int, observation: str) -> Callable:
    """``(key, state, checksum), pool -> same``: one ``BatchEnv.step`` of B envs (the trainer's
    batch-last state and pool), keeping the observation fields the trainer keeps."""
    benv, params_env = BatchEnv(env, observation), env.default_params

    def env_step(carry, pool):
        key, state, checksum = carry
        key, key_act, key_env = jax.random.split(key, 3)
        actions = jax.random.randint(key_act, (b, n), 0, constants.NUM_ACTIONS, dtype=jnp.int32)
        obs, state, reward, _, _, info = benv.step(
            jax.random.split(key_env, b), state, actions, params_env, pool
        )
        final = info["final_observation"]
        used = (reward, obs.grid, obs.features, final.grid, final.features, final.action_mask)
        return key, state, checksum + sum(jnp.sum(x.astype(jnp.float32)) for x in used)

    return env_step


def _act_fn(trainer: Any, config: DQNConfig) -> Callable:
    """``(key, checksum), params, obs -> same``: ``Trainer.act`` for B x n agents, at the point
    of the schedule where about half the moves explore."""
    half = jnp.int32(config.epsilon_decay_steps // (2 * config.num_envs))

    def act(carry, params, obs):
        key, checksum = carry
        key, key_act = jax.random.split(key)
        # The checksum enters the input so that XLA cannot hoist the forward pass out of the loop.
        obs = obs.replace(features=obs.features + 1e-30 * checksum)
        return key, checksum + jnp.sum(trainer.act(key_act, params, obs, half))

    return act


def parts_alone(
    env: GridCoverage, config: DQNConfig, runner: Any, min_time: float
) -> dict[str, float]:
    """Seconds per env step of each part of the env-step side, each timed alone."""
    b, n = config.num_envs, env.num_agents
    trainer = make_train(env, config)
    key = jax.random.key(7)
    flat_obs = jax.tree.map(lambda x: x.reshape((b * n, *x.shape[2:])), runner.obs)
    items = Transition(
        obs=flat_obs,
        action=jnp.zeros((b * n,), jnp.int32),
        reward=jnp.zeros((b * n,), jnp.float32),
        discount=jnp.zeros((b * n,), jnp.float32),
        next_obs=flat_obs,
    )
    t = min_time
    # Trainer.refresh_pool redraws train_every slots per iteration: per env step, divide by it.
    refresh_s = _per_step_s(trainer.refresh_pool, runner, min_time=t) / config.train_every
    return {
        "env step (BatchEnv.step of B, with obs)": _per_step_s(
            _env_step_fn(env, b, n, config.observation), (key, runner.env_state, jnp.float32(0)), runner.pool,
            min_time=t,
        ),
        "acting (Trainer.act: Q forward + eps-greedy, B x n)": _per_step_s(
            _act_fn(trainer, config), (key, jnp.float32(0)), runner.params, runner.obs, min_time=t
        ),
        "pool refresh (Trainer.refresh_pool, per env step)": refresh_s,
        "replay add (B x n transitions)": _per_step_s(replay.add, runner.buffer, items, min_time=t),
    }  # fmt: skip


# ---------------------------------------------------------------------- the profile


def _components(
    config: DQNConfig, chunk_s: float, env_side_s: float, updates_s: float, alone: dict
) -> list[dict[str, Any]]:
    """The profile's rows: the two differences, the parts alone, and the two remainders."""
    env_steps_per_chunk = config.chunk_iterations * config.train_every

    def part(name: str, seconds: float, how: str, method: str) -> dict[str, Any]:
        return {
            "part": name,
            "per_chunk_s": seconds,
            "per_env_step_s": seconds / env_steps_per_chunk,
            "share": seconds / chunk_s,
            "how": how,
            "method": method,
        }

    env_parts = [
        part(f"  {name}", per_step * env_steps_per_chunk, "alone", "own jitted loop, slope")
        for name, per_step in alone.items()
    ]
    return [
        part(f"env steps ({env_steps_per_chunk} x B envs)", env_side_s, "difference",
             "chunk with train_every doubled minus the chunk"),
        *env_parts,
        part("  other (transitions, stats, fusion)",
             env_side_s - sum(p["per_chunk_s"] for p in env_parts), "remainder",
             "env steps in place minus the parts timed alone"),
        part(f"updates ({config.chunk_iterations} x batch {config.batch_size})", updates_s,
             "difference", "chunk with updates_per_train doubled minus the chunk"),
        part("rest (loop overhead, noise)", chunk_s - env_side_s - updates_s, "remainder",
             "chunk minus env steps and updates"),
    ]  # fmt: skip


def profile_chunk(
    num_agents: int, config: DQNConfig, runner: Any, chunk: Callable, settings: Settings
) -> dict[str, Any]:
    """Where one chunk's time goes; see the module docstring. ``chunk`` donates its argument.

    In place, by difference: the env-step side (the chunk with ``train_every`` doubled, i.e. twice
    the env steps for the same updates, minus the chunk) and the updates (``updates_per_train``
    doubled minus the chunk). The env-step side is then split into parts timed alone.
    """
    env = GridCoverage(SIDE, SIDE, num_agents)
    doubled = {
        "env_steps": dataclasses.replace(config, train_every=2 * config.train_every),
        "updates": dataclasses.replace(config, updates_per_train=2 * config.updates_per_train),
    }
    variants = {"chunk": chunk} | {
        name: jax.jit(make_train(env, c).chunk, donate_argnums=0) for name, c in doubled.items()
    }
    times = _variant_times(variants, runner, settings.repeats)
    # The fastest call of each: on a shared machine a difference of medians can mix a quiet call
    # of one variant with a disturbed call of another (other work only ever adds time).
    best = {name: min(t) for name, t in times.items()}
    chunk_s = best["chunk"]
    env_side_s = best["env_steps"] - chunk_s
    updates_s = best["updates"] - chunk_s
    alone = parts_alone(env, config, runner, settings.min_time)
    return {
        "num_envs": config.num_envs,
        "num_agents": num_agents,
        "chunk_s": chunk_s,  # fastest of the repeats, as every variant's time here
        "env_steps_per_chunk": config.chunk_iterations * config.train_every,  # of all B envs
        "variant_repeat_s": times,  # chunk, env_steps doubled, updates doubled
        "components": _components(config, chunk_s, env_side_s, updates_s, alone),
    }


def print_profile(run: BenchRun, profile: dict[str, Any]) -> None:
    print_table(
        run.console,
        f"One chunk (fastest call), B={profile['num_envs']} n={profile['num_agents']}: "
        f"{profile['chunk_s']:.2f} s for {profile['env_steps_per_chunk']} env steps",
        ("part", "s/chunk", "share", "how"),
        (
            (c["part"], f"{c['per_chunk_s']:.3f}", f"{100 * c['share']:.0f}%", c["how"])
            for c in profile["components"]
        ),
        numeric=("s/chunk", "share"),
    )


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "train_profile", quick="B=16, 1 call per variant, short loops")
    add_dev_arguments(parser)
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("repeats", "chunk_iterations"))
    run = BenchRun("train_profile", args.quick)
    b, n = settings.num_envs, settings.num_agents
    config = bench_config(b, settings.repeats, settings.chunk_iterations)
    with run.console.status(f"B={b} n={n}: throughput row, then profile"):
        with contextlib.closing(XlaCompileWatch()) as watch:
            row, runner, chunk = measure_jaxgen(watch, n, config, 0, settings.repeats)
        profile = profile_chunk(n, config, runner, chunk, settings)
    del runner, chunk
    wall = run.elapsed()
    print_profile(run, profile)
    fields = {"rows": [row], "profile": profile}
    run.finish(args.out, fields, settings=settings, packages=PACKAGES, wall_s=wall)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
