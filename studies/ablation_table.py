"""What each ingredient of the learned row bought: a chain of paired differences on VALIDATION maps.

Reads ``studies.dqn_variants`` results (one or more JSON files of the same protocol: the same
validation maps, by SHA-256, and the same seeds; the script checks both) and, per n, takes the
named variants in the order given, each one adding an ingredient to the one before::

    python -m studies.ablation_table studies/results/dqn_variants_plus.json \\
        --chain base tb1 tb1u --out studies/results/ablation_plus.json

For each step it reports the fields it changes from the previous step, the variant's coverage at T = 100 and the paired difference to the
previous step and to the first one (per seed the mean over maps of a - b, which equals the
difference of the seeds' means over the same maps; Student t over seeds), and the difference
to greedy recorded by the run. No training happens here: every number is derived from the
files, which record the commit that produced them. Writes JSON (``--out``) and a Markdown
table beside it (same name, ``.md``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from jaxgen._io import atomic_write_text
from studies import dqn_variants
from studies._common import BenchRun, md_table, print_table


def load_variants(paths: list[Path]) -> tuple[dict[tuple[int, str], dict[str, Any]], dict]:
    """{(n, variant): row} over the files, and the protocol they share; raises ValueError when
    two files differ in maps or seeds, or name one (n, variant) twice with other numbers."""
    rows: dict[tuple[int, str], dict[str, Any]] = {}
    protocol: dict[str, Any] | None = None
    for path in paths:
        doc = json.loads(Path(path).read_text())
        if doc.get("benchmark") != "dqn_variants":
            raise ValueError(f"{path} is not a studies.dqn_variants result")
        this = {"validation_sha256": doc["validation_sha256"], "seeds": doc["seeds"]}
        if protocol is None:
            protocol = {**this, "greedy_T100": dict(doc["greedy_T100"])}
        elif {k: protocol[k] for k in this} != this:
            raise ValueError(f"{path}: other maps or seeds than {paths[0]} ({this} vs {protocol})")
        protocol["greedy_T100"].update(doc["greedy_T100"])
        for row in doc["rows"]:
            key = (int(row["num_agents"]), row["variant"])
            # The same run read twice agrees to float32 round-off (later commits compute the
            # per-map coverage on the host); anything more is another run under the same name.
            if key in rows and not np.allclose(rows[key]["per_seed"], row["per_seed"], atol=1e-4):
                raise ValueError(f"{path}: n={key[0]} {key[1]!r} differs from an earlier file")
            rows[key] = {**row, "file": str(path)}
    assert protocol is not None
    return rows, protocol


def paired(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """a - b, ``studies.dqn_variants.paired`` on the rows' per-seed means: the mean over maps of
    a - b is the difference of the seeds' means over the same maps."""
    return dqn_variants.paired(
        np.asarray(a["per_seed"])[:, None], np.asarray(b["per_seed"])[:, None]
    )


def chain_table(rows: dict, chain: list[str], agents: list[int]) -> list[dict[str, Any]]:
    """One entry per (n, step): coverage, changes, vs previous, vs first, vs greedy."""
    out = []
    for n in agents:
        missing = [v for v in chain if (n, v) not in rows]
        if missing:
            raise ValueError(f"n={n}: no variant {', '.join(missing)} in the files")
        first = rows[n, chain[0]]
        for i, name in enumerate(chain):
            row = rows[n, name]
            before = {} if i == 0 else rows[n, chain[i - 1]]["changes"]
            adds = {k: v for k, v in row["changes"].items() if before.get(k) != v}
            out.append({
                "num_agents": n, "variant": name, "changes": row["changes"], "adds": adds,
                "coverage_T100": row["coverage_T100"], "ci": row["ci"],
                "train_s": row["train_s"],
                "vs_previous": None if i == 0 else paired(row, rows[n, chain[i - 1]]),
                "vs_first": None if i == 0 else paired(row, first),
                "vs_greedy": row["vs_greedy"], "file": row["file"],
            })  # fmt: skip
    return out


def _fmt(p: dict[str, Any] | None) -> str:
    if p is None:
        return "-"
    star = "" if p["excludes_zero"] else " n.s."
    return f"{p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}]{star}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m studies.ablation_table",
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("files", type=Path, nargs="+", help="studies.dqn_variants JSON files")
    parser.add_argument("--chain", nargs="+", required=True, metavar="VARIANT",
                        help="variant names, each adding an ingredient to the one before")  # fmt: skip
    parser.add_argument("--agents", type=int, nargs="+", default=None,
                        help="agent counts (default: every n that has the whole chain)")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("studies/results/ablation_table.json"))
    args = parser.parse_args(argv)
    try:
        rows, protocol = load_variants(args.files)
        agents = args.agents or sorted(
            {n for n, _ in rows if all((n, v) in rows for v in args.chain)}
        )
        if not agents:
            raise ValueError(f"no n has every variant of {args.chain}")
        table = chain_table(rows, args.chain, agents)
    except (OSError, ValueError, KeyError) as err:
        parser.exit(2, f"python -m studies.ablation_table: error: {err}\n")
    run = BenchRun("ablation_table", False)
    columns = ["n", "step", "adds", "coverage [95%]", "- previous", "- first", "- greedy"]
    cells = [[r["num_agents"], r["variant"],
              ", ".join(f"{k}={v}" for k, v in r["adds"].items()) or "(baseline)",
              f"{r['coverage_T100']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}]",
              _fmt(r["vs_previous"]), _fmt(r["vs_first"]), _fmt(r["vs_greedy"])]
             for r in table]  # fmt: skip
    greedy = ", ".join(f"n={n} {protocol['greedy_T100'][str(n)]:.2f}%" for n in agents)
    title = (f"Ablation on validation maps, coverage@T=100, {len(protocol['seeds'])} seeds"
             f" (greedy: {greedy})")  # fmt: skip
    print_table(run.console, title, columns, cells)
    path = run.finish(args.out, {"chain": args.chain, "files": [str(f) for f in args.files],
                                 "protocol": protocol, "rows": table})  # fmt: skip
    note = ("Paired differences in coverage points (per seed on the same maps, Student t over"
            " seeds); n.s.: the interval includes 0.")  # fmt: skip
    atomic_write_text(
        path.with_suffix(".md"), f"# {title}\n\n{note}\n\n" + md_table(columns, cells)
    )


if __name__ == "__main__":
    main()
