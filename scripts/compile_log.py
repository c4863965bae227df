"""Where a run's compile time goes, from its ``JAX_LOG_COMPILES=1`` log: JSON on stdout.

    JAX_LOG_COMPILES=1 .venv/bin/jaxgen reproduce --quick --no-progress > run.log 2>&1
    python3 scripts/compile_log.py run.log [--top 10]

Sums JAX's own log lines: tracing (``Finished tracing <fn> for jit``), lowering to MLIR
(``Finished jaxpr to MLIR module conversion``), and XLA compilation, split into programs loaded
from the persistent compile cache (the line before says ``Persistent compilation cache hit``)
and programs compiled; with the programs that cost most in each. The seconds are what JAX
measured in the process, so they are part of the run's wall time, not extra.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import sys

TRACE = re.compile(r"Finished tracing (\S+) for jit in ([0-9.]+) sec")
LOWER = re.compile(r"Finished jaxpr to MLIR module conversion (\S+) in ([0-9.]+) sec")
COMPILE = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.]+) sec")
HIT = "Persistent compilation cache hit"


def summarise(lines: list[str], top: int) -> dict:
    parts = {name: collections.Counter() for name in ("trace", "lower", "cache_load", "compile")}
    counts = collections.Counter()
    for i, line in enumerate(lines):
        for kind, pattern in (("trace", TRACE), ("lower", LOWER), ("compile", COMPILE)):
            match = pattern.search(line)
            if match is None:
                continue
            if kind == "compile" and i > 0 and HIT in lines[i - 1]:
                kind = "cache_load"
            parts[kind][match.group(1)] += float(match.group(2))
            counts[kind] += 1
    return {
        kind: {
            "seconds": round(sum(by_name.values()), 2),
            "programs": counts[kind],
            "top": [[name, round(s, 2)] for name, s in by_name.most_common(top)],
        }
        for kind, by_name in parts.items()
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("--top", type=int, default=10)
    args = parser.parse_args(argv)
    try:
        with open(args.log) as f:
            lines = f.read().splitlines()
    except OSError as err:
        print(f"compile_log: cannot read {args.log}: {err.strerror}", file=sys.stderr)
        return 2
    summary = summarise(lines, args.top)
    summary["total_s"] = round(sum(part["seconds"] for part in summary.values()), 2)
    json.dump(summary, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
