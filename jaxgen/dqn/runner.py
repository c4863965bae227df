"""Host-side training runner: jitted chunks, rich progress, orbax checkpoints, exact resume.

``run_training`` trains S seeds at once (``vmap`` over seeds of the pure trainer), chunk by
chunk. After every ``checkpoint_every`` chunks, or once ``checkpoint_interval_s`` seconds have
passed since the last save, it saves the whole carry (networks, optimiser, replay buffer, envs,
keys) with orbax — written to a temporary folder and renamed, keeping the last ``keep`` — so a
run killed at any point and resumed from its last checkpoint ends with exactly the parameters of
an uninterrupted run with the same seeds. ``should_stop`` (e.g. ``jaxgen._signals.StopRequest``
on Ctrl-C) is read at every chunk boundary: the run saves and raises ``TrainingInterrupted``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._signals import TrainingInterrupted
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.distributed import per_device, to_host
from jaxgen.dqn.config import DQNConfig
from jaxgen.dqn.train import ChunkMetrics, RunnerState, make_train
from jaxgen.env import EnvParams, GridCoverage
from jaxgen.keys import train_key

METRIC_NAMES = tuple(f.name for f in dataclasses.fields(ChunkMetrics))


class TrainingDiverged(RuntimeError):
    """A chunk produced a non-finite loss or gradient; the last good checkpoint was kept."""


@dataclasses.dataclass
class TrainResult:
    """What a run produced. Arrays have a leading seed axis S."""

    params: Any
    metrics: dict[str, np.ndarray]  # name -> (chunks, S)
    seeds: tuple[int, ...]
    config: DQNConfig
    chunks_done: int
    compile_s: float
    run_s: float
    env_steps: int  # per seed
    resumed_from: int | None
    # (chunks done, env steps per seed, training seconds so far, params) every snapshot_every chunks
    snapshots: list = dataclasses.field(default_factory=list)
    env_steps_this_run: int = 0  # per seed, trained by this call (less than env_steps on resume)


def _checkpoint_manager(directory: Path, keep: int):
    import orbax.checkpoint as ocp

    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=True, enable_async_checkpointing=False
    )
    return ocp.CheckpointManager(directory.resolve(), options=options)


def _meta(config: DQNConfig, seeds: Sequence[int], env: GridCoverage, extra: dict) -> dict:
    from jaxgen.dqn.policy import env_spec

    return {
        "config": config.to_dict(),
        "seeds": list(seeds),
        "env": env_spec(env),
        "jaxgen_version": jaxgen_version,
        **extra,
    }


def run_training(
    env: GridCoverage,
    config: DQNConfig,
    seeds: Sequence[int] = (0,),
    *,
    env_params: EnvParams | None = None,
    waypoints: jax.Array | None = None,
    checkpoint_dir: str | Path | None = None,
    resume: bool = False,
    checkpoint_every: int = 10,
    keep: int = 3,
    progress: bool = True,
    stop_after_chunks: int | None = None,
    on_chunk: Callable[[int, dict[str, np.ndarray]], None] | None = None,
    tag: dict | None = None,
    time_budget_s: float | None = None,
    snapshot_every: int | None = None,
    mesh: Any = None,
    checkpoint_interval_s: float | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrainResult:
    """Trains ``len(seeds)`` seeds in one vmapped run.

    (Longer than 60 lines: the argument checks and the hand-off between its pieces: the
    compiled programs ``_Programs``, ``_start`` (restore or init) and the chunk loop ``_Loop``.)

    Args:
      env, config, env_params: as for ``make_train``.
      waypoints: None, int32[k, 2] placed in every episode of every seed, or int32[S, k, 2],
        one plan per seed (the hybrid: seed s trains with its own GA's W*).
      seeds: training seeds; seed s trains from ``jaxgen.keys.train_key(s)``.
      checkpoint_dir: where orbax checkpoints go (None: no checkpoints).
      resume: continue from the latest checkpoint in ``checkpoint_dir``; its config, seeds and env
        must match. Without ``resume`` an existing checkpoint is an error, never overwritten.
      checkpoint_every: chunks between checkpoints (the last chunk is always saved).
      checkpoint_interval_s: also save after the first chunk that ends this many seconds after
        the last save (or the start); None: by chunk count only.
      should_stop: read before the first chunk and after every chunk; when it returns True the
        run saves a checkpoint (if ``checkpoint_dir``) and raises ``TrainingInterrupted``.
      keep: checkpoints kept.
      progress: show a rich progress bar.
      stop_after_chunks: stop (as if killed) after this many chunks in total; for tests.
      on_chunk: called with (chunk index, that chunk's metrics) after every chunk.
      tag: extra metadata saved with checkpoints (e.g. the method name).
      time_budget_s: stop after the first chunk that ends past this many seconds of training
        (compilation excluded); the result says how many chunks ran.
      snapshot_every: keep a host copy of the parameters every this many chunks (learning
        curves); the time spent copying is not counted as training time.
      mesh: a ``jaxgen.distributed.make_mesh`` mesh: the seeds axis of the whole training state
        is split across its devices (``len(seeds)`` must be a multiple of the device count);
        each seed's numbers are the same as on one device.

    Raises:
      ValueError: bad arguments, or an incompatible / corrupted checkpoint.
      TrainingDiverged: a non-finite loss; names the chunk and env steps.
      TrainingInterrupted: ``should_stop`` asked to stop; the progress is saved.
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    if checkpoint_every < 1 or keep < 1:
        raise ValueError(f"checkpoint_every and keep must be >= 1, got {checkpoint_every}, {keep}")
    if checkpoint_interval_s is not None and not checkpoint_interval_s > 0:
        raise ValueError(f"checkpoint_interval_s must be > 0 or None, got {checkpoint_interval_s}")
    programs = _Programs(env, config, env_params, waypoints, len(seeds), mesh)
    meta = _meta(config, seeds, env, {**(tag or {}), "waypoints": programs.plan})
    keys = jnp.stack([train_key(s) for s in seeds])
    started = time.perf_counter()
    manager = None if checkpoint_dir is None else _checkpoint_manager(Path(checkpoint_dir), keep)
    runner, history, resumed_from = _start(programs, keys, manager, resume, meta, checkpoint_dir)
    if mesh is not None:
        from jaxgen.distributed import check_divisible, shard_leading

        check_divisible(len(seeds), mesh, "len(seeds)")
        runner = shard_leading(runner, mesh)
        programs.shard_waypoints(mesh)
    jax.block_until_ready(runner)
    compile_s = time.perf_counter() - started
    loop = _Loop(programs, config, manager, meta, history, len(seeds), checkpoint_dir)
    start = resumed_from or 0
    total = (
        config.num_chunks
        if stop_after_chunks is None
        else min(config.num_chunks, stop_after_chunks)
    )
    if should_stop is not None and should_stop():  # e.g. Ctrl-C during compilation
        loop.stop_here(runner, start)
    options = dict(checkpoint_every=checkpoint_every, checkpoint_interval_s=checkpoint_interval_s,
                   snapshot_every=snapshot_every, on_chunk=on_chunk, should_stop=should_stop,
                   time_budget_s=time_budget_s)  # fmt: skip
    with _progress(progress) as bar:
        runner, total = loop.run(runner, start, total, bar, **options)
    if (
        manager is not None
        and total > start
        and total % checkpoint_every
        and total < config.num_chunks
    ):
        _save(manager, total, runner, history, meta)  # a stopped run keeps its progress
    params = runner.params
    if not all(x.is_fully_addressable for x in jax.tree.leaves(params)):
        params = jax.device_put(to_host(params))  # several hosts: each process gets all seeds
    return TrainResult(
        params=params,
        metrics={k: np.stack(v) if v else np.zeros((0, len(seeds))) for k, v in history.items()},
        seeds=seeds,
        config=config,
        chunks_done=total,
        compile_s=compile_s,
        run_s=loop.trained_s(),
        env_steps=config.warmup_env_steps + total * config.chunk_env_steps,
        resumed_from=resumed_from,
        snapshots=loop.snapshots,
        env_steps_this_run=(total - start) * config.chunk_env_steps
        + (config.warmup_env_steps if resumed_from is None else 0),
    )


class _Programs:
    """The jitted, seed-vmapped ``init`` and ``chunk`` of ``make_train``.

    With one plan per seed (the hybrid's per-seed W*, int32[S, k, 2]) the plan is a traced
    argument, so all seeds still share one compiled init and one compiled chunk.
    """

    def __init__(self, env, config, env_params, waypoints, num_seeds: int, mesh) -> None:
        self.per_seed = waypoints is not None and np.ndim(waypoints) == 3
        if not self.per_seed:
            trainer = make_train(env, config, env_params, waypoints)
            self._init = jax.jit(jax.vmap(trainer.init))
            self._chunk = jax.jit(_split(jax.vmap(trainer.chunk), mesh, 1), donate_argnums=0)
            self.plan = None if waypoints is None else np.asarray(waypoints).tolist()
            return
        waypoints = jnp.asarray(waypoints, jnp.int32)
        if waypoints.shape[0] != num_seeds or waypoints.shape[1:] != (env.num_waypoints, 2):
            raise ValueError(
                f"per-seed waypoints must have shape ({num_seeds}, {env.num_waypoints}, 2),"
                f" got {tuple(waypoints.shape)}"
            )
        make_train(env, config, env_params, waypoints[0])  # validates config and env_params

        def init_one(key, wp):
            return make_train(env, config, env_params, wp).init(key)

        def chunk_one(runner, wp):
            return make_train(env, config, env_params, wp).chunk(runner)

        self._init = jax.jit(jax.vmap(init_one))
        self._chunk = jax.jit(_split(jax.vmap(chunk_one), mesh, 2), donate_argnums=0)
        self.waypoints = waypoints
        self.plan = np.asarray(waypoints).tolist()

    def shard_waypoints(self, mesh) -> None:
        if self.per_seed:
            from jaxgen.distributed import shard_leading

            self.waypoints = shard_leading(self.waypoints, mesh)

    def init(self, keys):
        return self._init(keys, self.waypoints) if self.per_seed else self._init(keys)

    def chunk(self, runner):
        return self._chunk(runner, self.waypoints) if self.per_seed else self._chunk(runner)


def _start(programs: _Programs, keys, manager, resume: bool, meta: dict, where):
    """(runner, history, chunks of the checkpoint resumed from or None): a restored checkpoint
    or a fresh init; an existing checkpoint without ``resume`` is an error."""
    history: dict[str, list] = {name: [] for name in METRIC_NAMES}
    latest = None if manager is None else manager.latest_step()
    if latest is not None and not resume:
        raise ValueError(
            f"{where} already holds checkpoints (latest after chunk {latest}); "
            "pass resume=True to continue, or use a fresh folder"
        )
    if latest is not None:
        runner, history = _restore(
            manager, latest, jax.eval_shape(programs.init, keys), meta, where
        )
        if latest > 0:
            return runner, history, latest
    return programs.init(keys), history, latest


class _Loop:
    """The host loop over chunks: metrics, divergence check, snapshots, checkpoints by chunk
    count and by wall time, progress, stop requests and the time budget."""

    def __init__(self, programs, config, manager, meta, history, num_seeds, checkpoint_dir):
        self.programs, self.config, self.manager, self.meta = programs, config, manager, meta
        self.history, self.num_seeds, self.checkpoint_dir = history, num_seeds, checkpoint_dir
        self.snapshots: list = []
        self.started = self.last_save = time.perf_counter()
        self.paused = 0.0

    def trained_s(self) -> float:
        return time.perf_counter() - self.started - self.paused

    def stop_here(self, runner, done: int) -> None:
        """Saves after ``done`` chunks (unless that checkpoint exists) and raises."""
        if self.manager is not None and self.manager.latest_step() != done:
            _save(self.manager, done, runner, self.history, self.meta)
        raise TrainingInterrupted(
            done,
            self.config.warmup_env_steps + done * self.config.chunk_env_steps,
            None if self.checkpoint_dir is None else str(self.checkpoint_dir),
        )

    def run(self, runner, start, total, bar, *, checkpoint_every, checkpoint_interval_s,
            snapshot_every, on_chunk, should_stop, time_budget_s):  # fmt: skip
        """Chunks ``start .. total - 1``; returns (runner, chunks done)."""
        config = self.config
        task = None
        if bar:
            task = bar.add_task("training", total=config.num_chunks, completed=start, sps=0.0,
                                cov=0.0, loss=0.0)  # fmt: skip
        for c in range(start, total):
            t0 = time.perf_counter()
            runner, metrics = self.programs.chunk(runner)
            self._record(c, to_host(metrics))
            if snapshot_every and (c + 1) % snapshot_every == 0:
                self._snapshot(c + 1, runner)
            if on_chunk is not None:
                on_chunk(c, {k: v[-1] for k, v in self.history.items()})
            due = (c + 1) % checkpoint_every == 0 or c + 1 == config.num_chunks
            if checkpoint_interval_s is not None:
                due = due or time.perf_counter() - self.last_save >= checkpoint_interval_s
            if self.manager is not None and due:
                _save(self.manager, c + 1, runner, self.history, self.meta)
                self.last_save = time.perf_counter()
            if bar:
                bar.update(task, advance=1,
                           sps=config.chunk_env_steps * self.num_seeds / (time.perf_counter() - t0),
                           cov=float(np.nanmean(metrics.episode_coverage)),
                           loss=float(np.mean(metrics.loss)))  # fmt: skip
            if should_stop is not None and should_stop() and c + 1 < config.num_chunks:
                self.stop_here(runner, c + 1)
            if time_budget_s is not None and self.trained_s() > time_budget_s:
                return runner, c + 1
        return runner, total

    def _record(self, c: int, metrics) -> None:
        if not np.all(metrics.finite):
            last = self.manager.latest_step() if self.manager else None
            steps = int(np.max(metrics.env_steps))
            raise TrainingDiverged(
                f"non-finite loss or gradient in chunk {c} (env steps up to {steps} per seed); "
                + (f"last good checkpoint after chunk {last} kept" if last else "no checkpoint")
            )
        for name in METRIC_NAMES:
            self.history[name].append(np.asarray(getattr(metrics, name)))

    def _snapshot(self, done: int, runner) -> None:
        """A host copy of the parameters; the time it takes is not training time."""
        t_pause = time.perf_counter()
        env_steps = self.config.warmup_env_steps + done * self.config.chunk_env_steps
        self.snapshots.append((done, env_steps, t_pause - self.started - self.paused,
                               to_host(runner.params)))  # fmt: skip
        self.paused += time.perf_counter() - t_pause


def latest_checkpoint(checkpoint_dir: str | Path) -> int | None:
    """Chunks done by the latest checkpoint in ``checkpoint_dir`` (None: there is none)."""
    directory = Path(checkpoint_dir)
    if not directory.is_dir():
        return None
    import orbax.checkpoint as ocp

    options = ocp.CheckpointManagerOptions(create=False, enable_async_checkpointing=False)
    return ocp.CheckpointManager(directory.resolve(), options=options).latest_step()


def _split(fn: Callable, mesh: Any, num_args: int) -> Callable:
    """With a mesh, each device trains its own seeds (``distributed.per_device``)."""
    return fn if mesh is None else per_device(fn, mesh, split=(True,) * num_args)


def _flat(tree) -> dict[str, Any]:
    """Leaves by position, without the zero-size ones (orbax cannot store those; e.g. no
    waypoints); ``_unflat`` rebuilds them from the abstract state."""
    return {f"leaf{i:05d}": x for i, x in enumerate(jax.tree.leaves(tree)) if np.size(x) > 0}


def _unflat(abstract, flat: dict[str, Any]):
    leaves, treedef = jax.tree.flatten(abstract)
    out = [
        jnp.asarray(flat[f"leaf{i:05d}"]) if np.prod(a.shape) > 0 else jnp.zeros(a.shape, a.dtype)
        for i, a in enumerate(leaves)
    ]
    for a, x in zip(leaves, out, strict=True):
        if a.shape != x.shape or a.dtype != x.dtype:
            raise ValueError(f"array {x.shape} {x.dtype} where {a.shape} {a.dtype} was expected")
    return jax.tree.unflatten(treedef, out)


def _save(manager, step: int, runner: RunnerState, history: dict, meta: dict) -> None:
    import orbax.checkpoint as ocp

    runner = _flat(to_host(runner))

    hist = {k: np.stack(v).tolist() for k, v in history.items() if v}
    manager.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(runner),
            meta=ocp.args.JsonSave({**meta, "chunks_done": step, "history": hist}),
        ),
    )
    manager.wait_until_finished()


