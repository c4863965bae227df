"""Paired differences of two learned rows that live in two ``jaxgen reproduce`` results files.

    python scripts/pair_runs.py A/results.json METHOD_A B/results.json METHOD_B [--out FILE.json]

A row trained in one study run and a row trained in another can be paired exactly as one run
pairs them (``jaxgen.evaluate.paired_comparison`` for two learned rows: per training seed the
mean over maps of a - b, Student t over the seeds), provided both runs evaluated on the same map
set (SHA-256), with the same training seeds and evaluation seed: then seed s's mean of a - b over
the maps is seed s's mean of a minus seed s's mean of b, which ``per_seed`` records. Refuses (exit
2, one line) files that differ in any of these. Prints a table and writes JSON (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from jaxgen.experiments.outputs import pair_runs as pair  # the function the README's table uses


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="scripts/pair_runs.py", description=__doc__.split("\n")[0]
    )
    parser.add_argument("a", type=Path)
    parser.add_argument("method_a")
    parser.add_argument("b", type=Path)
    parser.add_argument("method_b")
    parser.add_argument("--out", type=Path, default=None, help="JSON file (written atomically)")
    args = parser.parse_args(argv)
    try:
        a, b = (json.loads(p.read_text()) for p in (args.a, args.b))
        rows = pair(a, args.method_a, b, args.method_b)
    except (OSError, ValueError, KeyError) as error:
        parser.exit(2, f"scripts/pair_runs.py: error: {error}\n")
    print(f"{args.method_a} - {args.method_b}, paired by seed (Student t, 95%):")
    for r in rows:
        mark = "" if r["excludes_zero"] else " (n.s.)"
        print(f"  n={r['num_agents']} {r['budget']:>5}: {r['mean']:+.2f}"
              f" [{r['ci'][0]:+.2f}, {r['ci'][1]:+.2f}]{mark}")  # fmt: skip
    if args.out:
        doc = {"a": {"file": str(args.a), "method": args.method_a,
                     "git_commit": a["meta"]["git_commit"]},
               "b": {"file": str(args.b), "method": args.method_b,
                     "git_commit": b["meta"]["git_commit"]},
               "map_set_sha256": a["meta"]["map_set_sha256"], "seeds": a["meta"]["seeds"],
               "command": ["scripts/pair_runs.py", *(argv if argv is not None else sys.argv[1:])],
               "rows": rows}  # fmt: skip
        folder = args.out.resolve().parent
        with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".json", delete=False) as f:
            json.dump(doc, f, indent=2)
        os.chmod(f.name, 0o644)
        os.replace(f.name, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
