"""Training throughput at equal work: jaxgen's Double DQN against rejax's DQN, on the same env.

rejax (a maintained pure-JAX RL library) trains on jaxgen's env through the gymnax adapter that
jaxgen ships (``jaxgen.adapters.gymnax_env.GymnaxCoverage``: ``Coverage-Paper-v0``, 10 x 10,
p = 0.2, unknown map, n = 1, the ``hints`` observation, auto-reset from the reset pool). rejax
0.1 still speaks gymnax's old 5-tuple ``step`` (one ``done``); ``OldGymnaxStep`` below only
merges ``terminated | truncated`` for it. jaxgen trains on the same env and observation.

Equal work, both sides:

  * B = 256 envs stepped per iteration, one minibatch update of 256 transitions per iteration
    (jaxgen: ``train_every=1, updates_per_train=1``; rejax: ``num_epochs=1``);
  * Q-network: an MLP with hidden widths (64, 64) (rejax's fixed default; jaxgen
    ``hidden=(64, 64)``), Adam, Double-DQN targets, gradient-norm clipping 10;
  * learning starts after 10k env steps; replay capacity 100k; a hard target copy every 1000
    updates (rejax: ``polyak=0``, ``target_update_freq`` = 1000 updates x 256 env steps);
  * the same total env steps. rejax's evaluation callback is replaced by a no-op (jaxgen's
    ``train`` evaluates nothing either).

Differences that remain, and favour rejax: jaxgen masks invalid moves when acting and records
per-chunk metrics; rejax does not. Each side's whole run is one jitted function (``train(key)``);
it is compiled and run once, then run again with a new key and timed (``--repeats`` times,
median): env-steps/s = total env steps / run seconds. The target (speed issue) is jaxgen >= 1.5x
rejax.

    python -m bench.rejax_peer [--quick] [--env-steps N] [--out FILE.json]

(from the repository root; rejax comes with ``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    peer_unavailable,
    print_table,
    rank_promotion_for,
    settings_from,
    si,
)
from bench.env_throughput import total
from jaxgen.dqn import DQNConfig, make_train
from jaxgen.env import make
from jaxgen.keys import train_key

ENV_NAME = "Coverage-Paper-v0"
OBSERVATION = "hints"
TARGET_RATIO = 1.5
PACKAGES = ("jaxlib", "flax", "optax", "rejax", "gymnax")


@dataclass(frozen=True)
class Settings:
    env_steps: int  # per run, both sides
    num_envs: int
    batch_size: int
    learning_starts: int
    target_update_updates: int
    repeats: int


FULL = Settings(
    env_steps=1_000_000, num_envs=256, batch_size=256, learning_starts=10_000,
    target_update_updates=1000, repeats=3,
)  # fmt: skip
QUICK = dataclasses.replace(FULL, env_steps=40_960, learning_starts=2_560, repeats=1)


def timed(fn, *args) -> tuple[Any, float]:
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def param_checksum(params) -> jax.Array:
    """What each timed run returns: the trained parameters, summed (so XLA cannot drop the
    training as dead code; returning a step counter would let it)."""
    return total(*jax.tree.leaves(params))


def run_twice(train, keys) -> dict[str, Any]:
    """Compile + first run, then timed runs on new keys: the throughput fields of a row."""
    jitted = jax.jit(train)
    _, first_s = timed(jitted, keys[0])
    times = [timed(jitted, key)[1] for key in keys[1:]]
    return {"first_call_s": first_s, "run_s": times, "median_run_s": statistics.median(times)}


# ---------------------------------------------------------------------- jaxgen


def jaxgen_row(settings: Settings) -> dict[str, Any]:
    env, params = make(ENV_NAME, num_agents=1)
    iterations = settings.env_steps // settings.num_envs
    warmup = -(-settings.learning_starts // settings.num_envs)
    config = DQNConfig(
        num_envs=settings.num_envs,
        batch_size=settings.batch_size,
        train_every=1,
        updates_per_train=1,
        hidden=(64, 64),
        observation=OBSERVATION,
        learning_starts=settings.learning_starts,
        buffer_size=100_000,
        target_update_period=settings.target_update_updates,
        max_grad_norm=10.0,
        chunk_iterations=iterations - warmup,  # one chunk: the whole run is one scan
        total_env_steps=settings.env_steps,
    )
    trainer = make_train(env, config, params)
    keys = [train_key(s) for s in range(settings.repeats + 1)]
    row = run_twice(lambda key: param_checksum(trainer.train(key)[0].params), keys)
    return {"learner": "jaxgen DDQN", "env_steps": config.env_steps, **row}


# ---------------------------------------------------------------------- rejax


def old_gymnax_step(env):
    """``env`` with gymnax's pre-1.0 ``step`` (5-tuple, ``done = terminated | truncated``)."""

    class OldGymnaxStep(type(env)):
        def step(self, key, state, action, params=None):
            obs, state, reward, terminated, truncated, info = super().step(
                key, state, action, params
            )
            return obs, state, reward, terminated | truncated, info

    wrapped = object.__new__(OldGymnaxStep)
    wrapped.__dict__.update(env.__dict__)
    return wrapped


