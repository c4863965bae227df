"""The non-learned part of the Table 1 study: baselines, GA-only and the lower bound, same maps.

``run_baselines`` evaluates, for each agent count n, on ONE held-out map set (by default the
protocol's: paper family, 10x10, density 0.2, 1000 maps; its SHA-256 is in every result):

  * ``random_walk``: uniform moves among those not known to be blocked.
  * ``random_waypoints``: k distinct random coverable cells per map (drawn by the env from the
    map's rollout key) and the waypoint follower.
  * ``ga``: GA-only. W* = ``jaxgen.ga.evolve`` with rollout fitness of the waypoint follower on M
    FIXED training maps (drawn once from ``train_key(seed)``, a stream disjoint from the held-out
    set; fixed maps keep the noisy fitness comparable across generations, see
    ``jaxgen.ga.evolve``), then the follower with that one W* on every held-out map. One W* per n:
    the map is unknown when the plan is made, so the plan is for the map distribution.
  * ``greedy``: greedy nearest-frontier with the agents' own knowledge.
  * ``lower_bound``: the makespan lower bound LB of each map (see "The lower-bound rows").

Waypoints per agent count (``waypoints_for``): k(n) = min(4 n, max(1, H W // 8)), i.e.
4, 8, 12, 12, 12 on 10x10 for n = 1..5. The paper places a handful of waypoints per agent; four
per agent is one per quadrant of a lone agent's area. The cap of one waypoint per 8 cells (12 on
10x10, about one per 3x3 sensing footprint) stops k growing past the point where footprints
overlap: more waypoints then no longer spread the agents, they only lengthen the tours of the
follower (which visits its waypoints before exploring) and enlarge the GA's search space.
``num_waypoints`` overrides the rule (one k for every n, or a mapping n -> k).

GA defaults (``DEFAULT_GA_CONFIG``): P = 32, G = 20, M = 8, T = 100 (the paper budget), the
other fields as ``GAConfig``'s defaults; ``num_waypoints`` is always replaced by k(n). This is
21 * 32 * 8 = 5376 follower episodes per n, minutes on a small CPU. The GA wall time (compilation
included) is recorded per n.

The lower-bound rows. LB is not a controller, so "coverage 100% by definition" would be a
meaningless number. Its rows report, per budget T: ``coverage`` NaN (shown as "—");
``steps_to_100`` = min(LB, T) per map, i.e. the censored steps to 100% of an ideal team, whose
mean at T100 and at the tight budget is the mean LB; ``reached_100`` = share of maps with
LB <= T (where 100% is possible at all within T); ``makespan_over_lb`` = 1.0 on those maps (by
definition); the budget's T (the tight budget is per map, ceil(1.3 LB)); all other metrics NaN.
``meta`` of every LB result also holds ``lb_mean`` and ``tight_budget_mean``. Any controller's
steps to 100% on a map it covers is >= that map's LB.

Keys: everything derives from ``jax.random.key(seed)``. For each n, ONE evaluation key
``fold_in(fold_in(key(seed), crc32("eval")), n)`` is shared by all methods, so per-map rollout
keys are common random numbers across methods (the paired comparisons of ``jaxgen.evaluate``);
the GA search uses ``fold_in(fold_in(key(seed), crc32("ga")), n)``; the training maps come from
``train_key(seed)`` (the same M maps for every n). Re-running with the same arguments gives
identical numbers.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen import __version__ as jaxgen_version
from jaxgen.baselines import Policy, greedy_frontier, random_walk, waypoint_follower
from jaxgen.env import EnvParams, GridCoverage, GridMap
from jaxgen.evaluate import (
    BUDGETS,
    DEFAULT_HELDOUT,
    EpisodeMetrics,
    EvalResult,
    budget_steps,
    cached_map_set,
    evaluate_policy,
    family_generator,
    make_map_set,
    result_rows,
    summarize,
    train_key,
)
from jaxgen.evaluate.mapsets import DEFAULT_CACHE_DIR
from jaxgen.ga import FitnessFn, GAConfig, evolve, make_fitness

METHODS = ("random_walk", "random_waypoints", "ga", "greedy", "lower_bound")
WAYPOINTS_PER_AGENT = 4
CELLS_PER_WAYPOINT = 8  # caps k at H * W // 8: 12 on 10x10
DEFAULT_GA_CONFIG = GAConfig(population_size=32, generations=20, num_maps=8, rollout_steps=100)
STALL_WINDOW = 25  # steps without a new cell that count as stuck (see ``stalled_share``)
EVAL_TAG = zlib.crc32(b"eval")
GA_TAG = zlib.crc32(b"ga")

# Rough relative cost per agent-step (for the progress bar's ETA only): the planners run two BFS
# fields per agent and step on top of the env's own work.
_RANDOM_WALK_COST = 0.5


@dataclasses.dataclass(frozen=True)
class GARun:
    """One GA search (one n).

    Attributes:
      num_agents: n.
      num_waypoints: k.
      best: W*, int32[k, 2] (row, column).
      best_fitness: its fitness on the training maps when it was found.
      history_best: best-ever fitness after each generation (G + 1 entries).
      history_mean: the generation's mean fitness (G + 1 entries).
      wall_time_s: seconds ``evolve`` took, compilation included.
    """

    num_agents: int
    num_waypoints: int
    best: np.ndarray
    best_fitness: float
    history_best: list[float]
    history_mean: list[float]
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "num_agents": self.num_agents,
            "num_waypoints": self.num_waypoints,
            "best": self.best.tolist(),
            "best_fitness": self.best_fitness,
            "history_best": self.history_best,
            "history_mean": self.history_mean,
            "wall_time_s": self.wall_time_s,
        }


@dataclasses.dataclass(frozen=True)
class BaselineStudy:
    """What ``run_baselines`` returns.

    Attributes:
      results: one ``EvalResult`` per method x n, ordered by ``METHODS`` then n.
      ga_runs: n -> the GA search behind the ``ga`` rows.
      meta: map set (SHA-256, family, shape, N), seed, knowledge, k per n, GA config and wall
        times, LB statistics per n, versions, total wall time.
    """

    results: list[EvalResult]
    ga_runs: dict[int, GARun]
    meta: dict[str, Any]

    @property
    def map_set_sha256(self) -> str:
        return self.meta["map_set_sha256"]

    @property
    def num_agents(self) -> tuple[int, ...]:
        return tuple(self.meta["num_agents"])

    def result(self, method: str, num_agents: int) -> EvalResult:
        """The result of one method at one n."""
        for result in self.results:
            if result.method == method and result.num_agents == num_agents:
                return result
        raise KeyError(f"no result for method={method!r}, num_agents={num_agents}")

    def rows(self) -> list[dict[str, Any]]:
        """``jaxgen.evaluate.result_rows`` of every result."""
        return result_rows(self.results)


# ---------------------------------------------------------------------- settings


def ga_horizon(num_agents: int, height: int, width: int, density: float, cap: int) -> int:
    """Rollout steps the GA scores a plan over: about the protocol's tight budget.

    ``min(cap, ceil(1.3 * (1 - density) * H * W / n))``. At T = 100 almost every plan lets n >= 2
    agents cover all training maps, and since every agent-step either covers a new cell or
    counts as overlap, f = alpha * coverage - beta * overlap is then the same for all of them: the
    GA has nothing to select on (measured: best fitness flat from generation 0 for n = 2..5).
    Over a budget near the makespan lower bound, plans that spread the team score higher.
    """
    return int(min(cap, math.ceil(1.3 * (1.0 - density) * height * width / num_agents)))


def waypoints_for(
    num_agents: int,
    height: int = 10,
    width: int = 10,
    num_waypoints: int | Mapping[int, int] | None = None,
) -> int:
    """k for n agents: the module's rule (None), a fixed k (int), or ``num_waypoints[n]``.

    Raises:
      ValueError: k is not an integer in [1, H * W], or the mapping lacks n.
    """
    if num_waypoints is None:
        k = min(WAYPOINTS_PER_AGENT * num_agents, max(1, height * width // CELLS_PER_WAYPOINT))
    elif isinstance(num_waypoints, Mapping):
        if num_agents not in num_waypoints:
            raise ValueError(f"num_waypoints has no entry for num_agents={num_agents}")
        k = num_waypoints[num_agents]
    else:
        k = num_waypoints
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= height * width:
        raise ValueError(f"num_waypoints must be an integer in [1, {height * width}], got {k!r}")
    return int(k)


def _check_agents(num_agents: Sequence[int]) -> tuple[int, ...]:
    if isinstance(num_agents, (int, np.integer)) and not isinstance(num_agents, bool):
        num_agents = (int(num_agents),)
    agents = tuple(num_agents)
    bad = [n for n in agents if isinstance(n, bool) or not isinstance(n, (int, np.integer))]
    if not agents or bad or min(agents) < 1 or len(set(agents)) != len(agents):
        raise ValueError(f"num_agents must be distinct integers >= 1, got {num_agents!r}")
    return tuple(int(n) for n in agents)


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def eval_key(seed: int, num_agents: int) -> jax.Array:
    """The evaluation key of agent count n, shared by every method (common random numbers)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), EVAL_TAG), num_agents)


