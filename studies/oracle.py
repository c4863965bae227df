"""The oracle row: how close to the makespan lower bound can a team get that knows the whole map?

The oracle (``jaxgen.baselines.oracle_planner``) is a centralised team planner (mTSP tours
planned at t = 0) that knows the whole map and every agent's position from t = 0: it uses MORE INFORMATION than
any online method, and is an upper reference, not a competitor. It runs on the same maps, start
cells, per-map keys and collision rule as the online planners beside it (``greedy``: each agent
on its own knowledge; ``greedy_split``: the coordinated split). Per n:

  * coverage at T = 25, 50, 100 (the paper's budget) and at the tight budget ceil(1.3 LB),
    the study's budgets;
  * the share of maps each method covers completely within T = 200;
  * makespan / LB (steps to 100% over the map's lower bound) on the maps that EVERY method
    here finishes within T = 200, the speed issue's and the learned-hybrid issue's ratio
    (target for the learned hybrid at n = 5: <= 1.6).

Validation maps by default (``--stream validation``); the committed numbers use the held-out
set (``--stream heldout``, 1000 maps), as every reported row does.

``--v2 PLANS.npz`` adds ``oracle_v2`` (``jaxgen.baselines.routing_oracle``: the tours improved by
OR-Tools, ``--time-limit`` seconds per map and plan; needs the ``oracle`` extra; on each map and
budget the best of three plans by simulation: the plan that visits the most cells within the
budget, the makespan plan, the first oracle's plan; ``evaluate_v2``): its plans are read from
PLANS.npz where it has them and the file is written back with every new one, so a second run
gives the same bits; per n the plans' longest route against ``plan_tours``' and the LB, and the
budget plans' cells against the makespan plan's cut at the budget.

    python -m studies.oracle [--quick] [--stream heldout] [--maps 1000] [--agents 1 2 3 4 5]
                             [--v2 PLANS.npz [--time-limit 1.0]]

On two cores, two runs of different ``--agents`` (each with its own copy of the plans file) and
then ``--merge A.json B.json --v2 PLANS.npz --out RUN.json`` give the one file of all n (the
solver is single-threaded).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import zlib
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen.evaluate import EvalResult, paired_comparison
from jaxgen.experiments import MapFamily, methods
from studies._common import BenchRun, at_least, print_table, study_parser, write_json_atomic

BUDGETS = ("T25", "T50", "T100", "tight", "T200")
COVERAGE_BUDGETS = BUDGETS[:-1]  # the study's budgets; T200 is for the finished share


def evaluate_at(ev: methods.Evaluation, plans: Any = None) -> dict[str, EvalResult]:
    out = {"greedy": methods.greedy(ev), "greedy_split": methods.greedy_split(ev),
           "oracle": methods.oracle_row(ev)}  # fmt: skip
    if plans is not None:
        out["oracle_v2"] = evaluate_v2(ev, plans, out["oracle"])
    return out


def evaluate_v2(ev: methods.Evaluation, plans: Any, first: EvalResult) -> EvalResult:
    """oracle_v2: on each map and budget, the best of three map-knowing plans, chosen by
    simulating each from t = 0 with the episode's own key (the env and every plan are
    deterministic given it, so its episodes are those of the candidates run with the same key):
    the plan for that budget (``routing_oracle(budget=...)``: the most cells within it), the
    makespan plan, and the first oracle's plan (``first``); at T200 (only for the finished share)
    the last two. Coverage highest, then the earliest finish, then that order; the curve is the
    makespan plan's. ``meta["oracle_v2_choice"]`` counts the picks."""
    from jaxgen.baselines import routing_oracle
    from jaxgen.evaluate import TIGHT, budget_steps, summarize
    from jaxgen.experiments.family import oracle

    env, _ = oracle(*ev.shape, ev.num_agents)
    info = methods.ORACLE_INFORMATION
    base = ev.run(env, routing_oracle(env, plans), "oracle_v2", information=info)
    per_map, summary, choice = dict(base.per_map), dict(base.summary), {}
    for b in BUDGETS:
        candidates = {"makespan_plan": base.per_map[b], "oracle_plan": first.per_map[b]}
        if b in COVERAGE_BUDGETS:  # (T200: the makespan plan is the plan for it)
            budget = "tight" if b == TIGHT else budget_steps(b)
            own = ev.run(env, routing_oracle(env, plans, budget=budget), "oracle_v2",
                         information=info)  # fmt: skip
            candidates = {"budget_plan": own.per_map[b], **candidates}
        score = np.stack([1000.0 * np.asarray(m.coverage, np.float64)
                          - np.asarray(m.steps_to_100) for m in candidates.values()])  # fmt: skip
        pick = np.argmax(score, axis=0)  # the first of equal scores

        def chosen(*xs, pick=pick):
            return np.choose(pick, [np.asarray(x) for x in xs])

        per_map[b] = jax.tree.map(chosen, *candidates.values())
        key = jax.random.fold_in(jax.random.key(0), zlib.crc32(b.encode()))
        summary[b] = summarize(b, per_map[b], key)
        choice[b] = {c: int(np.sum(pick == i)) for i, c in enumerate(candidates)}
    meta = {**base.meta, "oracle_v2_choice": choice}
    return dataclasses.replace(base, per_map=per_map, summary=summary, meta=meta)


