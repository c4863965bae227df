"""The evaluation harness: any ``Policy`` on every map of a held-out set, every budget at once.

``evaluate_policy`` runs one vmapped, jitted ``make_rollout`` over all maps (in fixed-size chunks,
each compiled once) for ``T_max`` steps, the largest budget requested (by default
``max(100, max tight budget, 25, 50)``). The env keeps stepping after truncation, so every budget
T <= T_max reads off the same rollout: coverage after T steps, and overlap and collisions of the
first T steps. The per-map metrics are computed inside the same compiled call (``metrics.py``);
only aggregates and bootstrap CIs run on the host.

Keys: ``key`` is split into one key per map (map ``i`` gets ``jax.random.split(key_maps, N)[i]``
whatever the chunk size) and one for the bootstrap, so the same key gives identical numbers, and two
methods evaluated with the same key on the same maps share their per-map keys (common random
numbers for paired comparisons).
"""

from __future__ import annotations

import dataclasses
import functools
import time
import zlib
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxgen._version import __version__ as jaxgen_version
from jaxgen.env.env import GridCoverage
from jaxgen.env.maps import start_candidates
from jaxgen.env.types import EnvParams, GridMap
from jaxgen.evaluate.lower_bound import lower_bound_from_state, tight_budget
from jaxgen.evaluate.metrics import (
    BUDGETS,
    CI_METRICS,
    TIGHT,
    BudgetSummary,
    EpisodeMetrics,
    PairedDifference,
    bootstrap_ci,
    budget_steps,
    check_budgets,
    covered_curve,
    episode_metrics,
    paired_difference,
    student_t_ci,
    summarize,
)
from jaxgen.policy import Policy, make_rollout, rollout_keys

DEFAULT_CHUNK_SIZE = 256


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """Everything one evaluation produced (host numpy arrays; N maps).

    Attributes:
      method: the method's name (``policy.name`` unless given).
      num_agents: n.
      knowledge: the env's knowledge mode, "private" or "shared".
      budgets: budget names, in the order requested.
      per_map: budget name -> EpisodeMetrics with (N,) numpy fields.
      summary: budget name -> BudgetSummary (means, shares, bootstrap CIs over maps).
      lower_bound: int32[N], makespan lower bound per map.
      tight_budget: int32[N], ceil(1.3 LB) per map (at least 1).
      coverage_curve: float32[N, T_max + 1], coverage in % after t = 0..T_max steps.
      meta: metadata: map-set SHA-256, seed and key, versions, knowledge, wall time, ...
      seed_per_map: for a result of S seeds (``combine_seeds``): budget name -> EpisodeMetrics
        with (S, N) fields, every seed's per-map values (``per_map`` is their mean over seeds);
        None for a single run. ``paired_comparison`` pairs on it.
    """

    method: str
    num_agents: int
    knowledge: str
    budgets: tuple[str, ...]
    per_map: dict[str, EpisodeMetrics]
    summary: dict[str, BudgetSummary]
    lower_bound: np.ndarray
    tight_budget: np.ndarray
    coverage_curve: np.ndarray
    meta: dict[str, Any]
    seed_per_map: dict[str, EpisodeMetrics] | None = None

    @property
    def seeds(self) -> list[int] | None:
        """The training seeds of a combined result (None for a single run)."""
        return None if self.seed_per_map is None else list(self.meta.get("seeds") or [])

    @property
    def num_maps(self) -> int:
        return int(self.lower_bound.shape[0])

    @property
    def num_steps(self) -> int:
        """T_max, the steps every rollout ran."""
        return int(self.coverage_curve.shape[1] - 1)

    def mean_coverage_curve(self) -> np.ndarray:
        """float64[T_max + 1]: coverage in % after t steps, averaged over maps."""
        return self.coverage_curve.astype(np.float64).mean(axis=0)


@struct.dataclass
class _ChunkOutput:
    lower_bound: jax.Array  # (C,) int32
    tight_budget: jax.Array  # (C,) int32
    covered: jax.Array  # (C, T_max + 1) int32
    num_coverable: jax.Array  # (C,) int32
    metrics: dict[str, EpisodeMetrics]  # budget -> (C,) fields


