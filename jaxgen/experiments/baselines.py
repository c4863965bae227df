"""The non-learned part of the Table 1 study: baselines, GA-only and the lower bound, same maps.

``run_baselines`` evaluates, for each agent count n, on ONE held-out map set (by default the
protocol's: paper family, 10x10, density 0.2, 1000 maps; its SHA-256 is in every result) the
methods of ``jaxgen.experiments.methods``: ``random_walk``, ``random_waypoints``, ``ga`` (GA-only:
W* from ``evolve`` with follower-rollout fitness on M FIXED training maps drawn once from
``train_key(seed)``, a stream disjoint from the held-out set, then the follower with that one W*
on every held-out map; the map is unknown when the plan is made, so the plan is for the map
distribution), ``greedy``, ``greedy_split`` and ``lower_bound``. k(n) and the GA horizon: ``jaxgen.experiments.family``.

GA defaults (``DEFAULT_GA_CONFIG``): P = 32, G = 20, M = 8, T = 100 (the paper budget), the
other fields as ``GAConfig``'s defaults; ``num_waypoints`` is always replaced by k(n). This is
21 * 32 * 8 = 5376 follower episodes per n, minutes on a small CPU. The GA wall time (compilation
included) is recorded per n.

Keys (``jaxgen.keys``): one evaluation key ``eval_key(seed, n)`` shared by all methods; the GA
search uses ``ga_key(seed, n)`` (through ``run_ga_stage`` with the one seed); the training maps
come from ``train_key(seed)`` (the same M maps for every n). Re-running with the same arguments
gives identical numbers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen._checks import check_distinct_ints, check_int
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.evaluate import BUDGETS, EvalResult, budget_steps, result_rows
from jaxgen.experiments import methods
from jaxgen.experiments.family import (
    CELLS_PER_WAYPOINT,
    WAYPOINTS_PER_AGENT,
    MapFamily,
    follower,
    ga_horizon,
    rollout_fitness,
    shared_maps,
    waypoints_for,
)
from jaxgen.experiments.hybrid import GAStage, run_ga_stage
from jaxgen.experiments.progress import PieceProgress
from jaxgen.ga import GAConfig

BASELINE_METHODS = (
    "random_walk", "random_waypoints", "ga", "greedy", "greedy_split", "lower_bound",
)  # fmt: skip
DEFAULT_GA_CONFIG = GAConfig(population_size=32, generations=20, num_maps=8, rollout_steps=100)

# Rough relative cost per agent-step (for the progress bar's ETA only): the planners run two BFS
# fields per agent and step on top of the env's own work.
_RANDOM_WALK_COST = 0.5


@dataclasses.dataclass(frozen=True)
class BaselineStudy:
    """What ``run_baselines`` returns.

    Attributes:
      results: one ``EvalResult`` per method x n, ordered by ``BASELINE_METHODS`` then n.
      ga_stages: n -> the GA search behind the ``ga`` rows (one seed).
      meta: map set (SHA-256, family, shape, N), seed, knowledge, k per n, GA config and wall
        times, LB statistics per n, versions, total wall time.
    """

    results: list[EvalResult]
    ga_stages: dict[int, GAStage]
    meta: dict[str, Any]

    @property
    def map_set_sha256(self) -> str:
        return self.meta["map_set_sha256"]

    @property
    def num_agents(self) -> tuple[int, ...]:
        return tuple(self.meta["num_agents"])

    def result(self, method: str, num_agents: int) -> EvalResult:
        """The result of one method at one n."""
        return methods.find_result(self.results, method, num_agents)

    def rows(self) -> list[dict[str, Any]]:
        """``jaxgen.evaluate.result_rows`` of every result."""
        return result_rows(self.results)


def _fmt_result(result: EvalResult) -> str:
    s = result.summary["T100"]
    low, high = s.coverage_ci
    return (
        f"n={result.num_agents} {result.method}: coverage@T100 {s.coverage_mean:.1f}%"
        f" [{low:.1f}, {high:.1f}], {result.meta['wall_time_s']:.1f} s"
    )


def _ga_configs(
    base: GAConfig | None, agents, family: MapFamily, num_waypoints, tight_horizon: bool
) -> dict[int, GAConfig]:
    base = DEFAULT_GA_CONFIG if base is None else base
    if not isinstance(base, GAConfig):
        raise ValueError(f"ga_config must be a GAConfig, got {type(base).__name__}")
    if base.fitness != "rollout":
        raise ValueError(
            f"ga_config.fitness must be 'rollout' (GA-only scores plans by follower rollouts on"
            f" training maps), got {base.fitness!r}"
        )
    h, w = family.height, family.width
    return {
        n: base.replace(
            num_waypoints=waypoints_for(n, h, w, num_waypoints),
            rollout_steps=ga_horizon(n, h, w, family.density, base.rollout_steps)
            if tight_horizon
            else base.rollout_steps,
        )
        for n in agents
    }


def _weights(config: GAConfig, budgets: Sequence[str], num_maps: int) -> dict[str, float]:
    """Cost of each piece in agent-steps per agent, for the progress bar's ETA only."""
    t_eval = max(budget_steps(b) or 130 for b in budgets)
    ga_steps = (config.generations + 1) * config.population_size * config.num_maps
    return {
        "random_walk": _RANDOM_WALK_COST * num_maps * t_eval,
        "random_waypoints": num_maps * t_eval,
        "ga_search": ga_steps * config.rollout_steps,
        "ga": num_maps * t_eval,
        "greedy": num_maps * t_eval,
        "greedy_split": num_maps * t_eval,
        "lower_bound": 1.0,
    }


