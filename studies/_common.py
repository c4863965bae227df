"""The studies' share of the benchmark skeleton (``bench/_common.py``): the same command line, run
record (``BenchRun``: clock, load, provenance, JSON) and terminal output, with
``python -m studies.NAME`` as the program and ``studies/results/`` as the default output.

A study answers a question about quality (coverage on validation or held-out maps), not speed. It
is run from the repository root as ``python -m studies.NAME [--quick] [--out PATH]``; its shape is
that of a bench script (see ``bench/_common.py``) with ``study_parser`` for ``bench_parser``.
Studies import from ``bench`` (this skeleton; ``bench.study_floor``'s FLOP count); ``bench`` never
imports ``studies`` (a contract of ``[tool.importlinter]`` in pyproject.toml).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    machine_metadata,
    md_table,
    print_table,
    settings_from,
    write_json_atomic,
)

__all__ = [
    "RESULTS_DIR",
    "BenchRun",
    "at_least",
    "machine_metadata",
    "md_table",
    "print_table",
    "settings_from",
    "study_parser",
    "write_json_atomic",
]

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def study_parser(
    doc: str | None,
    name: str,
    *,
    quick: str,
    out: Path | None = None,
    out_help: str = "JSON results file (written atomically)",
) -> argparse.ArgumentParser:
    """The parser of ``python -m studies.<name>``: ``--quick`` and ``--out`` (default
    ``studies/results/<name>.json``); the description is the first paragraph of ``doc``."""
    default = RESULTS_DIR / f"{name}.json" if out is None else out
    parser = bench_parser(doc, name, quick=quick, out=default, out_help=out_help)
    parser.prog = f"python -m studies.{name}"
    return parser
