"""Which GA horizon? The rule ``ga_horizon`` (about the tight budget: ceil(1.3 (1 - p) H W / n),
capped at T = 100) re-measured on VALIDATION maps.

For each agent count and horizon factor f (the rule's 1.3, and others; ``T`` = the full T = 100):
Stage 1 exactly as the study runs it (``ReproduceConfig().ga_config(n)`` with the horizon replaced;
5 seeds, each on its own training maps), then GA-only (W* + follower) on the first N maps of the
validation stream at T = 100 and the tight budget. Paired differences of every factor against
the rule (Student t over seeds, per seed the mean over maps). The rule stays unless another
factor is better at every n >= 2 with an interval above 0 on both budgets.

    python -m studies.ga_horizon            # n = 2..5; f = 1.0, 1.3, 2.0, T; 5 seeds, 200 maps
    python -m studies.ga_horizon --quick    # n = 3; f = 1.3, T; 2 seeds, 50 maps

(from the repository root; writes ``--out`` JSON, default studies/results/ga_horizon.json).
"""

from __future__ import annotations

import dataclasses

from jaxgen.evaluate import paired_comparison
from jaxgen.experiments import MapFamily, ReproduceConfig, follower, methods, rollout_fitness
from jaxgen.experiments.family import GA_HORIZON_FACTOR, ga_horizon
from jaxgen.experiments.hybrid import run_ga_stage
from studies._common import BenchRun, print_table, settings_from, study_parser

RULE = GA_HORIZON_FACTOR


@dataclasses.dataclass(frozen=True)
class Settings:
    agents: tuple[int, ...] = (2, 3, 4, 5)
    factors: tuple[str, ...] = ("1.0", "1.3", "2.0", "T")
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    num_maps: int = 200


QUICK = Settings(agents=(3,), factors=("1.3", "T"), seeds=(0, 1), num_maps=50)
FULL = Settings()


def horizon(factor: str, n: int, family: MapFamily, cap: int) -> int:
    """The study's ``ga_horizon`` with another factor (``"T"``: the cap, the full T)."""
    if factor == "T":
        return cap
    return ga_horizon(n, family.height, family.width, family.density, cap, float(factor))


def measure(n: int, factor: str, settings: Settings, ev: methods.Evaluation) -> dict:
    study = ReproduceConfig()
    family = study.map_family
    base = study.ga_config(n)
    config = base.replace(rollout_steps=horizon(factor, n, family, study.ga.rollout_steps))
    env_wp, _ = follower(family.height, family.width, n, config.num_waypoints, study.env.knowledge)
    fitness = rollout_fitness(env_wp, config, settings.seeds[0], family)
    seed_maps = family.seed_training_maps(settings.seeds, config.num_maps)
    stage = run_ga_stage(fitness, config, settings.seeds, n, seed_maps=seed_maps)
    result = methods.ga(ev, stage.best, settings.seeds)
    result = dataclasses.replace(result, method=f"ga@{factor}")
    return {"num_agents": n, "factor": factor, "horizon": config.rollout_steps,
            "T100": float(result.summary["T100"].coverage_mean),
            "tight": float(result.summary["tight"].coverage_mean), "_result": result}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "ga_horizon", quick="n = 3, two horizons, 2 seeds, 50 maps")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL)
    run = BenchRun("ga_horizon", args.quick)
    family = ReproduceConfig().map_family
    maps, meta, sha = family.validation(settings.num_maps)
    rows, diffs = [], []
    for n in run.track(settings.agents, lambda n: f"n={n}"):
        ev = methods.Evaluation(maps, sha, family.params, n, budgets=("T100", "tight"))
        found = [measure(n, f, settings, ev) for f in settings.factors]
        rule = next(r for r in found if r["factor"] == str(RULE))
        for r in found:
            if r is rule:
                continue
            for budget in ("T100", "tight"):
                c = paired_comparison(r["_result"], rule["_result"], ev.key, budget)
                diffs.append({"num_agents": n, "factor": r["factor"], "budget": budget,
                              "mean": c.mean, "ci": list(c.ci),
                              "excludes_zero": bool(c.ci[0] > 0 or c.ci[1] < 0)})  # fmt: skip
        rows += found
    better = [f for f in settings.factors if f != str(RULE) and all(
        d["mean"] > 0 and d["excludes_zero"] for d in diffs if d["factor"] == f)]  # fmt: skip
    choice = better[0] if better else str(RULE)
    print_table(
        run.console, "GA-only on validation maps: coverage % (mean over seeds)",
        ["n", "factor", "horizon", "T100", "tight"],
        [[r["num_agents"], r["factor"], r["horizon"], f"{r['T100']:.1f}", f"{r['tight']:.1f}"]
         for r in rows],
    )  # fmt: skip
    for d in diffs:
        run.console.print(f"n={d['num_agents']} {d['budget']}: f={d['factor']} - f={RULE}:"
                          f" {d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]")  # fmt: skip
    run.console.print(f"choice: {choice} (the rule is {RULE})")
    for r in rows:
        r.pop("_result")
    run.finish(args.out, {"rows": rows, "paired_vs_rule": diffs, "choice": choice,
                          "validation_set": meta, "validation_sha256": sha},
               settings=settings)  # fmt: skip


if __name__ == "__main__":
    main()