def run_baselines(
    num_agents: Sequence[int] = (1, 2, 3, 4, 5),
    num_maps: int = 1000,
    knowledge: str = "private",
    num_waypoints: int | Mapping[int, int] | None = None,
    ga_config: GAConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    family: MapFamily | None = None,
    cache_dir: str | Path | None = None,
    budgets: Sequence[str] = BUDGETS,
    ga_tight_horizon: bool = True,
) -> BaselineStudy:
    """Random walk, random waypoints, GA-only, greedy and the lower bound on one held-out set.

    See the module docstring for the methods, the GA defaults and the keys.

    Args:
      num_agents: the agent counts n.
      num_maps: N held-out maps: the first N of the protocol's held-out stream (prefix-stable),
        stored and hashed as their own set (``cached_map_set``; N = 1000 is the default set).
      knowledge: ``"private"`` (the paper's) or ``"shared"``; used by every method, GA included.
      num_waypoints: None (k(n) = min(4 n, H W // 8)), one k for every n, or a mapping n -> k.
      ga_config: GA settings (default ``DEFAULT_GA_CONFIG``); must use rollout fitness. Its
        ``num_waypoints`` is replaced by k(n); ``num_maps`` is M, the fixed training maps.
      seed: root seed of training maps, GA search, rollouts and bootstrap (0 by default).
      progress: show a rich progress bar (with ETA) and one log line per (method, n).
      family: the maps (default: the protocol's paper family, ``MapFamily()``).
      cache_dir: where held-out sets are cached (default ``$JAXGEN_CACHE_DIR/mapsets``).
      budgets: budget names (default ``("T100", "tight", "T25", "T50")``); must include T100.
      ga_tight_horizon: score GA plans over ``ga_horizon(n)`` steps instead of the config's
        ``rollout_steps`` (see ``jaxgen.experiments.family.ga_horizon``).

    Raises:
      ValueError: bad agent counts, map count, k, GA config or budgets.
    """
    wall_start = time.perf_counter()
    family = MapFamily() if family is None else family
    agents = check_distinct_ints("num_agents", num_agents, low=1)
    num_maps = check_int("num_maps", num_maps, low=1)
    seed = check_int("seed", seed, low=0)
    budgets = tuple(budgets)
    if "T100" not in budgets:
        raise ValueError(f"budgets must include 'T100' (the paper protocol), got {budgets}")
    configs = _ga_configs(ga_config, agents, family, num_waypoints, ga_tight_horizon)
    base = DEFAULT_GA_CONFIG if ga_config is None else ga_config
    maps, map_meta, sha256 = family.heldout(num_maps, cache_dir)
    shared = shared_maps(family.training_maps(seed, base.num_maps), maps)
    if shared:
        raise RuntimeError(f"{shared} training maps also occur in the held-out set")
    weights = _weights(base, budgets, num_maps)
    found: dict[tuple[str, int], EvalResult] = {}
    stages: dict[int, GAStage] = {}
    study_meta = {"study": "heldout_baselines", "family": family.family, "density": family.density}
    with PieceProgress(progress, sum(weights.values()) * sum(agents)) as bar:
        for n in agents:
            ev = methods.Evaluation(maps, sha256, family.params, n, knowledge, seed, budgets,
                                    study_meta)  # fmt: skip
            stages[n] = _baselines_at(ev, family, configs[n], seed, weights, bar, found)
    results = [found[method, n] for method in BASELINE_METHODS for n in agents]
    meta = _meta(family, knowledge, agents, budgets, seed, num_maps, num_waypoints, base,
                 configs, stages, found, sha256, map_meta)  # fmt: skip
    meta["wall_time_s"] = time.perf_counter() - wall_start
    return BaselineStudy(results=results, ga_stages=stages, meta=meta)