def _episode_fn(env: GridCoverage, policy: Policy, num_steps: int, budgets: tuple[str, ...]):
    """(key, map, params, waypoints) -> _ChunkOutput of one episode (unbatched)."""
    rollout = make_rollout(env, policy, num_steps)

    def one_map(key, grid_map, params, waypoints) -> _ChunkOutput:
        initial, _, trace = rollout(key, grid_map, params, waypoints)
        lower_bound = lower_bound_from_state(initial)
        tight = tight_budget(lower_bound)
        covered = covered_curve(initial, trace)  # (T_max + 1,)
        metrics = {}
        for name in budgets:  # static budget names, not a loop over data
            steps = budget_steps(name)
            budget = tight if steps is None else jnp.int32(steps)
            metrics[name] = episode_metrics(
                covered,
                trace.overlap,
                trace.collisions,
                initial.num_coverable,
                env.num_agents,
                budget,
                lower_bound,
            )
        return _ChunkOutput(lower_bound, tight, covered, initial.num_coverable, metrics)

    return one_map


@functools.lru_cache(maxsize=16)
def _chunk_fn(
    env: GridCoverage,
    policy: Policy,
    num_steps: int,
    budgets: tuple[str, ...],
    waypoint_axis: int | None,
):
    """jit(vmap(one map -> _ChunkOutput)); cached so repeated evaluations do not recompile."""
    one_map = _episode_fn(env, policy, num_steps, budgets)
    return jax.jit(jax.vmap(one_map, in_axes=(0, 0, None, waypoint_axis)))


@functools.lru_cache(maxsize=16)
def _seeds_chunk_fn(
    env: GridCoverage,
    policy_factory: Callable[[Any], Policy],
    num_steps: int,
    budgets: tuple[str, ...],
    waypoint_axis: int | None,
):
    """jit(vmap over seeds (vmap over maps)): one compiled call for S parameter sets.

    ``waypoint_axis`` is the seeds axis of the waypoints (0: one plan per seed) or None.
    """

    def one_map(key, grid_map, params, waypoints, policy_params) -> _ChunkOutput:
        policy = policy_factory(policy_params)
        return _episode_fn(env, policy, num_steps, budgets)(key, grid_map, params, waypoints)

    over_maps = jax.vmap(one_map, in_axes=(0, 0, None, None, None))
    return jax.jit(jax.vmap(over_maps, in_axes=(None, None, None, waypoint_axis, 0)))


@functools.lru_cache(maxsize=16)
def _tight_fn(env: GridCoverage):
    """jit(vmap(key, map -> tight budget)), keyed like ``make_rollout``'s reset."""

    def one_map(key, grid_map, params, waypoints):
        del waypoints  # they do not move start cells
        key_reset, _, _ = rollout_keys(key)  # the reset make_rollout will do; checked afterwards
        _, state = env.reset_to(key_reset, grid_map, params, None)
        return tight_budget(lower_bound_from_state(state))

    return jax.jit(jax.vmap(one_map, in_axes=(0, 0, None, None)))


def validate_maps(env: GridCoverage, maps: GridMap) -> int:
    """Checks a map set against the env and returns N.

    Raises:
      ValueError: arrays are not (N, H, W) with the env's H x W (the message names both shapes), or
        a map offers fewer candidate start cells than the env has agents.
    """
    obstacles = np.asarray(maps.obstacles)
    starts = np.asarray(maps.starts)
    expected = (env.height, env.width)
    if obstacles.ndim != 3 or starts.shape != obstacles.shape or obstacles.shape[1:] != expected:
        raise ValueError(
            f"map set has obstacles {obstacles.shape} and starts {starts.shape}; the env needs"
            f" (N, {env.height}, {env.width}) for both"
        )
    if obstacles.shape[0] < 1:
        raise ValueError("map set is empty")
    available, _ = start_candidates(obstacles, starts)
    short = np.flatnonzero(available < env.num_agents)
    if short.size:
        raise ValueError(
            f"maps {short[:10].tolist()} offer fewer candidate start cells"
            f" ({available[short[:10]].tolist()}) than num_agents={env.num_agents}"
        )
    return int(obstacles.shape[0])


