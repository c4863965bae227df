"""Command-line interface: ``jaxgen <command> ...`` (also ``python -m jaxgen``).

Commands:
  demo: roll out a random walk (over moves not known to be blocked) on one map and write a
    picture, a GIF and a summary.

Every user mistake exits with code 2 and one line on stderr (``jaxgen: error: ...``), never a
traceback. ``main`` returns the exit code; the console script passes it to ``sys.exit``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import jax
import jax.numpy as jnp
import numpy as np

import jaxgen
from jaxgen._files import atomic_write_text
from jaxgen.baselines import make_rollout, random_walk
from jaxgen.env import GridCoverage, constants, make_generator
from jaxgen.env.types import EnvState

PROG = "jaxgen"
MAP_FAMILIES = ("random", "maze", "rooms")
MAX_GIF_FRAMES = 200  # longer rollouts are subsampled for the GIF (the last frame is kept)
MAX_SEED = 2**63 - 1


class UsageError(Exception):
    """A mistake in the command line; ``main`` prints it as one line and returns 2."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default once: not where the help text already says it, and not for
    flags (False) or options whose default is "not given" (None)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


class _ArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise ``UsageError`` (no usage dump, no exit)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


# ---------------------------------------------------------------------------------------- output


def _fresh_folder(parent: Path, tag: str) -> Path:
    """A not yet existing ``parent/<date-time>-<tag>[-k]``, so default runs never collide."""
    stem = f"{time.strftime('%Y%m%d-%H%M%S')}-{tag}"
    candidate, k = parent / stem, 1
    while candidate.exists():
        candidate, k = parent / f"{stem}-{k}", k + 1
    return candidate


