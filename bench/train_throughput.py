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

The peer, in the same run: Stable-Baselines3's ``DQN("MlpPolicy")`` with its default
hyper-parameters (``learning_starts`` set to 100) on ``bench/numpy_grid_env.py``, a NumPy
``gymnasium.Env`` with the same coverage rules for one agent. Its first ``learning_starts`` steps
are run untimed; then ``--sb3-steps`` steps are timed in blocks (``learn(...,
reset_num_timesteps=False)``), median block reported. Ratios are jaxgen / SB3 env-steps/s; the
target is jaxgen >= 100x SB3. The two defaults do not do the same learning work per env step
(jaxgen: 256 samples per 2 iterations of B envs; SB3: 32 samples every 4 steps), which the JSON
records as ``samples_per_env_step``.

Profile (full mode, the default B, n=1), in place by difference: the env-step side (the chunk with
``train_every`` doubled, i.e. twice the env steps for the same updates, minus the chunk) and the
updates (``updates_per_train`` doubled minus the chunk), fastest of ``--repeats`` interleaved calls
each; the env-step side is then split into parts timed alone in jitted loops: vmapped
``AutoReset.step``, acting (Q forward + epsilon-greedy), the reset-pool refresh (one
``env.reset`` per env step) and the replay add.

Usage: ``python bench/train_throughput.py [--quick] [--out bench/results/train_throughput.json]``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console
from rich.markup import escape

if __package__ in (None, ""):  # run as a script: make `bench` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import (  # noqa: E402
    RESULTS_DIR,
    compile_timed,
    machine_metadata,
    make_progress,
    print_table,
    si,
    write_json_atomic,
)
from jaxgen.baselines.random_walk import masked_uniform  # noqa: E402
from jaxgen.dqn import DQNConfig, Transition, apply_q, make_train, masked_q  # noqa: E402
from jaxgen.dqn import buffer as replay  # noqa: E402
from jaxgen.env import AutoReset, GridCoverage, constants  # noqa: E402
from jaxgen.evaluate.mapsets import train_key  # noqa: E402

SIDE = 10
# DQNConfig's default B, DeepGen's single agent
DEFAULT_CONFIG = {"num_envs": DQNConfig().num_envs, "num_agents": 1}
TARGET_RATIO = 100.0  # jaxgen training env-steps/s >= 100x SB3's
XLA_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@dataclass(frozen=True)
class Settings:
    batches: tuple[int, ...]  # B
    agents: tuple[int, ...]  # n
    repeats: int  # timed chunks per config (after the compiling call)
    num_seeds: int  # S for the vmapped-seeds row at DEFAULT_CONFIG (0: not measured)
    sb3_learning_starts: int
    sb3_steps: int  # timed SB3 steps after its learning_starts
    sb3_blocks: int  # the timed steps are run in this many learn() calls; median block reported
    sb3_probe_steps: int  # steps per torch thread count tried before the timed run
    profile: bool
    min_time: float  # seconds per timed call of the profile's component loops
    chunk_iterations: int | None  # None: DQNConfig's default (development runs only)


FULL = Settings(
    batches=(16, 64, 256),
    agents=(1, 3, 5),
    repeats=3,
    num_seeds=5,
    sb3_learning_starts=100,
    sb3_steps=5_000,
    sb3_blocks=5,
    sb3_probe_steps=500,
    profile=True,
    min_time=0.3,
    chunk_iterations=None,
)
QUICK = Settings(
    batches=(16,),
    agents=(1,),
    repeats=1,
    num_seeds=0,
    sb3_learning_starts=100,
    sb3_steps=1_000,
    sb3_blocks=1,
    sb3_probe_steps=200,
    profile=False,
    min_time=0.05,
    chunk_iterations=None,
)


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


def bench_config(num_envs: int, settings: Settings, **changes: Any) -> DQNConfig:
    """The default DQNConfig with ``num_envs`` and a total just long enough for the timed chunks."""
    if settings.chunk_iterations is not None:
        changes["chunk_iterations"] = settings.chunk_iterations
    probe = DQNConfig(num_envs=num_envs, **changes)
    total = probe.warmup_env_steps + (settings.repeats + 1) * probe.chunk_env_steps
    return dataclasses.replace(probe, total_env_steps=total)


# ---------------------------------------------------------------------- jaxgen