def validate_waypoints(
    env: GridCoverage, waypoints: Any, num_maps: int
) -> tuple[jax.Array | None, int | None]:
    """Returns (waypoints as int32, vmap axis): None, shared int32[k, 2] or per-map int32[N, k, 2].

    Raises:
      ValueError: wrong shape, non-integer values or cells outside the grid.
    """
    if waypoints is None:
        return None, None
    wp = np.asarray(waypoints)
    k = env.num_waypoints
    if wp.shape == (k, 2):
        axis = None
    elif wp.shape == (num_maps, k, 2):
        axis = 0
    else:
        raise ValueError(
            f"waypoints must have shape ({k}, 2) (shared by all maps) or ({num_maps}, {k}, 2)"
            f" (one configuration per map), got {wp.shape}"
        )
    if wp.size and not np.issubdtype(wp.dtype, np.integer):
        raise ValueError(f"waypoints must be integer (row, column) cells, got dtype {wp.dtype}")
    rows, cols = wp[..., 0], wp[..., 1]
    bad = (rows < 0) | (rows >= env.height) | (cols < 0) | (cols >= env.width)
    if bad.any():
        raise ValueError(
            f"waypoints {wp[bad][:10].tolist()} lie outside the {env.height}x{env.width} grid"
            f" (rows 0..{env.height - 1}, columns 0..{env.width - 1})"
        )
    return jnp.asarray(wp, jnp.int32), axis


def _take(tree: Any, start: int, stop: int, size: int) -> Any:
    """Rows start:stop of every leaf, padded to ``size`` rows by repeating row ``start``."""

    def take(x):
        part = x[start:stop]
        if stop - start < size:
            pad = jnp.repeat(x[start : start + 1], size - (stop - start), axis=0)
            part = jnp.concatenate([part, pad], axis=0)
        return part

    return jax.tree.map(take, tree)


def _run_chunks(fn, keys, maps, params, waypoints, waypoint_axis, num_maps, chunk) -> Any:
    outputs = []
    for start in range(0, num_maps, chunk):
        stop = min(start + chunk, num_maps)
        wp = waypoints if waypoint_axis is None else _take(waypoints, start, stop, chunk)
        out = fn(_take(keys, start, stop, chunk), _take(maps, start, stop, chunk), params, wp)
        outputs.append(jax.tree.map(lambda x, n=stop - start: np.asarray(x[:n]), out))
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *outputs)


def _params_meta(params: EnvParams) -> dict[str, Any]:
    meta = {}
    for field in dataclasses.fields(params):
        value = np.asarray(getattr(params, field.name))
        meta[field.name] = value.item() if value.ndim == 0 else value.tolist()
    return meta


def evaluate_policy(
    env: GridCoverage,
    policy: Policy,
    maps: GridMap,
    params: EnvParams,
    key: jax.Array,
    waypoints: jax.Array | None = None,
    budgets: Sequence[str] = BUDGETS,
    *,
    method: str | None = None,
    map_set_sha256: str | None = None,
    seed: int | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    num_resamples: int = 1000,
    extra_meta: dict[str, Any] | None = None,
) -> EvalResult:
    """Evaluates ``policy`` on every map of ``maps`` under the protocol's budgets.

    Args:
      env: the environment (its shape, agent count, knowledge mode and start rule apply).
      policy: any ``Policy``.
      maps: GridMap with arrays (N, H, W), e.g. from ``load_map_set`` / ``cached_map_set``.
      params: environment parameters (traced; a new value does not recompile). Note that the
        observation's time feature is ``time / params.max_steps``.
      key: PRNG key of this evaluation (split into per-map keys and a bootstrap key).
      waypoints: None (the env draws random waypoints if it has any), int32[k, 2] shared by every
        map (one GA configuration W* for the unknown map distribution), or int32[N, k, 2].
      budgets: budget names; default ``("T100", "tight", "T25", "T50")``.
      method: name in reports; default ``policy.name``.
      map_set_sha256: SHA-256 of the map-set file, recorded in ``meta`` (the protocol prints it
        next to every result).
      seed: the integer seed ``key`` came from, recorded in ``meta``.
      chunk_size: maps per compiled call (the last chunk is padded; one compilation).
      num_resamples: bootstrap resamples for the CIs.
      extra_meta: more metadata to record.

    Returns:
      EvalResult.

    Raises:
      ValueError: maps that do not fit the env, waypoints of the wrong shape or outside the grid,
        unknown budget names or a bad chunk size.
    """
    wall_start = time.perf_counter()
    budgets = check_budgets(budgets)
    num_maps = validate_maps(env, maps)
    waypoints, waypoint_axis = validate_waypoints(env, waypoints, num_maps)
    env.validate_params(params)
    maps, keys, key_stats, chunk, tight_pre, num_steps = _prepare(
        env, maps, budgets, params, chunk_size, key, num_maps
    )
    fn = _chunk_fn(env, policy, num_steps, budgets, waypoint_axis)
    out = _run_chunks(fn, keys, maps, params, waypoints, waypoint_axis, num_maps, chunk)
    _check_tight(tight_pre, out.tight_budget)
    mode = _waypoint_mode(env, waypoints, waypoint_axis, "per_map")
    meta = _base_meta(env, policy.name, method, mode, num_maps, num_steps, budgets)
    meta.update(
        map_set_sha256=map_set_sha256,
        seed=seed,
        key_data=np.asarray(jax.random.key_data(key)).ravel().tolist(),
        params=_params_meta(params),
        num_resamples=num_resamples,
        chunk_size=chunk,
        wall_time_s=time.perf_counter() - wall_start,
    )
    meta.update(extra_meta or {})
    return _make_result(env, out, budgets, key_stats, num_resamples, meta)