def plan_stats(plans: Any, n: int, results: dict[str, EvalResult]) -> dict[str, Any]:
    """Every v2 plan of n agents in the plans file (this run's maps and any that an earlier run
    with more maps solved): longest route (solver, plan_tours), the LB of this run's maps."""
    stats = [s for k, s in plans.stats.items() if f"-n{n}-" in k and "-T" not in k]
    budget = [s for k, s in plans.stats.items() if f"-n{n}-" in k and "-T" in k]
    lb = float(np.mean(next(iter(results.values())).lower_bound))
    solver = float(np.mean([s["makespan"] for s in stats]))
    heuristic = float(np.mean([s["heuristic_makespan"] for s in stats]))
    return {"plans": len(stats), "planned_makespan_mean": solver,
            "plan_tours_makespan_mean": heuristic, "lb_mean": lb,
            "planned_gap_to_lb": solver / lb - 1 if lb else None,
            "solve_s_mean": float(np.mean([s["solve_s"] for s in stats])),
            "budget_plans": len(budget),
            "budget_plan_cells_gained_mean": float(np.mean(
                [s["planned_cells"] - s["heuristic_cells"] for s in budget])) if budget else None,
            "budget_solve_s_mean": float(np.mean([s["solve_s"] for s in budget]))
            if budget else None}  # fmt: skip


def summarize_n(n: int, results: dict[str, EvalResult]) -> dict[str, Any]:
    """One n: per method coverage / finished share / makespan over LB on the common maps."""
    ratios = {m: np.asarray(r.per_map["T200"].makespan_over_lb, np.float64)
              for m, r in results.items()}  # fmt: skip
    common = np.all([np.isfinite(v) for v in ratios.values()], axis=0)
    out: dict[str, Any] = {"num_agents": n, "common_maps": int(common.sum()),
                           "of": int(common.size), "methods": {}}  # fmt: skip
    for m, r in results.items():
        out["methods"][m] = {
            **{f"coverage_{b}": float(r.summary[b].coverage_mean) for b in COVERAGE_BUDGETS},
            "finished_T200": float(np.isfinite(ratios[m]).mean()),
            "makespan_over_lb_common": float(ratios[m][common].mean()) if common.any() else None,
        }
    lb = next(iter(results.values())).lower_bound
    out["lb_mean"] = float(np.mean(lb))
    return out


def paired_v2(n: int, results: dict[str, EvalResult]) -> list[dict[str, Any]]:
    """oracle_v2 minus each other method, coverage at each budget of the study, paired by map
    (bootstrap over maps, 95% interval)."""
    out = []
    for other in ("greedy", "greedy_split", "oracle"):
        for budget in COVERAGE_BUDGETS:
            key = jax.random.fold_in(jax.random.key(0), 100 * n + len(out))
            d = paired_comparison(results["oracle_v2"], results[other], key, budget)
            out.append({"a": "oracle_v2", "b": other, "budget": budget, "mean": float(d.mean),
                        "ci95": [float(c) for c in d.ci]})  # fmt: skip
    return out


MERGE_SAME = ("benchmark", "mode", "budgets", "stream", "map_set_sha256", "oracle_v2_time_limit_s")


