"""Per-episode coverage metrics (pure jnp, vmappable) and their statistics (bootstrap CIs).

Conventions (docs/protocol.md, "Metrics"):

  * Time is counted in steps per agent: ``covered[t]`` is the number of covered coverable cells
    after ``t`` synchronous steps, ``t = 0`` being the reset (start cells covered). A rollout
    trace's entry ``trace.coverage[t - 1]`` is the coverage after step ``t``.
  * ``steps_to_90`` / ``steps_to_100``: the smallest ``t`` with ``covered[t] >= 0.9 F`` (resp. F),
    so "coverage reaches 90% at step 5" (``trace.coverage[4]``) gives 5. Censored at the budget
    T: a map that does not reach the threshold within T steps reports T and ``reached_* = False``.
    Thresholds are compared in integers (``100 * covered >= 90 * F``), never in floating point.
  * ``coverage`` = 100 * covered[T] / F, in %.
  * ``overlap`` = agent-steps (of the first T) that end on an already covered cell / (n * T);
    a blocked agent that stays on its covered cell counts.
  * ``collisions``: blocked moves of the team in the first T steps.
  * ``makespan_over_lb`` = steps_to_100 / LB where 100% is reached within T, NaN elsewhere
    (1 on the degenerate maps with LB = 0, which are covered at t = 0).

Budget names: ``"T100"`` (paper protocol, T = 100), ``"tight"`` (per map, ceil(1.3 LB)),
``"T25"``, ``"T50"``; any ``"T<k>"`` with k >= 1 is accepted as a fixed budget of k steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxgen.env.types import EnvState
from jaxgen.policy import Trace

BUDGETS = ("T100", "tight", "T25", "T50")
PAPER_BUDGET = "T100"
TIGHT = "tight"
# Per-map metrics that get a bootstrap CI in ``summarize``, in this order.
CI_METRICS = (
    "coverage",
    "steps_to_90",
    "steps_to_100",
    "reached_90",
    "reached_100",
    "overlap",
    "collisions",
)


def budget_steps(name: str) -> int | None:
    """Fixed steps of a budget name (``"T25"`` -> 25), None for ``"tight"`` (per map).

    Raises:
      ValueError: a name other than ``"tight"`` or ``"T<k>"`` with k >= 1.
    """
    if name == TIGHT:
        return None
    match = re.fullmatch(r"T([1-9][0-9]*)", name) if isinstance(name, str) else None
    if match is None:
        raise ValueError(
            f"unknown budget {name!r}; use 'tight' or 'T<steps>' such as {', '.join(BUDGETS)}"
        )
    return int(match.group(1))


def check_budgets(budgets: Sequence[str]) -> tuple[str, ...]:
    """Validates a sequence of budget names (non-empty, no duplicates) and returns it as a tuple."""
    if isinstance(budgets, str):
        budgets = (budgets,)
    budgets = tuple(budgets)
    if not budgets:
        raise ValueError("budgets must name at least one budget")
    if len(set(budgets)) != len(budgets):
        raise ValueError(f"budgets has duplicates: {budgets}")
    for name in budgets:
        budget_steps(name)
    return budgets


@struct.dataclass
class EpisodeMetrics:
    """Metrics of one episode at one budget (leading axes when batched; see the module docstring).

    Attributes:
      budget: steps per agent T of this budget.
      coverage: covered coverable cells after T steps / F, in %.
      steps_to_90: first t with coverage >= 90%, T if not reached within T.
      reached_90: whether 90% was reached within T.
      steps_to_100: first t with coverage = 100%, T if not reached within T.
      reached_100: whether 100% was reached within T.
      overlap: agent-steps ending on an already covered cell in the first T steps / (n T).
      collisions: blocked moves in the first T steps (team total).
      makespan_over_lb: steps_to_100 / LB if reached_100, else NaN.
    """

    budget: jax.Array  # () int32
    coverage: jax.Array  # () float32, %
    steps_to_90: jax.Array  # () int32
    reached_90: jax.Array  # () bool
    steps_to_100: jax.Array  # () int32
    reached_100: jax.Array  # () bool
    overlap: jax.Array  # () float32
    collisions: jax.Array  # () int32
    makespan_over_lb: jax.Array  # () float32


def covered_curve(initial_state: EnvState, trace: Trace) -> jax.Array:
    """int32[T + 1]: covered coverable cells after t = 0..T steps of one rollout.

    ``trace.coverage`` is a float share; with F < 2**24 ``round(share * F)`` recovers the count.
    """
    num_coverable = initial_state.num_coverable
    initial = jnp.sum(initial_state.covered & ~initial_state.obstacles).astype(jnp.int32)
    later = jnp.round(trace.coverage * num_coverable).astype(jnp.int32)  # (T,)
    return jnp.concatenate([initial[None], later])


def steps_to_threshold(
    covered: jax.Array, num_coverable: jax.Array, percent: int, budget: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """First t <= budget with ``100 * covered[t] >= percent * F``, censored at the budget.

    Args:
      covered: int32[T + 1], covered cells after t steps.
      num_coverable: int32[], F.
      percent: threshold in % (a Python int, e.g. 90 or 100).
      budget: int32[], T, in [0, len(covered) - 1].

    Returns:
      (steps int32[], reached bool[]); steps = budget where not reached.
    """
    t = jnp.arange(covered.shape[0])
    hit = (100 * covered >= percent * num_coverable) & (t <= budget)
    reached = jnp.any(hit)
    steps = jnp.where(reached, jnp.argmax(hit), budget).astype(jnp.int32)
    return steps, reached


def episode_metrics(
    covered: jax.Array,
    overlap: jax.Array,
    collisions: jax.Array,
    num_coverable: jax.Array,
    num_agents: int,
    budget: jax.Array,
    lower_bound: jax.Array,
) -> EpisodeMetrics:
    """All metrics of one episode at one budget (pure jnp; ``vmap`` it over maps).

    Args:
      covered: int32[T_max + 1], covered coverable cells after t steps (``covered_curve``).
      overlap: int32[T_max], per step, agent-steps ending on an already covered cell.
      collisions: int32[T_max], per step, blocked moves of the team.
      num_coverable: int32[], F.
      num_agents: n (static).
      budget: int32[], T; clipped to [1, T_max].
      lower_bound: int32[], LB of the map.

    Returns:
      EpisodeMetrics with scalar fields.
    """
    num_steps = overlap.shape[0]
    budget = jnp.clip(jnp.asarray(budget, jnp.int32), 1, num_steps)
    in_budget = jnp.arange(num_steps) < budget  # (T_max,)
    f = jnp.maximum(num_coverable, 1)
    steps_90, reached_90 = steps_to_threshold(covered, num_coverable, 90, budget)
    steps_100, reached_100 = steps_to_threshold(covered, num_coverable, 100, budget)
    ratio = jnp.where(lower_bound > 0, steps_100 / jnp.maximum(lower_bound, 1), 1.0)
    return EpisodeMetrics(
        budget=budget,
        coverage=(100.0 * covered[budget] / f).astype(jnp.float32),
        steps_to_90=steps_90,
        reached_90=reached_90,
        steps_to_100=steps_100,
        reached_100=reached_100,
        overlap=(jnp.sum(jnp.where(in_budget, overlap, 0)) / (num_agents * budget)).astype(
            jnp.float32
        ),
        collisions=jnp.sum(jnp.where(in_budget, collisions, 0)).astype(jnp.int32),
        makespan_over_lb=jnp.where(reached_100, ratio, jnp.nan).astype(jnp.float32),
    )


# ------------------------------------------------------------------------------ statistics


def bootstrap_ci(
    values: np.ndarray | jax.Array,
    key: jax.Array,
    num_resamples: int = 1000,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap CI of the mean over the leading axis.

    Use it over maps (one run: values of shape (N, ...)) or over seeds (values (S, ...), e.g. the
    per-seed mean coverage of 5 training seeds). Resampling is one vectorised draw: an
    (R, N) index matrix turned into resample counts, then one matrix product in float64.

    Args:
      values: (N, ...) samples; N >= 1. NaN propagates into the CI.
      key: PRNG key; the same key gives the same CI.
      num_resamples: R.
      confidence: in (0, 1).

    Returns:
      (low, high), each float64 of shape ``values.shape[1:]`` (0-d arrays for 1-D input).
    """
    values = np.asarray(values, np.float64)
    if values.ndim < 1 or values.shape[0] < 1:
        raise ValueError(f"values needs a leading axis with >= 1 sample, got shape {values.shape}")
    if isinstance(num_resamples, bool) or not isinstance(num_resamples, int) or num_resamples < 1:
        raise ValueError(f"num_resamples must be an integer >= 1, got {num_resamples!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    num = values.shape[0]
    index = np.asarray(jax.random.randint(key, (num_resamples, num), 0, num), np.int64)
    # Resample r's count of sample i, for all (r, i) at once.
    offsets = (np.arange(num_resamples, dtype=np.int64) * num)[:, None]  # (R, 1)
    counts = np.bincount((index + offsets).ravel(), minlength=num_resamples * num)
    counts = counts.reshape(num_resamples, num).astype(np.float64)  # (R, N)
    flat = values.reshape(num, -1)  # (N, D)
    means = counts @ flat / num  # (R, D)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2], axis=0)
    return low.reshape(values.shape[1:]), high.reshape(values.shape[1:])


@functools.lru_cache(maxsize=64)
def t_quantile(probability: float, df: int) -> float:
    """The ``probability`` quantile of Student's t with ``df`` degrees of freedom (float64).

    Written here rather than taken from scipy (not a dependency): the CDF is 1/2 plus Simpson's
    rule on the density over [0, t] (4096 panels, error far below 1e-9 for the t values of a
    95% interval), inverted by bisection. ``t_quantile(0.975, 4)`` = 2.776445.
    """
    if isinstance(df, bool) or not isinstance(df, (int, np.integer)) or df < 1:
        raise ValueError(f"df must be an integer >= 1, got {df!r}")
    if not 0.5 <= probability < 1.0:
        raise ValueError(f"probability must be in [0.5, 1), got {probability!r}")
    log_norm = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)

    def cdf(t: float) -> float:
        x = np.linspace(0.0, t, 4097)
        pdf = np.exp(log_norm - (df + 1) / 2 * np.log1p(x * x / df))
        weights = np.ones_like(x)
        weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
        return 0.5 + float(weights @ pdf) * (t / 4096) / 3.0

    low, high = 0.0, 1.0
    while cdf(high) < probability:
        low, high = high, 2.0 * high
    for _ in range(80):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if cdf(mid) < probability else (low, mid)
    return 0.5 * (low + high)


