"""The study commands of the CLI: reproduce, train, evaluate, ga, bench (see ``jaxgen.cli``).

Every handler checks its arguments first and raises ``UsageError`` (exit 2, one line on stderr)
naming the option; only then does it import the heavy modules and start work.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from jaxgen.cli import MAX_SEED, HelpFormatter, UsageError, _fresh_folder, _prepare_out

REPRODUCE_OUTPUTS = (
    "table1.md",
    "table1.csv",
    "results.json",
    "fig3_random_waypoints.png",
    "fig4_ga_waypoints.png",
    "fig5_ga_fitness.png",
    "fig6_coverage_vs_agents.png",
    "coverage_vs_steps.png",
    "hybrid_episode.gif",
)
EVALUATE_METHODS = ("random_walk", "random_waypoints", "greedy", "policy")
BENCHES = (
    "env_throughput",
    "ga_throughput",
    "train_throughput",
    "device_scaling",
    "numpy_peer",
    "suite",
    "heldout_baselines",
    "dqn_learning",
    "core_ceiling",
)


def add_commands(commands: Any, common: Any) -> None:
    fmt = HelpFormatter

    rep = commands.add_parser(
        "reproduce",
        help="the Table 1 / Figures 3-6 study: every method on the held-out maps, n = 1..5",
        description="Run random walk, random waypoints, GA-only, DDQN-only, GA+DDQN, greedy"
        " frontier and the lower bound on the protocol's held-out maps; write table1.md,"
        " table1.csv, results.json and the figures into --out. Defaults: the full study (5 seeds,"
        " 1000 maps); --quick: n = 1, 3, 5, 2 seeds, 100 maps, short training.",
        formatter_class=fmt,
    )
    common(rep)
    rep.add_argument("--quick", action="store_true", help="small first-look version")
    rep.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds")
    rep.add_argument("--train-steps", type=int, default=None, help="env steps per seed at n=1")
    rep.add_argument("--ga-population", type=int, default=None, help="GA population P")
    rep.add_argument("--ga-generations", type=int, default=None, help="GA generations G")
    rep.add_argument("--ga-maps", type=int, default=None, help="GA training maps M")
    rep.add_argument("--num-envs", type=int, default=None, help="parallel training envs B")
    rep.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    rep.add_argument(
        "--keep-checkpoints",
        action="store_true",
        help="keep each training piece's checkpoints in --out/parts (default: deleted once the"
        " piece is stored)",
    )
    rep.add_argument("--no-figures", action="store_true", help="tables and results.json only")
    rep.add_argument(
        "--devices", type=int, default=None, help="split training seeds over this many devices"
    )
    rep.set_defaults(handler=run_reproduce)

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
    common(train, agents_default=1, maps=False)
    train.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds")
    train.add_argument(
        "--train-steps",
        type=int,
        default=1_000_000,
        help="env steps per seed, rounded to the warm-up plus whole chunks",
    )
    train.add_argument("--num-envs", type=int, default=256, help="parallel training envs B")
    train.add_argument(
        "--waypoints", choices=("none", "ga"), default="none", help="none: DDQN; ga: GA+DDQN"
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

    ev = commands.add_parser(
        "evaluate",
        help="evaluate a baseline or a saved policy on the held-out maps",
        description="Evaluate a baseline (--method) or a policy file from `jaxgen train`"
        " (--policy) on the first --maps maps of the protocol's held-out set, with n agents for"
        " T=100 steps; write results.json, results.md and coverage.png into --out. A policy runs"
        " with the agent count and grid it was trained for (--agents must match it).",
        formatter_class=fmt,
    )
    common(ev, agents_default=1)
    ev.add_argument(
        "--method",
        default="greedy",
        help=f"one of {', '.join(EVALUATE_METHODS)} (policy: with --policy)",
    )
    ev.add_argument("--policy", default=None, help="policy file from `jaxgen train`")
    ev.add_argument("--seed", type=int, default=0, help="evaluation seed")
    ev.set_defaults(handler=run_evaluate)

    ga = commands.add_parser(
        "ga", help="run Stage 1 (the GA) and write W*, its fitness history and plots",
        description="Evolve waypoint configurations (k cells) on M training maps under the"
        " rollout fitness alpha * Wc - beta * Wo; write W* per seed and the fitness history to"
        " ga.json and fitness.png in --out.",
        formatter_class=fmt,
    )  # fmt: skip
    common(ga, agents_default=1, maps=False)
    ga.add_argument("--seeds", type=int, nargs="+", default=[0], help="GA seeds (vmapped)")
    ga.add_argument("--population", type=int, default=32, help="population P")
    ga.add_argument("--generations", type=int, default=20, help="generations G")
    ga.add_argument("--ga-maps", type=int, default=8, help="training maps M")
    ga.set_defaults(handler=run_ga)

    bench = commands.add_parser(
        "bench",
        help="run the benchmark suite (bench/suite.py) or single bench/ scripts (source checkout)",
        description="Without names: the whole suite (env, GA, training, device scaling, peers)"
        " -> <out>/<date>.json, <date>.md and a PNG. With names: those scripts only, each"
        " writing into --out. Peers that are not installed are reported as 'not measured'.",
        formatter_class=fmt,
    )
    bench.add_argument("names", nargs="*", default=[], help=f"subset of {', '.join(BENCHES)}")
    bench.add_argument("--quick", action="store_true", help="the small version of each")
    bench.add_argument(
        "--out",
        default=None,
        help="output folder (default: a new results/bench/<date-time>[-quick] folder, git-ignored;"
        " the committed record lives in bench/results/)",
    )
    bench.add_argument("--force", action="store_true", help="write into a non-empty output folder")
    bench.set_defaults(handler=run_bench)


# ------------------------------------------------------------------------------------ checks


def _positive(name: str, value: Any, low: int = 1) -> None:
    if value is not None and value < low:
        raise UsageError(f"{name} must be >= {low}, got {value}")


def _check_common(args: argparse.Namespace) -> tuple[int, ...]:
    agents = args.agents if isinstance(args.agents, list) else [args.agents]
    for n in agents:
        if n < 1:
            raise UsageError(f"--agents must be >= 1, got {n}")
    if len(set(agents)) != len(agents):
        raise UsageError(f"--agents must be distinct, got {agents}")
    _positive("--height", args.height, 2)
    _positive("--width", args.width, 2)
    cells = args.height * args.width
    if max(agents) > cells // 2:
        raise UsageError(
            f"--agents {max(agents)} is too many for a {args.height}x{args.width} grid"
            f" (at most {cells // 2})"
        )
    if not 0.0 <= args.density < 1.0:
        raise UsageError(f"--density must be in [0, 1), got {args.density}")
    _positive("--maps", getattr(args, "maps", None))
    return tuple(agents)


def _check_seeds(seeds: list[int] | None) -> None:
    if seeds is None:
        return
    for s in seeds:
        if not 0 <= s <= MAX_SEED:
            raise UsageError(f"--seeds must be in [0, 2**63 - 1], got {s}")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds must be distinct, got {seeds}")


def _mesh(args: argparse.Namespace, num_seeds: int) -> Any:
    """The mesh of ``--devices`` (None: one device), checked against the seeds."""
    if args.devices is None:
        return None
    import jax

    from jaxgen.distributed import make_mesh

    available = jax.device_count()
    if not 1 <= args.devices <= available:
        raise UsageError(
            f"--devices must be in [1, {available}] (devices JAX sees), got {args.devices}"
        )
    if num_seeds % args.devices:
        raise UsageError(f"--devices {args.devices} must divide the number of seeds ({num_seeds})")
    return make_mesh(args.devices)


def _host_variables() -> list[str]:
    """The ``JAXGEN_*`` multi-host variables that are set."""
    import os

    from jaxgen.distributed import HOST_VARIABLES

    return [name for name in HOST_VARIABLES if os.environ.get(name)]


def _start_hosts(command: str) -> bool:
    """``jax.distributed`` from the ``JAXGEN_*`` variables; True when this is a multi-host run.

    Only ``jaxgen train`` runs on several hosts (its seeds are split over all their devices);
    the other study commands refuse the variables rather than run once per host unawares.
    """
    from jaxgen.distributed import initialize

    if command != "train":
        given = _host_variables()
        if given:
            raise UsageError(
                f"{given[0]} is set, but only `jaxgen train` runs on several hosts;"
                f" unset {', '.join(given)} for `jaxgen {command}`"
            )
        return False
    try:
        return initialize()
    except ValueError as err:
        raise UsageError(str(err)) from None


def _out(args: argparse.Namespace, command: str, tag: str) -> Path:
    out = Path(args.out) if args.out else _fresh_folder(Path("results") / command, tag)
    return out


def _console():
    from rich.console import Console

    return Console()


# ------------------------------------------------------------------------------------ reproduce


def run_reproduce(args: argparse.Namespace) -> int:
    _start_hosts("reproduce")
    from jaxgen.reproduce import ReproduceConfig, quick_config

    base = quick_config() if args.quick else ReproduceConfig()
    if args.agents is None:
        args.agents = list(base.num_agents)
    agents = _check_common(args)
    _check_seeds(args.seeds)
    for name in ("train_steps", "ga_population", "ga_generations", "ga_maps", "num_envs"):
        _positive("--" + name.replace("_", "-"), getattr(args, name))
    if args.ga_generations is not None and args.ga_generations < 1:
        raise UsageError(f"--ga-generations must be >= 1, got {args.ga_generations}")
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    if args.resume and not args.out:
        raise UsageError("--resume needs --out (the folder of the run to continue)")

    import dataclasses

    try:
        ga = base.ga
        if args.ga_population is not None:
            ga = ga.replace(population_size=args.ga_population)
        if args.ga_generations is not None:
            ga = ga.replace(generations=args.ga_generations)
        if args.ga_maps is not None:
            ga = ga.replace(num_maps=args.ga_maps)
        dqn = base.dqn
        if args.num_envs is not None:
            dqn = dataclasses.replace(dqn, num_envs=args.num_envs, pool_size=max(args.num_envs, 8))
        config = dataclasses.replace(
            base,
            num_agents=agents,
            seeds=tuple(args.seeds) if args.seeds else base.seeds,
            num_maps=args.maps or base.num_maps,
            knowledge=args.knowledge,
            height=args.height,
            width=args.width,
            density=args.density,
            ga=ga,
            dqn=dqn,
            train_env_steps=args.train_steps or base.train_env_steps,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None

    mesh = _mesh(args, len(config.seeds))
    tag = ("quick-" if args.quick else "") + f"seed{config.seeds[0]}"
    out = _out(args, "reproduce", tag)
    if args.resume:
        if not (out / "parts" / "config.json").exists():
            raise UsageError(f"--resume: {out} holds no run to continue (no parts/config.json)")
    else:
        if args.force and out.is_dir():
            _clear_reproduce(out)
        _prepare_out(out, args.force)

    from jaxgen._signals import Interrupted, StopRequest
    from jaxgen.reproduce import run_reproduce as study
    from jaxgen.reproduce import summary_key, summary_table, write_outputs

    console = _console()
    console.print(f"[bold]jaxgen reproduce[/] -> {out}")
    started = time.perf_counter()
    try:
        with StopRequest("stopping after the current piece or training chunk") as stop:
            result = study(
                config,
                out,
                resume=args.resume,
                progress=not args.no_progress,
                log=console.print if args.no_progress else None,
                mesh=mesh,
                should_stop=stop,
                keep_checkpoints=args.keep_checkpoints,
            )
    except Interrupted as err:
        _say_interrupted(err, args, out)
        return 130
    except ValueError as err:
        if "another config" in str(err) or "earlier run" in str(err):
            raise UsageError(str(err)) from None
        raise
    with console.status("Writing tables and figures..."):
        write_outputs(result, out, figures=not args.no_figures)
    console.print(summary_table(result))
    console.print(summary_key(result), soft_wrap=True, highlight=False)
    console.print(
        f"wrote {out}/table1.md, table1.csv, results.json"
        + ("" if args.no_figures else " and figures")
        + f" in {time.perf_counter() - started:.0f} s",
        soft_wrap=True,
    )
    return 0


def _clear_reproduce(out: Path) -> None:
    """--force: removes what an earlier reproduce wrote there (and only that)."""
    if (out / "parts").is_dir():
        shutil.rmtree(out / "parts")
    for name in REPRODUCE_OUTPUTS:
        (out / name).unlink(missing_ok=True)


# ------------------------------------------------------------------------------------ train


def run_train(args: argparse.Namespace) -> int:
    (n,) = _check_common(args)
    _check_seeds(args.seeds)
    _positive("--train-steps", args.train_steps)
    _positive("--num-envs", args.num_envs)
    if not (args.checkpoint_every > 0 and math.isfinite(args.checkpoint_every)):
        raise UsageError(
            f"--checkpoint-every must be a number of seconds > 0, got {args.checkpoint_every}"
        )
    if args.resume and not args.out:
        raise UsageError("--resume needs --out (the folder of the run to continue)")
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    if _host_variables() and not args.out:
        raise UsageError("a multi-host run needs --out (one folder that every host sees)")
    hosts = _start_hosts("train")  # before any other JAX call

    import jax

    from jaxgen.distributed import is_main_process
    from jaxgen.dqn import (
        DQNConfig,
        StopRequest,
        TrainingInterrupted,
        latest_checkpoint,
        save_policy,
    )
    from jaxgen.env import EnvParams

    try:
        dqn = DQNConfig(num_envs=args.num_envs, pool_size=max(args.num_envs, 8))
        dqn = dqn.with_env_steps(args.train_steps)
    except ValueError as err:
        raise UsageError(f"--num-envs/--train-steps: {err}") from None
    if hosts and args.devices is None:  # several hosts: split the seeds over all devices
        args.devices = jax.device_count()
        if len(args.seeds) % args.devices:
            raise UsageError(
                f"a multi-host run splits --seeds over all {args.devices} devices of its hosts;"
                f" give a multiple of {args.devices} seeds (got {len(args.seeds)})"
            )
    mesh = _mesh(args, len(args.seeds))
    main = is_main_process()  # process 0 prepares the folder and writes the results
    out = _out(args, "train", f"n{n}-seed{args.seeds[0]}")
    checkpoints = out / "checkpoints"
    resumed = None
    if args.resume:
        resumed = latest_checkpoint(checkpoints)
        if resumed is None:
            raise UsageError(
                f"--resume: nothing to resume in {out} (no checkpoint in {checkpoints}; a completed"
                " run keeps none unless --keep-checkpoints)"
            )
    problem = None
    if not args.resume and main:
        try:
            _prepare_out(out, args.force)
            if args.force:  # --force replaces what an earlier train wrote (and only that)
                shutil.rmtree(checkpoints, ignore_errors=True)
        except UsageError as err:
            problem = err
    if hosts:  # every process learns whether process 0 could prepare the folder (and waits)
        import numpy as np
        from jax.experimental import multihost_utils

        ready = multihost_utils.broadcast_one_to_all(np.int32(problem is None))
        if problem is None and not int(ready):
            problem = UsageError(f"--out {out}: process 0 could not prepare it (see its error)")
    if problem is not None:
        raise problem
    show = not args.no_progress and main
    console = _console()
    if main:
        _say_budget(console, args.train_steps, dqn)
        if resumed is not None:
            steps = dqn.warmup_env_steps + resumed * dqn.chunk_env_steps
            console.print(
                f"resuming from {steps:,} env steps per seed (chunk {resumed} of {dqn.num_chunks})"
            )
    params = EnvParams(obstacle_density=float(args.density), max_steps=100)
    seeds = tuple(args.seeds)
    started = time.perf_counter()
    extra: dict[str, Any] = {}
    # Ctrl-C / SIGTERM set a flag that the loop reads at chunk boundaries (see jaxgen._signals).
    # Several hosts would each see their own signal and disagree on when to stop, so a multi-host
    # run keeps the default handlers.
    stop = StopRequest("saving at the next chunk boundary")
    training_options = dict(
        checkpoint_dir=checkpoints, resume=args.resume, progress=show, mesh=mesh,
        checkpoint_interval_s=args.checkpoint_every, should_stop=None if hosts else stop,
    )  # fmt: skip
    try:
        with contextlib.nullcontext() if hosts else stop:
            result, waypoints, env = _train(args, n, dqn, seeds, params, extra, training_options)
    except TrainingInterrupted as err:
        _say_interrupted(err, args, out)
        return 130
    if not main:
        return 0  # every process holds the same result; process 0 writes it
    files = []
    for i, seed in enumerate(seeds):
        one = jax.tree.map(lambda x, i=i: x[i], result.params)
        meta = {"method": "ddqn" if waypoints is None else "ga_ddqn"}
        if waypoints is not None:
            meta["waypoints"] = waypoints[i].tolist()
        files.append(save_policy(out / f"policy-seed{seed}.msgpack", one, dqn, env, seed, meta))
    summary = {
        "command": "train",
        "method": "ddqn" if waypoints is None else "ga_ddqn",
        "num_agents": n,
        "seeds": list(seeds),
        "config": dqn.to_dict(),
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
    from jaxgen._files import atomic_write_text

    atomic_write_text(out / "training.json", json.dumps(summary, indent=1) + "\n")
    if not args.keep_checkpoints:
        shutil.rmtree(checkpoints, ignore_errors=True)  # the policies above hold the result
    console.print(
        f"trained {len(seeds)} seed(s), {result.env_steps:,} env steps each,"
        f" {summary['env_steps_per_s']:,.0f} env-steps/s -> {out}",
        soft_wrap=True,
    )
    return 0


def _train(args, n, dqn, seeds, params, extra, options) -> tuple[Any, Any, Any]:
    """DDQN (``--waypoints none``) or the GA stage then GA+DDQN: (TrainResult, W* or None, env)."""
    from jaxgen.dqn import run_training
    from jaxgen.pipeline import run_ga_stage, run_hybrid
    from jaxgen.reproduce import ReproduceConfig
    from jaxgen.study import _controllers, _fitness, _follower, waypoints_for

    if args.waypoints == "none":
        env, _, _ = _controllers(args.height, args.width, n, args.knowledge)
        result = run_training(env, dqn, seeds, env_params=params, tag={"method": "ddqn"}, **options)
        return result, None, env
    study = ReproduceConfig(num_agents=(n,), height=args.height, width=args.width,
                            density=args.density, knowledge=args.knowledge)  # fmt: skip
    k = waypoints_for(n, args.height, args.width)
    env, _ = _follower(args.height, args.width, n, k, args.knowledge)
    ga_config = study.ga_config(n)
    fitness = _fitness(env, ga_config, seeds[0], "random", args.height, args.width, params)
    stage = run_ga_stage(fitness, ga_config, seeds, n)
    hybrid = run_hybrid(
        env, ga_config, dqn, fitness, seeds, env_params=params, ga_stage=stage, **options
    )
    extra["ga"] = stage.to_dict()
    return hybrid.training, stage.best, env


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


def _say_interrupted(err: Any, args: argparse.Namespace, out: Path) -> None:
    """One line on stderr: where the run stopped and the exact command that resumes it."""
    argv = [a for a in getattr(args, "argv", None) or sys.argv[1:] if a != "--force"]
    if not args.out:
        argv += ["--out", str(out)]
    if "--resume" not in argv:
        argv.append("--resume")
    if getattr(err, "env_steps", None) is not None:
        saved = f" (saved in {err.checkpoint_dir})" if err.checkpoint_dir else ""
        what = f"interrupted at {err.env_steps:,} env steps per seed{saved}"
    else:
        what = str(err)
    print(f"jaxgen: {what}; resume with: jaxgen {shlex.join(argv)}", file=sys.stderr)


# ------------------------------------------------------------------------------------ evaluate


def run_evaluate(args: argparse.Namespace) -> int:
    _start_hosts("evaluate")
    if args.method not in EVALUATE_METHODS:
        raise UsageError(
            f"--method must be one of {', '.join(EVALUATE_METHODS)}, got {args.method!r}"
        )
    (n,) = _check_common(args)
    if args.method == "policy" and not args.policy:
        raise UsageError("--method policy needs --policy FILE")
    if args.policy and args.method != "policy":
        args.method = "policy"
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed must be in [0, 2**63 - 1], got {args.seed}")
    policy_path = Path(args.policy) if args.policy else None
    if policy_path is not None and not policy_path.is_file():
        raise UsageError(f"--policy {policy_path} is not a file")

    import numpy as np

    from jaxgen.dqn import load_policy
    from jaxgen.env import EnvParams
    from jaxgen.evaluate import evaluate_policy, plot_coverage, write_json, write_markdown
    from jaxgen.study import _controllers, _follower, _load_maps, eval_key, waypoints_for

    waypoints = None
    if policy_path is not None:
        try:
            policy, env, meta = load_policy(policy_path)
        except ValueError as err:
            raise UsageError(f"--policy: {err}") from None
        if (env.height, env.width) != (args.height, args.width):
            raise UsageError(
                f"--policy was trained on {env.height}x{env.width}; pass --height/--width to match"
            )
        if env.num_agents != n:
            raise UsageError(
                f"--agents {n} does not match the policy, which was trained for"
                f" {env.num_agents} agent(s); pass --agents {env.num_agents}"
            )
        method = meta.get("method", "policy")
        if env.num_waypoints:
            waypoints = np.asarray(meta.get("waypoints"), np.int32)
    else:
        method = args.method
        if method == "random_waypoints":
            k = waypoints_for(n, args.height, args.width)
            env, policy = _follower(args.height, args.width, n, k, args.knowledge)
        else:
            env, walk, greedy = _controllers(args.height, args.width, n, args.knowledge)
            policy = walk if method == "random_walk" else greedy
    out = _out(args, "evaluate", f"{method}-n{n}")
    _prepare_out(out, args.force)
    num_maps = args.maps or 1000
    maps, map_meta, sha = _load_maps(
        "random", args.height, args.width, args.density, num_maps, None
    )
    params = EnvParams(obstacle_density=float(args.density), max_steps=100)
    console = _console()
    with console.status(f"Evaluating {method} (n={n}) on {num_maps} held-out maps..."):
        result = evaluate_policy(
            env, policy, maps, params, eval_key(args.seed, n), waypoints, method=method,
            map_set_sha256=sha, seed=args.seed, extra_meta={"map_set": map_meta},
        )  # fmt: skip
    write_json(out / "results.json", result)
    write_markdown(out / "results.md", result, title=f"{method}, n={n}")
    plot_coverage(out / "coverage.png", result)
    s = result.summary["T100"]
    console.print(
        f"{method} n={n}: coverage@T100 {s.coverage_mean:.1f}% [{s.coverage_ci[0]:.1f},"
        f" {s.coverage_ci[1]:.1f}] on {num_maps} maps (sha256 {sha[:12]}...) -> {out}"
    )
    return 0


# ------------------------------------------------------------------------------------ ga


def run_ga(args: argparse.Namespace) -> int:
    _start_hosts("ga")
    (n,) = _check_common(args)
    _check_seeds(args.seeds)
    _positive("--population", args.population, 2)
    _positive("--generations", args.generations)
    _positive("--ga-maps", args.ga_maps)

    import numpy as np

    from jaxgen._files import atomic_write_text
    from jaxgen.env import EnvParams
    from jaxgen.ga import GAConfig
    from jaxgen.pipeline import run_ga_stage
    from jaxgen.study import _fitness, _follower, ga_horizon, waypoints_for

    try:
        k = waypoints_for(n, args.height, args.width)
        config = GAConfig(
            population_size=args.population, generations=args.generations, num_maps=args.ga_maps,
            num_waypoints=k, fitness="rollout",
            rollout_steps=ga_horizon(n, args.height, args.width, args.density, 100),
        )  # fmt: skip
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = _out(args, "ga", f"n{n}-seed{args.seeds[0]}")
    _prepare_out(out, args.force)
    params = EnvParams(obstacle_density=float(args.density), max_steps=100)
    env, _ = _follower(args.height, args.width, n, k, args.knowledge)
    fitness = _fitness(env, config, args.seeds[0], "random", args.height, args.width, params)
    console = _console()
    with console.status(
        f"GA: P={args.population}, G={args.generations}, M={args.ga_maps}, k={k},"
        f" {len(args.seeds)} seed(s) vmapped..."
    ):
        stage = run_ga_stage(fitness, config, args.seeds, n)
    doc = {"command": "ga", "num_agents": n, "config": _ga_dict(config), **stage.to_dict()}
    atomic_write_text(out / "ga.json", json.dumps(doc, indent=1) + "\n")
    _plot_history(stage, out / "fitness.png", n)
    best = np.asarray(stage.best_fitness)
    console.print(
        f"W* fitness {best.mean():.3f} (seeds {list(args.seeds)}) in {stage.wall_time_s:.1f} s"
        f" -> {out}/ga.json, fitness.png"
    )
    return 0


def _ga_dict(config: Any) -> dict[str, Any]:
    import dataclasses

    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in dataclasses.asdict(config).items()}  # fmt: skip


def _plot_history(stage: Any, path: Path, n: int) -> None:
    import io

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxgen._files import atomic_write_bytes

    fig = Figure(figsize=(6.0, 4.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for i, seed in enumerate(stage.seeds):
        (line,) = ax.plot(np.asarray(stage.history.best)[i], label=f"seed {seed} best")
        ax.plot(np.asarray(stage.history.mean)[i], "--", color=line.get_color())
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.set_title(f"GA fitness, n={n} (dashed: population mean)")
    ax.legend(fontsize=8)
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


# ------------------------------------------------------------------------------------ bench


def bench_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "bench"


# Where each bench script writes when `jaxgen bench --out DIR` runs it: a file or a folder.
_BENCH_OUT = {"suite": ("--out-dir", ""), "heldout_baselines": ("--out", "heldout_baselines"),
              "dqn_learning": ("--out", "dqn_learning"), "numpy_peer": None}  # fmt: skip


def _bench_out_args(name: str, out: Path) -> list[str]:
    how = _BENCH_OUT.get(name, ("--out", f"{name}.json"))
    if how is None:  # prints only
        return []
    flag, leaf = how
    return [flag, str(out / leaf) if leaf else str(out)]


def run_bench(args: argparse.Namespace) -> int:
    unknown = [name for name in args.names if name not in BENCHES]
    if unknown:
        raise UsageError(f"unknown benchmark {unknown[0]!r}; allowed: {', '.join(BENCHES)}")
    folder = bench_dir()
    if not folder.is_dir():
        raise UsageError(f"{folder} not found: `jaxgen bench` runs from a source checkout")
    out = _out(args, "bench", "quick" if args.quick else "full")
    _prepare_out(out, args.force)
    names = args.names or ["suite"]
    for name in names:
        command = [sys.executable, str(folder / f"{name}.py")] + (["--quick"] if args.quick else [])
        command += _bench_out_args(name, out)
        print(f"$ {' '.join(command)}", flush=True)
        code = subprocess.call(command)
        if code != 0:
            print(f"jaxgen: error: {name} exited with {code}", file=sys.stderr)
            return 1
    print(f"jaxgen bench: results in {out}")
    return 0