def _prepare_out(out: Path, force: bool) -> None:
    """Creates ``out`` (or checks it may be written into); raises ``UsageError`` otherwise."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UsageError(f"--out {out} exists and is not empty; pass --force to overwrite")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{uuid.uuid4().hex}"
        probe.touch()
        probe.unlink()
    except OSError as err:
        raise UsageError(f"--out {out} is not writable: {err.strerror or err}") from None


# ---------------------------------------------------------------------------------------- demo


def _check_demo_args(args: argparse.Namespace) -> None:
    if args.height < 2:
        raise UsageError(f"--height must be >= 2, got {args.height}")
    if args.width < 2:
        raise UsageError(f"--width must be >= 2, got {args.width}")
    cells = args.height * args.width
    if args.agents < 1:
        raise UsageError(f"--agents must be >= 1, got {args.agents}")
    if args.agents > cells:
        raise UsageError(f"--agents must be <= height * width = {cells}, got {args.agents}")
    if not 0.0 <= args.density < 1.0:  # also rejects nan
        raise UsageError(f"--density must be in [0, 1), got {args.density}")
    if args.steps < 1:
        raise UsageError(f"--steps must be >= 1, got {args.steps}")
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed must be in [0, 2**63 - 1], got {args.seed}")


def _gif_frames(initial: EnvState, states: EnvState) -> EnvState:
    """Initial state plus the stepped states, subsampled to at most ``MAX_GIF_FRAMES``."""
    frames = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), initial, states)
    total = frames.time.shape[0]
    if total <= MAX_GIF_FRAMES:
        return frames
    index = np.unique(np.round(np.linspace(0, total - 1, MAX_GIF_FRAMES)).astype(np.int64))
    return jax.tree.map(lambda x: x[index], frames)


def _summary_table(summary: dict[str, Any]) -> Any:
    from rich.table import Table

    config = summary["config"]
    table = Table(title=f"jaxgen {summary['command']}", show_header=False, title_justify="left")
    table.add_column(style="bold")
    table.add_column()
    rows = [
        ("map", f"{summary['map_family']} {config['height']}x{config['width']}"),
        ("agents", str(config["agents"])),
        ("knowledge", summary["knowledge"]),
        ("policy", summary["policy"]),
        ("steps", str(summary["steps"])),
        ("coverage", f"{summary['coverage_percent']:.1f}%"),
        (
            "full coverage at",
            "-"
            if summary["steps_to_full_coverage"] is None
            else f"step {summary['steps_to_full_coverage']}",
        ),
        ("collisions", str(summary["collisions"])),
        ("overlap", str(summary["overlap"])),
        ("compile / run", f"{summary['compile_s']:.2f} s / {summary['run_s']:.3f} s"),
        ("output", summary["out"]),
    ]
    for name, value in rows:
        table.add_row(name, value)
    return table


# Library field names -> the command-line options that set them.
_OPTION_OF = {
    "num_agents": "--agents",
    "obstacle_density": "--density",
    "max_steps": "--steps",
    "height": "--height",
    "width": "--width",
    "knowledge": "--knowledge",
}


def _with_option(message: str) -> str:
    for field, option in _OPTION_OF.items():
        if field in message:
            return f"{option}: {message}"
    return message


RENDER_POLICIES = ("random_walk", "greedy", "random_waypoints")


def _render_policy(name: str, env: GridCoverage):
    from jaxgen.baselines import greedy_frontier, waypoint_follower

    if name == "random_walk":
        return random_walk()
    if name == "greedy":
        return greedy_frontier(env)
    return waypoint_follower(env)


def run_demo(args: argparse.Namespace) -> int:
    """The ``demo`` command; raises ``UsageError`` for bad input."""
    from rich.console import Console

    from jaxgen.env import render

    _check_demo_args(args)
    out = (
        Path(args.out)
        if args.out
        else _fresh_folder(Path("results") / args.command, f"seed{args.seed}")
    )
    started = time.perf_counter()
    key_map, key_rollout = jax.random.split(jax.random.key(args.seed))
    try:
        extra = {"min_reachable_cells": args.agents} if args.map == "random" else {}
        generator = make_generator(args.map, args.height, args.width, **extra)
        policy_name = getattr(args, "policy", "random_walk")
        k = 0
        if policy_name == "random_waypoints":
            from jaxgen.study import waypoints_for

            k = waypoints_for(args.agents, args.height, args.width)
        env = GridCoverage(
            args.height,
            args.width,
            args.agents,
            num_waypoints=k,
            max_steps=args.steps,
            knowledge=args.knowledge,
            map_generator=generator,
        )
        policy = _render_policy(policy_name, env)
        params = env.default_params.replace(obstacle_density=args.density)
        env.validate_params(params)
    except ValueError as err:  # the library names the bad value; say which option set it
        raise UsageError(_with_option(str(err))) from None
    _prepare_out(out, args.force)
    console = Console()
    # The env's constructor has already checked that its maps have room for the agents.
    with console.status(f"Drawing a {args.map} map..."):
        grid_map = jax.jit(generator)(key_map, params)
    rollout = make_rollout(env, policy, args.steps, record_states=True)

    with console.status(f"Compiling a {args.steps}-step rollout..."):
        t0 = time.perf_counter()
        compiled = jax.jit(rollout).lower(key_rollout, grid_map, params).compile()
        compile_s = time.perf_counter() - t0
    with console.status(f"Rolling out {args.steps} steps..."):
        t0 = time.perf_counter()
        state, _, trace = jax.block_until_ready(compiled(key_rollout, grid_map, params))
        run_s = time.perf_counter() - t0
    states = trace.states

    final = jax.tree.map(lambda x: x[-1], states)
    full = jnp.all(states.covered | states.obstacles, axis=(-2, -1))  # (T,)
    with console.status("Writing episode.png and episode.gif..."):
        render.save_png(final, out / "episode.png")
        frames = _gif_frames(state, states)
        render.animate(frames, out / "episode.gif", fps=args.fps)
    summary = {
        "command": args.command,
        "seed": args.seed,
        "jaxgen_version": jaxgen.__version__,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "config": {
            "height": args.height,
            "width": args.width,
            "agents": args.agents,
            "density": args.density,
            "steps": args.steps,
            "seed": args.seed,
            "knowledge": args.knowledge,
            "map": args.map,
            "view_radius": env.view_radius,
            "obs_radius": env.obs_radius,
            "start": env.start,
        },
        "map_family": args.map,
        "knowledge": args.knowledge,
        "policy": policy_name,
        "steps": args.steps,
        "coverage_percent": round(float(jaxgen.coverage(final)) * 100.0, 4),
        "coverable_cells": int(final.num_coverable),
        "steps_to_full_coverage": int(jnp.argmax(full)) + 1 if bool(jnp.any(full)) else None,
        "collisions": int(jnp.sum(final.collisions)),
        "collisions_per_agent": [int(c) for c in final.collisions],
        "overlap": int(jnp.sum(final.overlap)),
        "overlap_per_agent": [int(c) for c in final.overlap],
        "team_return": float(jnp.sum(trace.reward)),
        "gif_frames": int(frames.time.shape[0]),
        "compile_s": round(compile_s, 4),
        "run_s": round(run_s, 4),
        "wall_time_s": round(time.perf_counter() - started, 4),
        "out": str(out),
        "files": ["episode.png", "episode.gif", "summary.json"],
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    console.print(_summary_table(summary))
    return 0


# ---------------------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per command."""
    parser = _ArgumentParser(prog=PROG, description=jaxgen.__doc__)
    parser.add_argument("--version", action="version", version=f"{PROG} {jaxgen.__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    demo = commands.add_parser(
        "demo",
        help="roll out a random walk and write episode.png, episode.gif, summary.json",
        description="Roll out a random walk (over moves not known to be blocked) on one map; write a picture of the final "
        "state, a GIF of the episode and summary.json into --out.",
        formatter_class=HelpFormatter,
    )
    _episode_args(demo)
    demo.set_defaults(handler=run_demo, policy="random_walk")

    render = commands.add_parser(
        "render",
        help="render one episode of a baseline policy (PNG of the final state, GIF)",
        description="Roll out a baseline policy on one map and write episode.png, episode.gif and"
        " summary.json into --out (a trained Q-policy is rendered by `jaxgen evaluate --policy"
        " FILE --gif`).",
        formatter_class=HelpFormatter,
    )
    _episode_args(render)
    render.add_argument("--policy", choices=RENDER_POLICIES, default="greedy", help="policy")
    render.set_defaults(handler=run_demo)

    from jaxgen import _cli_study

    _cli_study.add_commands(commands, _common_study_args)
    return parser


