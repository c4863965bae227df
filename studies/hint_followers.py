"""How far can a policy that only follows the hint features get? (learned-hybrid issue, diagnosis)

The ``hints`` observation tells each agent, per move, whether the move lies on a shortest known
path to its nearest cell not known to be covered (``frontier_step`` = 0). The greedy frontier
planner always takes such a move too, but it also *commits*: it picks one target cell (the
nearest, ties broken row-major) and walks to it, and it re-plans around agents. A policy that
reads only the hints picks among several equally short moves step by step. This study measures
what that choice costs, with no learning involved:

  greedy          ``jaxgen.baselines.greedy_frontier`` (the classical row of Table 1);
  hint_order      the first move (up, down, left, right) with frontier_step 0;
  hint_reverse    the last such move (the opposite fixed order);
  hint_random     a uniformly random such move (each step independently);
  target_order    the first move with ``Observation.target`` 0 (the observation part ``target``:
                  a shortest-path move towards greedy's own target cell, other agents ignored).
                  At n = 1 this is greedy's move (``tests/test_env_knowledge.py``), so its row
                  checks that the target features carry the commitment the hints lack.

All are masked to allowed moves and evaluated on the same validation maps with the same keys
(coverage at T = 100, mean over maps, and paired against greedy per map: bootstrap over maps).
If the hint followers sit below greedy, the hints alone cannot express greedy's commitment, and
a learned policy on them would need more (memory, or a target it keeps).

``--ddqn`` also trains the study's DDQN-only config on the hints (``ReproduceConfig().dqn_config``,
one seed, 0) and, along its own greedy rollouts on the first 50 maps, counts how often its move is
one of the shortest-path moves the followers choose from, by the distance to the nearest
uncovered cell (steps before full coverage with at least one such move allowed).

    python -m studies.hint_followers [--quick] [--agents 1 3] [--maps 200] [--ddqn]
"""

from __future__ import annotations

import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.baselines import Policy, greedy_frontier, make_rollout
from jaxgen.env import constants
from jaxgen.evaluate import bootstrap_ci, evaluate_policy
from jaxgen.experiments import MapFamily, ReproduceConfig, methods
from jaxgen.experiments.family import controllers
from jaxgen.keys import eval_key
from studies._common import BenchRun, at_least, print_table, study_parser

ORDER = jnp.arange(constants.NUM_ACTIONS, dtype=jnp.float32)


def hint_follower(name: str, tiebreak: str, target: bool = False) -> Policy:
    """Takes a masked move with the smallest frontier_step (``target``: the smallest
    ``Observation.target``); ties by ``tiebreak``."""

    def init(key, knowledge):
        del key, knowledge
        return jnp.zeros((), jnp.int32)

    def act(key, knowledge, obs, state):
        del knowledge
        step = obs.target if target else obs.features[..., constants.FRONTIER_STEP]  # {0, .5, 1}
        if tiebreak == "order":
            tie = jnp.broadcast_to(ORDER * 1e-3, step.shape)
        elif tiebreak == "reverse":
            tie = jnp.broadcast_to(-ORDER * 1e-3, step.shape)
        else:
            tie = jax.random.uniform(key, step.shape) * 1e-2  # < 0.5: breaks ties only
        score = jnp.where(obs.action_mask, step, 9.0) + tie
        return jnp.argmin(score, axis=-1).astype(jnp.int32), state

    return Policy(name, init, act)


DISTANCE_BINS = ((1, 1), (2, 3), (4, 7), (8, 40))  # moves to the nearest uncovered cell