def measure_jaxgen(
    watch: XlaCompileWatch, num_envs: int, num_agents: int, num_seeds: int, settings: Settings
) -> tuple[dict[str, Any], Any, Callable]:
    """One row (see the module docstring for the protocol), the last runner state and the jitted
    (donating) chunk function."""
    env = GridCoverage(SIDE, SIDE, num_agents)
    config = bench_config(num_envs, settings)
    trainer = make_train(env, config)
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

    runner_a, init_first_s, _, init_xla_s = watch.timed_call(init, keys_a)
    runner, init_run_s, init_recompiles, _ = watch.timed_call(init, keys_b)
    _, chunk_first_s, _, chunk_xla_s = watch.timed_call(chunk, runner_a)
    del runner_a
    times, chunk_recompiles, metrics = [], 0, None
    for _ in range(settings.repeats):  # the first one is the new seed's first chunk
        (runner, metrics), elapsed, compiles, _ = watch.timed_call(chunk, runner)
        times.append(elapsed)
        chunk_recompiles += compiles
    median_s = statistics.median(times)
    seeds = max(num_seeds, 1)
    env_steps = seeds * config.chunk_env_steps / median_s
    metrics = jax.device_get(metrics)
    sizes = (cache_size(init), cache_size(chunk))
    recompiled = init_recompiles + chunk_recompiles > 0 or any(s not in (1, None) for s in sizes)
    row = {
        "grid": f"{SIDE}x{SIDE}",
        "num_envs": num_envs,
        "num_agents": num_agents,
        "seeds": seeds,
        "vmapped_seeds": bool(num_seeds),
        "config": config.to_dict(),
        "chunk_env_steps": config.chunk_env_steps,  # per seed
        "chunk_updates": config.chunk_iterations * config.updates_per_train,
        "warmup_env_steps": config.warmup_env_steps,
        "samples_per_env_step": config.batch_size
        * config.updates_per_train
        / (config.train_every * num_envs),
        "init_first_call_s": init_first_s,
        "init_run_s": init_run_s,
        "init_compile_s": init_first_s - init_run_s,
        "init_xla_compile_s": init_xla_s,
        "chunk_first_call_s": chunk_first_s,
        "chunk_compile_s": chunk_first_s - median_s,
        "chunk_xla_compile_s": chunk_xla_s,
        "repeats": len(times),
        "repeat_s": times,
        "median_s": median_s,
        "env_steps_per_s": env_steps,
        "agent_steps_per_s": env_steps * num_agents,
        "updates_per_s": seeds * config.chunk_iterations * config.updates_per_train / median_s,
        "recompile_check": {
            "init_cache_size": sizes[0],
            "chunk_cache_size": sizes[1],
            "xla_compiles_on_new_seed": init_recompiles + chunk_recompiles,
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
    return row, runner, chunk


def run_jaxgen(settings: Settings, console: Console) -> tuple[list[dict[str, Any]], dict | None]:
    configs = [(b, n, 0) for n in settings.agents for b in settings.batches]
    if settings.num_seeds:
        configs.append(
            (DEFAULT_CONFIG["num_envs"], DEFAULT_CONFIG["num_agents"], settings.num_seeds)
        )
    watch = XlaCompileWatch()
    rows, profile = [], None
    with make_progress(console) as progress, contextlib.closing(watch):
        task = progress.add_task("starting", total=len(configs))
        for b, n, seeds in configs:
            label = f"B={b} n={n}" + (f" x{seeds} seeds vmapped" if seeds else "")
            progress.update(task, description=label)
            row, runner, chunk = measure_jaxgen(watch, b, n, seeds, settings)
            rows.append(row)
            is_default = (b, n) == tuple(DEFAULT_CONFIG.values()) and not seeds
            if settings.profile and is_default:
                progress.update(task, description=f"{label}: profile")
                config = bench_config(b, settings)
                profile = profile_chunk(n, config, runner, chunk, settings)
            del runner, chunk
            progress.advance(task)
        progress.update(task, description="done")
    return rows, profile


# ---------------------------------------------------------------------- profile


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


def profile_chunk(
    num_agents: int, config: DQNConfig, runner: Any, chunk: Callable, settings: Settings
) -> dict[str, Any]:
    """Where one chunk's time goes; see the module docstring. ``chunk`` donates its argument.

    In place, by difference: the env-step side (the chunk with ``train_every`` doubled, i.e. twice
    the env steps for the same updates, minus the chunk) and the updates (``updates_per_train``
    doubled minus the chunk). The env-step side is then split into parts timed alone.
    """
    env = GridCoverage(SIDE, SIDE, num_agents)
    auto, params_env = AutoReset(env), env.default_params
    b, n = config.num_envs, num_agents
    env_steps_per_chunk = config.chunk_iterations * config.train_every  # of all B envs each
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
    network = make_train(env, config).network

    def env_step(carry, pool):
        key, state, checksum = carry
        key, key_act, key_env = jax.random.split(key, 3)
        actions = jax.random.randint(key_act, (b, n), 0, constants.NUM_ACTIONS, dtype=jnp.int32)
        obs, state, reward, _, _, info = jax.vmap(auto.step, in_axes=(0, 0, 0, None, None))(
            jax.random.split(key_env, b), state, actions, params_env, pool
        )
        final = info["final_observation"]
        used = (reward, obs.grid, obs.features, final.grid, final.features, final.action_mask)
        return key, state, checksum + sum(jnp.sum(x.astype(jnp.float32)) for x in used)

    def act(carry, params, obs):
        key, checksum = carry
        key, key_explore, key_random = jax.random.split(key, 3)
        # The checksum enters the input so that XLA cannot hoist the forward pass out of the loop.
        obs = obs.replace(features=obs.features + 1e-30 * checksum)
        q = masked_q(apply_q(network, params, obs), obs.action_mask)
        greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
        random = masked_uniform(key_random, obs.action_mask.reshape(b * n, -1)).reshape(b, n)
        explore = jax.random.bernoulli(key_explore, 0.5, (b, n))
        return key, checksum + jnp.sum(jnp.where(explore, random, greedy))

    def refresh_pool(carry):
        key, pool, count = carry
        key, key_reset = jax.random.split(key)
        obs, state = env.reset(key_reset, params_env, None)
        slot = count % config.pool_size
        pool = pool.replace(
            states=jax.tree.map(lambda p, x: p.at[slot].set(x), pool.states, state),
            observations=jax.tree.map(lambda p, x: p.at[slot].set(x), pool.observations, obs),
        )
        return key, pool, count + 1

    key = jax.random.key(7)
    flat_obs = jax.tree.map(lambda x: x.reshape((b * n, *x.shape[2:])), runner.obs)
    items = Transition(
        obs=flat_obs,
        action=jnp.zeros((b * n,), jnp.int32),
        reward=jnp.zeros((b * n,), jnp.float32),
        discount=jnp.zeros((b * n,), jnp.float32),
        next_obs=flat_obs,
    )
    t = settings.min_time
    alone = {
        "env step (AutoReset.step x B, with obs)": _per_step_s(
            env_step, (key, runner.env_state, jnp.float32(0)), runner.pool, min_time=t
        ),
        "acting (Q forward + eps-greedy, B x n)": _per_step_s(
            act, (key, jnp.float32(0)), runner.params, runner.obs, min_time=t
        ),
        "pool refresh (1 env.reset + write)": _per_step_s(
            refresh_pool, (key, runner.pool, jnp.int32(0)), min_time=t
        ),
        "replay add (B x n transitions)": _per_step_s(replay.add, runner.buffer, items, min_time=t),
    }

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
    components = [
        part(
            f"env steps ({env_steps_per_chunk} x B envs)",
            env_side_s,
            "difference",
            "chunk with train_every doubled minus the chunk",
        ),
        *env_parts,
        part(
            "  other (transitions, stats, fusion)",
            env_side_s - sum(p["per_chunk_s"] for p in env_parts),
            "remainder",
            "env steps in place minus the parts timed alone",
        ),
        part(
            f"updates ({config.chunk_iterations} x batch {config.batch_size})",
            updates_s,
            "difference",
            "chunk with updates_per_train doubled minus the chunk",
        ),
        part(
            "rest (loop overhead, noise)",
            chunk_s - env_side_s - updates_s,
            "remainder",
            "chunk minus env steps and updates",
        ),
    ]
    return {
        "num_envs": b,
        "num_agents": n,
        "chunk_s": chunk_s,  # fastest of the repeats, as every variant's time here
        "env_steps_per_chunk": env_steps_per_chunk,
        "variant_repeat_s": times,  # chunk, env_steps doubled, updates doubled
        "components": components,
    }


# ---------------------------------------------------------------------- Stable-Baselines3


def sb3_unavailable() -> str | None:
    """Why the SB3 peer cannot run (None if it can)."""
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as err:
        missing = getattr(err, "name", None) or str(err)
        return f"not measured: {missing} not installed (pip install -e '.[peers]'; torch: the CPU build first)"
    return None


SB3_ENV = {"kind": "adapter"}  # set by --sb3-env


def _sb3_env() -> Any:
    """The env SB3 trains on: jaxgen's Gymnasium adapter (default) or the plain NumPy env."""
    if SB3_ENV["kind"] == "adapter":
        from jaxgen.adapters.gymnasium_env import CoverageEnv

        return CoverageEnv(SIDE, SIDE, num_agents=1, flatten=True)
    from bench.numpy_grid_env import NumpyGridCoverage

    return NumpyGridCoverage(SIDE, SIDE)


def _sb3_env_name() -> str:
    if SB3_ENV["kind"] == "adapter":
        return f"jaxgen.adapters.gymnasium_env.CoverageEnv({SIDE}, {SIDE}, flatten=True)"
    return f"bench.numpy_grid_env.NumpyGridCoverage({SIDE}, {SIDE})"


def _sb3_model(settings: Settings, seed: int) -> Any:
    """A fresh SB3 DQN with its defaults except ``learning_starts``, past its warm-up."""
    from stable_baselines3 import DQN

    model = DQN(
        "MlpPolicy",
        _sb3_env(),
        learning_starts=settings.sb3_learning_starts,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=settings.sb3_learning_starts)
    return model


def measure_sb3(settings: Settings, seed: int = 0) -> dict[str, Any]:
    """SB3 DQN (defaults, small learning_starts) on the NumPy env: env-steps/s after warm-up.

    Torch's intra-op thread count is probed first (1 and torch's default): a tiny MLP on a busy
    2-core machine can be several times slower with two threads than with one, and the peer gets
    whichever is faster.
    """
    import torch

    probe = {}
    for threads in sorted({1, torch.get_num_threads()}):
        torch.set_num_threads(threads)
        model = _sb3_model(settings, seed)
        start = time.perf_counter()
        model.learn(total_timesteps=settings.sb3_probe_steps, reset_num_timesteps=False)
        probe[threads] = settings.sb3_probe_steps / (time.perf_counter() - start)
    torch.set_num_threads(max(probe, key=probe.get))

    start = time.perf_counter()
    model = _sb3_model(settings, seed)
    setup_s = time.perf_counter() - start
    block = settings.sb3_steps // settings.sb3_blocks
    times = []
    for _ in range(settings.sb3_blocks):
        start = time.perf_counter()
        model.learn(total_timesteps=block, reset_num_timesteps=False)
        times.append(time.perf_counter() - start)
    median_s = statistics.median(times)

    # The env alone, uniformly random actions, for scale.
    rng = np.random.default_rng(seed)
    env = _sb3_env()
    env.reset(seed=seed)
    env_only_steps = 5_000
    start = time.perf_counter()
    for _ in range(env_only_steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        if terminated or truncated:
            env.reset()
    env_only_s = time.perf_counter() - start
    return {
        "algorithm": "stable_baselines3.DQN('MlpPolicy')",
        "env": _sb3_env_name(),
        "observation_size": int(env.observation_space.shape[0]),
        "learning_starts": settings.sb3_learning_starts,
        "batch_size": model.batch_size,
        "train_freq": model.train_freq.frequency,
        "gradient_steps": model.gradient_steps,
        "samples_per_env_step": model.batch_size
        * model.gradient_steps
        / model.train_freq.frequency,
        "net_arch": list(model.policy.net_arch),
        "torch_threads": torch.get_num_threads(),
        "thread_probe": {str(t): v for t, v in probe.items()},  # threads -> steps/s
        "probe_steps": settings.sb3_probe_steps,
        "setup_and_warmup_s": setup_s,
        "timed_steps": block * settings.sb3_blocks,
        "block_steps": block,
        "repeat_s": times,
        "median_s": median_s,
        "env_steps_per_s": block / median_s,
        "num_timesteps": int(model.num_timesteps),
        "numpy_env_only_steps_per_s": env_only_steps / env_only_s,
    }


# ---------------------------------------------------------------------- comparison


def compute_ratios(rows: list[dict[str, Any]], sb3: dict[str, Any] | None) -> list[dict[str, Any]]:
    if sb3 is None:
        return []
    return [
        {
            "num_envs": r["num_envs"],
            "num_agents": r["num_agents"],
            "seeds": r["seeds"],
            "env_steps_ratio": r["env_steps_per_s"] / sb3["env_steps_per_s"],
            "agent_steps_ratio": r["agent_steps_per_s"] / sb3["env_steps_per_s"],
        }
        for r in rows
    ]


def check_targets(rows: list[dict[str, Any]], sb3: dict[str, Any] | None) -> list[dict[str, Any]]:
    """jaxgen env-steps/s >= TARGET_RATIO x SB3's: default config, best single seed, S seeds."""
    single = [r for r in rows if not r["vmapped_seeds"]]
    default = [
        r for r in single if (r["num_envs"], r["num_agents"]) == tuple(DEFAULT_CONFIG.values())
    ]
    picks = [
        (f"default B={DEFAULT_CONFIG['num_envs']}, n=1", default[0] if default else None),
        ("best single-seed", max(single, key=lambda r: r["env_steps_per_s"], default=None)),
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


def print_results(
    console: Console,
    rows: list[dict[str, Any]],
    sb3: dict[str, Any] | None,
    ratios: list[dict[str, Any]],
    checks: list[dict[str, Any]],
    profile: dict[str, Any] | None,
) -> None:
    ratio_of = {(r["num_envs"], r["num_agents"], r["seeds"]): r for r in ratios}

    def ratio(r: dict[str, Any], field: str) -> str:
        found = ratio_of.get((r["num_envs"], r["num_agents"], r["seeds"]))
        return "-" if found is None else f"{found[field]:.1f}x"

    columns = ("B", "n", "S", "env-steps/s", "agent-steps/s", "upd/s", "/SB3 env", "/SB3 agent")
    print_table(
        console,
        "DDQN training, 10x10 (S seeds; /SB3: jaxgen over SB3 env-steps/s)",
        columns,
        (
            (
                r["num_envs"],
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
    recompiled = [r for r in rows if r["recompile_check"]["recompiled"]]
    if recompiled:
        console.print(
            f"[bold red]Recompile check FAILED: a new seed recompiled for {len(recompiled)} "
            "config(s) (see recompile_check in the JSON).",
            soft_wrap=True,
        )
    else:
        sizes = sorted(
            {
                (r["recompile_check"]["init_cache_size"], r["recompile_check"]["chunk_cache_size"])
                for r in rows
            },
            key=str,
        )
        console.print(
            f"Recompile check passed for all {len(rows)} configs: init and chunk called on a new "
            "seed's key / RunnerState compiled nothing (0 XLA compilations); executables held "
            f"(init, chunk): {', '.join(map(str, sizes))}.",
            soft_wrap=True,
        )
    if sb3 is not None:
        defaults = [
            r for r in rows if (r["num_envs"], r["num_agents"]) == tuple(DEFAULT_CONFIG.values())
        ]
        reference = (defaults or rows)[0]
        probes = ", ".join(f"{t} threads {si(v)}" for t, v in sb3["thread_probe"].items())
        console.print(
            f"Peer: SB3 DQN (torch CPU, {sb3['torch_threads']} thread(s); probe: {probes} "
            f"steps/s) on {sb3['env']} (obs {sb3['observation_size']} floats): "
            f"[bold]{si(sb3['env_steps_per_s'])} env-steps/s[/bold], median of "
            f"{len(sb3['repeat_s'])} x {sb3['block_steps']} steps after learning_starts="
            f"{sb3['learning_starts']} (batch {sb3['batch_size']} every {sb3['train_freq']} "
            f"steps = {sb3['samples_per_env_step']:g} samples/env step; jaxgen default: "
            f"{reference['samples_per_env_step']:g} at B={reference['num_envs']}). The env "
            f"alone: {si(sb3['numpy_env_only_steps_per_s'])} steps/s.",
            soft_wrap=True,
        )
    console.print(f"Target: jaxgen training env-steps/s >= {TARGET_RATIO:.0f}x SB3:")
    for c in checks:
        colour = {"MET": "green", "NOT MET": "bold red"}.get(c["status"], "yellow")
        where = (
            "config not in this run"
            if c["num_envs"] is None
            else f"B={c['num_envs']}, n={c['num_agents']}, S={c['seeds']}"
        )
        if c["value"] is None:
            console.print(f"  {c['which']} ({where}): [{colour}]{c['status']}[/{colour}]")
            continue
        measured = f"{si(c['jaxgen_env_steps_per_s'])} / {si(c['sb3_env_steps_per_s'])} = {c['value']:.1f}x"
        console.print(
            f"  {c['which']} ({where}): [{colour}]{c['status']}[/{colour}] ({measured})",
            soft_wrap=True,
        )
    if profile is not None:
        print_table(
            console,
            f"One chunk (fastest call), B={profile['num_envs']} n={profile['num_agents']}: "
            f"{profile['chunk_s']:.2f} s for {profile['env_steps_per_chunk']} env steps",
            ("part", "s/chunk", "share", "how"),
            (
                (c["part"], f"{c['per_chunk_s']:.3f}", f"{100 * c['share']:.0f}%", c["how"])
                for c in profile["components"]
            ),
            numeric=("s/chunk", "share"),
        )


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="B=16, n=1, 1 timed chunk, SB3 1,000 steps"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=RESULTS_DIR / "train_throughput.json",
        help="JSON results file (written atomically)",
    )
    parser.add_argument("--repeats", type=int, default=None, help="timed chunks per config")
    parser.add_argument("--sb3-steps", type=int, default=None, help="timed SB3 steps")
    parser.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 peer")
    parser.add_argument(
        "--sb3-env",
        choices=("adapter", "numpy"),
        default="adapter",
        help="SB3 trains on jaxgen's Gymnasium adapter (same env) or the plain NumPy env",
    )
    parser.add_argument("--no-profile", action="store_true", help="skip the chunk profile")
    parser.add_argument(
        "--chunk-iterations",
        type=int,
        default=None,
        help="override DQNConfig.chunk_iterations (development only; not the benchmark)",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    SB3_ENV["kind"] = args.sb3_env
    settings = QUICK if args.quick else FULL
    overrides: dict[str, Any] = {}
    if args.repeats is not None:
        overrides["repeats"] = args.repeats
    if args.sb3_steps is not None:
        overrides["sb3_steps"] = args.sb3_steps
    if args.no_profile:
        overrides["profile"] = False
    if args.chunk_iterations is not None:
        overrides["chunk_iterations"] = args.chunk_iterations
    settings = dataclasses.replace(settings, **overrides)
    if settings.repeats < 1 or settings.sb3_steps < settings.sb3_blocks:
        raise SystemExit(
            f"need --repeats >= 1 and --sb3-steps >= {settings.sb3_blocks}, got "
            f"{settings.repeats} and {settings.sb3_steps}"
        )
    console = Console()
    start = time.perf_counter()
    load_start = os.getloadavg()  # the machine may be shared: context for the numbers

    skipped = "not measured: --no-sb3 given" if args.no_sb3 else sb3_unavailable()
    sb3 = None
    if skipped is None:
        with console.status("SB3 DQN peer"):
            sb3 = measure_sb3(settings)
    else:
        console.print(f"[yellow]SB3 peer {escape(skipped)}: the ratios and target checks are not measured.",
                      soft_wrap=True)  # fmt: skip
    rows, profile = run_jaxgen(settings, console)
    ratios = compute_ratios(rows, sb3)
    checks = check_targets(rows, sb3)
    wall = time.perf_counter() - start
    print_results(console, rows, sb3, ratios, checks, profile)
    packages = ("flax", "optax", "numpy", "rich", "torch", "stable-baselines3", "gymnasium")
    result = {
        "benchmark": "train_throughput",
        "mode": "quick" if args.quick else "full",
        "sb3_included": sb3 is not None,
        "sb3_skipped_reason": skipped,
        "settings": dataclasses.asdict(settings),
        "wall_s": wall,
        "load_average_1_5_15min": {"start": list(load_start), "end": list(os.getloadavg())},
        "metadata": machine_metadata(packages),
        "rows": rows,
        "sb3": sb3,
        "ratios": ratios,
        "targets": checks,
        "profile": profile,
    }
    path = write_json_atomic(args.out, result)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    console.print(
        f"Total {wall:.0f} s (load average now {load}). Results written to {path}", soft_wrap=True
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
