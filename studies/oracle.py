"""The oracle row: how close to the makespan lower bound can a team get that knows the whole map?

The oracle (``jaxgen.baselines.oracle_planner``) is a centralised team planner (mTSP tours
planned at t = 0) that knows the whole map and every agent's position from t = 0: it uses MORE INFORMATION than
any online method, and is an upper reference, not a competitor. It runs on the same maps, start
cells, per-map keys and collision rule as the online planners beside it (``greedy``: each agent
on its own knowledge; ``greedy_split``: the coordinated split). Per n:

  * coverage at T = 100 (the paper's budget) and at the tight budget ceil(1.3 LB);
  * the share of maps each method covers completely within T = 200;
  * makespan / LB (steps to 100% over the map's lower bound) on the maps that EVERY method
    here finishes within T = 200, the speed issue's and the learned-hybrid issue's ratio
    (target for the learned hybrid at n = 5: <= 1.6).

Validation maps by default (``--stream validation``); the committed numbers use the held-out
set (``--stream heldout``, 1000 maps), as every reported row does.

    python -m studies.oracle [--quick] [--stream heldout] [--maps 1000] [--agents 1 2 3 4 5]
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from jaxgen.evaluate import EvalResult
from jaxgen.experiments import MapFamily, methods
from studies._common import BenchRun, at_least, print_table, study_parser

BUDGETS = ("T100", "tight", "T200")


def evaluate_at(ev: methods.Evaluation) -> dict[str, EvalResult]:
    return {"greedy": methods.greedy(ev), "greedy_split": methods.greedy_split(ev),
            "oracle": methods.oracle_row(ev)}  # fmt: skip


def summarize_n(n: int, results: dict[str, EvalResult]) -> dict[str, Any]:
    """One n: per method coverage / finished share / makespan over LB on the common maps."""
    ratios = {m: np.asarray(r.per_map["T200"].makespan_over_lb, np.float64)
              for m, r in results.items()}  # fmt: skip
    common = np.all([np.isfinite(v) for v in ratios.values()], axis=0)
    out: dict[str, Any] = {"num_agents": n, "common_maps": int(common.sum()),
                           "of": int(common.size), "methods": {}}  # fmt: skip
    for m, r in results.items():
        out["methods"][m] = {
            "coverage_T100": float(r.summary["T100"].coverage_mean),
            "coverage_tight": float(r.summary["tight"].coverage_mean),
            "finished_T200": float(np.isfinite(ratios[m]).mean()),
            "makespan_over_lb_common": float(ratios[m][common].mean()) if common.any() else None,
        }
    lb = next(iter(results.values())).lower_bound
    out["lb_mean"] = float(np.mean(lb))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__, "oracle", quick="n = 1 and 3, 20 validation maps")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--maps", type=at_least(1), default=None, help="maps of the stream")
    parser.add_argument("--stream", choices=("validation", "heldout"), default="validation")
    args = parser.parse_args(argv)
    agents = args.agents or ([1, 3] if args.quick else [1, 2, 3, 4, 5])
    num_maps = args.maps or (20 if args.quick else (200 if args.stream == "validation" else 1000))
    run = BenchRun("oracle", args.quick)
    family = MapFamily()
    stream = family.validation if args.stream == "validation" else family.heldout
    maps, meta, sha = stream(num_maps)
    rows = []
    for n in run.track(agents, lambda n: f"n={n}: greedy, greedy_split, oracle"):
        ev = methods.Evaluation(maps, sha, family.params, n, "private", 0, BUDGETS,
                                {"study": "oracle", "stream": args.stream})  # fmt: skip
        rows.append(summarize_n(n, evaluate_at(ev)))

    def fmt(v, spec):
        return "-" if v is None else format(v, spec)

    print_table(
        run.console,
        f"Oracle (knows the whole map: more information) beside the online planners,"
        f" {num_maps} {args.stream} maps",
        ["n", "method", "cov T100 %", "cov tight %", "done <= T200", "makespan/LB (common)"],
        [[r["num_agents"], m, f"{v['coverage_T100']:.2f}", f"{v['coverage_tight']:.2f}",
          f"{100 * v['finished_T200']:.1f}%",
          fmt(v["makespan_over_lb_common"], ".3f") + f" ({r['common_maps']}/{r['of']})"]
         for r in rows for m, v in r["methods"].items()],
    )  # fmt: skip
    run.finish(args.out, {"rows": rows, "budgets": list(BUDGETS), "stream": args.stream,
                          "map_set": meta, "map_set_sha256": sha,
                          "oracle_information": methods.ORACLE_INFORMATION})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
