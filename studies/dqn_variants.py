"""Which training ingredients make the learned row stronger? DDQN variants on VALIDATION maps.

Each variant is the study's DDQN-only config for n agents (``ReproduceConfig().dqn_config(n)``,
the ``hints`` observation of the ``+`` rows unless a variant says otherwise) with a few fields
replaced, trained for S seeds (vmapped) and evaluated greedily on the first N maps of the
validation stream (coverage at T = 100, the maps' common per-map keys). Every variant is paired
against the first one (the baseline) and against the greedy frontier planner on the same maps:
per seed the mean over maps of the difference, Student t over seeds. Nothing here reads the
held-out set.

Variants are ``NAME=FIELD:VALUE[,FIELD:VALUE...]`` (``DQNConfig`` fields; a tuple as
``hidden:256-128``), and ``steps_x:K`` scales the study's env-step budget by K::

    python -m studies.dqn_variants --agents 1 --variant base= --variant long=steps_x:3 \\
        --variant more_updates=train_every:1

(from the repository root; writes ``--out`` JSON, default studies/results/dqn_variants.json).
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np

from jaxgen.baselines import greedy_frontier, greedy_split
from jaxgen.dqn import DQNConfig, run_training
from jaxgen.evaluate import evaluate_policy, evaluate_seeds, student_t_ci
from jaxgen.experiments import MapFamily, ReproduceConfig, controllers, methods
from jaxgen.keys import eval_key
from studies._common import BenchRun, at_least, print_table, study_parser

DEFAULT_VARIANTS = ("base=",)
# Coverage at the paper's T = 100 (where every choice is made) and at the tight budget
# ceil(1.3 LB) per map (reported beside it; the learned-hybrid issue has a target there too).
BUDGETS = ("T100", "tight")


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME=FIELD:VALUE,...`` -> (name, {field: value}); raises ArgumentTypeError naming it."""
    name, sep, body = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"a variant is NAME=FIELD:VALUE[,...], got {text!r}")
    fields = {f.name: f for f in dataclasses.fields(DQNConfig)}
    changes: dict[str, Any] = {}
    for item in filter(None, body.split(",")):
        key, sep, value = item.partition(":")
        if not sep or (key not in fields and key != "steps_x"):
            raise argparse.ArgumentTypeError(
                f"variant {name!r}: {item!r} is not FIELD:VALUE with FIELD a DQNConfig field"
                " or steps_x"
            )
        try:
            changes[key] = float(value) if key == "steps_x" else DQNConfig.parse_field(key, value)
        except ValueError as err:
            raise argparse.ArgumentTypeError(f"variant {name!r}: {err}") from None
    return name, changes


# Trained runs by (n, training config, seeds): variants that differ only in how the trained
# policy acts (``unstick_prob``, read by evaluation only) share one run, the same bits as two.
_TRAINED: dict[tuple, Any] = {}