def _waypoint_mode(env: GridCoverage, waypoints: Any, axis: int | None, batched: str) -> str:
    """How waypoints were placed, for ``meta["waypoints"]``; ``batched`` names axis 0."""
    if waypoints is None:
        return "env_random" if env.num_waypoints else "none"
    return batched if axis == 0 else "shared"


def _base_meta(env, policy_name, method, waypoint_mode, num_maps, num_steps, budgets) -> dict:
    return {
        "method": method or policy_name,
        "policy": policy_name,
        "num_agents": env.num_agents,
        "knowledge": env.knowledge,
        "height": env.height,
        "width": env.width,
        "num_waypoints": env.num_waypoints,
        "view_radius": env.view_radius,
        "start": env.start,
        "waypoints": waypoint_mode,
        "num_maps": num_maps,
        "num_steps": num_steps,
        "budgets": list(budgets),
        "jaxgen_version": jaxgen_version,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
    }


def _exact_coverage(metrics: EpisodeMetrics, out: _ChunkOutput) -> EpisodeMetrics:
    """``metrics`` with its coverage recomputed on the host from the integer counts
    (100 * covered[T] / F in float64, then float32).

    The device's float32 ``100 * c / F`` can come out one ulp apart between two compiled
    programs (XLA fuses and rewrites it differently, e.g. a planner's rollout and a Q-network's),
    and two policies with the same per-map outcomes must then compare as exactly equal: a paired
    difference of 0, not a spurious interval of +-1e-6 that excludes 0."""
    budget = np.asarray(metrics.budget)
    covered = np.asarray(out.covered)[np.arange(budget.shape[0]), budget].astype(np.float64)
    f = np.maximum(np.asarray(out.num_coverable), 1).astype(np.float64)
    return metrics.replace(coverage=(100.0 * covered / f).astype(np.float32))


def _make_result(
    env: GridCoverage,
    out: _ChunkOutput,
    budgets: tuple[str, ...],
    key_stats: jax.Array,
    num_resamples: int,
    meta: dict[str, Any],
) -> EvalResult:
    """Host-side summaries of one evaluation's per-map outputs."""
    per_map = {name: _exact_coverage(out.metrics[name], out) for name in budgets}
    # The bootstrap key of a budget depends on its name only, not on the other budgets requested.
    summary = {
        name: summarize(
            name,
            per_map[name],
            jax.random.fold_in(key_stats, zlib.crc32(name.encode())),
            num_resamples,
        )
        for name in budgets
    }
    coverage_curve = (
        100.0 * out.covered / np.maximum(out.num_coverable, 1)[:, None].astype(np.float64)
    ).astype(np.float32)
    return EvalResult(
        method=meta["method"],
        num_agents=env.num_agents,
        knowledge=env.knowledge,
        budgets=budgets,
        per_map=per_map,
        summary=summary,
        lower_bound=out.lower_bound,
        tight_budget=out.tight_budget,
        coverage_curve=coverage_curve,
        meta=meta,
    )


