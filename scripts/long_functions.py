#!/usr/bin/env python3
"""Lists the longest functions of jaxgen/ by their own lines of code.

    .venv/bin/python scripts/long_functions.py [--top N] [--max 60]

A function's own lines run from its first body statement after the docstring to its last line
(``end_lineno``): blank and comment-only lines inside count as they appear, nested functions and
classes count as part of the function that holds them (and are listed on their own too), the
signature, decorators and docstring do not. ``--max M`` exits 1 where a function over ``M`` own
lines lacks the phrase "longer than 60 lines" (the house's reason marker; case and whitespace,
line breaks included, are normalised before matching) in its docstring, and lists those
functions.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "jaxgen"
REASON = "longer than 60 lines"

Function = ast.FunctionDef | ast.AsyncFunctionDef


def own_lines(node: Function) -> int:
    """The lines from the first body statement after the docstring to the function's last."""
    body = node.body
    if ast.get_docstring(node, clean=False) is not None:
        body = body[1:]
    if not body:
        return 0
    return node.end_lineno - body[0].lineno + 1


def has_reason(node: Function) -> bool:
    """Whether the docstring gives the reason marker (case and whitespace normalised)."""
    doc = ast.get_docstring(node, clean=False) or ""
    return REASON in " ".join(doc.lower().split())


def _visit(node: ast.AST, where: str, prefix: str, found: list) -> None:
    """Appends the functions under ``node`` (nested ones too) to ``found``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
            name = f"{prefix}{child.name}"
            found.append((own_lines(child), f"{where}:{name}", has_reason(child)))
            _visit(child, where, f"{name}.<locals>.", found)
        elif isinstance(child, ast.ClassDef):
            _visit(child, where, f"{prefix}{child.name}.", found)
        else:
            _visit(child, where, prefix, found)


def functions(package: Path = PACKAGE) -> list[tuple[int, str, bool]]:
    """Every function and method under ``package``: (own lines, path:qualname, has a reason),
    the longest first."""
    found: list[tuple[int, str, bool]] = []
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        _visit(tree, path.relative_to(package.parent).as_posix(), "", found)
    return sorted(found, key=lambda row: (-row[0], row[1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=10, help="how many to list (default 10)")
    parser.add_argument(
        "--max",
        type=int,
        default=None,
        help=f"exit 1 if a function over this many own lines lacks {REASON!r} in its docstring",
    )
    args = parser.parse_args(argv)
    rows = functions()
    width = max([len(name) for _, name, _ in rows[: args.top]] + [len("function")])
    print(f"{'lines':>5}  {'function':<{width}}  reason")
    for lines, name, reason in rows[: args.top]:
        print(f"{lines:>5}  {name:<{width}}  {'yes' if reason else ''}")
    if args.max is None:
        return 0
    offenders = [(lines, name) for lines, name, reason in rows if lines > args.max and not reason]
    if offenders:
        print(f"\n{len(offenders)} function(s) over {args.max} lines without {REASON!r}:")
        for lines, name in offenders:
            print(f"{lines:>5}  {name}")
        return 1
    print(f"\nno function over {args.max} lines lacks {REASON!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