def _restore(
    manager, step: int, abstract: RunnerState, meta: dict, where
) -> tuple[RunnerState, dict]:
    import orbax.checkpoint as ocp

    try:
        saved_meta = manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))[
            "meta"
        ]
    except Exception as err:  # orbax raises many types for unreadable files
        raise ValueError(f"checkpoint after chunk {step} in {where} is unreadable: {err}") from None
    for field in ("config", "seeds", "env", "waypoints"):
        if saved_meta.get(field) != json.loads(json.dumps(meta[field])):
            raise ValueError(
                f"checkpoint in {where} is incompatible: its {field} is {saved_meta.get(field)}, "
                f"this run's is {meta[field]}"
            )
    try:
        target = _flat(abstract)
        restored = manager.restore(
            step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target))
        )["state"]
        restored = _unflat(abstract, restored)
    except Exception as err:
        raise ValueError(f"checkpoint after chunk {step} in {where} is corrupted: {err}") from None
    history = {k: [np.asarray(x) for x in saved_meta["history"].get(k, [])] for k in METRIC_NAMES}
    return restored, history


def _progress(enabled: bool):
    """Progress over chunks (env-steps/s, coverage, loss, ETA): a rich bar on a terminal, plain
    lines in a log (``jaxgen._io``)."""
    if not enabled:
        return contextlib.nullcontext()
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from jaxgen._io import progress

    def describe(f: dict) -> str:
        return f"{f['sps']:,.0f} env-steps/s | cov {f['cov']:.3f} | loss {f['loss']:.4f}"

    return progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TextColumn("{task.fields[sps]:>9,.0f} env-steps/s"),
        TextColumn("cov {task.fields[cov]:.3f}"),
        TextColumn("loss {task.fields[loss]:.4f}"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        describe=describe,
        unit=" chunks",
    )
