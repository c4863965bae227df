"""``jaxgen train``: the Double DQN (optionally with GA waypoints), checkpointed, interruptible
(SIGINT / SIGTERM save at the next chunk and exit 130) and resumable bit-identically."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

from jaxgen._io import git_provenance
from jaxgen._version import __version__
from jaxgen.cli._common import (
    HelpFormatter,
    UsageError,
    base_config,
    check_common,
    check_seeds,
    config_args,
    env_of_args,
    host_variables,
    make_console,
    mesh_of,
    out_folder,
    override_args,
    positive,
    prepare_out,
    say_interrupted,
    start_hosts,
    study_args,
)


def add_commands(commands: Any) -> None:
    """The parser of train (longer than 60 lines: one flat block of argparse declarations)."""
    fmt = HelpFormatter

    train = commands.add_parser(
        "train",
        help="train the Double DQN (optionally with GA waypoints) and save the policies",
        description="Train the shared Double DQN for n agents on random maps of the training"
        " stream (--waypoints ga: first the GA's W* per seed, then GA+DDQN) and write"
        " policy-seed<S>.msgpack and training.json into --out. Progress is checkpointed every"
        " --checkpoint-every seconds; Ctrl-C (or SIGTERM) saves at the next chunk and exits 130,"
        " and --resume continues bit-identically. The budget is rounded to whole chunks (said"
        " at the start).",
        formatter_class=fmt,
    )
    study_args(train, maps=False, env_defaults=False, one_agent_count=True)
    config_args(train)
    train.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="training seeds (default 0)"
    )
    train.add_argument(
        "--train-steps",
        type=int,
        default=None,
        help="env steps per seed (dqn.total_env_steps, default 1000000), rounded to the warm-up"
        " plus whole chunks",
    )
    train.add_argument(
        "--num-envs", type=int, default=None, help="parallel training envs B (default 256)"
    )
    train.add_argument(
        "--waypoints", choices=("none", "ga"), default=None,
        help="none (the default): DDQN; ga: GA+DDQN",
    )  # fmt: skip
    train.add_argument(
        "--observation",
        default=None,
        metavar="OBS",
        help="what the Q-network reads: grid (the paper's state, the whole knowledge map),"
        " window, hints, target (per move towards greedy's target cell), split (towards"
        " greedy_split's), or a sum such as"
        " grid+hints (default: that of Table 1's + rows, chosen on validation maps)",
    )
    train.add_argument(
        "--planner-bias",
        type=float,
        default=None,
        metavar="K",
        help="weight of the planner cost in the action choice (DQNConfig.planner_bias; needs"
        " target or hints in --observation; default: that of the + rows with their"
        " observation, else 0: off)",
    )
    train.add_argument(
        "--train-every",
        type=int,
        default=None,
        metavar="N",
        help="env steps of all envs between minibatch updates (DQNConfig.train_every;"
        " default: that of the + rows)",
    )
    train.add_argument(
        "--unstick-prob",
        type=float,
        default=None,
        metavar="P",
        help="the saved policy's unstick rule: a random allowed move with probability P when the"
        " agent is blocked or shuttling next to another agent (DQNConfig.unstick_prob;"
        " evaluation only; default: that of the + rows)",
    )
    train.add_argument("--resume", action="store_true", help="resume from --out's checkpoints")
    train.add_argument(
        "--checkpoint-every",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="save a checkpoint after the first chunk that ends this long after the last one",
    )
    train.add_argument(
        "--keep-checkpoints",
        action="store_true",
        help="keep --out/checkpoints when the run completes (default: deleted; the policies stay)",
    )
    train.add_argument(
        "--devices", type=int, default=None, help="split the seeds over this many devices"
    )
    train.set_defaults(handler=run_train)


# ------------------------------------------------------------------------------------ train


def run_train(args: argparse.Namespace) -> int:
    run = _train_config(args)
    n = run.num_agents
    hosts = start_hosts("train")  # before any other JAX call

    import jax

    from jaxgen.distributed import is_main_process
    from jaxgen.dqn import StopRequest, TrainingInterrupted
    from jaxgen.env import EnvParams

    dqn = run.dqn.with_env_steps(run.dqn.total_env_steps)
    if hosts and args.devices is None:  # several hosts: split the seeds over all devices
        args.devices = _all_devices(jax.device_count(), len(run.seeds))
    mesh = mesh_of(args, len(args.seeds))
    main = is_main_process()  # process 0 prepares the folder and writes the results
    out = out_folder(args, "train", f"n{n}-seed{args.seeds[0]}")
    console = make_console()
    # Ctrl-C / SIGTERM set a flag that the loop reads at chunk boundaries (see jaxgen._signals),
    # from here on: a signal while the folder is prepared, the checkpoint restored or the step
    # compiled stops the run at its first chunk boundary. Before this line (the interpreter's
    # start and the imports, ~2-5 s) the default handlers apply and nothing has been written.
    # Several hosts would each see their own signal and disagree on when to stop, so a multi-host
    # run keeps the default handlers.
    stop = StopRequest("saving at the next chunk boundary")
    try:
        with contextlib.nullcontext() if hosts else stop:
            resumed = _prepare_folder(args, out, main, hosts)
            if main:
                _say_start(console, args.train_steps, dqn, resumed, None if hosts else out)
            params = EnvParams(obstacle_density=float(run.env.density), max_steps=100)
            started = time.perf_counter()
            extra: dict[str, Any] = {}
            training_options = dict(
                checkpoint_dir=out / "checkpoints", resume=args.resume,
                progress=not args.no_progress and main, mesh=mesh,
                checkpoint_interval_s=args.checkpoint_every, should_stop=None if hosts else stop,
            )  # fmt: skip
            trained = _train(run, dqn, params, extra, training_options)
    except TrainingInterrupted as err:
        say_interrupted(err, args, out)
        return 130
    if not main:
        return 0  # every process holds the same result; process 0 writes it
    summary = _write(run, args, out, dqn, *trained, extra, started)
    console.print(
        f"trained {len(args.seeds)} seed(s), {summary['env_steps_per_seed']:,} env steps each,"
        f" {summary['env_steps_per_s']:,.0f} env-steps/s -> {out}",
        soft_wrap=True,
    )
    return 0


def _train_config(args: argparse.Namespace) -> Any:
    """The ``TrainConfig`` of the options: ``--config FILE``'s (a ``training.json``) or the
    defaults, then the named options, then ``--set``; the options' values are written back into
    ``args`` for the rest of the command."""
    from jaxgen.experiments import TrainConfig

    base = base_config(args, TrainConfig, TrainConfig.from_dict)
    (n,) = _check_train_args(args)
    try:
        run = dataclasses.replace(
            base, num_agents=n, seeds=tuple(args.seeds) if args.seeds else base.seeds,
            waypoints=args.waypoints or base.waypoints, dqn=_dqn_options(base.dqn, args),
            env=env_of_args(base.env, args),
        )  # fmt: skip
    except ValueError as err:
        raise UsageError(
            f"--num-envs/--train-steps/--observation/--planner-bias/--train-every/--unstick-prob:"
            f" {err}"
        ) from None
    run = override_args(run, args)
    args.seeds, args.train_steps = list(run.seeds), run.dqn.total_env_steps
    return run


def _dqn_options(dqn: Any, args: argparse.Namespace) -> Any:
    """``dqn`` with the named options: ``--observation`` (Table 1's + rows' fields for it, see
    ``ReproduceConfig.variant_fields``: a planner bias is kept only with the + rows' observation,
    and an observation with the paper's grid state also takes the paper rows' ``paper_dqn``),
    ``--planner-bias``, ``--train-every``, ``--unstick-prob``, ``--num-envs`` (the reset pool
    as large) and ``--train-steps``."""
    from jaxgen.env import observation_parts
    from jaxgen.experiments import ReproduceConfig

    fields: dict[str, Any] = {}
    if args.observation is not None:
        study = ReproduceConfig()
        fields = study.variant_fields(args.observation)
        if "grid" in observation_parts(fields["observation"]):  # the paper rows' encoder and rate
            fields.update(dict(study.paper_dqn))
        fields.setdefault("planner_bias", 0.0)
    for name in ("planner_bias", "train_every", "unstick_prob"):
        if getattr(args, name) is not None:
            fields[name] = getattr(args, name)
    if args.num_envs is not None:
        fields.update(num_envs=args.num_envs, pool_size=max(args.num_envs, 8))
    if args.train_steps is not None:
        fields["total_env_steps"] = args.train_steps
    return dataclasses.replace(dqn, **fields)


def _check_train_args(args: argparse.Namespace) -> tuple[int, ...]:
    agents = check_common(args)
    check_seeds(args.seeds)
    positive("--train-steps", args.train_steps)
    positive("--num-envs", args.num_envs)
    if not (args.checkpoint_every > 0 and math.isfinite(args.checkpoint_every)):
        raise UsageError(
            f"--checkpoint-every must be a number of seconds > 0, got {args.checkpoint_every}"
        )
    if args.resume and not args.out:
        raise UsageError("--resume needs --out (the folder of the run to continue)")
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    if host_variables() and not args.out:
        raise UsageError("a multi-host run needs --out (one folder that every host sees)")
    return agents


def _prepare_folder(args: argparse.Namespace, out: Path, main: bool, hosts: bool) -> int | None:
    """Checks ``--resume`` (returns the chunks of its checkpoint) or prepares ``--out`` on
    process 0; with several hosts every process learns whether that worked (and waits)."""
    from jaxgen.dqn import latest_checkpoint

    checkpoints = out / "checkpoints"
    if args.resume:
        resumed = latest_checkpoint(checkpoints)
        if resumed is None:
            raise UsageError(
                f"--resume: nothing to resume in {out} (no checkpoint in {checkpoints}; a completed"
                " run keeps none unless --keep-checkpoints)"
            )
        return resumed
    problem = None
    if main:
        try:
            prepare_out(out, args.force)
            if args.force:  # --force replaces what an earlier train wrote (and only that)
                shutil.rmtree(checkpoints, ignore_errors=True)
        except UsageError as err:
            problem = err
    if hosts:
        import numpy as np
        from jax.experimental import multihost_utils

        ready = multihost_utils.broadcast_one_to_all(np.int32(problem is None))
        if problem is None and not int(ready):
            problem = UsageError(f"--out {out}: process 0 could not prepare it (see its error)")
    if problem is not None:
        raise problem
    return None


def _write(run, args, out, dqn, result, waypoints, env, extra, started) -> dict[str, Any]:
    """The policy files and training.json; deletes the checkpoints unless --keep-checkpoints."""
    import jax

    from jaxgen._io import atomic_write_text
    from jaxgen.dqn import save_policy

    seeds, n = run.seeds, run.num_agents
    method = "ddqn" if waypoints is None else "ga_ddqn"
    files = []
    for i, seed in enumerate(seeds):
        one = jax.tree.map(lambda x, i=i: x[i], result.params)
        meta = {"method": method}
        if waypoints is not None:
            meta["waypoints"] = waypoints[i].tolist()
        files.append(save_policy(out / f"policy-seed{seed}.msgpack", one, dqn, env, seed, meta))
    summary = {
        "command": "train",
        # which code made it (the seeds are below): the version and, from a checkout, the commit
        "jaxgen_version": __version__,
        **git_provenance(),
        "method": method,
        "num_agents": n,
        "seeds": list(seeds),
        "config": run.to_dict(),  # the whole tree: `jaxgen train --config training.json` reruns it
        "dqn_config": dqn.to_dict(),  # the network and budget as trained (rounded to chunks)
        "env_steps_per_seed": result.env_steps,
        "requested_env_steps_per_seed": args.train_steps,
        "resumed_from_env_steps": None
        if result.resumed_from is None
        else dqn.warmup_env_steps + result.resumed_from * dqn.chunk_env_steps,
        "compile_s": result.compile_s,
        "run_s": result.run_s,
        # this call's steps only: a resumed run did not train the restored ones
        "env_steps_per_s": result.env_steps_this_run * len(seeds) / max(result.run_s, 1e-9),
        "final_train_coverage": [float(x) for x in result.metrics["episode_coverage"][-1]],
        "policies": [f.name for f in files],
        "wall_time_s": time.perf_counter() - started,
        **extra,
    }
    atomic_write_text(out / "training.json", json.dumps(summary, indent=1) + "\n")
    if not args.keep_checkpoints:
        shutil.rmtree(out / "checkpoints", ignore_errors=True)  # the policies hold the result
    return summary


def _train(run, dqn, params, extra, options) -> tuple[Any, Any, Any]:
    """DDQN (``--waypoints none``) or the GA stage then GA+DDQN: (TrainResult, W* or None, env)."""
    from jaxgen.dqn import run_training
    from jaxgen.experiments import (
        ReproduceConfig,
        controllers,
        follower,
        rollout_fitness,
        run_ga_stage,
        run_hybrid,
        waypoints_for,
    )

    n, seeds, grid = run.num_agents, run.seeds, run.env
    if run.waypoints == "none":
        env, _, _ = controllers(grid.height, grid.width, n, grid.knowledge)
        result = run_training(env, dqn, seeds, env_params=params, tag={"method": "ddqn"}, **options)
        return result, None, env
    study = ReproduceConfig(num_agents=(n,), env=run.env, ga=run.ga)
    k = waypoints_for(n, grid.height, grid.width)
    env, _ = follower(grid.height, grid.width, n, k, grid.knowledge)
    ga_config = study.ga_config(n)
    family = run.env.map_family
    fitness = rollout_fitness(env, ga_config, seeds[0], family)
    seed_maps = family.seed_training_maps(seeds, ga_config.num_maps)  # each seed its own maps
    stage = run_ga_stage(fitness, ga_config, seeds, n, seed_maps=seed_maps)
    hybrid = run_hybrid(
        env, ga_config, dqn, fitness, seeds, env_params=params, ga_stage=stage, **options
    )
    extra["ga"] = stage.to_dict()
    return hybrid.training, stage.best, env


def _all_devices(devices: int, seeds: int) -> int:
    """A multi-host run's device count: the seeds must split evenly over all of them."""
    if seeds % devices:
        raise UsageError(
            f"a multi-host run splits --seeds over all {devices} devices of its hosts;"
            f" give a multiple of {devices} seeds (got {seeds})"
        )
    return devices


