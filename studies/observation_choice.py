"""Which observation should our Q-learning rows (``ddqn+`` / ``ga_ddqn+``) read? Measured on
VALIDATION maps only.

For each candidate observation and agent count: DDQN-only trained with the study's own budget
rule (``ReproduceConfig().dqn_config(n)``) for S seeds (vmapped), snapshots every
``num_chunks // 3`` chunks and at the end of training (the JSON gives their env steps), each
evaluated greedily on the first N maps of the validation stream
(coverage at T = 100). Then paired differences of every candidate against ``hints`` (the
previous default), per seed the mean over maps, Student t over seeds. The study's
``variant_observation`` is the candidate with the highest final mean unless no paired interval
says so (then the incumbent ``hints`` stays). The curve also shows whether the budget is still
rising at the end.

    python -m studies.observation_choice            # n = 1, 3; grid, hints, grid+hints; 3 seeds
    python -m studies.observation_choice --quick    # n = 1; grid, hints; 2 seeds, short training

(from the repository root; writes ``--out`` JSON, default studies/results/observation_choice.json).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxgen.dqn import run_training
from jaxgen.evaluate import evaluate_seeds, student_t_ci
from jaxgen.experiments import MapFamily, ReproduceConfig, controllers, methods
from jaxgen.keys import eval_key
from studies._common import BenchRun, print_table, settings_from, study_parser


@dataclasses.dataclass(frozen=True)
class Settings:
    agents: tuple[int, ...] = (1, 3)
    # "grid/raw": the allocentric map fed to the MLP as it is (DQNConfig.centre_grid=False);
    # "grid": re-centred on the agent first (the default network for the paper's state).
    observations: tuple[str, ...] = ("grid/raw", "grid", "hints", "grid+hints")
    raw_agents: tuple[int, ...] = (1,)  # "grid/raw" only at these n (it fails at n = 1)
    seeds: tuple[int, ...] = (0, 1, 2)
    num_maps: int = 200
    budget_scale: float = 1.0  # times the study's budget rule


QUICK = Settings(agents=(1,), observations=("grid", "hints"), seeds=(0, 1), num_maps=50,
                 budget_scale=0.1)  # fmt: skip
FULL = Settings()
INCUMBENT = "hints"


def measure(n: int, observation: str, settings: Settings, maps, sha, run: BenchRun) -> dict:
    study = ReproduceConfig()
    name, raw = observation.removesuffix("/raw"), observation.endswith("/raw")
    config = dataclasses.replace(study.dqn_config(n), observation=name, centre_grid=not raw)
    config = config.with_env_steps(config.env_steps * settings.budget_scale)
    env, _, _ = controllers(10, 10, n, "private")
    family = MapFamily()
    every = max(1, config.num_chunks // 3)
    result = run_training(env, config, settings.seeds, env_params=family.params, progress=True,
                          snapshot_every=every)  # fmt: skip
    snaps = result.snapshots
    if not snaps or snaps[-1][0] != config.num_chunks:
        snaps = [*snaps, (config.num_chunks, result.env_steps, result.run_s, result.params)]
    factory = methods.q_factory(methods.network(env, config), config.mask_actions)
    curve, per_map = [], None
    for chunks, env_steps, trained_s, params in snaps:
        per_seed = evaluate_seeds(
            env, factory, params, maps, family.params, eval_key(0, n), budgets=("T100",),
            method=f"ddqn[{observation}]", seeds=settings.seeds, map_set_sha256=sha,
        )  # fmt: skip
        means = [r.summary["T100"].coverage_mean for r in per_seed]
        mean, low, high = student_t_ci(means)
        curve.append({"chunks": int(chunks), "env_steps": int(env_steps),
                      "train_seconds": float(trained_s), "coverage_T100": mean,
                      "coverage_ci": [low, high], "per_seed": means})  # fmt: skip
        per_map = np.stack([np.asarray(r.per_map["T100"].coverage, np.float64) for r in per_seed])
    run.console.print(
        f"n={n} {observation}: "
        + ", ".join(
            f"{c['env_steps']:,} steps {c['coverage_T100']:.1f}%" for c in curve
        )  # fmt: skip
    )
    return {
        "num_agents": n,
        "observation": observation,
        "env_steps_per_seed": result.env_steps,
        "env_steps_per_s": result.env_steps * len(settings.seeds) / max(result.run_s, 1e-9),
        "curve": curve,
        "final": curve[-1]["coverage_T100"],
        "final_ci": curve[-1]["coverage_ci"],
        "_per_map": per_map,  # (S, N), for the paired differences; not written
    }


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "observation_choice", quick="n = 1, 2 observations, short")
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL)
    run = BenchRun("observation_choice", args.quick)
    maps, meta, sha = MapFamily().validation(settings.num_maps)
    rows = [measure(n, o, settings, maps, sha, run)
            for n in settings.agents for o in settings.observations
            if not o.endswith("/raw") or n in settings.raw_agents]  # fmt: skip
    diffs = []
    for n in settings.agents:
        base = next(r for r in rows if r["num_agents"] == n and r["observation"] == INCUMBENT)
        for r in rows:
            if r["num_agents"] != n or r is base:
                continue
            per_seed = (r["_per_map"] - base["_per_map"]).mean(axis=1)
            mean, low, high = student_t_ci(per_seed)
            diffs.append({"num_agents": n, "a": r["observation"], "b": INCUMBENT, "mean": mean,
                          "ci": [low, high], "excludes_zero": bool(low > 0 or high < 0)})  # fmt: skip
    # The choice: a candidate replaces the incumbent only where it is better at EVERY n with a
    # paired interval above 0; otherwise the incumbent stays.
    better = [o for o in settings.observations if o != INCUMBENT and not o.endswith("/raw")
              and all(d["mean"] > 0 and d["excludes_zero"] for d in diffs if d["a"] == o)]  # fmt: skip
    choice = max(better, key=lambda o: np.mean([r["final"] for r in rows
                                                if r["observation"] == o])) if better else INCUMBENT  # fmt: skip
    print_table(
        run.console, "DDQN-only on validation maps, coverage@T=100 (Student t over seeds)",
        ["n", "observation", "env steps/seed", "snapshot 1", "snapshot 2", "final [95%]"],
        [[r["num_agents"], r["observation"], f"{r['env_steps_per_seed']:,}",
          *([f"{c['coverage_T100']:.1f}" for c in r["curve"][:-1]] + ["—", "—"])[:2],
          f"{r['final']:.1f} [{r['final_ci'][0]:.1f}, {r['final_ci'][1]:.1f}]"]
         for r in rows],
    )  # fmt: skip
    for d in diffs:
        run.console.print(f"n={d['num_agents']} {d['a']} - {d['b']}: {d['mean']:+.2f}"
                          f" [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]")  # fmt: skip
    run.console.print(f"choice for ddqn+ / ga_ddqn+: {choice}")
    for r in rows:
        r.pop("_per_map")
    run.finish(args.out, {"rows": rows, "paired_vs_incumbent": diffs, "choice": choice,
                          "validation_set": meta, "validation_sha256": sha},
               settings=settings)  # fmt: skip


if __name__ == "__main__":
    main()