def train_and_evaluate(n, name, changes, seeds, maps, sha, family, run) -> dict[str, Any]:
    changes = dict(changes)
    scale = float(changes.pop("steps_x", 1.0))
    base = dataclasses.replace(ReproduceConfig().dqn_config(n), observation="hints")
    config = dataclasses.replace(base, **changes)
    config = config.with_env_steps(int(config.env_steps * scale))
    env, _, _ = controllers(10, 10, n, "private")
    trained = (n, dataclasses.replace(config, unstick_prob=0.0), seeds)
    reused = trained in _TRAINED
    if not reused:
        _TRAINED[trained] = run_training(
            env, config, seeds, env_params=family.params, progress=True
        )
    result = _TRAINED[trained]
    factory = methods.q_factory(
        methods.network(env, config), config.mask_actions, config.unstick_prob
    )
    per_seed = evaluate_seeds(
        env, factory, result.params, maps, family.params, eval_key(0, n), budgets=BUDGETS,
        method=f"ddqn[{name}]", seeds=seeds, map_set_sha256=sha,
    )  # fmt: skip
    per_map = np.stack([np.asarray(r.per_map["T100"].coverage, np.float64) for r in per_seed])
    tight = np.stack([np.asarray(r.per_map["tight"].coverage, np.float64) for r in per_seed])
    mean, low, high = student_t_ci(per_map.mean(axis=1))
    run.console.print(f"n={n} {name}: {result.env_steps:,} env steps/seed, {mean:.2f}%"
                      f" [{low:.2f}, {high:.2f}] ({result.run_s:.0f} s training)")  # fmt: skip
    return {
        "num_agents": n, "variant": name, "changes": {k: list(v) if isinstance(v, tuple) else v
                                                      for k, v in changes.items()},
        "steps_x": scale, "env_steps_per_seed": int(result.env_steps),
        "train_s": float(result.run_s), "training_reused": reused, "coverage_T100": mean, "ci": [low, high],
        "per_seed": per_map.mean(axis=1).tolist(), "_per_map": per_map,
        "coverage_tight": float(tight.mean()), "per_seed_tight": tight.mean(axis=1).tolist(),
        "_per_map_tight": tight,
    }  # fmt: skip


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """a - b per seed (mean over maps; b may be (N,) for a deterministic planner), Student t."""
    diff = (a - (b[None] if b.ndim == 1 else b)).mean(axis=1)
    mean, low, high = student_t_ci(diff)
    return {"mean": mean, "ci": [low, high], "excludes_zero": bool(low > 0 or high < 0)}


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "dqn_variants", quick="n = 1, 2 seeds, 50 maps, 0.1x budget")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--variant", type=parse_variant, action="append", default=None,
                        help="NAME=FIELD:VALUE[,...]; the first is the baseline")  # fmt: skip
    parser.add_argument("--seeds", type=at_least(1), default=None, help="seeds per variant")
    parser.add_argument("--maps", type=at_least(1), default=None, help="validation maps")
    args = parser.parse_args(argv)
    agents = args.agents or [1]
    variants = args.variant or [parse_variant(v) for v in DEFAULT_VARIANTS]
    if args.quick:
        variants = [(name, {**c, "steps_x": 0.1 * float(c.get("steps_x", 1))})
                    for name, c in variants]  # fmt: skip
    seeds = tuple(range(args.seeds or (2 if args.quick else 3)))
    num_maps = args.maps or (50 if args.quick else 200)
    run = BenchRun("dqn_variants", args.quick)
    family = MapFamily()
    maps, meta, sha = family.validation(num_maps)
    rows, greedy, greedy_tight, split_tight = [], {}, {}, {}
    for n in agents:
        env, _, _ = controllers(10, 10, n, "private")
        g = evaluate_policy(env, greedy_frontier(env), maps, family.params, eval_key(0, n),
                            budgets=BUDGETS, map_set_sha256=sha)  # fmt: skip
        greedy[n] = np.asarray(g.per_map["T100"].coverage, np.float64)
        greedy_tight[n] = np.asarray(g.per_map["tight"].coverage, np.float64)
        gs = evaluate_policy(env, greedy_split(env), maps, family.params, eval_key(0, n),
                             budgets=BUDGETS, map_set_sha256=sha)  # fmt: skip
        split_tight[n] = np.asarray(gs.per_map["tight"].coverage, np.float64)
        for name, changes in variants:
            rows.append(train_and_evaluate(n, name, changes, seeds, maps, sha, family, run))
    for r in rows:
        n = r["num_agents"]
        base = next(b for b in rows if b["num_agents"] == n)
        r["vs_base"] = None if r is base else paired(r["_per_map"], base["_per_map"])
        r["vs_greedy"] = paired(r["_per_map"], greedy[n])
        r["vs_base_tight"] = (
            None if r is base else paired(r["_per_map_tight"], base["_per_map_tight"])
        )
        r["vs_greedy_tight"] = paired(r["_per_map_tight"], greedy_tight[n])
        r["vs_greedy_split_tight"] = paired(r["_per_map_tight"], split_tight[n])

    def show(p):
        return "-" if p is None else f"{p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}]"

    print_table(
        run.console, f"DDQN variants on {num_maps} validation maps, coverage@T=100,"
        f" {len(seeds)} seeds (greedy: " + ", ".join(f"n={n} {v.mean():.2f}%" for n, v in greedy.items()) + ")",
        ["n", "variant", "env steps/seed", "train s", "coverage [95%]", "- baseline", "- greedy"],
        [[r["num_agents"], r["variant"], f"{r['env_steps_per_seed']:,}", f"{r['train_s']:.0f}",
          f"{r['coverage_T100']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}]", show(r["vs_base"]),
          show(r["vs_greedy"])] for r in rows],
    )  # fmt: skip
    print_table(
        run.console, "The same policies at the tight budget ceil(1.3 LB) per map (greedy: "
        + ", ".join(f"n={n} {v.mean():.2f}%" for n, v in greedy_tight.items()) + "; greedy_split: "
        + ", ".join(f"n={n} {v.mean():.2f}%" for n, v in split_tight.items()) + ")",
        ["n", "variant", "coverage", "- baseline", "- greedy", "- greedy_split"],
        [[r["num_agents"], r["variant"], f"{r['coverage_tight']:.2f}", show(r["vs_base_tight"]),
          show(r["vs_greedy_tight"]), show(r["vs_greedy_split_tight"])] for r in rows],
    )  # fmt: skip
    for r in rows:
        r.pop("_per_map")
        r.pop("_per_map_tight")
    run.finish(args.out, {"rows": rows, "greedy_T100": {str(n): float(v.mean())
                                                        for n, v in greedy.items()},
                          "greedy_tight": {str(n): float(v.mean()) for n, v in greedy_tight.items()},
                          "greedy_split_tight": {str(n): float(v.mean())
                                                 for n, v in split_tight.items()},
                          "seeds": list(seeds), "validation_set": meta,
                          "validation_sha256": sha})  # fmt: skip


if __name__ == "__main__":
    main()
