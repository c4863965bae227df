"""The skeleton every benchmark script shares: command line, settings, a run's clock and JSON,
timing, random actions, peers, machine metadata and terminal output.

A script is run from the repository root as ``python -m bench.NAME [--quick] [--out PATH]``
(``bench`` is a package; nothing here edits ``sys.path``). Its shape:

    parser = bench_parser(__doc__, "NAME", quick="what --quick runs")   # --quick, --out
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("repeats", ...))      # mode + overrides
    run = BenchRun("NAME", args.quick)                                  # console, clock, load
    ...measure, print tables...
    run.finish(args.out, {"rows": rows, ...}, settings=settings)       # JSON + one line

The benchmarks time a jitted loop ``(carry, num_steps, *constants) -> carry`` whose step count is
a traced argument: it is lowered and compiled once (``compile_timed``), then calibrated and timed
(``time_steps``) so that each timed call lasts at least ``min_time`` seconds whatever one step
costs, without recompiling for a longer loop and without per-call dispatch overhead mattering.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import importlib
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from importlib import metadata as _metadata
from pathlib import Path
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

import jaxgen
from jaxgen._io import atomic_write_text, git_provenance, json_safe, progress

RESULTS_DIR = Path(__file__).resolve().parent / "results"
S = TypeVar("S")
T = TypeVar("T")


# ---------------------------------------------------------------------- command line


def bench_parser(
    doc: str | None,
    name: str,
    *,
    quick: str,
    out: Path | None = None,
    out_help: str = "JSON results file (written atomically)",
) -> argparse.ArgumentParser:
    """The parser of ``python -m bench.<name>``: ``--quick`` and ``--out`` (default
    ``bench/results/<name>.json``); the description is the first paragraph of ``doc``."""
    parser = argparse.ArgumentParser(
        prog=f"python -m bench.{name}", description=(doc or name).split("\n\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help=quick)
    parser.add_argument(
        "--out", type=Path, default=RESULTS_DIR / f"{name}.json" if out is None else out,
        help=out_help,
    )  # fmt: skip
    return parser


def at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type``: an int >= ``minimum`` (else a usage error, exit status 2)."""

    def parse(text: str) -> int:
        value = int(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def settings_from(args: argparse.Namespace, quick: S, full: S, fields: Iterable[str] = ()) -> S:
    """``quick`` or ``full`` (by ``--quick``), with every field in ``fields`` that the command
    line gives (not None) replaced; lists become tuples."""
    settings = quick if args.quick else full
    changes = {field: getattr(args, field) for field in fields}
    changes = {
        k: tuple(v) if isinstance(v, list) else v for k, v in changes.items() if v is not None
    }
    return dataclasses.replace(settings, **changes)


# ---------------------------------------------------------------------- one run


class BenchRun:
    """One run of a benchmark script: its console, wall clock, load average and JSON document.

    The document is ``{"benchmark", "mode", "settings", "wall_s", "load_average_1_5_15min",
    "metadata", **fields}``; ``finish`` writes it atomically and prints one line naming the file.
    """

    def __init__(self, name: str, quick: bool, console: Console | None = None) -> None:
        self.name = name
        self.mode = "quick" if quick else "full"
        self.console = Console() if console is None else console
        self._start = time.perf_counter()
        self._load_start = os.getloadavg()  # the machine may be shared: context for the numbers
        # The checkout the run started from: edits made while it runs are not in its numbers.
        self._git_start = git_provenance()

    def elapsed(self) -> float:
        """Seconds since the run started."""
        return time.perf_counter() - self._start

    def document(
        self,
        fields: dict[str, Any],
        *,
        settings: Any = None,
        packages: Iterable[str] = (),
        wall_s: float | None = None,
    ) -> dict[str, Any]:
        """The JSON document of the run (``wall_s``: now, unless given)."""
        head: dict[str, Any] = {"benchmark": self.name, "mode": self.mode}
        if settings is not None:
            head["settings"] = dataclasses.asdict(settings)
        return {
            **head,
            "wall_s": self.elapsed() if wall_s is None else wall_s,
            "load_average_1_5_15min": {
                "start": list(self._load_start),
                "end": list(os.getloadavg()),
            },
            "metadata": machine_metadata(packages, git=self._git_start),
            **fields,
        }

    def finish(self, out: str | os.PathLike, fields: dict[str, Any], **document: Any) -> Path:
        """Writes ``document(fields, **document)`` to ``out`` and prints where; returns the path."""
        doc = self.document(fields, **document)
        path = write_json_atomic(out, doc)
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        self.console.print(
            f"Total {doc['wall_s']:.0f} s (load average now {load}). Results written to {path}",
            soft_wrap=True,
        )
        return path

    def track(self, items: Iterable[T], describe: Callable[[T], str]) -> Iterator[T]:
        """Yields ``items`` under a progress bar showing ``describe(item)`` for the current one."""
        items = list(items)
        with make_progress(self.console) as bar:
            task = bar.add_task("starting", total=len(items))
            for item in items:
                bar.update(task, description=describe(item))
                yield item
                bar.advance(task)
            bar.update(task, description="done")


# ---------------------------------------------------------------------- timing


@dataclass(frozen=True)
class Timing:
    """Wall-clock times of the repeats of one measurement.

    Attributes:
      times: seconds per timed repeat; a repeat is one call running ``steps_per_call`` steps.
      steps_per_call: loop steps per timed call, calibrated so a call lasts about ``min_time``.
      calibration_calls: untimed calls made to warm up and calibrate (at least one).
      calibration_s: seconds those calls took together.
    """

    times: tuple[float, ...]
    steps_per_call: int
    calibration_calls: int
    calibration_s: float

    @property
    def median_s(self) -> float:
        return statistics.median(self.times)

    def rates(self, work_per_step: float) -> list[float]:
        """Units of work per second of each timed repeat (with ``time_interleaved``: per round)."""
        return [work_per_step * self.steps_per_call / t for t in self.times]

    def rate(self, work_per_step: float) -> float:
        """Units of work per second (e.g. env-steps), from the median repeat."""
        return work_per_step * self.steps_per_call / self.median_s


def compile_timed(fn: Callable, *args: Any) -> tuple[Callable, float]:
    """Lowers and compiles ``jax.jit(fn)`` for ``args``; returns (compiled, seconds it took)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def _timed_call(run: Callable[..., Any], carry: Any, steps: int, args: tuple) -> tuple[Any, float]:
    start = time.perf_counter()
    carry = jax.block_until_ready(run(carry, jnp.int32(steps), *args))
    return carry, time.perf_counter() - start


def time_steps(
    run: Callable[..., Any],
    carry: Any,
    *args: Any,
    repeats: int,
    min_time: float,
    max_steps: int = 1_000_000,
    long_call_s: float = 2.0,
) -> tuple[Timing, Any]:
    """Times ``run(carry, num_steps, *args) -> carry``, compiled with ``num_steps`` a traced int32.

    Calibration: calls with 1, then more and more steps (untimed; the first call doubles as the
    warm-up) until a call lasts ``min_time / 4``; the timed calls then run enough steps to last
    ``min_time`` each, so dispatch overhead stays negligible whatever a step costs. Each repeat
    ends with ``jax.block_until_ready``. A call longer than ``long_call_s`` is timed once, not
    ``repeats`` times, to bound the cost of very slow configurations. Returns the timing and the
    last carry (consume it, e.g. its checksum, so nothing the loop computed is dead).
    """
    calibrated, carry = _calibrate(run, carry, args, repeats, min_time, max_steps, long_call_s)
    times = []
    for _ in range(calibrated.repeats):
        carry, elapsed = _timed_call(run, carry, calibrated.steps, args)
        times.append(elapsed)
    return calibrated.timing(times), carry


@dataclass(frozen=True)
class _Calibrated:
    steps: int  # per timed call
    repeats: int  # timed calls (1 where a call is longer than long_call_s)
    calls: int  # calibration calls made
    calibration_s: float

    def timing(self, times: list[float]) -> Timing:
        return Timing(times=tuple(times), steps_per_call=self.steps,
                      calibration_calls=self.calls, calibration_s=self.calibration_s)  # fmt: skip


def _calibrate(run, carry, args, repeats, min_time, max_steps, long_call_s):
    """``time_steps``' calibration: (steps per timed call and repeats, the carry after it)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if min_time <= 0:
        raise ValueError(f"min_time must be > 0, got {min_time}")
    steps, calls, calibration_s = 1, 0, 0.0
    while True:
        carry, elapsed = _timed_call(run, carry, steps, args)
        calls, calibration_s = calls + 1, calibration_s + elapsed
        if elapsed >= min_time / 4 or steps >= max_steps:
            break
        steps = min(max_steps, steps * max(2, math.ceil(min_time / 4 / max(elapsed, 1e-6))))
    per_step = elapsed / steps
    steps = int(min(max_steps, max(1, math.ceil(min_time / per_step))))
    if per_step * steps > long_call_s:
        repeats = 1
    return _Calibrated(steps, repeats, calls, calibration_s), carry


def time_interleaved(
    cases: list[tuple[Callable[..., Any], Any, tuple[Any, ...]]],
    *,
    repeats: int,
    min_time: float,
    max_steps: int = 1_000_000,
    long_call_s: float = 2.0,
) -> list[tuple[Timing, Any]]:
    """``time_steps`` for several ``(run, carry, args)`` cases, their repeats taken in rounds.

    Each case is calibrated first (as ``time_steps`` does); then round r times repeat r of every
    case, one after the other. On a machine whose speed drifts (this 2-core VM's varies by up to
    ~1.7x between minutes and processes), the cases of one round see the same conditions, so
    ratios between them (round by round, ``Timing.rates``) are steadier than ratios of medians taken minutes
    apart. Every case gets the largest repeat count any case was calibrated to (a case slower
    than ``long_call_s`` per call is timed once per round all the same).
    """
    calibrated, carries = [], []
    for run, carry, args in cases:
        cal, carry = _calibrate(run, carry, args, repeats, min_time, max_steps, long_call_s)
        calibrated.append(cal)
        carries.append(carry)
    rounds = max(cal.repeats for cal in calibrated)
    times: list[list[float]] = [[] for _ in cases]
    for _ in range(rounds):
        for i, ((run, _, args), cal) in enumerate(zip(cases, calibrated, strict=True)):
            carries[i], elapsed = _timed_call(run, carries[i], cal.steps, args)
            times[i].append(elapsed)
    return [(cal.timing(t), c) for cal, t, c in zip(calibrated, times, carries, strict=True)]


# ---------------------------------------------------------------------- random actions


def random_actions(key: jax.Array, shape: tuple[int, ...], num_actions: int = 4) -> jax.Array:
    """Uniform random actions int32[shape] for a benchmark step, from one 32-bit draw of ``key``.

    Why not ``jax.random.randint(key, shape, ...)``: threefry for 12288 values (B=4096, n=3) costs
    more than a 10x10 env step itself (it alone caps a loop near 12M env-steps/s on this CPU), so
    the loop would time the RNG. Here the key gives one word, and each action is the top bits of
    an integer hash (``lowbias32``, Chris Wellons' hash-prospector) of (that word, flat index):
    one fused elementwise pass, deterministic from the key. The NumPy peer draws its actions
    before its timer starts, so this keeps the peers on an equal footing.
    """
    u32 = jnp.uint32
    size = math.prod(shape)
    x = jnp.arange(size, dtype=u32) ^ (jax.random.bits(key, (), u32) * u32(0x9E3779B1))
    x = (x ^ (x >> 16)) * u32(0x7FEB352D)
    x = (x ^ (x >> 15)) * u32(0x846CA68B)
    x = x ^ (x >> 16)
    # Multiply-shift maps the top 16 bits onto 0..num_actions-1 (exactly uniform for powers of 2).
    return (((x >> 16) * u32(num_actions)) >> 16).astype(jnp.int32).reshape(shape)


# ---------------------------------------------------------------------- peers

# Each peer of the ``bench`` extra: the modules a benchmark imports from it, and the install hint.
# (jumanji 1.1 imports dm-tree's ``tree`` without declaring it, so importing only ``jumanji`` is
# not enough to know the Cleaner peer will run: the check imports what the benchmark uses.)
PEER_MODULES: dict[str, tuple[str, ...]] = {
    "jumanji": (
        "jumanji",
        "jumanji.environments",
        "jumanji.environments.routing.cleaner.generator",
        "jumanji.wrappers",
    ),
    # bench.grid_peers: JAX grid worlds with egocentric views
    "xminigrid": ("xminigrid", "xminigrid.wrappers"),
    "navix": ("navix",),
    # bench.rejax_peer: rejax's DQN on jaxgen's gymnax adapter
    "rejax": ("rejax", "gymnax"),
}
PEER_INSTALL = "pip install -e '.[bench]'"


def rank_promotion_for(peer: bool) -> Any:
    """The ``jax.numpy_rank_promotion`` context to trace a benchmark part in: "allow" for a
    peer's own code (XLand-MiniGrid, Navix and rejax rely on implicit rank promotion, which
    jaxgen's tests forbid), the current setting for jaxgen's."""
    return jax.numpy_rank_promotion("allow" if peer else jax.config.jax_numpy_rank_promotion)


def peer_unavailable(name: str) -> str | None:
    """Why the peer ``name`` cannot run, as one line naming the missing module (None: it can).

    E.g. "not measured: tree not installed (pip install -e '.[bench]')".
    """
    for module in PEER_MODULES[name]:
        try:
            importlib.import_module(module)
        except ImportError as err:
            missing = getattr(err, "name", None) or module
            return f"not measured: {missing} not installed ({PEER_INSTALL})"
    return None


# ---------------------------------------------------------------------- files


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Writes ``obj`` as JSON to ``path`` via a temporary file in the same folder + ``os.replace``.

    A reader never sees a half-written file, and an interrupted run leaves the old file intact.
    Non-finite floats are written as ``null`` (strict JSON has no NaN / Infinity).
    """
    text = json.dumps(json_safe(obj), indent=2, sort_keys=False, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def md_table(columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A Markdown table (header, rule, one line per row), ending with a newline."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- metadata


def package_version(name: str) -> str | None:
    """Installed version of a distribution, or None if it is not installed."""
    try:
        return _metadata.version(name)
    except _metadata.PackageNotFoundError:
        return None


def machine_metadata(
    packages: Iterable[str] = (), git: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Where and with what a benchmark ran: versions, CPU count, platform, devices, date (UTC).
    ``git``: the commit and dirty flag when the run started (``BenchRun`` passes it); when the
    checkout changed while it ran, the end state is recorded beside it as ``git_at_end``."""
    devices = jax.devices()
    now = git_provenance()
    start = now if git is None else git
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]],
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "jax": jax.__version__,
        "jaxlib": package_version("jaxlib"),
        "jaxgen": jaxgen.__version__,
        **start,  # the commit (and dirty flag) of the checkout that ran it
        **({} if now == start else {"git_at_end": now}),
        "backend": jax.default_backend(),
        "devices": [f"{d.platform}:{d.device_kind}" for d in devices],
        "packages": {name: package_version(name) for name in packages},
    }


# ---------------------------------------------------------------------- terminal output


def make_progress(console: Console | None = None) -> Progress:
    """A rich progress bar: description (the config being measured), bar, M/N, elapsed, ETA."""
    return progress(
        SpinnerColumn(),
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
        interval=0.0,
    )


def print_table(
    console: Console,
    title: str,
    columns: Sequence[str],
    rows: Iterable[Sequence[Any]],
    numeric: Iterable[str] = (),
) -> None:
    """Prints ``rows`` as a rich table; columns named in ``numeric`` are right-aligned."""
    numeric = set(numeric)
    table = Table(title=title)
    for name in columns:
        table.add_column(name, justify="right" if name in numeric else "left")
    for row in rows:
        table.add_row(*(str(cell) for cell in row))
    console.print(table)


def si(value: float | None, digits: int = 3) -> str:
    """``12345678 -> '12.3M'``; for throughputs in tables."""
    if value is None or not math.isfinite(value):
        return "-"
    for threshold, suffix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= threshold:
            return f"{value / threshold:.{digits}g}{suffix}"
    return f"{value:.{digits}g}"
