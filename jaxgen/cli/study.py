"""``jaxgen reproduce`` (the Table 1 study), ``jaxgen evaluate`` and ``jaxgen ga``.

Every handler checks its arguments first and raises ``UsageError`` (exit 2, one line on stderr)
naming the option; only then does it start work.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from jaxgen._io import atomic_write_bytes, atomic_write_text
from jaxgen._signals import Interrupted, StopRequest
from jaxgen.cli._common import (
    GRID_OPTIONS,
    MAX_SEED,
    HelpFormatter,
    UsageError,
    base_config,
    check_common,
    check_seeds,
    config_args,
    env_of_args,
    make_console,
    mesh_of,
    out_folder,
    override_args,
    positive,
    prepare_out,
    read_map_file,
    read_policy_file,
    say_interrupted,
    start_hosts,
    study_args,
)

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
EVALUATE_METHODS = (
    "random_walk", "random_waypoints_only", "random_waypoints", "greedy", "greedy_split", "policy",
)  # fmt: skip


def add_commands(commands: Any) -> None:
    """The parsers of reproduce, evaluate and ga (longer than 60 lines: one flat block of
    argparse declarations per command)."""
    fmt = HelpFormatter

    rep = commands.add_parser(
        "reproduce",
        help="the Table 1 / Figures 3-6 study: every method on the held-out maps, n = 1..5",
        description="Run random walk, random waypoints, GA-only, DDQN-only and GA+DDQN (the"
        " paper's grid state, and ours with the best observation), greedy frontier, greedy split"
        " and the lower bound on the protocol's held-out maps; write table1.md (with paired"
        " differences), table1.csv, results.json and the figures into --out. Defaults: the full"
        " study (5 seeds, 1000 maps); --quick: n = 1, 3, 5, 2 seeds, 100 maps, short training.",
        formatter_class=fmt,
    )
    study_args(rep, env_defaults=False)
    config_args(rep, presets="full (the default), quick or tiny")
    rep.add_argument("--quick", action="store_true", help="the same as --preset quick")
    rep.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds")
    rep.add_argument("--train-steps", type=int, default=None, help="env steps per seed at n=1")
    rep.add_argument("--ga-population", type=int, default=None, help="GA population P")
    rep.add_argument("--ga-generations", type=int, default=None, help="GA generations G")
    rep.add_argument("--ga-maps", type=int, default=None, help="GA training maps M")
    rep.add_argument("--num-envs", type=int, default=None, help="parallel training envs B")
    rep.add_argument(
        "--ablations",
        action="store_true",
        help="also train the ablations: DDQN-only with our observation, plain DQN vs Double"
        " DQN on the paper's state, the egocentric window, and random waypoints instead of W*"
        " (the paper's Figures 3/4): 6 more learned rows",
    )
    rep.add_argument(
        "--map-stream",
        choices=("heldout", "validation"),
        default=None,
        help="evaluation maps (default: heldout): the held-out set (final numbers) or the validation set (where"
        " every choice is made)",
    )
    rep.add_argument(
        "--variant-observation",
        default=None,
        metavar="OBS",
        help="what the ddqn+ / ga_ddqn+ rows' network reads: grid, window, hints, target, split"
        " or a sum such as grid+hints (default: hints+split, chosen on validation maps; another"
        " observation drops the + rows' planner bias unless --set variant_dqn.planner_bias=K"
        " gives one)",
    )
    rep.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="run only these rows (and lower_bound), e.g. --only ga_ddqn+ greedy greedy_split;"
        " comparisons are made among them",
    )
    rep.add_argument(
        "--moving",
        type=int,
        default=None,
        metavar="K",
        help="K moving obstacles in every env of the study (training, GA rollouts, evaluation;"
        " default 0: the paper's static env); see --mover-rule",
    )
    rep.add_argument(
        "--mover-rule",
        choices=("random", "patrol"),
        default=None,
        help="how the --moving obstacles move: a random walk (default) or a patrol of a cycle"
        " drawn at reset",
    )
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

    ev = commands.add_parser(
        "evaluate",
        help="evaluate a baseline or a saved policy on the held-out maps",
        description="Evaluate a baseline (--method) or a policy file from `jaxgen train` or"
        " `jaxgen reproduce` (--policy) on the first --maps maps of the protocol's held-out set"
        " (or on the maps of --map-file), with n agents for T=100 steps; write results.json,"
        " results.md and coverage.png into --out. A policy runs with the agent count and grid it"
        " was trained for (--agents must match it).",
        formatter_class=fmt,
    )
    study_args(ev, env_defaults=False, one_agent_count=True)
    config_args(ev)
    ev.add_argument(
        "--method",
        default=None,
        help=f"one of {', '.join(EVALUATE_METHODS)} (default greedy; policy: with --policy)",
    )
    ev.add_argument(
        "--policy", default=None,
        help="policy file from `jaxgen train` or `jaxgen reproduce` (its policies/ folder)",
    )  # fmt: skip
    ev.add_argument(
        "--map-file", default=None,
        help="evaluate on your own maps instead: a .npz map set, or a text file of ASCII maps"
        " ('#' obstacle, '.' free, 'S' start cell) separated by blank lines; the grid size"
        " comes from the file",
    )  # fmt: skip
    ev.add_argument("--seed", type=int, default=None, help="evaluation seed (default 0)")
    ev.set_defaults(handler=run_evaluate)

    ga = commands.add_parser(
        "ga", help="run Stage 1 (the GA) and write W*, its fitness history and plots",
        description="Evolve waypoint configurations (k cells) on M training maps under the"
        " rollout fitness alpha * Wc - beta * Wo; write W* per seed and the fitness history to"
        " ga.json and fitness.png in --out.",
        formatter_class=fmt,
    )  # fmt: skip
    study_args(ga, agents_default=None, maps=False, env_defaults=False, one_agent_count=True)
    config_args(ga)
    ga.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="GA seeds (vmapped; default 0)"
    )
    ga.add_argument("--population", type=int, default=None, help="population P (default 32)")
    ga.add_argument("--generations", type=int, default=None, help="generations G (default 20)")
    ga.add_argument("--ga-maps", type=int, default=None, help="training maps M (default 8)")
    ga.set_defaults(handler=run_ga)


# ------------------------------------------------------------------------------------ reproduce


def run_reproduce(args: argparse.Namespace) -> int:
    start_hosts("reproduce")
    config = _reproduce_config(args)
    mesh = mesh_of(args, len(config.seeds))
    tag = (
        ("quick-" if args.quick else "")
        + ("ablations-" if config.ablations else "")
        + ("validation-" if config.stream == "validation" else "")
        + f"seed{config.seeds[0]}"
    )
    out = out_folder(args, "reproduce", tag)
    if args.resume:
        if not (out / "parts" / "config.json").exists():
            raise UsageError(f"--resume: {out} holds no run to continue (no parts/config.json)")
    else:
        if args.force and out.is_dir():
            _clear_reproduce(out)
        prepare_out(out, args.force)

    from jaxgen.experiments import run_reproduce as study
    from jaxgen.experiments import summary_key, summary_table, write_outputs

    console = make_console()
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
        say_interrupted(err, args, out)
        return 130
    except ValueError as err:
        if "another config" in str(err) or "earlier run" in str(err):
            raise UsageError(str(err)) from None
        raise
    with console.status("Writing tables and figures..."):
        write_outputs(result, out, figures=not args.no_figures)
    console.print(summary_table(result))
    console.print(summary_key(result), soft_wrap=True, highlight=False, markup=False)
    console.print(
        f"wrote {out}/table1.md, table1.csv, results.json"
        + ("" if args.no_figures else ", figures")
        + f" and {len(result.meta['policies'])} policy files (policies/, for"
        f" `jaxgen evaluate --policy`) in {time.perf_counter() - started:.0f} s",
        soft_wrap=True,
    )
    return 0


def _reproduce_config(args: argparse.Namespace) -> Any:
    """The ``ReproduceConfig`` of the options: ``--config FILE``'s, else the preset's (``--quick``
    is ``--preset quick``), then the named options, then ``--set`` (``jaxgen.config.override``)."""
    from jaxgen.experiments import ReproduceConfig, preset

    if args.quick and args.preset not in (None, "quick"):
        raise UsageError(f"--quick is --preset quick; got --preset {args.preset} too")
    if args.config is not None and (args.quick or args.preset):
        raise UsageError("--config reruns a results file's config; it excludes --preset/--quick")
    try:
        named = preset(args.preset or ("quick" if args.quick else "full"))
    except ValueError as err:
        raise UsageError(f"--{err}") from None
    base = base_config(args, lambda: named, ReproduceConfig.from_dict)
    agents = check_common(args)
    check_seeds(args.seeds)
    for name in ("train_steps", "ga_population", "ga_generations", "ga_maps", "num_envs"):
        positive("--" + name.replace("_", "-"), getattr(args, name))
    if args.resume and args.force:
        raise UsageError("--resume and --force exclude each other")
    if args.resume and not args.out:
        raise UsageError("--resume needs --out (the folder of the run to continue)")
    try:
        config = dataclasses.replace(
            base,
            num_agents=agents,
            seeds=tuple(args.seeds) if args.seeds else base.seeds,
            num_maps=args.maps or base.num_maps,
            env=dataclasses.replace(
                base.env,
                height=args.height,
                width=args.width,
                density=args.density,
                knowledge=args.knowledge,
                moving_obstacles=base.env.moving_obstacles if args.moving is None else args.moving,
                mover_rule=args.mover_rule or base.env.mover_rule,
            ),  # fmt: skip
            ga=_ga_options(base.ga, args),
            dqn=_dqn_options(base.dqn, args),
            train_env_steps=args.train_steps or base.train_env_steps,
            ablations=args.ablations or base.ablations,
            stream=args.map_stream or base.stream,
            only=tuple(args.only) if args.only else base.only,
        )
        if args.variant_observation is not None:
            fields = config.variant_fields(args.variant_observation)
            config = dataclasses.replace(
                config, variant_observation=fields.pop("observation"), variant_dqn=fields
            )
    except ValueError as err:
        raise UsageError(str(err)) from None
    return override_args(config, args)


def _ga_options(ga: Any, args: argparse.Namespace) -> Any:
    """``ga`` with ``--ga-population`` / ``--ga-generations`` / ``--ga-maps`` applied."""
    for flag, field in (("ga_population", "population_size"), ("ga_generations", "generations"),
                        ("ga_maps", "num_maps")):  # fmt: skip
        if getattr(args, flag) is not None:
            ga = ga.replace(**{field: getattr(args, flag)})
    return ga


def _dqn_options(dqn: Any, args: argparse.Namespace) -> Any:
    """``dqn`` with ``--num-envs`` applied (and the reset pool at least that large)."""
    if args.num_envs is None:
        return dqn
    return dataclasses.replace(dqn, num_envs=args.num_envs, pool_size=max(args.num_envs, 8))


def _clear_reproduce(out: Path) -> None:
    """--force: removes what an earlier reproduce wrote there (and only that)."""
    for folder in ("parts", "policies"):
        if (out / folder).is_dir():
            shutil.rmtree(out / folder)
    for name in REPRODUCE_OUTPUTS:
        (out / name).unlink(missing_ok=True)


# ------------------------------------------------------------------------------------ evaluate


def run_evaluate(args: argparse.Namespace) -> int:
    start_hosts("evaluate")
    run, n, policy_path = _evaluate_config(args)

    from jaxgen.evaluate import plot_coverage, write_json, write_markdown
    from jaxgen.experiments import MapFamily, methods

    map_file = None
    if args.map_file is not None:
        map_file = read_map_file(args.map_file)
        args.height, args.width = (int(x) for x in map_file[0].obstacles.shape[1:])
    waypoints = policy = env = None
    if policy_path is not None:
        policy, env, method, waypoints = _read_evaluate_policy(args, policy_path, n, map_file)
    else:
        method = args.method
    out = out_folder(args, "evaluate", f"{method}-n{n}")
    family = MapFamily("random", args.height, args.width, float(args.density))
    maps, map_meta, sha, num_maps, where = _evaluate_maps(args, family, map_file, env, n)
    prepare_out(out, args.force)
    ev = methods.Evaluation(maps, sha, family.params, n, args.knowledge, args.seed,
                            extra_meta={"map_set": map_meta})  # fmt: skip
    console = make_console()
    with console.status(f"Evaluating {method} (n={n}) on {num_maps} {where}..."):
        if policy is not None:  # a policy file: its own env, agents and waypoints
            result = ev.run(env, policy, method, waypoints)
        else:  # the same functions the Table 1 study calls
            result = getattr(methods, method)(ev)
    write_json(out / "results.json", result, meta={"config": run.to_dict()})  # --config reruns it
    write_markdown(out / "results.md", result, title=f"{method}, n={n}")
    plot_coverage(out / "coverage.png", result)
    s = result.summary["T100"]
    console.print(
        f"{method} n={n}: coverage@T100 {s.coverage_mean:.1f}% [{s.coverage_ci[0]:.1f},"
        f" {s.coverage_ci[1]:.1f}] on {num_maps} maps (sha256 {sha[:12]}...) -> {out}"
    )
    return 0


def _evaluate_config(args: argparse.Namespace) -> tuple[Any, int, Path | None]:
    """(the ``EvaluateConfig``, n, the policy file or None) of the options: ``--config FILE``'s
    or the defaults fill the options not given, the options are checked (``UsageError`` naming
    the option), then ``--set`` applies; the result is written back into ``args`` for the rest
    of the command."""
    from jaxgen.experiments import EvaluateConfig

    base = base_config(args, EvaluateConfig, EvaluateConfig.from_dict)  # fills --agents, grid
    fields = {"agents": "num_agents", "method": "method", "seed": "seed", "maps": "num_maps",
              "policy": "policy", "map_file": "map_file"}  # fmt: skip
    for flag, field in fields.items():
        if getattr(args, flag) is None:
            setattr(args, flag, getattr(base, field))
    _check_evaluate_args(args)
    try:
        run = dataclasses.replace(
            base, **{field: getattr(args, flag) for flag, field in fields.items()},
            env=env_of_args(base.env, args),
        )  # fmt: skip
    except ValueError as err:
        raise UsageError(str(err)) from None
    run = override_args(run, args)
    for flag, field in fields.items():
        setattr(args, flag, getattr(run, field))
    for name in GRID_OPTIONS:
        setattr(args, name, getattr(run.env, name))
    return run, *_check_evaluate_args(args)


def _check_evaluate_args(args: argparse.Namespace) -> tuple[int, Path | None]:
    """``jaxgen evaluate``'s checks before any work: (n, the policy file or None). A
    ``--policy`` makes the method ``policy``."""
    if args.method not in EVALUATE_METHODS:
        raise UsageError(
            f"--method must be one of {', '.join(EVALUATE_METHODS)}, got {args.method!r}"
        )
    (n,) = check_common(args)
    if args.method == "policy" and not args.policy:
        raise UsageError("--method policy needs --policy FILE")
    if args.policy and args.method != "policy":
        args.method = "policy"
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed must be in [0, 2**63 - 1], got {args.seed}")
    policy_path = Path(args.policy) if args.policy else None
    if policy_path is not None and not policy_path.is_file():
        raise UsageError(f"--policy {policy_path} is not a file")
    return n, policy_path


def _read_evaluate_policy(
    args: argparse.Namespace, policy_path: Path, n: int, map_file: Any
) -> tuple[Any, Any, str, Any]:
    """The policy file's (policy, env, method, waypoints); raises UsageError unless its env has
    the grid size of the run (``--map-file``'s or ``--height/--width``) and ``n`` agents."""
    policy, env, meta, waypoints = read_policy_file(policy_path)
    if (env.height, env.width) != (args.height, args.width):
        where = "--map-file's maps are" if map_file else "pass --height/--width to match"
        raise UsageError(
            f"--policy was trained on {env.height}x{env.width};"
            f" {where}{f' {args.height}x{args.width}' if map_file else ''}"
        )
    if env.num_agents != n:
        raise UsageError(
            f"--agents {n} does not match the policy, which was trained for"
            f" {env.num_agents} agent(s); pass --agents {env.num_agents}"
        )
    return policy, env, meta.get("method", "policy"), waypoints


def _evaluate_maps(
    args: argparse.Namespace, family: Any, map_file: Any, env: Any, n: int
) -> tuple[Any, dict[str, Any], str, int, str]:
    """The maps to evaluate on: (maps, their meta, sha256, how many, what they are, in words).

    Without ``--map-file``, the first ``--maps`` (default 1000) held-out maps of ``family``;
    with it, its first ``--maps`` (default all), checked against ``env`` (the policy's, else a
    ``GridCoverage`` of the run's size and ``n``). Raises UsageError naming the option.
    """
    if map_file is None:
        num_maps = args.maps or 1000
        maps, map_meta, sha = family.heldout(num_maps)
        return maps, map_meta, sha, num_maps, "held-out maps"
    import jax

    from jaxgen.env import GridCoverage
    from jaxgen.evaluate.harness import validate_maps

    maps, map_meta, sha = map_file
    if args.maps is not None and args.maps > map_meta["num_maps"]:
        raise UsageError(
            f"--maps {args.maps} exceeds the {map_meta['num_maps']} map(s) of --map-file"
        )
    num_maps = args.maps or map_meta["num_maps"]
    maps = jax.tree.map(lambda x: x[:num_maps], maps)
    try:
        validate_maps(env or GridCoverage(args.height, args.width, n), maps)
    except ValueError as err:
        raise UsageError(f"--map-file {args.map_file}: {err}") from None
    return maps, map_meta, sha, num_maps, f"maps of {Path(args.map_file).name}"


# ------------------------------------------------------------------------------------ ga


def run_ga(args: argparse.Namespace) -> int:
    start_hosts("ga")
    run = _ga_run_config(args)
    n, env = run.num_agents, run.env

    from jaxgen.experiments import MapFamily, follower, rollout_fitness, run_ga_stage

    config = run.ga_config()
    out = out_folder(args, "ga", f"n{n}-seed{run.seeds[0]}")
    prepare_out(out, args.force)
    env_wp, _ = follower(env.height, env.width, n, config.num_waypoints, env.knowledge)
    family = MapFamily(env.family, env.height, env.width, env.density)
    fitness = rollout_fitness(env_wp, config, run.seeds[0], family)
    console = make_console()
    with console.status(
        f"GA: P={config.population_size}, G={config.generations}, M={config.num_maps},"
        f" k={config.num_waypoints}, {len(run.seeds)} seed(s) vmapped..."
    ):
        stage = run_ga_stage(fitness, config, run.seeds, n)
    doc = {"command": "ga", "num_agents": n, "config": run.to_dict(), "ga_config": _ga_dict(config),
           **stage.to_dict()}  # fmt: skip
    atomic_write_text(out / "ga.json", json.dumps(doc, indent=1) + "\n")
    _plot_history(stage, out / "fitness.png", n)
    best = np.asarray(stage.best_fitness)
    console.print(
        f"W* fitness {best.mean():.3f} (seeds {list(run.seeds)}) in {stage.wall_time_s:.1f} s"
        f" -> {out}/ga.json, fitness.png"
    )
    return 0


def _ga_run_config(args: argparse.Namespace) -> Any:
    """The ``GARunConfig`` of the options: ``--config FILE``'s or the defaults, then the named
    options, then ``--set``."""
    from jaxgen.experiments import GARunConfig

    base = base_config(args, GARunConfig, GARunConfig.from_dict)
    (n,) = check_common(args)
    check_seeds(args.seeds)
    positive("--population", args.population, 2)
    positive("--generations", args.generations)
    positive("--ga-maps", args.ga_maps)
    ga = base.ga
    for flag, field in (("population", "population_size"), ("generations", "generations"),
                        ("ga_maps", "num_maps")):  # fmt: skip
        if getattr(args, flag) is not None:
            ga = ga.replace(**{field: getattr(args, flag)})
    try:
        run = dataclasses.replace(
            base, num_agents=n, seeds=tuple(args.seeds) if args.seeds else base.seeds, ga=ga,
            env=env_of_args(base.env, args),
        )  # fmt: skip
    except ValueError as err:
        raise UsageError(str(err)) from None
    return override_args(run, args)


def _ga_dict(config: Any) -> dict[str, Any]:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in dataclasses.asdict(config).items()}  # fmt: skip


def _plot_history(stage: Any, path: Path, n: int) -> None:

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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
