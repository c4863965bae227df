"""Which GA fitness for GA+DDQN? The paper's geometric W_c / W_o against the study's rollouts.

``studies.ga_fitness`` chose the fitness of the GA-only rows; this study asks the same of the
paper's hybrid. Per n, Stage 1 runs as the study runs it (``studies.ga_fitness.search``: k(n),
the GA horizon, each seed on its own training maps) under two fitnesses:

  frontier   rollouts of the follower that goes on as greedy frontier (the study's W*, the
             ``ga_ddqn`` row's)
  geometric  the paper's f(W) = alpha * W_c - beta * W_o

and then Stage 2 trains the ``ga_ddqn`` row's network (the paper's state through its encoder,
the study's training budget for n) on each seed's W*, every other setting the study's. Both are
evaluated on the first N maps of the VALIDATION stream at T = 100 and the tight budget;
``geometric - frontier`` is paired by training seed (Student t over seeds, per seed the mean over
maps). The study keeps ``frontier`` unless ``geometric`` is better at every n with an interval
above 0 at T = 100 (the rule of ``studies.ga_fitness``).

    python -m studies.ga_fitness_hybrid            # n = 1, 3, 5; 5 seeds, 200 maps
    python -m studies.ga_fitness_hybrid --quick    # n = 1; 2 seeds, 8 maps, the tiny preset

(from the repository root; writes ``--out`` JSON, default
studies/results/ga_fitness_hybrid.json).
"""

from __future__ import annotations

import dataclasses

from jaxgen.dqn import run_training
from jaxgen.experiments import ReproduceConfig, follower, methods, tiny_config
from studies._common import BenchRun, settings_from, study_parser
from studies.ga_fitness import BUDGETS, choose, paired_vs_frontier, report, search

FITNESSES = ("frontier", "geometric")
METHOD = "ga_ddqn"


@dataclasses.dataclass(frozen=True)
class Settings:
    agents: tuple[int, ...] = (1, 3, 5)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    num_maps: int = 200
    preset: str = "full"  # the ReproduceConfig the GA and the training come from


QUICK = Settings(agents=(1,), seeds=(0, 1), num_maps=8, preset="tiny")
FULL = Settings()


def study_config(settings: Settings) -> ReproduceConfig:
    return tiny_config() if settings.preset == "tiny" else ReproduceConfig()


def measure(n: int, fitness: str, settings: Settings, ev: methods.Evaluation) -> dict:
    """W* under ``fitness``, the ``ga_ddqn`` network trained on it, its validation coverage."""
    study = study_config(settings)
    stage = search(n, fitness, settings, study.map_family, study)
    dqn_config = study.dqn_config(n, METHOD)
    env, _ = follower(study.env.height, study.env.width, n, stage.best.shape[1],
                      study.env.knowledge)  # fmt: skip
    trained = run_training(env, dqn_config, settings.seeds, env_params=study.map_family.params,
                           waypoints=stage.best, tag={"method": METHOD, "fitness": fitness})  # fmt: skip
    result = methods.learned(
        ev, METHOD, env, dqn_config, trained.params, settings.seeds, stage.best,
        observation=study.observation_of(METHOD), ga_fitness=fitness,
    )  # fmt: skip
    return {
        "num_agents": n, "fitness": fitness, "row": METHOD,
        **{b: float(result.summary[b].coverage_mean) for b in BUDGETS},
        "best_fitness": stage.best_fitness.tolist(), "train_run_s": trained.run_s,
        "_result": result,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "ga_fitness_hybrid", quick="n = 1; 2 seeds, 8 maps, tiny")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL)
    run = BenchRun("ga_fitness_hybrid", args.quick)
    family = study_config(settings).map_family
    maps, meta, sha = family.validation(settings.num_maps)
    rows, diffs = [], []
    for n in run.track(settings.agents, lambda n: f"n={n}"):
        ev = methods.Evaluation(maps, sha, family.params, n, budgets=BUDGETS)
        found = [measure(n, f, settings, ev) for f in FITNESSES]
        diffs += paired_vs_frontier(n, found, ev.key)
        rows += found
    report(run, args, settings, "GA+DDQN on validation maps: coverage % (mean over seeds)",
           rows, diffs, choose(diffs, (METHOD,), FITNESSES), meta, sha)  # fmt: skip


if __name__ == "__main__":
    main()