def _say_start(console: Any, requested: int, dqn: Any, resumed: int | None, out: Any) -> None:
    """The budget's rounding (if any), where a resumed run starts, and (``out``, one host) where
    the run goes and that Ctrl-C saves."""
    _say_budget(console, requested, dqn)
    if resumed is not None:
        steps = dqn.warmup_env_steps + resumed * dqn.chunk_env_steps
        console.print(
            f"resuming from {steps:,} env steps per seed (chunk {resumed} of {dqn.num_chunks})"
        )
    if out is not None:
        console.print(f"training -> {out} (Ctrl-C: save at the next chunk boundary and stop)")


def _say_budget(console: Any, requested: int, dqn: Any) -> None:
    """Says how ``--train-steps`` was rounded to the warm-up plus whole chunks (if it was)."""
    if dqn.env_steps == requested:
        return
    console.print(
        f"--train-steps {requested:,} rounded to {dqn.env_steps:,} env steps per seed: warm-up"
        f" {dqn.warmup_env_steps:,} + {dqn.num_chunks} chunk(s) of {dqn.chunk_env_steps:,}"
        f" (a chunk is {dqn.chunk_iterations} iterations x {dqn.train_every} steps x"
        f" {dqn.num_envs} envs)",
        soft_wrap=True,
    )