def rejax_row(settings: Settings) -> dict[str, Any]:
    from rejax import DQN

    from jaxgen.adapters.gymnax_env import GymnaxCoverage

    env = old_gymnax_step(GymnaxCoverage(ENV_NAME, observation=OBSERVATION))
    algo = DQN.create(
        env=env,
        env_params=env.default_params,
        num_envs=settings.num_envs,
        batch_size=settings.batch_size,
        num_epochs=1,
        total_timesteps=settings.env_steps,
        eval_freq=settings.env_steps,
        skip_initial_evaluation=True,
        fill_buffer=settings.learning_starts,
        buffer_size=100_000,
        target_update_freq=settings.target_update_updates * settings.num_envs,
        polyak=0.0,
        learning_rate=1e-3,
        gamma=0.9,
        max_grad_norm=10.0,
        ddqn=True,
        agent_kwargs={"activation": "relu"},
    )
    algo = algo.replace(eval_callback=lambda algo, ts, rng: jnp.float32(0))
    keys = [jax.random.key(s) for s in range(settings.repeats + 1)]
    row = run_twice(lambda key: param_checksum(algo.train(key)[0].q_ts.params), keys)
    return {"learner": "rejax DQN", "env_steps": settings.env_steps, **row}


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "rejax_peer", quick="40k env steps, one timed run each")
    parser.add_argument("--env-steps", type=at_least(1024), help="env steps per training run")
    parser.add_argument("--repeats", type=at_least(1), help="timed runs per learner")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("env_steps", "repeats"))
    run = BenchRun("rejax_peer", args.quick)
    missing = peer_unavailable("rejax")
    rows = []
    builders = [("jaxgen DDQN", jaxgen_row), ("rejax DQN", rejax_row)]
    for name, build in run.track(builders, lambda b: f"training: {b[0]}"):
        if name == "rejax DQN" and missing is not None:
            rows.append({"learner": name, "skipped": missing})
            continue
        with rank_promotion_for(peer=name == "rejax DQN"):
            row = build(settings)
        row["env_steps_per_s"] = row["env_steps"] / row["median_run_s"]
        rows.append(row)
    rate = {r["learner"]: r.get("env_steps_per_s") for r in rows}
    ratio = None
    if rate.get("jaxgen DDQN") and rate.get("rejax DQN"):
        ratio = rate["jaxgen DDQN"] / rate["rejax DQN"]
    check = {"comparison": "jaxgen DDQN / rejax DQN", "ratio": ratio, "target": TARGET_RATIO,
             "met": None if ratio is None else ratio >= TARGET_RATIO}  # fmt: skip
    print_table(
        run.console,
        f"Training at equal work ({ENV_NAME}, n = 1, {OBSERVATION}, B = {settings.num_envs})",
        ["learner", "env steps", "first call s", "run s (median)", "env-steps/s"],
        [[r["learner"], r.get("env_steps", "-"),
          f"{r['first_call_s']:.1f}" if "first_call_s" in r else "-",
          f"{r['median_run_s']:.2f}" if "median_run_s" in r else r.get("skipped", "-"),
          si(r["env_steps_per_s"]) if r.get("env_steps_per_s") else "-"] for r in rows],
    )  # fmt: skip
    met = {None: "not measured", True: "met", False: "NOT MET"}[check["met"]]
    shown = "-" if ratio is None else f"{ratio:.2f}x"
    run.console.print(f"jaxgen / rejax >= {TARGET_RATIO}x: {met} (measured {shown})")
    run.finish(args.out, {"rows": rows, "target": check}, settings=settings, packages=PACKAGES)
    return 0


if __name__ == "__main__":
    sys.exit(main())
