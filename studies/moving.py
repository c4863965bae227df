"""Moving obstacles: which method degrades least as movers are added (issue 36's study).

Reads ``jaxgen reproduce`` runs that differ only in their moving obstacles (the same held-out
maps, training seeds and evaluation seed; ``--only greedy greedy_split ga_ddqn ga_ddqn+
--agents 1 3 5``, every row trained, searched and evaluated with its movers):

  k0        no movers (the paper's env)             ``--moving 0``
  k2, k4    2 / 4 random walkers                    ``--moving 2`` / ``--moving 4``
  patrol4   4 patrols on cycles drawn at reset      ``--moving 4 --mover-rule patrol``

and reports, per n, config and budget (T = 100 and the tight budget), each method's coverage,
its change from k0 and how that change compares with greedy's:

  * planners (``greedy``, ``greedy_split``, deterministic given the episode key): evaluated
    again here on the same maps with the same key (their means are checked against the runs'
    rows: the same episodes), then paired by map with k0 (bootstrap over maps, key 0);
  * learned rows (``ga_ddqn``: the paper's state; ``ga_ddqn+``: ours): paired by training seed
    with k0 (``jaxgen.experiments.outputs.pair_runs``: per seed the mean over maps of the
    difference, Student t over seeds);
  * "- greedy's change": per seed s, (L_s(k) - L_s(k0)) - (G(k) - G(k0)) with G greedy's mean
    over the same maps (Student t over seeds); for greedy_split, per map (bootstrap).
    A method degrades less than greedy where this interval is above 0.

    python -m studies.moving [--runs DIR] [--out FILE.json]   (default studies/results/moving_obstacles.json)

(``--runs``: the folder holding k0/ k2/ k4/ patrol4/, default ``bench/results/moving``.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen._io import atomic_write_text
from jaxgen.evaluate import bootstrap_ci, paired_comparison, student_t_ci
from jaxgen.experiments import MapFamily, methods
from jaxgen.experiments.outputs import pair_runs
from studies._common import RESULTS_DIR, BenchRun, md_table, print_table, study_parser

CONFIGS = ("k0", "k2", "k4", "patrol4")
PLANNERS = ("greedy", "greedy_split")
LEARNED = ("ga_ddqn", "ga_ddqn+")
BUDGETS = ("T100", "tight")
RUNS = Path("bench/results/moving")


def load_runs(folder: Path, configs=CONFIGS) -> dict[str, dict[str, Any]]:
    """config -> results.json of its run; checks they share maps, seeds and evaluation seed."""
    docs = {c: json.loads((folder / c / "results.json").read_text()) for c in configs}
    first = docs["k0"]["meta"]
    for name, doc in docs.items():
        for key in ("map_set_sha256", "seeds", "eval_seed"):
            if doc["meta"][key] != first[key]:
                raise ValueError(f"{name} differs from k0 in meta.{key}")
    return docs


def row_of(doc: dict, method: str, n: int, budget: str) -> dict[str, Any]:
    for row in doc["rows"]:
        if (row["method"], row["num_agents"], row["budget"]) == (method, n, budget):
            return row
    raise KeyError(f"no row {method} n={n} {budget}")


def planner_results(doc: dict, n: int) -> dict[str, Any]:
    """The planners of one run evaluated again (same maps, key and movers as the run's)."""
    meta = doc["meta"]
    env = meta["config"]["env"]
    family = MapFamily(env["family"], env["height"], env["width"], env["density"])
    maps, _, sha = family.heldout(meta["num_maps"])
    if sha != meta["map_set_sha256"]:
        raise ValueError("the held-out maps' SHA-256 differs from the run's")
    ev = methods.Evaluation(
        maps, sha, family.params, n, env["knowledge"], meta["eval_seed"], BUDGETS + ("T25",),
        movers=(env.get("moving_obstacles", 0), env.get("mover_rule", "random")),
    )  # fmt: skip
    out = {"greedy": methods.greedy(ev), "greedy_split": methods.greedy_split(ev)}
    for name, result in out.items():  # the same episodes as the run's rows
        for budget in BUDGETS:
            ours = float(result.summary[budget].coverage_mean)
            theirs = row_of(doc, name, n, budget)["coverage_mean"]
            if abs(ours - theirs) > 1e-6:
                raise ValueError(f"{name} n={n} {budget}: {ours} here, {theirs} in the run")
    return out


def _interval(mean: float, low: float, high: float, unit: str) -> dict[str, Any]:
    return {"mean": float(mean), "ci": [float(low), float(high)], "interval": unit,
            "excludes_zero": bool(low > 0 or high < 0)}  # fmt: skip


def seed_means(doc: dict, method: str, n: int, budget: str) -> np.ndarray:
    return np.array([r[budget]["coverage_mean"] for r in doc["per_seed"][f"{method}-n{n}"]])


def changes(docs, planners, n) -> list[dict[str, Any]]:
    """One row per (config, method, budget) at n: coverage, change from k0, change minus
    greedy's change (the learned rows the runs have: a smaller run may leave one out)."""
    rows, key = [], jax.random.key(0)
    present = {r["method"] for r in docs["k0"]["rows"]}
    for config in docs:
        for method in PLANNERS + tuple(m for m in LEARNED if m in present):
            for budget in BUDGETS:
                row = {"config": config, "num_agents": n, "method": method, "budget": budget,
                       "coverage": row_of(docs[config], method, n, budget)["coverage_mean"]}  # fmt: skip
                if config != "k0":
                    row["minus_k0"], row["change_minus_greedys"] = _change(
                        docs, planners, config, method, n, budget, key
                    )
                rows.append(row)
    return rows


def _change(docs, planners, config, method, n, budget, key):
    greedy = [float(planners[c]["greedy"].summary[budget].coverage_mean) for c in (config, "k0")]
    greedy_change = greedy[0] - greedy[1]
    if method in PLANNERS:
        a, b = planners[config][method], planners["k0"][method]
        d = paired_comparison(a, b, key, budget)
        change = _interval(d.mean, *d.ci, "bootstrap_over_maps")
        if method == "greedy":
            return change, None
        per_map = (a.per_map[budget].coverage - b.per_map[budget].coverage) - (
            planners[config]["greedy"].per_map[budget].coverage
            - planners["k0"]["greedy"].per_map[budget].coverage
        )
        low, high = bootstrap_ci(per_map, key)
        return change, _interval(per_map.mean(), low, high, "bootstrap_over_maps")
    (d,) = [
        r for r in pair_runs(docs[config], method, docs["k0"], method)
        if r["num_agents"] == n and r["budget"] == budget
    ]  # fmt: skip
    change = _interval(d["mean"], *d["ci"], "student_t_over_seeds")
    per_seed = seed_means(docs[config], method, n, budget) - seed_means(
        docs["k0"], method, n, budget
    )
    mean, low, high = student_t_ci(per_seed - greedy_change)
    return change, _interval(mean, low, high, "student_t_over_seeds")


def least_degraded(rows: list[dict]) -> list[dict[str, Any]]:
    """Per (n, config, budget): the method whose coverage fell least from k0."""
    out = []
    keys = sorted({(r["num_agents"], r["config"], r["budget"]) for r in rows if "minus_k0" in r})
    for n, config, budget in keys:
        group = [r for r in rows if (r["num_agents"], r["config"], r["budget"]) == (n, config,
                                                                                    budget)]  # fmt: skip
        best = max(group, key=lambda r: r["minus_k0"]["mean"])
        out.append({"num_agents": n, "config": config, "budget": budget,
                    "method": best["method"], "minus_k0": best["minus_k0"]["mean"],
                    "vs_greedy": best.get("change_minus_greedys")})  # fmt: skip
    return out


def _show(d: dict | None) -> str:
    if d is None:
        return "—"
    mark = "" if d["excludes_zero"] else " n.s."
    return f"{d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]{mark}"


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__, "moving", quick="the same (reads committed runs)",
                          out=RESULTS_DIR / "moving_obstacles.json")  # fmt: skip
    parser.add_argument("--runs", type=Path, default=RUNS, help="folder with k0/ k2/ k4/ patrol4/")
    parser.add_argument("--configs", nargs="+", choices=CONFIGS, default=list(CONFIGS),
                        help="the runs to compare (k0 always; default: all four)")  # fmt: skip
    args = parser.parse_args(argv)
    configs = tuple(c for c in CONFIGS if c in args.configs or c == "k0")
    run = BenchRun("moving", args.quick)
    try:
        docs = load_runs(args.runs, configs)
    except (OSError, ValueError, KeyError) as error:
        parser.exit(2, f"python -m studies.moving: error: {error}\n")
    agents = sorted({r["num_agents"] for r in docs["k0"]["rows"]})
    rows: list[dict[str, Any]] = []
    for n in run.track(agents, lambda n: f"n={n}: planners on every config"):
        planners = {c: planner_results(docs[c], n) for c in configs}
        rows += changes(docs, planners, n)
    columns = ["n", "config", "method", "budget", "coverage %", "- k0", "- greedy's change"]
    table = [[r["num_agents"], r["config"], r["method"], r["budget"], f"{r['coverage']:.2f}",
              _show(r.get("minus_k0")), _show(r.get("change_minus_greedys"))] for r in rows]  # fmt: skip
    print_table(run.console, "Coverage with moving obstacles (held-out maps; paired)", columns,
                table)  # fmt: skip
    least = least_degraded(rows)
    runs = {c: {"file": str(args.runs / c / "results.json"),
                "git_commit": docs[c]["meta"]["git_commit"],
                "env": docs[c]["meta"]["config"]["env"]} for c in configs}  # fmt: skip
    md = args.out.with_suffix(".md")
    atomic_write_text(
        md,
        "# Coverage with moving obstacles\n\n"
        f"`python -m studies.moving` over {', '.join(configs)} "
        f"({docs['k0']['meta']['num_maps']} held-out maps, seeds {docs['k0']['meta']['seeds']}).\n\n"
        + md_table(columns, table)
        + "\n",
    )
    run.finish(args.out, {"runs": runs, "rows": rows, "least_degraded": least,
                          "configs": list(configs), "budgets": list(BUDGETS)})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
