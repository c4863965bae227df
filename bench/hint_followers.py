"""How far can a policy that only follows the hint features get? (learned-hybrid issue, diagnosis)

The ``hints`` observation tells each agent, per move, whether the move lies on a shortest known
path to its nearest cell not known to be covered (``frontier_step`` = 0). The greedy frontier
planner always takes such a move too, but it also *commits*: it picks one target cell (the
nearest, ties broken row-major) and walks to it, and it re-plans around agents. A policy that
reads only the hints picks among several equally short moves step by step. This bench measures
what that choice costs, with no learning involved:

  greedy          ``jaxgen.baselines.greedy_frontier`` (the classical row of Table 1);
  hint_order      the first move (up, down, left, right) with frontier_step 0;
  hint_reverse    the last such move (the opposite fixed order);
  hint_random     a uniformly random such move (each step independently).

All are masked to allowed moves and evaluated on the same validation maps with the same keys
(coverage at T = 100, mean over maps, and paired against greedy per map: bootstrap over maps).
If the hint followers sit below greedy, the hints alone cannot express greedy's commitment, and
a learned policy on them would need more (memory, or a target it keeps).

    python -m bench.hint_followers [--quick] [--agents 1 3] [--maps 200]
"""

from __future__ import annotations

import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from bench._common import BenchRun, at_least, bench_parser, print_table
from jaxgen.baselines import Policy, greedy_frontier
from jaxgen.env import constants
from jaxgen.evaluate import bootstrap_ci, evaluate_policy
from jaxgen.experiments import MapFamily
from jaxgen.experiments.family import controllers
from jaxgen.keys import eval_key

FIRST = constants.FEATURES.index("frontier_up")
ORDER = jnp.arange(constants.NUM_ACTIONS, dtype=jnp.float32)


def hint_follower(name: str, tiebreak: str) -> Policy:
    """Takes a masked move with the smallest frontier_step; ties by ``tiebreak``."""

    def init(key, knowledge):
        del key, knowledge
        return jnp.zeros((), jnp.int32)

    def act(key, knowledge, obs, state):
        del knowledge
        step = obs.features[..., FIRST : FIRST + constants.NUM_ACTIONS]  # (n, 4) in {0, .5, 1}
        if tiebreak == "order":
            tie = jnp.broadcast_to(ORDER * 1e-3, step.shape)
        elif tiebreak == "reverse":
            tie = jnp.broadcast_to(-ORDER * 1e-3, step.shape)
        else:
            tie = jax.random.uniform(key, step.shape) * 1e-2  # < 0.5: breaks ties only
        score = jnp.where(obs.action_mask, step, 9.0) + tie
        return jnp.argmin(score, axis=-1).astype(jnp.int32), state

    return Policy(name, init, act)


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "hint_followers", quick="n = 1, 20 validation maps")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--maps", type=at_least(1), default=None, help="validation maps")
    args = parser.parse_args(argv)
    agents = args.agents or ([1] if args.quick else [1, 3])
    num_maps = args.maps or (20 if args.quick else 200)
    run = BenchRun("hint_followers", args.quick)
    family = MapFamily()
    maps, meta, sha = family.validation(num_maps)
    rows: list[dict[str, Any]] = []
    for n in run.track(agents, lambda n: f"n={n}"):
        env, _, _ = controllers(family.height, family.width, n, "private")
        policies = [greedy_frontier(env), hint_follower("hint_order", "order"),
                    hint_follower("hint_reverse", "reverse"),
                    hint_follower("hint_random", "random")]  # fmt: skip
        per_map = {}
        for policy in policies:
            result = evaluate_policy(env, policy, maps, family.params, eval_key(0, n),
                                     budgets=("T100",), map_set_sha256=sha)  # fmt: skip
            per_map[policy.name] = np.asarray(result.per_map["T100"].coverage, np.float64)
        greedy = per_map["greedy_frontier"]
        for name, values in per_map.items():
            diff = values - greedy
            low, high = bootstrap_ci(diff, jax.random.fold_in(jax.random.key(n), len(rows)))
            rows.append({"num_agents": n, "policy": name, "coverage_T100": float(values.mean()),
                         "minus_greedy": float(diff.mean()), "ci": [float(low), float(high)]})  # fmt: skip
    print_table(
        run.console,
        f"Hint followers vs greedy, {num_maps} validation maps, coverage@T=100",
        ["n", "policy", "coverage %", "- greedy [95% bootstrap]"],
        [[r["num_agents"], r["policy"], f"{r['coverage_T100']:.2f}",
          f"{r['minus_greedy']:+.2f} [{r['ci'][0]:+.2f}, {r['ci'][1]:+.2f}]"] for r in rows],
    )  # fmt: skip
    run.finish(args.out, {"rows": rows, "validation_set": meta, "validation_sha256": sha})
    return 0


if __name__ == "__main__":
    sys.exit(main())
