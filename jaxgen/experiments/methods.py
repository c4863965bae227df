"""One function per Table 1 method, each returning an ``EvalResult`` on one held-out set.

Every method at one agent count n is evaluated on the same maps with the same evaluation key
(``jaxgen.keys.eval_key``), so per-map rollout keys are common random numbers across methods.
``Evaluation`` holds what they share (maps, their SHA-256, env parameters, key, budgets, the
metadata every result carries); the study loops (``jaxgen.experiments.baselines``,
``jaxgen.experiments.reproduce``) and the CLI's ``jaxgen evaluate`` all call these functions.

  * ``random_walk``: uniform moves among those not known to be blocked.
  * ``random_waypoints``: k distinct random cells per map, uniform over all grid cells (no
    knowledge of the map), and the waypoint follower.
  * ``ga``: the waypoint follower with each seed's W* on every map, going on as greedy
    frontier after its last waypoint (our variant); seeds combined.
  * ``ga_waypoints`` / ``random_waypoints_only``: the paper's GA column and its random
    reference: the same plans as ``ga`` / ``random_waypoints``, the agents stop after their last
    waypoint (``jaxgen.baselines.waypoints_only``).
  * ``learned``: a Q-policy per seed (``ddqn``: no waypoints; ``ga_ddqn``: each seed's W*).
  * ``greedy``: greedy nearest-frontier with the agents' own knowledge.
  * ``greedy_split``: the coordinated greedy: each agent prefers frontier cells of its own part
    of a balanced split of the grid made at t = 0 from the start positions and the grid size.
  * ``oracle``: the upper reference, NOT an online method: a centralised planner that knows
    the whole map at t = 0 (``oracle_row``; labelled as using more information).
  * ``lower_bound``: the makespan lower bound LB of each map (rows explained below).

The lower-bound rows. LB is not a controller, so "coverage 100% by definition" would be a
meaningless number. Its rows report, per budget T: ``coverage`` NaN (shown as "—");
``steps_to_100`` = min(LB, T) per map, i.e. the censored steps to 100% of an ideal team, whose
mean at T100 and at the tight budget is the mean LB; ``reached_100`` = share of maps with
LB <= T (where 100% is possible at all within T); ``makespan_over_lb`` = 1.0 on those maps (by
definition); the budget's T (the tight budget is per map, ceil(1.3 LB)); all other metrics NaN.
``meta`` of every LB result also holds ``lb_mean`` and ``tight_budget_mean``. Any controller's
steps to 100% on a map it covers is >= that map's LB.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.dqn import DQNConfig, QNetwork, q_network, q_policy
from jaxgen.env import EnvParams, GridCoverage, GridMap
from jaxgen.evaluate import (
    BUDGETS,
    EpisodeMetrics,
    EvalResult,
    budget_steps,
    combine_seeds,
    evaluate_policy,
    evaluate_seeds,
    summarize,
)
from jaxgen.experiments.family import (
    NO_MOVERS,
    controllers,
    follower,
    oracle,
    split_planner,
    waypoints_for,
)
from jaxgen.ga import init_individual
from jaxgen.keys import eval_key, ga_key

STALL_WINDOW = 25  # steps without a new cell that count as stuck (see ``stalled_share``)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """What every method at one n is evaluated with (see the module docstring).

    Attributes:
      maps: the held-out maps (leading axis N).
      map_set_sha256: their SHA-256 (recorded in every result).
      params: env parameters (density, T = 100).
      num_agents: n.
      knowledge: "private" or "shared".
      seed: the evaluation seed (``eval_key(seed, n)``).
      budgets: budget names (must include T100).
      extra_meta: metadata every result carries (e.g. the study's name and map family).
      movers: the envs' moving obstacles, (count, rule); (0, "random"): none.
    """

    maps: GridMap
    map_set_sha256: str
    params: EnvParams
    num_agents: int
    knowledge: str = "private"
    seed: int = 0
    budgets: tuple[str, ...] = BUDGETS
    extra_meta: dict = dataclasses.field(default_factory=dict)
    movers: tuple[int, str] = NO_MOVERS

    @property
    def key(self) -> jax.Array:
        return eval_key(self.seed, self.num_agents)

    @property
    def shape(self) -> tuple[int, int]:
        obstacles = self.maps.obstacles
        return int(obstacles.shape[-2]), int(obstacles.shape[-1])

    def run(
        self, env, policy, method: str, waypoints=None, seed: int | None = None, **meta: Any
    ) -> EvalResult:
        """``evaluate_policy`` on these maps with this key (``meta`` joins ``extra_meta``;
        ``seed``, recorded in the result, defaults to the evaluation seed)."""
        return evaluate_policy(
            env, policy, self.maps, self.params, self.key, waypoints, method=method,
            seed=self.seed if seed is None else seed, extra_meta={**self.extra_meta, **meta},
            map_set_sha256=self.map_set_sha256, budgets=self.budgets,
        )  # fmt: skip


def find_result(results: Sequence[EvalResult], method: str, num_agents: int) -> EvalResult:
    """The result of ``method`` at ``num_agents`` among ``results`` (KeyError if absent)."""
    for result in results:
        if result.method == method and result.num_agents == num_agents:
            return result
    raise KeyError(f"no result for method={method!r}, num_agents={num_agents}")


def random_walk(ev: Evaluation) -> EvalResult:
    env, walk, _ = controllers(*ev.shape, ev.num_agents, ev.knowledge, ev.movers)
    return ev.run(env, walk, "random_walk")


def greedy(ev: Evaluation) -> EvalResult:
    env, _, planner = controllers(*ev.shape, ev.num_agents, ev.knowledge, ev.movers)
    return ev.run(env, planner, "greedy")


RANDOM_WAYPOINTS_TAG = zlib.crc32(b"random_waypoints")


def uniform_waypoints(key: jax.Array, num_maps: int, num_waypoints: int, height: int,
                      width: int) -> np.ndarray:  # fmt: skip
    """int32[N, k, 2]: per map, k distinct cells uniform over ALL H x W cells.

    The draw reads nothing of the maps (only their count and shape), so a random plan knows no
    more about an unseen map than W* does; a waypoint on an obstacle is dropped by the agents
    once they sense it, as W*'s are.
    """
    everywhere = jnp.ones((height, width), bool)
    keys = jax.random.split(key, num_maps)
    draw = jax.vmap(init_individual, in_axes=(0, None, None))
    return np.asarray(draw(keys, everywhere, num_waypoints), np.int32)


def seed_random_waypoints(seeds: Sequence[int], num_agents: int, num_waypoints: int, height: int,
                          width: int) -> np.ndarray:  # fmt: skip
    """int32[S, k, 2]: per training seed, one configuration of k cells uniform over all H x W
    cells (``uniform_waypoints``), from that seed's GA key (``jaxgen.keys.ga_key``) folded with
    ``RANDOM_WAYPOINTS_TAG``: what ``random_waypoints_ddqn`` trains and is evaluated with in
    place of the seed's W*."""
    return np.stack([
        uniform_waypoints(jax.random.fold_in(ga_key(s, num_agents), RANDOM_WAYPOINTS_TAG), 1,
                          num_waypoints, height, width)[0]
        for s in seeds
    ])  # fmt: skip


def greedy_split(ev: Evaluation) -> EvalResult:
    env, _, _ = controllers(*ev.shape, ev.num_agents, ev.knowledge, ev.movers)
    return ev.run(env, split_planner(env), "greedy_split")


ORACLE_INFORMATION = (
    "MORE INFORMATION than any online method: the whole map and every agent's position from"
    " t = 0, one centralised plan for the team (an upper reference, not a competitor)"
)


def oracle_row(ev: Evaluation) -> EvalResult:
    """The oracle: a centralised team planner (mTSP tours planned at t = 0) that knows the whole
    map (``jaxgen.baselines.oracle_planner``), on the same maps, starts and collision rule."""
    env, policy = oracle(*ev.shape, ev.num_agents, ev.movers)
    return ev.run(env, policy, "oracle", information=ORACLE_INFORMATION)


def random_waypoints(
    ev: Evaluation, num_waypoints: int | None = None, then_frontier: bool = True
) -> EvalResult:
    """The follower with k random cells per map, uniform over all grid cells (no knowledge of
    the map: ``uniform_waypoints``; k: ``waypoints_for`` by default); ``then_frontier=False``:
    the follower stops after its last waypoint (``random_waypoints_only``)."""
    k = num_waypoints or waypoints_for(ev.num_agents, *ev.shape)
    env, policy = follower(*ev.shape, ev.num_agents, k, ev.knowledge, then_frontier, ev.movers)
    num_maps = int(np.shape(ev.maps.obstacles)[0])
    plans = uniform_waypoints(
        jax.random.fold_in(ev.key, RANDOM_WAYPOINTS_TAG), num_maps, k, *ev.shape
    )
    method = "random_waypoints" if then_frontier else "random_waypoints_only"
    return ev.run(
        env, policy, method, plans, num_waypoints=k,
        waypoint_draw="uniform over all H x W cells, independent of the map",
        after_last_waypoint=AFTER_LAST_WAYPOINT[then_frontier],
    )  # fmt: skip


def random_waypoints_only(ev: Evaluation, num_waypoints: int | None = None) -> EvalResult:
    """The paper's random-waypoints reference: ``random_waypoints`` whose agents stop after
    their last waypoint (the same plans, so the pair is paired map by map)."""
    return random_waypoints(ev, num_waypoints, then_frontier=False)


AFTER_LAST_WAYPOINT = {
    True: "continues as greedy frontier (our variant)",
    False: "stops (the paper's GA column): a move known to be blocked, or back and forth"
    " between covered cells",
}


def ga(
    ev: Evaluation, best: np.ndarray, seeds: Sequence[int], then_frontier: bool = True,
    **meta: Any,
) -> EvalResult:  # fmt: skip
    """GA-only: the follower with each seed's W* (``best``: int32[S, k, 2]); seeds combined.
    ``then_frontier=False``: the paper's GA column, ``ga_waypoints`` (the follower stops after
    its last waypoint)."""
    best = np.asarray(best, np.int32)
    k = best.shape[1]
    env, policy = follower(*ev.shape, ev.num_agents, k, ev.knowledge, then_frontier, ev.movers)
    method = "ga" if then_frontier else "ga_waypoints"
    per_seed = [
        ev.run(
            env,
            policy,
            method,
            best[i],
            seed=s,
            num_waypoints=k,
            ga_best=best[i].tolist(),
            after_last_waypoint=AFTER_LAST_WAYPOINT[then_frontier],
            **meta,
        )  # fmt: skip
        for i, s in enumerate(seeds)
    ]
    return combine_seeds(per_seed, ev.key)


def ga_waypoints(ev: Evaluation, best: np.ndarray, seeds: Sequence[int], **meta: Any) -> EvalResult:
    """The paper's GA column: each seed's W*, visited in order, then the agents stop."""
    return ga(ev, best, seeds, then_frontier=False, **meta)


def learned(
    ev: Evaluation,
    method: str,
    env: GridCoverage,
    dqn_config: DQNConfig,
    params: Any,
    seeds: Sequence[int],
    waypoints: np.ndarray | None = None,
    **meta: Any,
) -> EvalResult:
    """``ddqn`` / ``ga_ddqn``: the greedy Q-policy of each seed (``params`` with a seed axis),
    with each seed's W* (``waypoints``: int32[S, k, 2]) for ``ga_ddqn``; seeds combined."""
    factory = q_factory(network(env, dqn_config), dqn_config.mask_actions, dqn_config.unstick_prob)
    per_seed = evaluate_seeds(
        env, factory, params, ev.maps, ev.params, ev.key, waypoints, method=method,
        seeds=seeds, map_set_sha256=ev.map_set_sha256, budgets=ev.budgets,
        extra_meta={**ev.extra_meta, "num_waypoints": env.num_waypoints, "epsilon": 0.0,
                    "unstick_prob": dqn_config.unstick_prob, **meta},
    )  # fmt: skip
    return combine_seeds(per_seed, ev.key)


def lower_bound(reference: EvalResult, key: jax.Array) -> EvalResult:
    """The ``lower_bound`` rows from another result's per-map LB (see the module docstring).

    Args:
      reference: any result on the maps (LB depends only on the map and the start cells).
      key: bootstrap key (per budget, folded with the budget's name like the harness does).
    """
    lb = np.asarray(reference.lower_bound, np.int32)
    tight = np.asarray(reference.tight_budget, np.int32)
    per_map = {name: _lb_metrics(lb, tight, name) for name in reference.budgets}
    summary = {
        name: summarize(name, per_map[name], jax.random.fold_in(key, zlib.crc32(name.encode())))
        for name in reference.budgets
    }
    meta = dict(reference.meta)
    meta.update(
        method="lower_bound",
        policy=None,
        waypoints="none",
        num_waypoints=0,
        wall_time_s=0.0,
        lb_mean=float(lb.mean()),
        tight_budget_mean=float(tight.mean()),
        definition=(
            "LB = max(ceil((F - n) / n), max BFS distance start -> coverable cell); rows: "
            "steps_to_100 = min(LB, T), reached_100 = LB <= T, makespan_over_lb = 1, rest NaN"
        ),
    )
    return EvalResult(
        method="lower_bound",
        num_agents=reference.num_agents,
        knowledge=reference.knowledge,
        budgets=reference.budgets,
        per_map=per_map,
        summary=summary,
        lower_bound=lb,
        tight_budget=tight,
        coverage_curve=np.full(reference.coverage_curve.shape, np.nan, np.float32),
        meta=meta,
    )


def _lb_metrics(lb: np.ndarray, tight: np.ndarray, name: str) -> EpisodeMetrics:
    steps = budget_steps(name)
    budget = tight if steps is None else np.full(lb.shape, steps, np.int32)
    reached = lb <= budget
    nan = np.full(lb.shape, np.nan, np.float32)
    return EpisodeMetrics(
        budget=budget,
        coverage=nan,
        steps_to_90=nan,
        reached_90=nan,
        steps_to_100=np.minimum(lb, budget).astype(np.int32),
        reached_100=reached,
        overlap=nan,
        collisions=nan,
        makespan_over_lb=np.where(reached, 1.0, np.nan).astype(np.float32),
    )


def stalled_share(result: EvalResult, window: int = STALL_WINDOW, budget: int = 100) -> float:
    """Share of maps not covered at ``budget`` steps where no new cell was covered in the last
    ``window`` steps before it; NaN if undefined.

    For the planners this flags a deadlock or livelock (with a frontier left, a working planner
    reaches a new cell well within 25 steps on 10x10); a random walk can also stall by chance.
    """
    curve = np.asarray(result.coverage_curve, np.float64)  # (N, T_max + 1)
    if curve.shape[1] <= budget or budget < window or np.isnan(curve).all():
        return float("nan")
    final = curve[:, budget]
    stuck = (final < 100.0) & (final == curve[:, budget - window])
    return float(stuck.mean())


_FACTORIES: dict[tuple, Callable] = {}


def q_factory(net: QNetwork, mask_actions: bool, unstick_prob: float = 0.0) -> Callable:
    """One policy factory object per network shape (and acting rule), so evaluations share
    compilations."""
    key = (
        net.num_actions,
        tuple(net.hidden),
        tuple(net.conv_channels),
        net.observation,
        net.centre_grid,
        net.planner_prior,
        net.planner_bias,
        net.encoder,
        net.scale_size,
        net.num_scales,
        mask_actions,
        unstick_prob,
    )
    if key not in _FACTORIES:
        _FACTORIES[key] = lambda p: q_policy(net, p, mask_actions, unstick_prob=unstick_prob)
    return _FACTORIES[key]


def network(env: GridCoverage, config: DQNConfig) -> QNetwork:
    """The Q-network ``config`` trains for ``env``."""
    return q_network(config, env.num_actions)
