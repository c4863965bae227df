#!/usr/bin/env python3
"""Writes the README's Table 1 from a committed study's results.json (default: the full study,
bench/results/reproduce_full/results.json, with the rows it lacks from the other runs of
``README_TABLE_SOURCES``): replaces the block between the table1 markers.

    .venv/bin/python scripts/readme_table1.py [RESULTS_JSON [EXTRA_RESULTS_JSON ...]]

tests/test_readme.py checks that the README's block equals what this script writes."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from jaxgen._io import atomic_write_text
from jaxgen.experiments.outputs import README_TABLE_END, README_TABLE_SOURCES, readme_table1

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    paths = argv or list(README_TABLE_SOURCES)
    for path in paths:
        if not (ROOT / path).is_file():
            print(f"readme_table1: {path} is not a file", file=sys.stderr)
            return 2
    docs = [json.loads((ROOT / p).read_text()) for p in paths]
    table = readme_table1(docs[0], paths[0], list(zip(docs[1:], paths[1:], strict=True)))
    path = paths[0]
    readme = ROOT / "README.md"
    text = readme.read_text()
    block = re.compile(r"<!-- table1: .*?" + re.escape(README_TABLE_END), flags=re.S)
    if not block.search(text):
        print("readme_table1: README.md has no table1 markers", file=sys.stderr)
        return 2
    atomic_write_text(readme, block.sub(lambda _: table, text, count=1))
    print(f"README.md: Table 1 from {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
