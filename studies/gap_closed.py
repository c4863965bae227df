"""How much of the gap from greedy_split to the oracle does the best learned row close?

Reads two committed files of the SAME held-out maps and evaluation keys: the full study
(``bench/results/reproduce_full/results.json``: every row of Table 1) and the oracle study
(``studies/results/oracle_v2_heldout.json``: greedy, greedy_split, the first oracle and oracle
v2). It first checks that they are the same episodes: the planners that both run (greedy,
greedy_split) have the same coverage in both at every n and budget. Then per n and budget
(T = 25, 50, 100 and the tight budget):

  * oracle v2's coverage against every online row of the study (the upper reference must be at
    least each of them);
  * for the learned row ``--method`` (default ``ga_ddqn+``, our best), the share of the gap
    closed, (row - greedy_split) / (oracle_v2 - greedy_split), with the row's paired difference
    to greedy_split from the study (an interval over seeds) and oracle v2's to greedy_split from
    the oracle study (over maps). A negative share: the row is below greedy_split.

    python -m studies.gap_closed [--method ga_ddqn+]

(from the repository root; writes ``--out`` JSON, default studies/results/gap_closed.json).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from studies._common import BenchRun, print_table, study_parser

ROOT = Path(__file__).resolve().parents[1]
STUDY = "bench/results/reproduce_full/results.json"
ORACLE = "studies/results/oracle_v2_heldout.json"
BUDGETS = ("T25", "T50", "T100", "tight")
SHARED = ("greedy", "greedy_split")  # rows both files compute on the same episodes
PLANNERS = ("random_walk", "random_waypoints", "random_waypoints_only", "greedy", "greedy_split")
TOLERANCE = 1e-3  # points: the two files round-trip float32 means differently


def gap_closed(study: dict[str, Any], oracle: dict[str, Any], method: str) -> dict[str, Any]:
    """The per-n, per-budget rows of the module docstring.

    Raises:
      ValueError: the files are not of the same maps, or a shared planner's coverage differs
        (not the same episodes), or ``method`` is not a row of the study.
    """
    if study["meta"]["map_set_sha256"] != oracle["map_set_sha256"]:
        raise ValueError("the study and the oracle run are not of the same map set (SHA-256)")
    rows = {(r["method"], r["num_agents"], r["budget"]): r["coverage_mean"]
            for r in study["rows"] if r["coverage_mean"] is not None}  # fmt: skip
    if not any(m == method for m, _, _ in rows):
        raise ValueError(f"{method!r} is not a row of the study")
    diffs = {(c["num_agents"], c["budget"]): c for c in study["comparisons"]
             if (c["a"], c["b"], c["metric"]) == (method, "greedy_split", "coverage")}  # fmt: skip
    online = sorted({m for m, _, _ in rows})
    out = []
    for row in oracle["rows"]:
        n, methods = row["num_agents"], row["methods"]
        paired = {d["budget"]: d for d in row["paired"] if d["b"] == "greedy_split"}
        for budget in BUDGETS:
            key = f"coverage_{budget}"
            for planner in SHARED:
                here, there = rows[planner, n, budget], methods[planner][key]
                if abs(here - there) > TOLERANCE:
                    raise ValueError(f"{planner} at n={n}, {budget}: {here} in the study,"
                                     f" {there} in the oracle run: not the same episodes")  # fmt: skip
            top = methods["oracle_v2"][key]
            split = methods["greedy_split"][key]
            learned = rows.get((method, n, budget))
            best_online = max((rows[m, n, budget], m) for m in online if (m, n, budget) in rows)
            planners = [m for m in PLANNERS if (m, n, budget) in rows]
            entry = {
                "num_agents": n, "budget": budget, "oracle_v2": top, "greedy_split": split,
                method: learned, "best_online": best_online[0], "best_online_row": best_online[1],
                "oracle_v2_at_least_every_online_row": bool(top >= best_online[0]),
                "best_planner": max(rows[m, n, budget] for m in planners),
                "oracle_v2_minus_greedy_split": paired.get(budget),
                f"{method}_minus_greedy_split": _diff(diffs.get((n, budget))),
                "share_of_gap_closed": None if learned is None or top <= split
                else (learned - split) / (top - split),
            }  # fmt: skip
            out.append(entry)
    return {"method": method, "rows": out, "online_rows": online}


def _diff(c: dict[str, Any] | None) -> dict[str, Any] | None:
    if c is None:
        return None
    return {"mean": c["mean"], "ci": c["ci"], "excludes_zero": c["excludes_zero"]}


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "gap_closed", quick="the same (the study only reads files)")
    parser.add_argument("--method", default="ga_ddqn+", help="the learned row (default ga_ddqn+)")
    args = parser.parse_args(argv)
    run = BenchRun("gap_closed", args.quick)
    study, oracle = (json.loads((ROOT / p).read_text()) for p in (STUDY, ORACLE))
    try:
        found = gap_closed(study, oracle, args.method)
    except ValueError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    method = args.method

    def fmt(d):
        return "—" if d is None else f"{d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]"

    def fmt95(d):
        return "—" if d is None else f"{d['mean']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}]"

    print_table(
        run.console,
        f"Share of the greedy_split -> oracle v2 gap that {method} closes (held-out maps)",
        ["n", "budget", "oracle_v2", "greedy_split", method, "oracle - split",
         f"{method} - split", "share"],
        [[r["num_agents"], r["budget"], f"{r['oracle_v2']:.2f}", f"{r['greedy_split']:.2f}",
          "—" if r[method] is None else f"{r[method]:.2f}",
          fmt95(r["oracle_v2_minus_greedy_split"]), fmt(r[f"{method}_minus_greedy_split"]),
          "—" if r["share_of_gap_closed"] is None else f"{r['share_of_gap_closed']:+.2f}"]
         for r in found["rows"]],
    )  # fmt: skip
    run.finish(args.out, {**found, "study_file": STUDY, "oracle_file": ORACLE,
                          "study_commit": study["meta"]["git_commit"],
                          "oracle_commit": oracle["metadata"].get("git_commit"),
                          # a merged oracle file: the commit of each run and the n it gave
                          "oracle_runs": [{"agents": m["agents"],
                                           "git_commit": m["metadata"].get("git_commit")}
                                          for m in oracle.get("merged_from", [])]})  # fmt: skip


if __name__ == "__main__":
    main()
