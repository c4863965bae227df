"""What every command of the CLI shares: the usage error, the help formatter, output folders,
argument checks and the multi-host set-up.

Every user mistake raises ``UsageError``; ``jaxgen.cli.main`` prints it as one line on stderr
(``jaxgen: error: ...``) and exits with code 2, never with a traceback.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
import uuid
from pathlib import Path
from typing import Any, NoReturn

from jaxgen.env import constants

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


class ArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise ``UsageError`` (no usage dump, no exit)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


# ---------------------------------------------------------------------------------------- output


def fresh_folder(parent: Path, tag: str) -> Path:
    """A not yet existing ``parent/<date-time>-<tag>[-k]``, so default runs never collide."""
    stem = f"{time.strftime('%Y%m%d-%H%M%S')}-{tag}"
    candidate, k = parent / stem, 1
    while candidate.exists():
        candidate, k = parent / f"{stem}-{k}", k + 1
    return candidate


def prepare_out(out: Path, force: bool) -> None:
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


def study_args(
    p: argparse.ArgumentParser, agents_default: Any = None, maps: bool = True,
    env_defaults: bool = True, one_agent_count: bool = False,
) -> None:  # fmt: skip
    """Options shared by reproduce / train / evaluate / ga (``agents_default`` None: several n,
    default from the study's config; an int: one n; ``maps``: the command evaluates on
    held-out maps and takes ``--maps``; ``env_defaults`` False: the grid options default to
    None, i.e. to the command's config, which fills them in; ``one_agent_count``: one n whose
    default, None, the config fills in)."""
    many = agents_default is None and not one_agent_count
    env = (10, 10, 0.2, "private") if env_defaults else (None,) * 4
    of_config = "" if env_defaults else " (default: the config's; the paper's: "
    p.add_argument(
        "--agents",
        type=int,
        nargs="+" if many else None,
        default=agents_default,
        help="agent counts n (default: 1..5; --quick: 1 3 5)"
        if many
        else "agent count n" + (" (default: the config's, 1)" if one_agent_count else ""),
    )
    p.add_argument(
        "--height", type=int, default=env[0], help="grid rows" + (of_config and of_config + "10)")
    )
    p.add_argument(
        "--width", type=int, default=env[1], help="grid columns" + (of_config and of_config + "10)")
    )
    p.add_argument(
        "--density", type=float, default=env[2],
        help="obstacle density in [0, 1)" + (of_config and of_config + "0.2)"),
    )  # fmt: skip
    p.add_argument(
        "--knowledge", choices=constants.KNOWLEDGE_MODES, default=env[3],
        help="map knowledge" + (of_config and of_config + "private)"),
    )  # fmt: skip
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


def config_args(p: argparse.ArgumentParser, presets: str | None = None) -> None:
    """The config-tree options every command with a config takes (``jaxgen.config``):
    ``--set PATH=VALUE ...``, ``--config FILE`` and, with ``presets`` (their names for the help),
    ``--preset NAME``."""
    if presets is not None:
        p.add_argument(
            "--preset", default=None, metavar="NAME", help=f"the config to start from: {presets}"
        )
    p.add_argument(
        "--config", default=None, metavar="FILE",
        help="start from the config a results file records (results.json, training.json,"
        " ga.json), e.g. to rerun it",
    )  # fmt: skip
    p.add_argument(
        "--set", nargs="+", default=[], metavar="PATH=VALUE", dest="overrides",
        help="set any setting of the config tree, applied after the other options, e.g."
        " --set dqn.lr=3e-4 ga.population_size=32 env.knowledge=shared (true/false, numbers,"
        " a,b,c for a list, none for an empty optional)",
    )  # fmt: skip


GRID_OPTIONS = ("height", "width", "density", "knowledge")  # the options of a config's env node


def base_config(args: argparse.Namespace, default: Any, reader: Any) -> Any:
    """The config a command starts from: ``--config FILE``'s (read by ``reader``) or
    ``default()``; the grid options and ``--agents`` not given are filled from it."""
    base = default() if args.config is None else config_of_file(args.config, reader)
    if getattr(args, "agents", None) is None and hasattr(base, "num_agents"):
        args.agents = base.num_agents if isinstance(base.num_agents, int) else list(base.num_agents)
    for name in GRID_OPTIONS:
        if getattr(args, name) is None:
            setattr(args, name, getattr(base.env, name))
    return base


def env_of_args(env: Any, args: argparse.Namespace) -> Any:
    """``env`` (an ``EnvConfig``) with the grid options' values."""
    import dataclasses

    return dataclasses.replace(env, **{name: getattr(args, name) for name in GRID_OPTIONS})