def _baselines_at(ev, family, config, seed, weights, bar, found) -> GAStage:
    """Every method of ``BASELINE_METHODS`` at one n into ``found``; returns the GA search."""
    n = ev.num_agents

    def done(result: EvalResult) -> EvalResult:
        found[result.method, n] = result
        bar.done(weights[result.method] * n, _fmt_result(result))
        return result

    bar.start(f"n={n} random_walk")
    reference = done(methods.random_walk(ev))
    bar.start(f"n={n} random_waypoints")
    done(methods.random_waypoints(ev, config.num_waypoints))
    bar.start(f"n={n} ga search (P={config.population_size}, G={config.generations},"
              f" M={config.num_maps}, k={config.num_waypoints})")  # fmt: skip
    env_wp, _ = follower(family.height, family.width, n, config.num_waypoints, ev.knowledge)
    stage = run_ga_stage(rollout_fitness(env_wp, config, seed, family), config, (seed,), n)
    bar.done(weights["ga_search"] * n, f"n={n} ga search: best training fitness"
             f" {float(stage.best_fitness[0]):.3f}, {stage.wall_time_s:.1f} s")  # fmt: skip
    bar.start(f"n={n} ga")
    done(methods.ga(ev, stage.best, (seed,), ga_wall_time_s=stage.wall_time_s))
    bar.start(f"n={n} greedy")
    done(methods.greedy(ev))
    bar.start(f"n={n} greedy_split")
    done(methods.greedy_split(ev))
    bar.start(f"n={n} lower_bound")
    lb = methods.lower_bound(reference, ev.key)
    for method in BASELINE_METHODS[:-1]:
        if not np.array_equal(found[method, n].lower_bound, lb.lower_bound):
            raise RuntimeError(f"n={n}: {method} saw other start cells or maps than LB")
    found["lower_bound", n] = lb
    bar.done(weights["lower_bound"] * n, f"n={n} lower_bound: mean LB {lb.meta['lb_mean']:.1f},"
             f" mean tight budget {lb.meta['tight_budget_mean']:.1f}")  # fmt: skip
    return stage


def _meta(family, knowledge, agents, budgets, seed, num_maps, num_waypoints, base, configs,
          stages, found, sha256, map_meta) -> dict[str, Any]:  # fmt: skip
    """The study's metadata (see ``BaselineStudy``)."""
    return {
        "map_set_sha256": sha256,
        "map_set": map_meta,
        "num_maps": num_maps,
        "height": family.height,
        "width": family.width,
        "density": family.density,
        "family": family.family,
        "knowledge": knowledge,
        "num_agents": list(agents),
        "methods": list(BASELINE_METHODS),
        "budgets": list(budgets),
        "seed": seed,
        "keys": {
            "eval": "fold_in(fold_in(key(seed), crc32('eval')), n), shared by all methods",
            "ga": "fold_in(fold_in(key(seed), crc32('ga')), n)",
            "train_maps": "train_key(seed), map i = fold_in(train_key(seed), i)",
        },
        "num_waypoints": {str(n): configs[n].num_waypoints for n in agents},
        "num_waypoints_rule": (
            "given"
            if num_waypoints is not None
            else f"min({WAYPOINTS_PER_AGENT} n, max(1, H W // {CELLS_PER_WAYPOINT}))"
        ),
        "ga_config": dataclasses.asdict(base),
        "ga_training_maps": base.num_maps,
        "ga": {str(n): stage.to_dict() for n, stage in stages.items()},
        "ga_wall_time_s": {str(n): stage.wall_time_s for n, stage in stages.items()},
        "ga_wall_time_total_s": sum(stage.wall_time_s for stage in stages.values()),
        "lower_bound": {
            str(n): {
                "lb_mean": found["lower_bound", n].meta["lb_mean"],
                "tight_budget_mean": found["lower_bound", n].meta["tight_budget_mean"],
                "makespan_over_lb": 1.0,
            }
            for n in agents
        },
        "stalled_share": {
            method: {str(n): methods.stalled_share(found[method, n]) for n in agents}
            for method in BASELINE_METHODS[:-1]
        },
        "stalled_definition": (
            f"share of maps below 100% at T=100 with no new cell covered in steps"
            f" {100 - methods.STALL_WINDOW}..100 (deadlock / livelock)"
        ),
        "jaxgen_version": jaxgen_version,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
    }
