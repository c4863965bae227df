"""``jaxgen bench``: the benchmark suite or single bench/ scripts (from a source checkout)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

from jaxgen.cli._common import HelpFormatter, UsageError, out_folder, prepare_out

BENCHES = (
    "env_throughput",
    "ga_throughput",
    "train_throughput",
    "train_profile",
    "sb3_peer",
    "device_scaling",
    "numpy_peer",
    "suite",
    "core_ceiling",
    "grid_peers",
    "rejax_peer",
    "study_floor",
    "observation_cost",
    "train_v2",
)


def add_commands(commands: Any) -> None:
    fmt = HelpFormatter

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


def source_root() -> Path:
    """The checkout that holds ``bench/`` (jaxgen/cli/bench.py -> the repository root)."""
    return Path(__file__).resolve().parents[2]


# Where each bench script writes when `jaxgen bench --out DIR` runs it: a folder (suite) or
# DIR/<name>.json.
_BENCH_OUT = {"suite": ""}


def bench_out_args(name: str, out: Path) -> list[str]:
    leaf = _BENCH_OUT.get(name, f"{name}.json")
    return ["--out", str(out / leaf) if leaf else str(out)]


def run_bench(args: argparse.Namespace) -> int:
    unknown = [name for name in args.names if name not in BENCHES]
    if unknown:
        raise UsageError(f"unknown benchmark {unknown[0]!r}; allowed: {', '.join(BENCHES)}")
    root = source_root()
    if not (root / "bench" / "__init__.py").is_file():
        raise UsageError(f"{root / 'bench'} not found: `jaxgen bench` runs from a source checkout")
    out = out_folder(args, "bench", "quick" if args.quick else "full")
    prepare_out(out, args.force)
    names = args.names or ["suite"]
    for name in names:
        command = [sys.executable, "-m", f"bench.{name}"] + (["--quick"] if args.quick else [])
        command += bench_out_args(name, out)
        print(f"$ {' '.join(command[1:])}", flush=True)
        code = subprocess.call(command, cwd=root)
        if code != 0:
            print(f"jaxgen: error: {name} exited with {code}", file=sys.stderr)
            return 1
    print(f"jaxgen bench: results in {out}")
    return 0