def ddqn_agreement(env, family, maps, sha, n, quick: bool) -> dict[str, Any]:
    """Trains the DDQN-only hints config (seed 0) and measures how often it follows the hints."""
    import dataclasses

    from jaxgen.dqn import run_training

    config = dataclasses.replace(ReproduceConfig().dqn_config(n), observation="hints")
    if quick:
        config = config.with_env_steps(config.warmup_env_steps + config.chunk_env_steps)
    trained = run_training(env, config, (0,), env_params=family.params, progress=False)
    net = methods.network(env, config)
    params = jax.tree.map(lambda x: x[0], trained.params)
    policy = methods.q_factory(net, config.mask_actions)(params)
    result = evaluate_policy(env, policy, maps, family.params, eval_key(0, n),
                             budgets=("T100",), map_set_sha256=sha)  # fmt: skip
    count = min(50, int(np.shape(maps.obstacles)[0]))
    few = jax.tree.map(lambda x: x[:count], maps)
    rollout = jax.vmap(make_rollout(env, policy, 100, record_states=True), in_axes=(0, 0, None))
    keys = jax.random.split(jax.random.key(5), count)
    _, _, trace = jax.jit(rollout)(keys, few, family.params)
    states = trace.states  # (maps, T, ...): the state after each step, the next step's input

    def moves(state):
        obs = env.observe(state, family.params)
        q = jnp.where(obs.action_mask, net.apply(params, obs), -jnp.inf)
        step = obs.features[..., constants.FRONTIER_STEP]
        chosen = jnp.take_along_axis(step, jnp.argmax(q, -1)[..., None], -1)[..., 0]
        shortest = jnp.any((step == 0) & obs.action_mask, axis=-1)
        dist = obs.features[..., constants.FRONTIER_DISTANCE]
        return chosen == 0, shortest, jnp.round(dist * (env.height + env.width))  # (best + 1)

    on_path, shortest, dist = jax.jit(jax.vmap(jax.vmap(moves)))(states)
    live = np.asarray(shortest) & (np.asarray(trace.coverage) < 1.0)[..., None]
    on_path, dist = np.asarray(on_path), np.asarray(dist)
    bins = []
    for low, high in DISTANCE_BINS:
        sel = live & (dist >= low) & (dist <= high)
        bins.append({"distance": [low, high], "steps": int(sel.sum()),
                     "on_path_share": float(on_path[sel].mean()) if sel.any() else None})  # fmt: skip
    return {
        "num_agents": n, "env_steps": int(trained.env_steps),
        "coverage_T100": float(np.mean(result.per_map["T100"].coverage)),
        "on_path_share": float(on_path[live].mean()) if live.any() else None,
        "by_distance": bins, "maps_traced": count,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__, "hint_followers", quick="n = 1, 20 validation maps")
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--maps", type=at_least(1), default=None, help="validation maps")
    parser.add_argument("--ddqn", action="store_true", help="also train and trace a DDQN")
    args = parser.parse_args(argv)
    agents = args.agents or ([1] if args.quick else [1, 3])
    num_maps = args.maps or (20 if args.quick else 200)
    run = BenchRun("hint_followers", args.quick)
    family = MapFamily()
    maps, meta, sha = family.validation(num_maps)
    rows: list[dict[str, Any]] = []
    ddqn: list[dict[str, Any]] = []
    for n in run.track(agents, lambda n: f"n={n}"):
        env, _, _ = controllers(family.height, family.width, n, "private")
        policies = [greedy_frontier(env), hint_follower("hint_order", "order"),
                    hint_follower("hint_reverse", "reverse"),
                    hint_follower("hint_random", "random"),
                    hint_follower("target_order", "order", target=True)]  # fmt: skip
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
        if args.ddqn:
            ddqn.append(ddqn_agreement(env, family, maps, sha, n, args.quick))
    print_table(
        run.console,
        f"Hint followers vs greedy, {num_maps} validation maps, coverage@T=100",
        ["n", "policy", "coverage %", "- greedy [95% bootstrap]"],
        [[r["num_agents"], r["policy"], f"{r['coverage_T100']:.2f}",
          f"{r['minus_greedy']:+.2f} [{r['ci'][0]:+.2f}, {r['ci'][1]:+.2f}]"] for r in rows],
    )  # fmt: skip
    if ddqn:
        print_table(
            run.console,
            "DDQN (hints, seed 0): share of its moves on a shortest path to the nearest uncovered"
            " cell, by that cell's distance",
            ["n", "coverage %", "all steps", *[f"d {lo}-{hi}" for lo, hi in DISTANCE_BINS]],
            [[d["num_agents"], f"{d['coverage_T100']:.2f}", f"{d['on_path_share']:.3f}",
              *[f"{b['on_path_share']:.3f} ({b['steps']})" if b["steps"] else "-"
                for b in d["by_distance"]]] for d in ddqn],
        )  # fmt: skip
    run.finish(args.out, {"rows": rows, "ddqn": ddqn, "validation_set": meta,
                          "validation_sha256": sha})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