def config_of_file(path: str, reader: Any) -> Any:
    """The config recorded in a results file (``meta.config`` of a study's results.json, or the
    top-level ``config``), rebuilt by ``reader`` (e.g. ``ReproduceConfig.from_dict``); a file
    that cannot be read or holds no such config is a UsageError naming it."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise UsageError(f"--config {path}: cannot read it as JSON ({err})") from None
    data = doc.get("meta", {}).get("config") if isinstance(doc, dict) else None
    if data is None and isinstance(doc, dict):
        data = doc.get("config")
    if not isinstance(data, dict):
        raise UsageError(f"--config {path}: the file records no config (no meta.config or config)")
    try:
        return reader(data)
    except (TypeError, ValueError) as err:
        raise UsageError(f"--config {path}: {err}") from None


def override_args(config: Any, args: argparse.Namespace) -> Any:
    """``config`` with ``--set``'s items applied (``jaxgen.config.override``); a bad item is a
    UsageError naming it."""
    from jaxgen.config import override

    try:
        return override(config, args.overrides)
    except ValueError as err:
        raise UsageError(f"--set {err}") from None


# ------------------------------------------------------------------------------------ checks


def positive(name: str, value: Any, low: int = 1) -> None:
    if value is not None and value < low:
        raise UsageError(f"{name} must be >= {low}, got {value}")


def check_common(args: argparse.Namespace) -> tuple[int, ...]:
    agents = args.agents if isinstance(args.agents, list) else [args.agents]
    for n in agents:
        if n < 1:
            raise UsageError(f"--agents must be >= 1, got {n}")
    if len(set(agents)) != len(agents):
        raise UsageError(f"--agents must be distinct, got {agents}")
    positive("--height", args.height, 2)
    positive("--width", args.width, 2)
    cells = args.height * args.width
    if max(agents) > cells // 2:
        raise UsageError(
            f"--agents {max(agents)} is too many for a {args.height}x{args.width} grid"
            f" (at most {cells // 2})"
        )
    if not 0.0 <= args.density < 1.0:
        raise UsageError(f"--density must be in [0, 1), got {args.density}")
    positive("--maps", getattr(args, "maps", None))
    return tuple(agents)


def check_seeds(seeds: list[int] | None) -> None:
    if seeds is None:
        return
    for s in seeds:
        if not 0 <= s <= MAX_SEED:
            raise UsageError(f"--seeds must be in [0, 2**63 - 1], got {s}")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds must be distinct, got {seeds}")


def mesh_of(args: argparse.Namespace, num_seeds: int) -> Any:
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


def host_variables() -> list[str]:
    """The ``JAXGEN_*`` multi-host variables that are set."""
    import os

    from jaxgen.distributed import HOST_VARIABLES

    return [name for name in HOST_VARIABLES if os.environ.get(name)]


def start_hosts(command: str) -> bool:
    """``jax.distributed`` from the ``JAXGEN_*`` variables; True when this is a multi-host run.

    Only ``jaxgen train`` runs on several hosts (its seeds are split over all their devices);
    the other study commands refuse the variables rather than run once per host unawares.
    """
    from jaxgen.distributed import initialize

    if command != "train":
        given = host_variables()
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


def out_folder(args: argparse.Namespace, command: str, tag: str) -> Path:
    out = Path(args.out) if args.out else fresh_folder(Path("results") / command, tag)
    return out


def make_console():
    from rich.console import Console

    return Console()


def say_interrupted(err: Any, args: argparse.Namespace, out: Path) -> None:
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


def read_policy_file(path: Path) -> tuple[Any, Any, dict[str, Any], Any]:
    """``--policy FILE`` (from ``jaxgen train`` or ``jaxgen reproduce``): (policy, the env it
    was trained in, its metadata, its waypoints: int32[k, 2] for a GA policy, else None)."""
    import numpy as np

    from jaxgen.dqn import load_policy

    try:
        policy, env, meta = load_policy(path)
    except ValueError as err:
        raise UsageError(f"--policy: {err}") from None
    waypoints = np.asarray(meta.get("waypoints"), np.int32) if env.num_waypoints else None
    return policy, env, meta, waypoints


def read_map_file(path: str) -> tuple[Any, dict[str, Any], str]:
    """``--map-file FILE``: (maps with arrays (N, H, W), metadata, SHA-256); one-line usage
    error naming the map and the problem."""
    from jaxgen.evaluate import load_map_file

    try:
        return load_map_file(path)
    except ValueError as err:
        raise UsageError(f"--map-file: {err}") from None