def ga_key(seed: int, num_agents: int) -> jax.Array:
    """The key of the GA search for agent count n."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), GA_TAG), num_agents)


# ---------------------------------------------------------------------- lower bound rows


def lower_bound_result(reference: EvalResult, key: jax.Array) -> EvalResult:
    """The ``lower_bound`` rows from another result's per-map LB (see the module docstring).

    Args:
      reference: any result on the maps (LB depends only on the map and the start cells).
      key: bootstrap key (per budget, folded with the budget's name like the harness does).
    """
    lb = np.asarray(reference.lower_bound, np.int32)
    tight = np.asarray(reference.tight_budget, np.int32)
    num_maps = lb.shape[0]
    nan = np.full((num_maps,), np.nan, np.float32)
    per_map, summary = {}, {}
    for name in reference.budgets:
        steps = budget_steps(name)
        budget = tight if steps is None else np.full((num_maps,), steps, np.int32)
        reached = lb <= budget
        per_map[name] = EpisodeMetrics(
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
        summary[name] = summarize(
            name, per_map[name], jax.random.fold_in(key, zlib.crc32(name.encode()))
        )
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


# ---------------------------------------------------------------------- progress


class _Progress:
    """A rich progress bar over weighted (method, n) pieces, or nothing when disabled."""

    def __init__(self, enabled: bool, total: float):
        self._bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            from jaxgen._progress import progress

            self._bar = progress(
                SpinnerColumn(),
                TextColumn("[progress.description]{task.description}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(log_path=False),
                transient=False,
                interval=0.0,  # in a log: one line per finished piece
                unit=" pieces",
            )
            self._task = self._bar.add_task("starting", total=total)

    def __enter__(self) -> _Progress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description="done")
            self._bar.stop()

    def start(self, text: str) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description=text)

    def done(self, weight: float, text: str) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, weight)
            self._bar.console.log(text)


# ---------------------------------------------------------------------- the study


def _load_maps(
    family: str, height: int, width: int, density: float, num_maps: int, cache_dir: Any
) -> tuple[GridMap, dict[str, Any], str]:
    cache_dir = DEFAULT_CACHE_DIR / "mapsets" if cache_dir is None else Path(cache_dir)
    return cached_map_set(
        cache_dir, family, height, width, density, None, DEFAULT_HELDOUT["seed"], num_maps
    )


def _training_maps(
    seed: int, family: str, height: int, width: int, params: EnvParams, num_maps: int
) -> GridMap:
    """M maps from the training stream, drawn with the held-out set's generator."""
    generator = family_generator(family, height, width)
    maps = make_map_set(train_key(seed), generator, params, num_maps)
    return jax.tree.map(np.asarray, maps)


def _rows(maps: GridMap) -> set[bytes]:
    obstacles = np.asarray(maps.obstacles, bool)
    starts = np.asarray(maps.starts, bool)
    flat = np.concatenate(
        [obstacles.reshape(len(obstacles), -1), starts.reshape(len(starts), -1)], 1
    )
    return {row.tobytes() for row in flat}


def _shared_maps(a: GridMap, b: GridMap) -> int:
    """How many distinct maps of ``a`` also occur (same obstacles and starts) in ``b``."""
    return len(_rows(a) & _rows(b))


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


def _fmt_result(result: EvalResult) -> str:
    s = result.summary["T100"]
    low, high = s.coverage_ci
    return (
        f"n={result.num_agents} {result.method}: coverage@T100 {s.coverage_mean:.1f}%"
        f" [{low:.1f}, {high:.1f}], {result.meta['wall_time_s']:.1f} s"
    )


def run_baselines(
    num_agents: Sequence[int] = (1, 2, 3, 4, 5),
    num_maps: int = 1000,
    knowledge: str = "private",
    num_waypoints: int | Mapping[int, int] | None = None,
    ga_config: GAConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    height: int = DEFAULT_HELDOUT["height"],
    width: int = DEFAULT_HELDOUT["width"],
    density: float = DEFAULT_HELDOUT["density"],
    family: str = DEFAULT_HELDOUT["family"],
    cache_dir: str | Path | None = None,
    budgets: Sequence[str] = BUDGETS,
    ga_tight_horizon: bool = True,
) -> BaselineStudy:
    """Random walk, random waypoints, GA-only, greedy and the lower bound on one held-out set.

    See the module docstring for the methods, k(n), the GA defaults, the lower-bound rows and
    the keys.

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
      height, width, density, family: the map family (default: the protocol's paper family).
      cache_dir: where held-out sets are cached (default ``$JAXGEN_CACHE_DIR/mapsets``).
      budgets: budget names (default ``("T100", "tight", "T25", "T50")``); must include T100.
      ga_tight_horizon: score GA plans over ``ga_horizon(n)`` steps instead of the config's
        ``rollout_steps`` (see ``ga_horizon``).

    Returns:
      A ``BaselineStudy``.

    Raises:
      ValueError: bad agent counts, map count, k, GA config or budgets.
    """
    wall_start = time.perf_counter()
    agents = _check_agents(num_agents)
    num_maps = _check_count("num_maps", num_maps)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    budgets = tuple(budgets)
    if "T100" not in budgets:
        raise ValueError(f"budgets must include 'T100' (the paper protocol), got {budgets}")
    base_config = DEFAULT_GA_CONFIG if ga_config is None else ga_config
    if not isinstance(base_config, GAConfig):
        raise ValueError(f"ga_config must be a GAConfig, got {type(base_config).__name__}")
    if base_config.fitness != "rollout":
        raise ValueError(
            f"ga_config.fitness must be 'rollout' (GA-only scores plans by follower rollouts on"
            f" training maps), got {base_config.fitness!r}"
        )
    ks = {n: waypoints_for(n, height, width, num_waypoints) for n in agents}
    configs = {
        n: base_config.replace(
            num_waypoints=ks[n],
            rollout_steps=ga_horizon(n, height, width, density, base_config.rollout_steps)
            if ga_tight_horizon
            else base_config.rollout_steps,
        )
        for n in agents
    }

    maps, map_meta, sha256 = _load_maps(family, height, width, density, num_maps, cache_dir)
    params = EnvParams(obstacle_density=float(density), max_steps=100)
    m = base_config.num_maps
    train_maps = _training_maps(seed, family, height, width, params, m)
    shared = _shared_maps(train_maps, maps)
    if shared:
        raise RuntimeError(f"{shared} training maps also occur in the held-out set")

    # Weights in agent-steps, for the ETA only.
    t_eval = max(budget_steps(b) or 130 for b in budgets)
    ga_steps = (base_config.generations + 1) * base_config.population_size * m
    ga_steps *= base_config.rollout_steps
    weights = {
        "random_walk": _RANDOM_WALK_COST * num_maps * t_eval,
        "random_waypoints": num_maps * t_eval,
        "ga_search": ga_steps,
        "ga": num_maps * t_eval,
        "greedy": num_maps * t_eval,
        "lower_bound": 1.0,
    }
    total = sum(weights.values()) * sum(agents)

    common = dict(map_set_sha256=sha256, seed=seed, budgets=budgets)
    study_meta = {"study": "heldout_baselines", "family": family, "density": float(density)}
    found: dict[tuple[str, int], EvalResult] = {}
    ga_runs: dict[int, GARun] = {}
    with _Progress(progress, total) as bar:
        for n in agents:
            key = eval_key(seed, n)
            env, walk, greedy = _controllers(height, width, n, knowledge)
            env_wp, follower = _follower(height, width, n, ks[n], knowledge)

            def evaluate(method, env, policy, waypoints=None, extra=None, n=n, key=key):
                bar.start(f"n={n} {method}")
                result = evaluate_policy(
                    env,
                    policy,
                    maps,
                    params,
                    key,
                    waypoints,
                    method=method,
                    extra_meta={**study_meta, **(extra or {})},
                    **common,
                )
                found[method, n] = result
                bar.done(weights[method] * n, _fmt_result(result))
                return result

            reference = evaluate("random_walk", env, walk)
            evaluate("random_waypoints", env_wp, follower, None, {"num_waypoints": ks[n]})

            bar.start(
                f"n={n} ga search (P={base_config.population_size},"
                f" G={base_config.generations}, M={m}, k={ks[n]})"
            )
            fitness_fn = _fitness(env_wp, configs[n], seed, family, height, width, params)
            ga_runs[n] = _search(ga_key(seed, n), fitness_fn, configs[n], n)
            bar.done(
                weights["ga_search"] * n,
                f"n={n} ga search: best training fitness {ga_runs[n].best_fitness:.3f},"
                f" {ga_runs[n].wall_time_s:.1f} s",
            )
            extra = {"num_waypoints": ks[n], "ga_best": ga_runs[n].best.tolist()}
            extra["ga_wall_time_s"] = ga_runs[n].wall_time_s
            evaluate("ga", env_wp, follower, ga_runs[n].best, extra)
            evaluate("greedy", env, greedy)

            bar.start(f"n={n} lower_bound")
            lb = lower_bound_result(reference, key)
            for method in METHODS[:-1]:
                if not np.array_equal(found[method, n].lower_bound, lb.lower_bound):
                    raise RuntimeError(f"n={n}: {method} saw other start cells or maps than LB")
            found["lower_bound", n] = lb
            bar.done(
                weights["lower_bound"] * n,
                f"n={n} lower_bound: mean LB {lb.meta['lb_mean']:.1f},"
                f" mean tight budget {lb.meta['tight_budget_mean']:.1f}",
            )

    results = [found[method, n] for method in METHODS for n in agents]
    meta = {
        "map_set_sha256": sha256,
        "map_set": map_meta,
        "num_maps": num_maps,
        "height": int(height),
        "width": int(width),
        "density": float(density),
        "family": family,
        "knowledge": knowledge,
        "num_agents": list(agents),
        "methods": list(METHODS),
        "budgets": list(budgets),
        "seed": seed,
        "keys": {
            "eval": "fold_in(fold_in(key(seed), crc32('eval')), n), shared by all methods",
            "ga": "fold_in(fold_in(key(seed), crc32('ga')), n)",
            "train_maps": "train_key(seed), map i = fold_in(train_key(seed), i)",
        },
        "num_waypoints": {str(n): ks[n] for n in agents},
        "num_waypoints_rule": (
            "given"
            if num_waypoints is not None
            else f"min({WAYPOINTS_PER_AGENT} n, max(1, H W // {CELLS_PER_WAYPOINT}))"
        ),
        "ga_config": dataclasses.asdict(base_config),
        "ga_training_maps": m,
        "ga": {str(n): run.to_dict() for n, run in ga_runs.items()},
        "ga_wall_time_s": {str(n): run.wall_time_s for n, run in ga_runs.items()},
        "ga_wall_time_total_s": sum(run.wall_time_s for run in ga_runs.values()),
        "lower_bound": {
            str(n): {
                "lb_mean": found["lower_bound", n].meta["lb_mean"],
                "tight_budget_mean": found["lower_bound", n].meta["tight_budget_mean"],
                "makespan_over_lb": 1.0,
            }
            for n in agents
        },
        "stalled_share": {
            method: {str(n): stalled_share(found[method, n]) for n in agents}
            for method in METHODS[:-1]
        },
        "stalled_definition": (
            f"share of maps below 100% at T=100 with no new cell covered in steps"
            f" {100 - STALL_WINDOW}..100 (deadlock / livelock)"
        ),
        "jaxgen_version": jaxgen_version,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "wall_time_s": time.perf_counter() - wall_start,
    }
    return BaselineStudy(results=results, ga_runs=ga_runs, meta=meta)


# Envs, policies and fitness functions are cached so that a second study in one process (a test,
# a notebook) reuses the compiled code: the harness and ``evolve`` cache compilations per object.


@functools.lru_cache(maxsize=32)
def _controllers(height: int, width: int, num_agents: int, knowledge: str) -> tuple[Any, ...]:
    """(env without waypoints, random walk, greedy frontier)."""
    env = GridCoverage(height, width, num_agents, knowledge=knowledge)
    return env, random_walk(), greedy_frontier(env)


@functools.lru_cache(maxsize=32)
def _follower(
    height: int, width: int, num_agents: int, num_waypoints: int, knowledge: str
) -> tuple[GridCoverage, Policy]:
    """(env with k waypoints, waypoint follower)."""
    env = GridCoverage(height, width, num_agents, num_waypoints=num_waypoints, knowledge=knowledge)
    return env, waypoint_follower(env)


@functools.lru_cache(maxsize=32)
def _fitness(
    env: GridCoverage,
    config: GAConfig,
    seed: int,
    family: str,
    height: int,
    width: int,
    params: EnvParams,
) -> FitnessFn:
    """Follower-rollout fitness on the M fixed training maps of ``seed``."""
    train_maps = _training_maps(seed, family, height, width, params, config.num_maps)
    return make_fitness(config, env=env, maps=train_maps, params=params)


def _search(key: jax.Array, fitness_fn: FitnessFn, config: GAConfig, num_agents: int) -> GARun:
    """W* for one n: ``evolve`` with follower-rollout fitness on the fixed training maps."""
    start = time.perf_counter()
    result = jax.block_until_ready(evolve(key, fitness_fn, config))
    wall = time.perf_counter() - start
    best_fitness = float(result.best_fitness)
    return GARun(
        num_agents=num_agents,
        num_waypoints=config.num_waypoints,
        best=np.asarray(result.best, np.int32),
        best_fitness=best_fitness if math.isfinite(best_fitness) else float("nan"),
        history_best=np.asarray(result.history.best, np.float64).tolist(),
        history_mean=np.asarray(result.history.mean, np.float64).tolist(),
        wall_time_s=wall,
    )