def student_t_ci(
    values: np.ndarray | Sequence[float], confidence: float = 0.95
) -> tuple[float, float, float]:
    """(mean, low, high): the Student-t interval of the mean of S samples (df = S - 1).

    mean +- t_{(1 + confidence) / 2, S - 1} * s / sqrt(S), s the sample standard deviation. The
    protocol's interval over training seeds (5 seeds: df = 4, t = 2.776). With one sample the
    bounds are NaN (no spread can be estimated).
    """
    x = np.asarray(values, np.float64).ravel()
    if x.size < 1:
        raise ValueError("student_t_ci needs at least one value")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    mean = float(x.mean())
    if x.size < 2:
        return mean, float("nan"), float("nan")
    half = t_quantile(0.5 + confidence / 2, x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return mean, mean - half, mean + half


@dataclasses.dataclass(frozen=True)
class PairedDifference:
    """Mean of the per-map difference a - b and its bootstrap CI.

    Attributes:
      mean: mean of a - b over the pairs used.
      ci: (low, high), 95% bootstrap CI (or the requested confidence).
      num_pairs: pairs used (pairs with a NaN on either side are dropped).
    """

    mean: float
    ci: tuple[float, float]
    num_pairs: int


def paired_difference(
    a: np.ndarray | jax.Array,
    b: np.ndarray | jax.Array,
    key: jax.Array,
    num_resamples: int = 1000,
    confidence: float = 0.95,
) -> PairedDifference:
    """Paired comparison of two methods evaluated on the same maps, in the same order.

    Args:
      a, b: (N,) per-map values of one metric (e.g. ``result.per_map["T100"].coverage``).
      key: PRNG key for the bootstrap.
      num_resamples, confidence: as in ``bootstrap_ci``.

    Raises:
      ValueError: shapes differ or are not 1-D, or no pair is finite on both sides.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(
            f"paired values must be 1-D of one shape (same maps), got {a.shape} and {b.shape}"
        )
    keep = np.isfinite(a) & np.isfinite(b)
    if not keep.any():
        raise ValueError("no map has a finite value for both methods")
    diff = a[keep] - b[keep]
    low, high = bootstrap_ci(diff, key, num_resamples, confidence)
    return PairedDifference(float(diff.mean()), (float(low), float(high)), int(keep.sum()))


@dataclasses.dataclass(frozen=True)
class BudgetSummary:
    """Aggregates of one budget over the maps of a set.

    Attributes:
      budget: budget name.
      budget_steps_mean: mean T over maps (differs per map only for "tight").
      num_maps: N.
      coverage_mean: mean coverage in %.
      coverage_ci: (low, high), bootstrap CI of ``coverage_mean`` in %.
      steps_to_90, steps_to_100: mean censored steps.
      reached_90, reached_100: share of maps (in [0, 1]) reaching 90% / 100% within T.
      overlap, collisions: means over maps.
      makespan_over_lb: mean over the maps reaching 100% (NaN if none).
      ci: bootstrap CI (low, high) of every mean in ``CI_METRICS`` (and of makespan_over_lb when
        defined), keyed by metric name.
      coverage_ci_kind: what ``coverage_ci`` is: ``"bootstrap"`` (over maps, or over seeds),
        ``"student_t"`` (over seeds) or ``"seed_range"`` (the seeds' lowest and highest
        coverage: the protocol's stand-in for a Student-t interval that would reach past 0 or
        100%; 2 seeds give +-12.7 sd).
    """

    budget: str
    budget_steps_mean: float
    num_maps: int
    coverage_mean: float
    coverage_ci: tuple[float, float]
    steps_to_90: float
    steps_to_100: float
    reached_90: float
    reached_100: float
    overlap: float
    collisions: float
    makespan_over_lb: float
    ci: dict[str, tuple[float, float]]
    coverage_ci_kind: str = "bootstrap"


def summarize(
    budget: str,
    metrics: EpisodeMetrics,
    key: jax.Array,
    num_resamples: int = 1000,
    confidence: float = 0.95,
) -> BudgetSummary:
    """Means over maps, shares reaching 90/100%, and bootstrap CIs over maps.

    Args:
      budget: the budget's name.
      metrics: EpisodeMetrics with (N,) fields.
      key: PRNG key for the bootstrap.
    """
    key_main, key_ratio = jax.random.split(key)
    table = np.stack(
        [np.asarray(getattr(metrics, name), np.float64) for name in CI_METRICS], axis=1
    )  # (N, M)
    low, high = bootstrap_ci(table, key_main, num_resamples, confidence)
    ci = {name: (float(low[i]), float(high[i])) for i, name in enumerate(CI_METRICS)}
    means = {name: float(table[:, i].mean()) for i, name in enumerate(CI_METRICS)}
    ratio = np.asarray(metrics.makespan_over_lb, np.float64)
    ratio = ratio[np.isfinite(ratio)]
    ratio_mean = float(ratio.mean()) if ratio.size else float("nan")
    if ratio.size:
        r_low, r_high = bootstrap_ci(ratio, key_ratio, num_resamples, confidence)
        ci["makespan_over_lb"] = (float(r_low), float(r_high))
    return BudgetSummary(
        budget=budget,
        budget_steps_mean=float(np.mean(np.asarray(metrics.budget, np.float64))),
        num_maps=int(table.shape[0]),
        coverage_mean=means["coverage"],
        coverage_ci=ci["coverage"],
        steps_to_90=means["steps_to_90"],
        steps_to_100=means["steps_to_100"],
        reached_90=means["reached_90"],
        reached_100=means["reached_100"],
        overlap=means["overlap"],
        collisions=means["collisions"],
        makespan_over_lb=ratio_mean,
        ci=ci,
    )