def _prepare(env, maps, budgets, params, chunk_size, key, num_maps):
    """Shared set-up of both entry points: maps as jax arrays, per-map keys, T_max."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    chunk = min(chunk_size, num_maps)
    maps = GridMap(
        obstacles=jnp.asarray(maps.obstacles, bool), starts=jnp.asarray(maps.starts, bool)
    )
    key_maps, key_stats = jax.random.split(key)
    keys = jax.random.split(key_maps, num_maps)
    fixed = [budget_steps(name) for name in budgets if name != TIGHT]
    tight_pre = None
    if TIGHT in budgets:
        tight_pre = _run_chunks(_tight_fn(env), keys, maps, params, None, None, num_maps, chunk)
        fixed.append(int(tight_pre.max()))
    return maps, keys, key_stats, chunk, tight_pre, max(fixed)


def _check_tight(tight_pre, tight) -> None:
    if tight_pre is not None and not np.array_equal(tight_pre, tight):
        raise RuntimeError(
            "the tight budgets from the rollout's start states differ from the pre-pass; "
            "make_rollout's reset key derivation changed (update _tight_fn)"
        )


def _check_seed_axis(policy_params: Any, seeds: Sequence[int]) -> tuple[int, ...]:
    """The seeds as ints; raises ValueError unless every leaf of ``policy_params`` has a leading
    axis of size ``len(seeds)`` (and there is a seed)."""
    seeds = tuple(int(s) for s in seeds)
    leaves = jax.tree.leaves(policy_params)
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
    if not seeds or sizes != {len(seeds)}:
        raise ValueError(
            f"policy_params needs a leading seed axis of size len(seeds)={len(seeds)} on every"
            f" leaf; got leading sizes {sorted(map(str, sizes))}"
        )
    return seeds


def _seed_waypoints(
    env: GridCoverage, waypoints: Any, num_seeds: int, num_maps: int
) -> tuple[Any, int | None]:
    """``evaluate_seeds``' waypoints checked: (None or shared int32[k, 2], None) or per-seed
    (int32[S, k, 2], 0); raises ValueError for a wrong shape, cells off the grid or per-map
    waypoints."""
    if waypoints is None:
        return None, None
    wp = np.asarray(waypoints)
    if wp.ndim == 3:
        if wp.shape[0] != num_seeds:
            raise ValueError(
                f"per-seed waypoints must have shape ({num_seeds}, {env.num_waypoints}, 2),"
                f" got {wp.shape}"
            )
        for plan in wp:
            validate_waypoints(env, plan, num_maps)
        return jnp.asarray(wp, jnp.int32), 0
    waypoints, axis = validate_waypoints(env, wp, num_maps)
    if axis is not None:
        raise ValueError("evaluate_seeds takes shared or per-seed waypoints, not per-map")
    return waypoints, None


def _run_seed_chunks(
    fn, keys, maps, params, waypoints, policy_params, num_maps, chunk
) -> _ChunkOutput:
    """``_run_chunks`` for ``_seeds_chunk_fn``: every seed's outputs, (S, N, ...) per leaf."""
    outputs = []
    for start in range(0, num_maps, chunk):
        stop = min(start + chunk, num_maps)
        out = fn(
            _take(keys, start, stop, chunk),
            _take(maps, start, stop, chunk),
            params,
            waypoints,
            policy_params,
        )
        outputs.append(jax.tree.map(lambda x, n=stop - start: np.asarray(x[:, :n]), out))
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *outputs)  # (S, N, ...)