def merge(paths: list[str], out: str, plans_out: str | None, replace: bool = False) -> None:
    """One results file from runs of this study that differ only in their agent counts (the
    same maps, budgets and solver time limit; each n in one run only): their rows in order of n,
    the first run's fields, and per run its file, command, provenance and wall time. With
    ``plans_out`` the runs' plans files are joined into it (a map's plan is the same in every
    file that has it, or the merge is refused). ``replace``: a later run's rows and plans
    replace an earlier run's of the same n and map (a rerun of some n with newer code; each
    run's ``agents`` in ``merged_from`` says which rows it gave)."""
    docs = [json.loads(Path(p).read_text()) for p in paths]
    for key in MERGE_SAME:
        values = {json.dumps(d.get(key)) for d in docs}
        if len(values) > 1:
            raise ValueError(f"the runs differ in {key}: {sorted(values)}")
    agents = [r["num_agents"] for d in docs for r in d["rows"]]
    if len(set(agents)) != len(agents) and not replace:
        raise ValueError(f"an agent count is in more than one run: {sorted(agents)}")
    rows = {}  # n -> (run index, row): the last run that has n
    for i, d in enumerate(docs):
        for r in d["rows"]:
            rows[r["num_agents"]] = (i, r)
    doc = dict(docs[0])
    doc["rows"] = [rows[n][1] for n in sorted(rows)]
    doc["wall_s"] = max(d["wall_s"] for d in docs)
    doc["merged_from"] = [{"file": p, "wall_s": d["wall_s"], "metadata": d["metadata"],
                           "agents": [r["num_agents"] for r in d["rows"]
                                      if rows[r["num_agents"]][0] == i]}
                          for i, (p, d) in enumerate(zip(paths, docs, strict=True))]  # fmt: skip
    if plans_out is not None:
        from jaxgen.baselines import RoutePlans

        joined = RoutePlans.load(docs[0]["oracle_v2_plans_file"])
        for d in docs[1:]:
            more = RoutePlans.load(d["oracle_v2_plans_file"])
            for key, plan in more.plans.items():
                same = key not in joined.plans or np.array_equal(joined.plans[key], plan)
                if not same and not replace:
                    raise ValueError(f"the runs' plans files differ on map {key}")
                joined.plans[key], joined.stats[key] = plan, more.stats[key]
        joined.save(plans_out)
        doc["oracle_v2_plans_file"] = plans_out
    write_json_atomic(out, doc)
    print(f"merged {len(paths)} runs (n = {sorted(set(agents))}) into {out}")


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__, "oracle", quick="n = 1 and 3, 20 validation maps")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--maps", type=at_least(1), default=None, help="maps of the stream")
    parser.add_argument("--stream", choices=("validation", "heldout"), default="validation")
    parser.add_argument(
        "--v2",
        default=None,
        metavar="PLANS.npz",
        help="add oracle_v2 (OR-Tools); its per-map plans are kept in this file",
    )
    parser.add_argument("--time-limit", type=float, default=None,
                        help="oracle_v2: s per map (default 1.0, or the plans file's)")  # fmt: skip
    parser.add_argument(
        "--merge", nargs="+", default=None, metavar="RUN.json",
        help="join runs of the same maps made for different --agents (two processes: one CPU"
        " core each) into --out, their plans files into --v2",
    )  # fmt: skip
    parser.add_argument("--replace", action="store_true",
                        help="--merge: a later run's n and plans replace an earlier run's")  # fmt: skip
    args = parser.parse_args(argv)
    if args.merge:
        try:
            merge(args.merge, args.out, args.v2, args.replace)
        except (OSError, ValueError, KeyError) as error:
            parser.exit(2, f"{parser.prog}: error: --merge: {error}\n")
        return 0
    if args.time_limit is not None and args.time_limit <= 0:
        parser.error(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    plans = None
    if args.v2:
        from jaxgen.baselines import RoutePlans

        if os.path.exists(args.v2):
            try:
                plans = RoutePlans.load(args.v2)
            except (ValueError, OSError) as error:
                parser.error(f"--v2: {error}")
            if args.time_limit is not None and args.time_limit != plans.time_limit_s:
                parser.error(f"--time-limit {args.time_limit} differs from the"
                             f" {plans.time_limit_s} s of the plans in {args.v2}")  # fmt: skip
        else:
            plans = RoutePlans(time_limit_s=1.0 if args.time_limit is None else args.time_limit)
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
        results = evaluate_at(ev, plans)
        rows.append(summarize_n(n, results))
        if plans is not None:
            rows[-1]["oracle_v2_plans"] = plan_stats(plans, n, results)
            rows[-1]["oracle_v2_choice"] = results["oracle_v2"].meta["oracle_v2_choice"]
            rows[-1]["paired"] = paired_v2(n, results)
            plans.save(args.v2)

    def fmt(v, spec):
        return "-" if v is None else format(v, spec)

    print_table(
        run.console,
        f"Oracle (knows the whole map: more information) beside the online planners,"
        f" {num_maps} {args.stream} maps",
        ["n", "method", *(f"cov {b} %" for b in COVERAGE_BUDGETS), "done <= T200",
         "makespan/LB (common)"],
        [[r["num_agents"], m, *(f"{v[f'coverage_{b}']:.2f}" for b in COVERAGE_BUDGETS),
          f"{100 * v['finished_T200']:.1f}%",
          fmt(v["makespan_over_lb_common"], ".3f") + f" ({r['common_maps']}/{r['of']})"]
         for r in rows for m, v in r["methods"].items()],
    )  # fmt: skip
    if plans is not None:
        print_table(
            run.console,
            "oracle_v2 minus each method, coverage points (paired by map, 95% interval)",
            ["n", "minus", *COVERAGE_BUDGETS],
            [[r["num_agents"], other,
              *(f"{d['mean']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}]"
                for d in r["paired"] if d["b"] == other)]
             for r in rows for other in ("greedy", "greedy_split", "oracle")],
        )  # fmt: skip
    run.finish(args.out, {"rows": rows, "budgets": list(BUDGETS), "stream": args.stream,
                          "map_set": meta, "map_set_sha256": sha,
                          "oracle_information": methods.ORACLE_INFORMATION,
                          "oracle_v2_plans_file": args.v2,
                          "oracle_v2_time_limit_s": plans.time_limit_s if plans else None})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
