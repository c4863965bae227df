"""``jaxgen demo`` and ``jaxgen render``: roll out one episode of a baseline on one map and write
episode.png, episode.gif and summary.json."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxgen
from jaxgen._io import atomic_write_text
from jaxgen.baselines import greedy_frontier, make_rollout, random_walk, waypoint_follower
from jaxgen.cli._common import (
    MAX_SEED,
    HelpFormatter,
    UsageError,
    fresh_folder,
    prepare_out,
    read_map_file,
    read_policy_file,
)
from jaxgen.env import GridCoverage, constants, make_generator
from jaxgen.env.types import EnvState

MAP_FAMILIES = ("random", "maze", "rooms")
MAX_GIF_FRAMES = 200  # longer rollouts are subsampled for the GIF (the last frame is kept)
RENDER_POLICIES = ("random_walk", "greedy", "random_waypoints")


def add_commands(commands: Any) -> None:
    demo = commands.add_parser(
        "demo",
        help="roll out a random walk and write episode.png, episode.gif, summary.json",
        description="Roll out a random walk (over moves not known to be blocked) on one map;"
        " write a picture of the final state, a GIF of the episode and summary.json into --out.",
        formatter_class=HelpFormatter,
    )
    episode_args(demo)
    demo.set_defaults(handler=run_demo, policy="random_walk", map_file=None, map_index=0)

    render = commands.add_parser(
        "render",
        help="render one episode of a baseline or a trained policy (PNG of the final state, GIF)",
        description="Roll out a baseline or a policy file (from `jaxgen train` or the policies/"
        " folder of `jaxgen reproduce`) on one map (drawn from --map, or map --map-index of"
        " --map-file) and write episode.png, episode.gif and summary.json into --out.",
        formatter_class=HelpFormatter,
    )
    episode_args(render)
    render.add_argument(
        "--policy", default="greedy",
        help=f"a baseline ({', '.join(RENDER_POLICIES)}) or a policy file; a policy file brings"
        " its own agent count, grid size and waypoints",
    )  # fmt: skip
    render.add_argument(
        "--map-file", default=None,
        help="your own maps: a .npz map set or a text file of ASCII maps separated by blank lines",
    )  # fmt: skip
    render.add_argument("--map-index", type=int, default=0, help="which map of --map-file (from 0)")
    render.set_defaults(handler=run_demo)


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


def with_option(message: str) -> str:
    for field, option in _OPTION_OF.items():
        if field in message:
            return f"{option}: {message}"
    return message


def _render_policy(name: str, env: GridCoverage):

    if name == "random_walk":
        return random_walk()
    if name == "greedy":
        return greedy_frontier(env)
    return waypoint_follower(env)


def run_demo(args: argparse.Namespace) -> int:
    """The ``demo`` and ``render`` commands; raises ``UsageError`` for bad input."""
    from rich.console import Console

    from jaxgen.env import render

    _check_demo_args(args)
    out = (
        Path(args.out)
        if args.out
        else fresh_folder(Path("results") / args.command, f"seed{args.seed}")
    )
    started = time.perf_counter()
    key_map, key_rollout = jax.random.split(jax.random.key(args.seed))
    grid_map = _map_from_file(args)
    env, generator, policy, params, waypoints = _episode_setup(args)
    prepare_out(out, args.force)
    console = Console()
    if grid_map is None:
        # The env's constructor has already checked that its maps have room for the agents.
        with console.status(f"Drawing a {args.map} map..."):
            grid_map = jax.jit(generator)(key_map, params)
    else:
        try:
            env.validate_map(grid_map)
        except ValueError as err:
            raise UsageError(f"--map-file {args.map_file}, map {args.map_index}: {err}") from None
    rollout = make_rollout(env, policy, args.steps, record_states=True)
    with console.status(f"Compiling a {args.steps}-step rollout..."):
        t0 = time.perf_counter()
        compiled = jax.jit(rollout).lower(key_rollout, grid_map, params, waypoints).compile()
        timings = {"compile_s": time.perf_counter() - t0}
    with console.status(f"Rolling out {args.steps} steps..."):
        t0 = time.perf_counter()
        state, _, trace = jax.block_until_ready(compiled(key_rollout, grid_map, params, waypoints))
        timings["run_s"] = time.perf_counter() - t0
    final = jax.tree.map(lambda x: x[-1], trace.states)
    with console.status("Writing episode.png and episode.gif..."):
        render.save_png(final, out / "episode.png")
        frames = _gif_frames(state, trace.states)
        render.animate(frames, out / "episode.gif", fps=args.fps)
    timings["wall_time_s"] = time.perf_counter() - started
    summary = _summary(args, env, trace, int(frames.time.shape[0]), timings, out)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    console.print(_summary_table(summary))
    return 0


def _map_from_file(args: argparse.Namespace) -> Any:
    """Map ``--map-index`` of ``--map-file`` (None without one); sets --height/--width from it."""
    if args.map_file is None:
        return None
    maps, _, _ = read_map_file(args.map_file)
    count = int(maps.obstacles.shape[0])
    if not 0 <= args.map_index < count:
        raise UsageError(
            f"--map-index must be in [0, {count - 1}] for {args.map_file}, got {args.map_index}"
        )
    args.height, args.width = (int(x) for x in maps.obstacles.shape[1:])
    args.map = "file"
    return jax.tree.map(lambda x: x[args.map_index], maps)


def _load_policy_file(args: argparse.Namespace) -> tuple[Any, GridCoverage, Any]:
    """(policy, its env, its waypoints or None) of ``--policy FILE``."""
    path = Path(args.policy)
    if not path.is_file():
        raise UsageError(
            f"--policy must be one of {', '.join(RENDER_POLICIES)} or a policy file,"
            f" got {args.policy!r}"
        )
    policy, env, _, waypoints = read_policy_file(path)
    if (env.height, env.width) != (args.height, args.width):
        raise UsageError(
            f"--policy was trained on {env.height}x{env.width}, the map is"
            f" {args.height}x{args.width}"
        )
    return policy, env, None if waypoints is None else jnp.asarray(waypoints)


def _episode_setup(args: argparse.Namespace) -> tuple[Any, Any, Any, Any, Any]:
    """(env, map generator, policy, env params, waypoints) of the options; ``UsageError`` names
    the option. A policy file sets the agent count and the waypoints."""
    policy = waypoints = None
    if args.policy not in RENDER_POLICIES:
        policy, trained, waypoints = _load_policy_file(args)
        args.agents = trained.num_agents
    try:
        generator = None
        if args.map_file is None:
            extra = {"min_reachable_cells": args.agents} if args.map == "random" else {}
            generator = make_generator(args.map, args.height, args.width, **extra)
        k, sensing = 0, {}
        if args.policy == "random_waypoints":
            from jaxgen.experiments import waypoints_for

            k = waypoints_for(args.agents, args.height, args.width)
        elif policy is not None:  # the env the policy was trained in, on this map
            if trained.knowledge != args.knowledge:
                raise UsageError(
                    f"--knowledge {args.knowledge} does not match the policy's"
                    f" {trained.knowledge!r}; pass --knowledge {trained.knowledge}"
                )
            k = trained.num_waypoints
            sensing = {"view_radius": trained.view_radius, "obs_radius": trained.obs_radius}
        env = GridCoverage(
            args.height, args.width, args.agents, num_waypoints=k, max_steps=args.steps,
            knowledge=args.knowledge, map_generator=generator, **sensing,
        )  # fmt: skip
        params = env.default_params.replace(obstacle_density=args.density)
        env.validate_params(params)
    except ValueError as err:  # the library names the bad value; say which option set it
        raise UsageError(with_option(str(err))) from None
    if policy is None:
        policy = _render_policy(args.policy, env)
    return env, generator, policy, params, waypoints


def _summary(args, env, trace, gif_frames: int, timings: dict, out: Path) -> dict[str, Any]:
    """summary.json: the config, the episode's numbers and where the files are."""
    states = trace.states
    final = jax.tree.map(lambda x: x[-1], states)
    full = jnp.all(states.covered | states.obstacles, axis=(-2, -1))  # (T,)
    return {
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
            "map_file": args.map_file,
            "map_index": args.map_index if args.map_file else None,
            "view_radius": env.view_radius,
            "obs_radius": env.obs_radius,
            "start": env.start,
        },
        "map_family": args.map,
        "knowledge": args.knowledge,
        "policy": args.policy,
        "steps": args.steps,
        "coverage_percent": round(float(jaxgen.coverage(final)) * 100.0, 4),
        "coverable_cells": int(final.num_coverable),
        "steps_to_full_coverage": int(jnp.argmax(full)) + 1 if bool(jnp.any(full)) else None,
        "collisions": int(jnp.sum(final.collisions)),
        "collisions_per_agent": [int(c) for c in final.collisions],
        "overlap": int(jnp.sum(final.overlap)),
        "overlap_per_agent": [int(c) for c in final.overlap],
        "team_return": float(jnp.sum(trace.reward)),
        "gif_frames": gif_frames,
        **{name: round(seconds, 4) for name, seconds in timings.items()},
        "out": str(out),
        "files": ["episode.png", "episode.gif", "summary.json"],
    }


# ---------------------------------------------------------------------------------------- parser


def episode_args(p: argparse.ArgumentParser) -> None:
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