def evaluate_seeds(
    env: GridCoverage,
    policy_factory: Callable[[Any], Policy],
    policy_params: Any,
    maps: GridMap,
    params: EnvParams,
    key: jax.Array,
    waypoints: jax.Array | None = None,
    budgets: Sequence[str] = BUDGETS,
    *,
    method: str,
    seeds: Sequence[int],
    map_set_sha256: str | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    num_resamples: int = 1000,
    extra_meta: dict[str, Any] | None = None,
) -> list[EvalResult]:
    """``evaluate_policy`` for S trained seeds at once: one compiled call, vmapped over seeds.

    Every seed is evaluated on the same maps with the same per-map keys (common random numbers),
    so seed-to-seed differences come from training only. Combine the results with
    ``combine_seeds`` for the protocol's mean and 95% bootstrap CI over seeds.

    Args:
      env, maps, params, key, budgets, map_set_sha256, chunk_size, num_resamples, extra_meta:
        as for ``evaluate_policy``.
      policy_factory: ``policy_params -> Policy``, traced inside the compiled call (e.g.
        ``lambda p: q_policy(network, p)``). It is the compilation cache key: keep one object.
      policy_params: a pytree whose leaves have a leading seed axis S.
      waypoints: None, int32[k, 2] shared by all seeds and maps, or int32[S, k, 2], one plan per
        seed (shared by that seed's maps; e.g. each seed's GA W*).
      method: the method's name in reports.
      seeds: the S training seeds, recorded in each result's ``meta["seed"]``.

    Returns:
      One ``EvalResult`` per seed, in the order of ``seeds``.
    """
    wall_start = time.perf_counter()
    seeds = _check_seed_axis(policy_params, seeds)
    budgets = check_budgets(budgets)
    num_maps = validate_maps(env, maps)
    waypoints, wp_axis = _seed_waypoints(env, waypoints, len(seeds), num_maps)
    env.validate_params(params)
    maps, keys, key_stats, chunk, tight_pre, num_steps = _prepare(
        env, maps, budgets, params, chunk_size, key, num_maps
    )
    fn = _seeds_chunk_fn(env, policy_factory, num_steps, budgets, wp_axis)
    out = _run_seed_chunks(fn, keys, maps, params, waypoints, policy_params, num_maps, chunk)
    wall_time = time.perf_counter() - wall_start
    mode = _waypoint_mode(env, waypoints, wp_axis, "per_seed")
    results = []
    for i, seed in enumerate(seeds):
        seed_out = jax.tree.map(lambda x, i=i: x[i], out)
        _check_tight(tight_pre, seed_out.tight_budget)
        meta = _base_meta(env, method, method, mode, num_maps, num_steps, budgets)
        meta.update(
            map_set_sha256=map_set_sha256,
            seed=seed,
            seeds=list(seeds),
            key_data=np.asarray(jax.random.key_data(key)).ravel().tolist(),
            params=_params_meta(params),
            num_resamples=num_resamples,
            chunk_size=chunk,
            wall_time_s=wall_time / len(seeds),
            wall_time_all_seeds_s=wall_time,
        )
        if wp_axis == 0:
            meta["waypoints_of_seed"] = np.asarray(waypoints[i]).tolist()
        meta.update(extra_meta or {})
        results.append(_make_result(env, seed_out, budgets, key_stats, num_resamples, meta))
    return results


def combine_seeds(
    results: Sequence[EvalResult],
    key: jax.Array | None = None,
    num_resamples: int = 1000,
    interval: str = "student_t",
) -> EvalResult:
    """The protocol's view of S seeds: means over seeds and a 95% interval over seeds.

    Each seed contributes its mean over maps; every summary field is the mean of those S numbers
    and ``coverage_ci`` (and ``ci[m]``) is the interval of that mean *over seeds*:
    ``interval="student_t"`` (the protocol's: Student t with S - 1 degrees of freedom, NaN for
    one seed) or ``"bootstrap"`` (percentile bootstrap over seeds with ``key``; narrower than t
    for 5 seeds, kept for comparison). The per-map arrays and the coverage curve are averaged
    over seeds (for plots); ``seed_per_map`` keeps every seed's per-map values (for paired
    comparisons by seed) and ``meta["per_seed"]`` every seed's own summary.

    Raises:
      ValueError: no results, results from different methods, n or map sets, an unknown
        ``interval``, or ``"bootstrap"`` without a key.
    """
    results = list(results)
    _check_combinable(results, key, interval)
    first = results[0]
    summary = {}
    for name in first.budgets:
        summary[name] = _summary_over_seeds(
            name,
            [r.summary[name] for r in results],
            None if key is None else jax.random.fold_in(key, zlib.crc32(name.encode())),
            num_resamples,
            interval,
        )
    per_map = {
        name: jax.tree.map(
            lambda *xs: np.mean(np.stack(xs).astype(np.float64), axis=0).astype(np.float32),
            *[r.per_map[name] for r in results],
        )
        for name in first.budgets
    }
    return EvalResult(
        method=first.method,
        num_agents=first.num_agents,
        knowledge=first.knowledge,
        budgets=first.budgets,
        per_map=per_map,
        summary=summary,
        lower_bound=first.lower_bound,
        tight_budget=first.tight_budget,
        coverage_curve=np.mean(np.stack([r.coverage_curve for r in results]), axis=0).astype(
            np.float32
        ),
        meta=_combined_meta(results, interval),
        seed_per_map={
            name: jax.tree.map(lambda *xs: np.stack(xs), *[r.per_map[name] for r in results])
            for name in first.budgets
        },
    )


