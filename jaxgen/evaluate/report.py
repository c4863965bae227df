"""Results as JSON (every number plus metadata), Markdown tables and a coverage-vs-steps plot.

All three writers are atomic (temporary file + ``os.replace``). JSON is strict (NaN and inf are
written as ``null``). The Markdown table has one row per method x num_agents x budget and is
preceded by the map set's SHA-256 and the knowledge mode, as the protocol asks. The plot uses
matplotlib's Agg canvas directly (no pyplot, so no global figure state), imported lazily.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxgen._io import atomic_write_bytes, json_safe
from jaxgen.evaluate.harness import EvalResult
from jaxgen.evaluate.metrics import budget_steps

ROW_KEYS = (
    "method",
    "num_agents",
    "budget",
    "coverage_mean",
    "coverage_ci",
    "steps_to_90",
    "steps_to_100",
    "reached_90",
    "reached_100",
    "overlap",
    "collisions",
    "makespan_over_lb",
)


def _as_list(results: EvalResult | Sequence[EvalResult]) -> list[EvalResult]:
    if isinstance(results, EvalResult):
        return [results]
    results = list(results)
    if not results or not all(isinstance(r, EvalResult) for r in results):
        raise ValueError("expected an EvalResult or a non-empty sequence of them")
    return results


def result_rows(results: EvalResult | Sequence[EvalResult]) -> list[dict[str, Any]]:
    """One dict per method x num_agents x budget, with the keys ``ROW_KEYS``.

    ``coverage_mean`` and ``coverage_ci`` ([low, high]) are in %; ``reached_90`` and
    ``reached_100`` are shares of maps in [0, 1]; ``steps_to_*`` are means of censored steps;
    ``makespan_over_lb`` is the mean over maps reaching 100% (NaN if none).
    """
    rows = []
    for result in _as_list(results):
        for name in result.budgets:
            s = result.summary[name]
            rows.append(
                {
                    "method": result.method,
                    "num_agents": result.num_agents,
                    "budget": name,
                    "coverage_mean": s.coverage_mean,
                    "coverage_ci": [s.coverage_ci[0], s.coverage_ci[1]],
                    "steps_to_90": s.steps_to_90,
                    "steps_to_100": s.steps_to_100,
                    "reached_90": s.reached_90,
                    "reached_100": s.reached_100,
                    "overlap": s.overlap,
                    "collisions": s.collisions,
                    "makespan_over_lb": s.makespan_over_lb,
                }
            )
    return rows


def result_to_dict(result: EvalResult, per_map: bool = True) -> dict[str, Any]:
    """Everything in a result as JSON-ready Python values (per-map arrays if ``per_map``)."""
    out: dict[str, Any] = {
        "method": result.method,
        "num_agents": result.num_agents,
        "knowledge": result.knowledge,
        "budgets": list(result.budgets),
        "meta": result.meta,
        "rows": result_rows(result),
        "summary": {name: dataclasses.asdict(s) for name, s in result.summary.items()},
        "mean_coverage_curve": result.mean_coverage_curve(),
    }
    if per_map:
        out["per_map"] = {
            "lower_bound": result.lower_bound,
            "tight_budget": result.tight_budget,
            **{
                name: {f.name: getattr(m, f.name) for f in dataclasses.fields(m)}
                for name, m in result.per_map.items()
            },
        }
    return json_safe(out)


def to_json(
    results: EvalResult | Sequence[EvalResult],
    meta: dict[str, Any] | None = None,
    per_map: bool = True,
) -> str:
    """Strict JSON text: ``{"meta": ..., "rows": [...], "results": [...]}``."""
    results = _as_list(results)
    document = {
        "meta": json_safe(meta or {}),
        "rows": json_safe(result_rows(results)),
        "results": [result_to_dict(r, per_map) for r in results],
    }
    return json.dumps(document, indent=1, allow_nan=False, sort_keys=False)


def write_json(
    path: str | os.PathLike,
    results: EvalResult | Sequence[EvalResult],
    meta: dict[str, Any] | None = None,
    per_map: bool = True,
) -> Path:
    """Writes ``to_json(...)`` to ``path`` atomically and returns the path."""
    path = Path(path)
    atomic_write_bytes(path, (to_json(results, meta, per_map) + "\n").encode())
    return path


def _fmt(value: float, digits: int) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _share(value: float) -> str:
    """A share in [0, 1] as a percentage that never rounds a nonzero share to 0% (or 100%)."""
    if 0.0 < value < 0.005:
        return "<1%"
    if 0.995 <= value < 1.0:
        return ">99%"
    return f"{100 * value:.0f}%"


def markdown_table(results: EvalResult | Sequence[EvalResult]) -> str:
    """A Markdown table (one row per method x num_agents x budget), headed by the map sets used."""
    results = _as_list(results)
    lines = []
    sources = sorted(
        {
            (
                str(r.meta.get("map_set_sha256") or "unknown"),
                r.knowledge,
                r.num_maps,
                f"{r.meta.get('height')}x{r.meta.get('width')}",
            )
            for r in results
        }
    )
    for sha, knowledge, num_maps, shape in sources:
        lines.append(f"Map set SHA-256 `{sha}` ({num_maps} maps, {shape}), knowledge: {knowledge}.")
    lines.append("")
    lines.append(
        "| method | n | budget | T | coverage % [95% CI] | steps to 90% (reached) |"
        " steps to 100% (reached) | overlap | collisions | makespan/LB |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|")
    for result in results:
        for row in result_rows(result):
            s = result.summary[row["budget"]]
            steps = budget_steps(row["budget"])
            t = str(steps) if steps is not None else f"{s.budget_steps_mean:.1f} (mean)"
            low, high = row["coverage_ci"]
            lines.append(
                f"| {row['method']} | {row['num_agents']} | {row['budget']} | {t}"
                f" | {_fmt(row['coverage_mean'], 1)} [{_fmt(low, 1)}, {_fmt(high, 1)}]"
                f" | {_fmt(row['steps_to_90'], 1)} ({_share(row['reached_90'])})"
                f" | {_fmt(row['steps_to_100'], 1)} ({_share(row['reached_100'])})"
                f" | {_fmt(row['overlap'], 3)} | {_fmt(row['collisions'], 1)}"
                f" | {_fmt(row['makespan_over_lb'], 2)} |"
            )
    return "\n".join(lines) + "\n"


def write_markdown(
    path: str | os.PathLike, results: EvalResult | Sequence[EvalResult], title: str | None = None
) -> Path:
    """Writes ``markdown_table(...)`` (under an optional ``# title``) atomically."""
    path = Path(path)
    text = markdown_table(results)
    if title:
        text = f"# {title}\n\n{text}"
    atomic_write_bytes(path, text.encode())
    return path


def plot_coverage(
    path: str | os.PathLike,
    results: EvalResult | Sequence[EvalResult],
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """PNG of mean coverage (%) vs steps, one curve per result, the budgets marked.

    Fixed budgets (T25, T50, T100, ...) are dotted vertical lines; each curve's mean tight budget
    is a marker on that curve.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    results = _as_list(results)
    fig = Figure(figsize=(7.0, 4.5), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    fixed = sorted(
        {steps for r in results for b in r.budgets if (steps := budget_steps(b)) is not None}
    )
    for steps in fixed:
        ax.axvline(steps, color="0.6", linestyle=":", linewidth=1.0)
        ax.text(steps, 101.0, f"T={steps}", ha="center", va="bottom", fontsize=8, color="0.4")
    for result in results:
        curve = result.mean_coverage_curve()
        (line,) = ax.plot(
            np.arange(curve.shape[0]), curve, label=f"{result.method} (n={result.num_agents})"
        )
        if "tight" in result.summary:
            t = result.summary["tight"].budget_steps_mean
            y = float(np.interp(t, np.arange(curve.shape[0]), curve))
            ax.plot([t], [y], marker="o", color=line.get_color(), markersize=5)
    ax.plot([], [], marker="o", linestyle="none", color="0.3", label="mean tight budget")
    ax.set_xlabel("steps per agent")
    ax.set_ylabel("mean coverage (%)")
    ax.set_ylim(0.0, 105.0)
    ax.set_xlim(0, 1.03 * max(r.num_steps for r in results))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    sha = {str(r.meta.get("map_set_sha256") or "unknown")[:12] for r in results}
    knowledge = ", ".join(sorted({r.knowledge for r in results}))
    subtitle = f"map set {', '.join(sorted(sha))}; knowledge {knowledge}"
    ax.set_title(f"{title}\n{subtitle}" if title else subtitle, fontsize=9)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue())
    return path
