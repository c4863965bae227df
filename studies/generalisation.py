"""How do the learned policies generalise? (learned-hybrid issue: a report, no target)

Each learned config is trained on the paper family only (random obstacles, 10x10, density 0.2,
the study's training stream and env-step budget for n agents, S seeds vmapped) and then
evaluated, greedily, on the HELD-OUT set of every family below, beside the greedy frontier
planner on the same maps with the same keys:

  paper          random 10x10, density 0.2 (the training family)
  random_p0.1    random 10x10, density 0.1
  random_p0.3    random 10x10, density 0.3
  random_7x13    random 7x13, density 0.2 (not square)
  random_16x16   random 16x16, density 0.2
  random_32x32   random 32x32, density 0.2
  maze_11x11     a perfect maze, 11x11
  rooms_14x14    rooms joined by doors, 14x14

Budgets: the family's T (100 on 10x10; one step per cell, H x W, on the larger maps, as the
registered env names use) and the tight budget ceil(1.3 LB). Learned − greedy is the study's
paired difference (per training seed the mean over maps, Student t over seeds).

The learned configs (``DQNConfig`` fields over the study's DDQN-only config for n, that of
the paper's rows, ``ReproduceConfig().dqn_config(n, "ddqn")``, with the observation replaced):

  ddqn           the paper's rows' own config: the paper's ``grid`` state through the
                 ``multiscale`` encoder (a fixed-size input on any grid size);
  ddqn+          ``hints``, the ``+`` rows of the committed Table 1 run;
  ddqn+target    ``hints+target`` with ``planner_bias`` 5, the best config on validation maps
                 (``studies/results/dqn_variants_target.json``, ``dqn_variants_bias.json``).

Each of these inputs has the same size on every grid, so one network runs on every family
(the ``dense`` encoder of the paper's state would not: its input is the H x W map).
``--configs`` trains and evaluates only the named ones.

    python -m studies.generalisation [--quick] [--agents 1 3] [--seeds 5] [--maps 1000]
                                     [--configs ddqn ddqn+ ddqn+target]
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import jax

from jaxgen.dqn import run_training
from jaxgen.env import EnvParams
from jaxgen.evaluate import combine_seeds, evaluate_policy, evaluate_seeds, paired_comparison
from jaxgen.experiments import MapFamily, ReproduceConfig, controllers, methods
from jaxgen.keys import eval_key
from studies._common import BenchRun, at_least, print_table, study_parser

FAMILIES = {
    "paper": MapFamily(),
    "random_p0.1": MapFamily(density=0.1),
    "random_p0.3": MapFamily(density=0.3),
    "random_7x13": MapFamily(height=7, width=13),
    "random_16x16": MapFamily(height=16, width=16),
    "random_32x32": MapFamily(height=32, width=32),
    "maze_11x11": MapFamily("maze", 11, 11),
    "rooms_14x14": MapFamily("rooms", 14, 14),
}
CONFIGS = {
    "ddqn": {},  # the paper's rows: grid state, multiscale encoder (ReproduceConfig.paper_dqn)
    "ddqn+": {"observation": "hints"},
    "ddqn+target": {"observation": "hints+target", "planner_bias": 5.0},
}


def family_steps(family: MapFamily) -> int:
    """The family's T: the paper's 100 on 10x10, one step per cell on larger maps."""
    return max(100, family.height * family.width)


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__, "generalisation", quick="n = 1, 2 seeds, 20 maps, 0.1x budget")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--seeds", type=at_least(1), default=None, help="training seeds")
    parser.add_argument("--maps", type=at_least(1), default=None, help="held-out maps per family")
    parser.add_argument(
        "--configs",
        nargs="+",
        choices=list(CONFIGS),
        default=list(CONFIGS),
        help="the learned configs to train and evaluate (default: all)",
    )
    args = parser.parse_args(argv)
    configs = {name: CONFIGS[name] for name in CONFIGS if name in args.configs}
    agents = args.agents or ([1] if args.quick else [1, 3])
    seeds = tuple(range(args.seeds or (2 if args.quick else 5)))
    num_maps = args.maps or (20 if args.quick else 1000)
    scale = 0.1 if args.quick else 1.0
    run = BenchRun("generalisation", args.quick)
    paper = FAMILIES["paper"]
    rows: list[dict[str, Any]] = []
    trained: dict[tuple[int, str], Any] = {}
    for n in agents:
        train_env, _, _ = controllers(paper.height, paper.width, n, "private")
        for name, changes in configs.items():
            base = ReproduceConfig().dqn_config(n, "ddqn")  # not the + rows' variant_dqn
            config = dataclasses.replace(base, **changes)
            config = config.with_env_steps(int(config.env_steps * scale))
            result = run_training(train_env, config, seeds, env_params=paper.params, progress=True)
            trained[n, name] = (config, result.params)
            run.console.print(f"n={n} {name}: trained {result.env_steps:,} env steps/seed"
                              f" in {result.run_s:.0f} s")  # fmt: skip
    for family_name, family in run.track(FAMILIES.items(), lambda item: item[0]):
        maps, meta, sha = family.heldout(num_maps)
        steps = family_steps(family)
        budgets = (f"T{steps}", "tight")
        params = EnvParams(obstacle_density=family.density, max_steps=steps)
        for n in agents:
            env, _, greedy_policy = controllers(family.height, family.width, n, "private")
            key = eval_key(0, n)
            greedy = evaluate_policy(env, greedy_policy, maps, params, key, budgets=budgets,
                                     method="greedy", map_set_sha256=sha)  # fmt: skip
            results = {"greedy": greedy}
            for name in configs:
                config, trained_params = trained[n, name]
                factory = methods.q_factory(methods.network(env, config), config.mask_actions)
                per_seed = evaluate_seeds(env, factory, trained_params, maps, params, key,
                                          budgets=budgets, method=name, seeds=seeds,
                                          map_set_sha256=sha)  # fmt: skip
                results[name] = combine_seeds(per_seed)
            for name, result in results.items():
                row = {"family": family_name, "num_agents": n, "method": name,
                       "steps": steps, "num_maps": num_maps, "heldout_sha256": sha}  # fmt: skip
                for budget in budgets:
                    label = "T" if budget != "tight" else "tight"
                    row[f"coverage_{label}"] = float(result.summary[budget].coverage_mean)
                    if name != "greedy":
                        d = paired_comparison(result, greedy, jax.random.key(0), budget)
                        row[f"minus_greedy_{label}"] = {
                            "mean": d.mean, "ci": list(d.ci), "excludes_zero": d.excludes_zero,
                        }  # fmt: skip
                rows.append(row)

    def show(d):
        if d is None:
            return "-"
        return f"{d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}]"

    print_table(
        run.console,
        f"Trained on the paper family, held-out maps of each family ({num_maps}), {len(seeds)}"
        " seeds; T = the family's budget",
        ["family", "n", "method", "cov T %", "- greedy (T)", "cov tight %", "- greedy (tight)"],
        [[r["family"], r["num_agents"], r["method"], f"{r['coverage_T']:.2f}",
          show(r.get("minus_greedy_T")), f"{r['coverage_tight']:.2f}",
          show(r.get("minus_greedy_tight"))] for r in rows],
    )  # fmt: skip
    run.finish(args.out, {"rows": rows, "seeds": list(seeds), "configs": configs,
                          "families": {k: dataclasses.asdict(v) for k, v in FAMILIES.items()},
                          "trained_on": dataclasses.asdict(paper)})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
