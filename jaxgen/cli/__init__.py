"""Command-line interface: ``jaxgen <command> ...`` (also ``python -m jaxgen``).

One module per command group: ``demo`` (demo, render), ``study`` (reproduce, evaluate, ga),
``train``, ``bench``; shared helpers in ``_common``. Every user mistake exits with code 2 and one
line on stderr (``jaxgen: error: ...``), never a traceback. ``main`` returns the exit code; the
console script (``entry``) passes it to ``sys.exit``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import jax

import jaxgen
from jaxgen.cli import bench, demo, study, train
from jaxgen.cli._common import PROG, ArgumentParser, UsageError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one subparser per command."""
    parser = ArgumentParser(prog=PROG, description=jaxgen.__doc__)
    parser.add_argument("--version", action="version", version=f"{PROG} {jaxgen.__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    demo.add_commands(commands)
    study.add_commands(commands)
    train.add_commands(commands)
    bench.add_commands(commands)
    return parser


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


COMPILE_CACHE_VARIABLE = "JAXGEN_COMPILE_CACHE"


def enable_compile_cache() -> str | None:
    """Turns on JAX's persistent compilation cache for the console script; returns its folder.

    A second ``jaxgen reproduce`` (or ``train``, ``evaluate``) then loads its XLA programs from
    disk instead of compiling them again (the quick study compiles ~20 programs of 2-12 s each on
    this CPU). The programs are the same executables, so results are the same bits. The folder is
    ``$JAXGEN_COMPILE_CACHE`` or ``~/.cache/jaxgen/xla``; ``JAXGEN_COMPILE_CACHE=off`` disables
    it, as does a folder that cannot be created. ``main`` (what tests and notebooks call) leaves
    the cache alone.
    """
    where = os.environ.get(COMPILE_CACHE_VARIABLE, "")
    if where.lower() in ("off", "0", "false", "no"):
        return None
    folder = Path(where).expanduser() if where else Path.home() / ".cache" / "jaxgen" / "xla"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # Every program, not only those that took JAX's default 1 s to compile: the quick study
    # compiles ~70 small ones (bootstrap draws of each shape, evaluation steps) of 0.1-0.5 s,
    # which a warm run compiled again (13 s of it); a hit loads them in a few milliseconds.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return str(folder)


def entry() -> None:
    """The console script: ``main`` with its exit code (with the compile cache, see
    ``enable_compile_cache``).

    After an interruption (130) the process ends with ``os._exit``: a ``KeyboardInterrupt``
    that unwound out of a jitted call can leave XLA threads running, and the interpreter's
    shutdown then segfaulted (exit -11). Everything the command writes is written atomically
    before it returns, so skipping the shutdown loses nothing.
    """
    enable_compile_cache()
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