def _episode_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--height", type=int, default=10, help="grid rows (>= 2)")
    p.add_argument("--width", type=int, default=10, help="grid columns (>= 2)")
    p.add_argument("--agents", type=int, default=3, help="number of agents")
    p.add_argument(
        "--density", type=float, default=0.2, help="obstacle density in [0, 1) (random maps only)"
    )
    p.add_argument("--steps", type=int, default=100, help="steps to roll out")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    p.add_argument(
        "--knowledge",
        choices=constants.KNOWLEDGE_MODES,
        default="private",
        help="private or shared (pooled) map knowledge",
    )
    p.add_argument("--map", choices=MAP_FAMILIES, default="random", help="map family")
    p.add_argument(
        "--out",
        default=None,
        help="output folder (default: a new results/<command>/<date-time>-seed<seed> folder)",
    )
    p.add_argument("--fps", type=int, default=4, help=argparse.SUPPRESS)
    p.add_argument("--force", action="store_true", help="write into a non-empty output folder")


def _common_study_args(
    p: argparse.ArgumentParser, agents_default: Any = None, maps: bool = True
) -> None:
    """Options shared by reproduce / train / evaluate / ga (``agents_default`` None: several n,
    default from the study's config; an int: one n; ``maps``: the command evaluates on
    held-out maps and takes ``--maps``)."""
    many = agents_default is None
    p.add_argument(
        "--agents",
        type=int,
        nargs="+" if many else None,
        default=agents_default,
        help="agent counts n (default: 1..5; --quick: 1 3 5)" if many else "agent count n",
    )
    p.add_argument("--height", type=int, default=10, help="grid rows")
    p.add_argument("--width", type=int, default=10, help="grid columns")
    p.add_argument("--density", type=float, default=0.2, help="obstacle density in [0, 1)")
    p.add_argument(
        "--knowledge", choices=constants.KNOWLEDGE_MODES, default="private", help="map knowledge"
    )
    if maps:
        p.add_argument(
            "--maps",
            type=int,
            default=None,
            help="held-out maps to evaluate on, the first M of the protocol's set (default:"
            " 1000; reproduce --quick: 100)",
        )
    p.add_argument(
        "--out", default=None, help="output folder (default: a new one under results/<command>/)"
    )
    p.add_argument("--force", action="store_true", help="overwrite a non-empty output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # e.g. for a resume hint
        if getattr(args, "fps", 1) < 1:
            raise UsageError(f"--fps must be >= 1, got {args.fps}")
        return int(args.handler(args))
    except UsageError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except SystemExit as exit_:  # --help and --version exit through argparse
        code = exit_.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    except OSError as err:  # e.g. the disk filled up while writing
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """The console script: ``main`` with its exit code.

    After an interruption (130) the process ends with ``os._exit``: a ``KeyboardInterrupt``
    that unwound out of a jitted call can leave XLA threads running, and the interpreter's
    shutdown then segfaulted (exit -11). Everything the command writes is written atomically
    before it returns, so skipping the shutdown loses nothing.
    """
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