def _check_combinable(results: list[EvalResult], key: jax.Array | None, interval: str) -> None:
    """Raises ``combine_seeds``' ValueErrors: no results, an unknown ``interval``, a bootstrap
    without a key, results of different methods, n, budgets, map sets or start cells."""
    if not results:
        raise ValueError("combine_seeds needs at least one result")
    if interval not in ("student_t", "bootstrap"):
        raise ValueError(f"interval must be 'student_t' or 'bootstrap', got {interval!r}")
    if interval == "bootstrap" and key is None:
        raise ValueError("interval='bootstrap' needs a key")
    first = results[0]
    for r in results[1:]:
        same = (r.method, r.num_agents, r.budgets, r.num_maps) == (
            first.method,
            first.num_agents,
            first.budgets,
            first.num_maps,
        )
        if not same or r.meta.get("map_set_sha256") != first.meta.get("map_set_sha256"):
            raise ValueError(
                f"cannot combine {r.method} n={r.num_agents} ({r.num_maps} maps) with"
                f" {first.method} n={first.num_agents} ({first.num_maps} maps)"
            )
    if not np.array_equal(np.stack([r.lower_bound for r in results]).min(0), first.lower_bound):
        raise ValueError("the seeds' results were made on different maps or start cells")


def _combined_meta(results: list[EvalResult], interval: str) -> dict[str, Any]:
    """The first seed's ``meta`` made the combined result's: no single seed, every seed's own
    summary under ``per_seed``, the CI's kind and the seeds' wall time summed."""
    meta = dict(results[0].meta)
    meta.update(
        seed=None,
        seeds=[r.meta.get("seed") for r in results],
        ci_over="seeds",
        ci_method="student_t" if interval == "student_t" else "bootstrap",
        per_seed=[
            {
                "seed": r.meta.get("seed"),
                **{name: dataclasses.asdict(r.summary[name]) for name in r.budgets},
            }
            for r in results
        ],
        wall_time_s=float(sum(r.meta.get("wall_time_s", 0.0) for r in results)),
    )
    meta.pop("waypoints_of_seed", None)
    return meta


def _summary_over_seeds(
    name: str,
    summaries: Sequence[BudgetSummary],
    key: jax.Array | None,
    num_resamples: int,
    interval: str = "student_t",
) -> BudgetSummary:
    # BudgetSummary holds CI_METRICS' means under the same names, "coverage" as coverage_mean.
    fields = ["coverage_mean" if m == "coverage" else m for m in CI_METRICS]
    table = np.array([[getattr(s, f) for f in fields] for s in summaries], np.float64)

    def over_seeds(values: np.ndarray, salt: int) -> tuple[float, float]:
        if interval == "student_t":
            return student_t_ci(values)[1:]
        low, high = bootstrap_ci(values, jax.random.fold_in(key, salt), num_resamples)
        return float(low), float(high)

    ci = {m: over_seeds(table[:, i], i) for i, m in enumerate(CI_METRICS)}
    kind = interval
    coverage = table[:, fields.index("coverage_mean")]
    low, high = ci["coverage"]
    if interval == "student_t" and (low < 0.0 or high > 100.0):  # the protocol: the seeds' range
        ci["coverage"] = (float(coverage.min()), float(coverage.max()))
        kind = "seed_range"
    means = dict(zip(fields, table.mean(axis=0).tolist(), strict=True))
    ratio = np.array([s.makespan_over_lb for s in summaries], np.float64)
    ratio = ratio[np.isfinite(ratio)]
    if ratio.size:
        ci["makespan_over_lb"] = over_seeds(ratio, len(CI_METRICS) + 1)
    return BudgetSummary(
        budget=name,
        budget_steps_mean=float(np.mean([s.budget_steps_mean for s in summaries])),
        num_maps=summaries[0].num_maps,
        **means,
        coverage_ci=ci["coverage"],
        makespan_over_lb=float(ratio.mean()) if ratio.size else float("nan"),
        ci=ci,
        coverage_ci_kind=kind,
    )


def _check_pair(a: EvalResult, b: EvalResult, budget: str, metric: str) -> None:
    """Raises ValueError unless ``a`` and ``b`` pair up: same map set, the budget, the metric."""
    sha_a, sha_b = a.meta.get("map_set_sha256"), b.meta.get("map_set_sha256")
    if a.num_maps != b.num_maps or (sha_a and sha_b and sha_a != sha_b):
        raise ValueError(
            f"results use different map sets ({a.num_maps} maps, sha256 {sha_a} vs"
            f" {b.num_maps} maps, sha256 {sha_b}); a paired comparison needs the same maps"
        )
    for result in (a, b):
        if budget not in result.per_map:
            raise ValueError(f"budget {budget!r} not in {result.method}'s budgets {result.budgets}")
    fields = {f.name for f in dataclasses.fields(EpisodeMetrics)}
    if metric not in fields:
        raise ValueError(f"unknown metric {metric!r}; allowed: {sorted(fields)}")


