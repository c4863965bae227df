"""``jaxgen bench``: the benchmark suite or single bench/ scripts (from a source checkout).

``bench/`` holds the speed benchmarks only; the research studies (questions about quality) are
``studies/`` scripts, run as ``python -m studies.NAME``. Neither folder is in the wheel: from an
installed package without a checkout beside it, ``jaxgen bench`` says so in one line (exit 2).
"""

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
    "movers_throughput",
)

# The research studies: `python -m studies.NAME` from a source checkout (named here so that
# `jaxgen bench NAME` can point at them).
STUDIES = (
    "ablation_table",
    "dqn_learning",
    "dqn_variants",
    "ga_fitness",
    "ga_fitness_hybrid",
    "ga_horizon",
    "gap_closed",
    "generalisation",
    "heldout_baselines",
    "hint_followers",
    "ippo_jaxmarl",
    "moving",
    "observation_choice",
    "oracle",
    "paper_encoders",
    "paper_learning",
)


def add_commands(commands: Any) -> None:
    fmt = HelpFormatter

    bench = commands.add_parser(
        "bench",
        help="run the benchmark suite (bench/suite.py) or single bench/ scripts (source checkout)",
        description="Speed benchmarks, from a source checkout (git clone; bench/ is not in the"
        " wheel). Without names: the whole suite (env, GA, training, device scaling, peers)"
        " -> <out>/<date>.json, <date>.md and a PNG. With names: those scripts only, each"
        " writing into --out. Peers that are not installed are reported as 'not measured'."
        " The research studies (quality, not speed) are not run here: `python -m studies.NAME"
        " [--quick]` from the checkout's root, results in studies/results/.",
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
    """Where a source checkout would hold ``bench/``: the folder above the jaxgen package
    (jaxgen/cli/bench.py -> the repository root; site-packages for an installed wheel)."""
    return Path(__file__).resolve().parents[2]


def checkout_or_error(root: Path) -> Path:
    """``root`` if it holds the bench/ package, else a one-line ``UsageError`` (installed
    without a source checkout: bench/ is not in the wheel)."""
    if not (root / "bench" / "__init__.py").is_file():
        raise UsageError(
            "jaxgen bench runs the bench/ scripts of a source checkout (git clone the jaxgen"
            f" repository and pip install -e it); none found next to {root}"
        )
    return root


# Where each bench script writes when `jaxgen bench --out DIR` runs it: a folder (suite) or
# DIR/<name>.json.
_BENCH_OUT = {"suite": ""}


def bench_out_args(name: str, out: Path) -> list[str]:
    leaf = _BENCH_OUT.get(name, f"{name}.json")
    return ["--out", str(out / leaf) if leaf else str(out)]


def run_bench(args: argparse.Namespace) -> int:
    for name in args.names:
        if name in STUDIES:
            raise UsageError(
                f"{name} is a research study, not a benchmark: run `python -m studies.{name}`"
                " from the root of a source checkout"
            )
        if name not in BENCHES:
            raise UsageError(f"unknown benchmark {name!r}; allowed: {', '.join(BENCHES)}")
    root = checkout_or_error(source_root())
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
