"""Which GA fitness for the paper's GA column? W* from three fitnesses, scored as waypoints only.

The paper's GA-only (Table 1's GA column, ``ga_waypoints``: agents visit W* in order and stop)
scores plans by a geometric fitness, f(W) = alpha * W_c - beta * W_o (``ga.fitness.geometric``:
the share of cells within the coverage radius of a waypoint, minus the waypoints' overlap). The
study's GA scores them by rollouts of the follower that goes on as greedy frontier after its last
waypoint (``ga``). This study runs Stage 1 as the study does (``ReproduceConfig().ga_config(n)``:
k(n), the horizon, 5 seeds each on its own training maps) with three fitnesses:

  frontier        rollouts of the frontier-continuing follower (today's W*, the ``ga`` row's)
  waypoints_only  rollouts of the follower that stops (``jaxgen.baselines.waypoints_only``)
  geometric       the paper's W_c / W_o

and evaluates each W* both ways on the first N maps of the VALIDATION stream at T = 100 and the
tight budget: ``ga_waypoints`` (the paper's GA column) and ``ga``. Paired differences of every
fitness against ``frontier`` (Student t over seeds, per seed the mean over maps). A fitness
replaces ``frontier`` for a row only if it is better at every n with an interval above 0 at
T = 100.

    python -m studies.ga_fitness            # n = 1..5, 5 seeds, 200 maps
    python -m studies.ga_fitness --quick    # n = 1, 3; 2 seeds, 50 maps

(from the repository root; writes ``--out`` JSON, default studies/results/ga_fitness.json).
"""

from __future__ import annotations

import dataclasses

from jaxgen.baselines import waypoints_only
from jaxgen.evaluate import paired_comparison
from jaxgen.experiments import MapFamily, ReproduceConfig, follower, methods, rollout_fitness
from jaxgen.experiments.hybrid import run_ga_stage
from jaxgen.ga import make_fitness
from studies._common import BenchRun, print_table, settings_from, study_parser

FITNESSES = ("frontier", "waypoints_only", "geometric")
ROWS = ("ga_waypoints", "ga")
BUDGETS = ("T100", "tight")


@dataclasses.dataclass(frozen=True)
class Settings:
    agents: tuple[int, ...] = (1, 2, 3, 4, 5)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    num_maps: int = 200


QUICK = Settings(agents=(1, 3), seeds=(0, 1), num_maps=50)
FULL = Settings()


def search(n: int, fitness: str, settings, family: MapFamily, study: ReproduceConfig | None = None):
    """W* of every seed (``GAStage``) under ``fitness``, Stage 1 otherwise as the study runs it
    (``study``: the full study's settings by default; ``settings.seeds``: the seeds)."""
    study = ReproduceConfig() if study is None else study
    config = study.ga_config(n)
    env, _ = follower(family.height, family.width, n, config.num_waypoints, study.env.knowledge)
    if fitness == "geometric":
        fn = make_fitness(config.replace(fitness="geometric"), env=env)
        return run_ga_stage(fn, config, settings.seeds, n)
    if fitness == "frontier":
        fn = rollout_fitness(env, config, settings.seeds[0], family)
    else:
        maps = family.training_maps(settings.seeds[0], config.num_maps)
        fn = make_fitness(config, env=env, maps=maps, params=family.params,
                          policy_factory=waypoints_only)  # fmt: skip
    seed_maps = family.seed_training_maps(settings.seeds, config.num_maps)
    return run_ga_stage(fn, config, settings.seeds, n, seed_maps=seed_maps)


def measure(n: int, fitness: str, settings: Settings, ev: methods.Evaluation, family) -> list:
    stage = search(n, fitness, settings, family)
    found = []
    for row in ROWS:
        result = getattr(methods, row)(ev, stage.best, settings.seeds)
        found.append({
            "num_agents": n, "fitness": fitness, "row": row,
            **{b: float(result.summary[b].coverage_mean) for b in BUDGETS},
            "best_fitness": stage.best_fitness.tolist(), "_result": result,
        })  # fmt: skip
    return found


def paired_vs_frontier(n: int, found: list[dict], key) -> list[dict]:
    """Each non-``frontier`` row of ``found`` (one n) minus the ``frontier`` row of the same
    ``row``, paired (``paired_comparison`` with the evaluation ``key``), at every budget."""
    diffs = []
    for r in found:
        if r["fitness"] == "frontier":
            continue
        base = next(b for b in found if b["fitness"] == "frontier" and b["row"] == r["row"])
        for budget in BUDGETS:
            c = paired_comparison(r["_result"], base["_result"], key, budget)
            diffs.append({"num_agents": n, "row": r["row"], "fitness": r["fitness"],
                          "budget": budget, "mean": c.mean, "ci": list(c.ci),
                          "excludes_zero": bool(c.ci[0] > 0 or c.ci[1] < 0)})  # fmt: skip
    return diffs


def choose(diffs: list[dict], rows: tuple[str, ...], fitnesses: tuple[str, ...]) -> dict:
    """Per row, the first fitness after ``frontier`` that is better at every n with an interval
    above 0 at T = 100, else ``frontier``."""
    choice = {}
    for row in rows:
        better = [f for f in fitnesses[1:] if all(
            d["mean"] > 0 and d["ci"][0] > 0 for d in diffs
            if d["fitness"] == f and d["row"] == row and d["budget"] == "T100")]  # fmt: skip
        choice[row] = better[0] if better else "frontier"
    return choice


def report(run: BenchRun, args, settings, title: str, rows, diffs, choice, meta, sha) -> None:
    """The table, the paired differences and the choice on the terminal, then the JSON."""
    print_table(
        run.console, title, ["n", "fitness", "row", "T100", "tight"],
        [[r["num_agents"], r["fitness"], r["row"], f"{r['T100']:.1f}", f"{r['tight']:.1f}"]
         for r in rows],
    )  # fmt: skip
    for d in diffs:
        run.console.print(f"n={d['num_agents']} {d['row']} {d['budget']}: {d['fitness']} -"
                          f" frontier: {d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]")  # fmt: skip
    run.console.print(f"choice: {choice}")
    for r in rows:
        r.pop("_result")
    run.finish(args.out, {"rows": rows, "paired_vs_frontier": diffs, "choice": choice,
                          "validation_set": meta, "validation_sha256": sha},
               settings=settings)  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "ga_fitness", quick="n = 1, 3; 2 seeds, 50 maps")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL)
    run = BenchRun("ga_fitness", args.quick)
    family = ReproduceConfig().map_family
    maps, meta, sha = family.validation(settings.num_maps)
    rows, diffs = [], []
    for n in run.track(settings.agents, lambda n: f"n={n}"):
        ev = methods.Evaluation(maps, sha, family.params, n, budgets=BUDGETS)
        found = [r for f in FITNESSES for r in measure(n, f, settings, ev, family)]
        diffs += paired_vs_frontier(n, found, ev.key)
        rows += found
    report(run, args, settings, "GA W* on validation maps: coverage % (mean over seeds)", rows,
           diffs, choose(diffs, ROWS, FITNESSES), meta, sha)  # fmt: skip


if __name__ == "__main__":
    main()