def compare(
    a: EvalResult,
    b: EvalResult,
    key: jax.Array,
    budget: str = "T100",
    metric: str = "coverage",
    num_resamples: int = 1000,
) -> PairedDifference:
    """Paired difference a - b of one per-map metric at one budget (same maps required).

    Raises:
      ValueError: the results come from different map sets (SHA-256 or N differ), or the budget
        or metric is unknown.
    """
    _check_pair(a, b, budget, metric)
    return paired_difference(
        getattr(a.per_map[budget], metric), getattr(b.per_map[budget], metric), key, num_resamples
    )


@dataclasses.dataclass(frozen=True)
class PairedComparison:
    """``a - b`` of one metric at one budget, paired on the same maps (and seeds).

    Attributes:
      a, b: the method names; num_agents: n; budget, metric: what is compared.
      mean: the mean difference a - b.
      ci: its 95% interval.
      interval: ``"student_t_over_seeds"`` (a learned method is involved: per training seed the
        mean over maps of a - b, paired by seed when both are learned, then a Student-t
        interval over the seeds) or ``"bootstrap_over_maps"`` (two single runs: a bootstrap of
        the per-map differences).
      num_seeds, num_maps: what the interval rests on (maps: pairs finite on both sides).
    """

    a: str
    b: str
    num_agents: int
    budget: str
    metric: str
    mean: float
    ci: tuple[float, float]
    interval: str
    num_seeds: int
    num_maps: int

    @property
    def excludes_zero(self) -> bool:
        """True when the interval lies strictly on one side of 0 (a ranking may be stated)."""
        low, high = self.ci
        return bool(low > 0 or high < 0)

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "excludes_zero": self.excludes_zero}


def paired_comparison(
    a: EvalResult,
    b: EvalResult,
    key: jax.Array,
    budget: str = "T100",
    metric: str = "coverage",
    num_resamples: int = 1000,
) -> PairedComparison:
    """The protocol's paired difference a - b (see ``PairedComparison``).

    Two learned results (``combine_seeds``) are paired by training seed, which must be the
    same list; a learned and a single run pair each seed with the single run on every map; two
    single runs use ``compare`` (bootstrap over maps with ``key``).

    Raises:
      ValueError: different map sets or n, different seed lists, unknown budget or metric.
    """
    if a.num_agents != b.num_agents:
        raise ValueError(f"cannot pair n={a.num_agents} with n={b.num_agents}")
    if a.seed_per_map is None and b.seed_per_map is None:
        d = compare(a, b, key, budget, metric, num_resamples)
        return PairedComparison(
            a.method, b.method, a.num_agents, budget, metric, d.mean, d.ci,
            "bootstrap_over_maps", 1, d.num_pairs,
        )  # fmt: skip
    _check_pair(a, b, budget, metric)
    if a.seed_per_map is not None and b.seed_per_map is not None and a.seeds != b.seeds:
        raise ValueError(
            f"{a.method} has seeds {a.seeds}, {b.method} seeds {b.seeds}: pairing by seed needs"
            " the same training seeds"
        )

    def per_seed(result: EvalResult) -> np.ndarray:  # (S or 1, N)
        if result.seed_per_map is None:
            return np.asarray(getattr(result.per_map[budget], metric), np.float64)[None]
        return np.asarray(getattr(result.seed_per_map[budget], metric), np.float64)

    diff = per_seed(a) - per_seed(b)  # (S, N)
    finite = np.isfinite(diff)
    if not finite.all(axis=0).any():
        raise ValueError(f"no map has a finite {metric} for both {a.method} and {b.method}")
    keep = finite.all(axis=0)  # maps finite for every seed of both
    mean, low, high = student_t_ci(diff[:, keep].mean(axis=1))
    return PairedComparison(
        a.method, b.method, a.num_agents, budget, metric, mean, (low, high),
        "student_t_over_seeds", int(diff.shape[0]), int(keep.sum()),
    )  # fmt: skip
