"""Table 1, non-learned rows: random walk, random waypoints, GA-only, greedy, greedy split, lower bound.

Runs ``jaxgen.experiments.run_baselines`` on the protocol's held-out set (paper family, 10x10, density
0.2, 1000 maps; n = 1..5; private knowledge by default) and writes to ``--out`` (default
``studies/results/heldout_baselines/``):

  * ``results.json``: the rows of ``jaxgen.evaluate.report`` (method x n x budget) and every
    result's summary and metadata, plus the study's metadata: map-set SHA-256, seeds and key
    derivation, k per n, GA config, W* and wall time per n, LB statistics, versions, machine;
  * ``per_map.npz``: the per-map metrics (``<method>/n<n>/<budget>/<field>``, and
    ``lower_bound/n<n>`` / ``tight_budget/n<n>``), for paired comparisons on the same maps;
  * ``table.md``: coverage@T100 per method x n, greedy makespan/LB, the full protocol table;
  * ``coverage.png``: mean coverage vs steps, one panel per n.

It prints coverage@T100 mean [95% bootstrap CI] per method x n beside the paper's Table 1 GA
numbers (labelled as the paper's), and greedy's makespan/LB and steps to 100% per n.

Usage (from the repository root): ``python -m studies.heldout_baselines [--quick] [--out DIR]
[--force]``. ``--quick``: n in {1, 2}, 50 maps, a tiny GA. A non-empty ``--out`` is refused
unless ``--force``.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from jaxgen._io import atomic_write_bytes
from jaxgen.evaluate import budget_steps, markdown_table, write_json
from jaxgen.experiments.baselines import (
    BASELINE_METHODS,
    DEFAULT_GA_CONFIG,
    BaselineStudy,
    run_baselines,
)
from jaxgen.ga import GAConfig
from studies._common import (
    RESULTS_DIR,
    at_least,
    machine_metadata,
    md_table,
    print_table,
    study_parser,
)

DEFAULT_OUT = RESULTS_DIR / "heldout_baselines"
QUICK_GA = GAConfig(population_size=8, generations=3, num_maps=2, rollout_steps=100)

# The paper's Table 1 (GA-only, coverage % at T = 100, n = 1..5). the protocol gives no per-n
# values; the brief of this study gives the range 63-72 over n = 1..5, shown as a range.
PAPER_GA_RANGE = (63, 72)
PAPER_LABEL = "ga — PAPER Table 1 (range over n=1..5)"
LB_NOTE = (
    "lower_bound rows: LB is not a controller, so its coverage is not reported (—). Its"
    " steps_to_100 is min(LB, T) per map (mean LB at T100 and tight), reached_100 the share of"
    " maps with LB <= T, makespan/LB = 1 by definition; other metrics are not defined."
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = study_parser(
        __doc__, "heldout_baselines", quick="n in {1,2}, 50 maps, tiny GA", out=DEFAULT_OUT,
        out_help="output folder",
    )  # fmt: skip
    parser.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--knowledge", choices=("private", "shared"), default="private")
    parser.add_argument("--num-maps", type=at_least(1), help="held-out maps (1000; 50)")
    parser.add_argument("--agents", type=at_least(1), nargs="+", help="n (1..5; 1 2)")
    parser.add_argument("--ga-population", type=at_least(2), help="P (32; quick 8)")
    parser.add_argument("--ga-generations", type=at_least(1), help="G (20; quick 3)")
    parser.add_argument("--ga-maps", type=at_least(1), help="M training maps (8; quick 2)")
    parser.add_argument("--ga-steps", type=at_least(1), help="GA rollout T (100)")
    return parser.parse_args(argv)


def ga_config_from(args: argparse.Namespace) -> GAConfig:
    config = QUICK_GA if args.quick else DEFAULT_GA_CONFIG
    changes = {
        "population_size": args.ga_population,
        "generations": args.ga_generations,
        "num_maps": args.ga_maps,
        "rollout_steps": args.ga_steps,
    }
    return config.replace(**{k: v for k, v in changes.items() if v is not None})


# ---------------------------------------------------------------------- formatting


def _num(value: float | None, digits: int = 1) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def coverage_cell(study: BaselineStudy, method: str, n: int) -> str:
    s = study.result(method, n).summary["T100"]
    low, high = s.coverage_ci
    return f"{_num(s.coverage_mean)} [{_num(low)}, {_num(high)}]"


def coverage_rows(study: BaselineStudy) -> list[list[str]]:
    """method x n: coverage@T100 mean [95% CI], plus the paper's GA row (LB has no coverage)."""
    rows = [
        [method, *(coverage_cell(study, method, n) for n in study.num_agents)]
        for method in BASELINE_METHODS
        if method != "lower_bound"
    ]
    low, high = PAPER_GA_RANGE
    rows.append([PAPER_LABEL, *(f"{low}–{high}" for _ in study.num_agents)])
    return rows


def stalled_rows(study: BaselineStudy) -> list[list[str]]:
    """method x n: share of maps stuck below 100% (no new cell in the last steps before T=100)."""
    shares = study.meta["stalled_share"]
    return [
        [method, *(f"{100 * shares[method][str(n)]:.1f}%" for n in study.num_agents)]
        for method in shares
    ]


def greedy_rows(study: BaselineStudy) -> list[list[str]]:
    """Per n: k, greedy makespan/LB and steps to 100%, LB statistics, GA wall time."""
    rows = []
    for n in study.num_agents:
        greedy = study.result("greedy", n).summary["T100"]
        ratio_ci = greedy.ci.get("makespan_over_lb", (float("nan"), float("nan")))
        lb = study.meta["lower_bound"][str(n)]
        run = study.ga_stages[n]
        rows.append(
            [
                str(n),
                str(study.meta["num_waypoints"][str(n)]),
                f"{_num(greedy.makespan_over_lb, 2)} [{_num(ratio_ci[0], 2)},"
                f" {_num(ratio_ci[1], 2)}]",
                f"{_num(greedy.steps_to_100)} ({100 * greedy.reached_100:.1f}%)",
                _num(lb["lb_mean"]),
                _num(lb["tight_budget_mean"]),
                f"{run.wall_time_s:.1f}",
                f"{float(run.best_fitness[0]):.3f}",
            ]
        )
    return rows


GREEDY_COLUMNS = (
    "n",
    "k",
    "greedy makespan/LB [95% CI]",
    "greedy steps to 100% @T100 (reached)",
    "mean LB",
    "mean tight T",
    "GA wall s",
    "GA best train fitness",
)


def lb_markdown(study: BaselineStudy) -> str:
    """The lower-bound rows in protocol form (steps to 100% = min(LB, T), share LB <= T)."""
    rows = []
    for n in study.num_agents:
        result = study.result("lower_bound", n)
        for budget in result.budgets:
            s = result.summary[budget]
            steps = budget_steps(budget)
            t = str(steps) if steps is not None else f"{s.budget_steps_mean:.1f} (mean)"
            rows.append(
                [
                    "lower_bound",
                    str(n),
                    budget,
                    t,
                    f"{s.steps_to_100:.1f}",
                    f"{100 * s.reached_100:.1f}%",
                    "1.00",
                ]
            )
    columns = ["method", "n", "budget", "T", "min(LB, T) mean", "maps with LB <= T", "makespan/LB"]
    return md_table(columns, rows)


def table_markdown(study: BaselineStudy, command: str) -> str:
    meta = study.meta
    config = meta["ga_config"]
    ks = ", ".join(f"n={n}: {k}" for n, k in meta["num_waypoints"].items())
    walls = ", ".join(f"n={n}: {s:.1f} s" for n, s in meta["ga_wall_time_s"].items())
    controllers = [r for r in study.results if r.method != "lower_bound"]
    parts = [
        "# Held-out baselines (Table 1, non-learned rows)\n",
        f"Map set SHA-256 `{meta['map_set_sha256']}` ({meta['num_maps']} maps,"
        f" {meta['height']}x{meta['width']}, {meta['family']}, density {meta['density']}),"
        f" knowledge: {meta['knowledge']}, seed {meta['seed']}.\n",
        f"Command: `{command}`\n",
        f"Waypoints k per n ({meta['num_waypoints_rule']}): {ks}.\n",
        f"GA-only: P={config['population_size']}, G={config['generations']},"
        f" M={meta['ga_training_maps']} fixed training maps (train stream), T="
        f"{config['rollout_steps']}, fitness {config['alpha']} * coverage - {config['beta']} *"
        f" overlap; one W* per n. GA wall time: {walls} (total"
        f" {meta['ga_wall_time_total_s']:.1f} s).\n",
        "## Coverage @ T=100, % (mean [95% bootstrap CI over maps])\n",
        md_table(["method", *(f"n={n}" for n in study.num_agents)], coverage_rows(study)),
        f"\nThe last row is the PAPER's Table 1 GA-only coverage, {PAPER_GA_RANGE[0]}–"
        f"{PAPER_GA_RANGE[1]}% over n = 1..5 (per-n values not given in the protocol), not ours.\n",
        "## Greedy makespan / LB, lower bound, GA cost\n",
        md_table(list(GREEDY_COLUMNS), greedy_rows(study)),
        "\nmakespan/LB is the mean over maps where greedy reached 100% within T = 100.\n",
        "## Stalled maps\n",
        "S" + study.meta["stalled_definition"][1:] + ".\n",
        md_table(["method", *(f"n={n}" for n in study.num_agents)], stalled_rows(study)),
        "## All budgets (protocol table)\n",
        markdown_table(controllers),
        "\n## Lower bound\n",
        LB_NOTE + "\n\n",
        lb_markdown(study),
    ]
    return "\n".join(parts)


# ---------------------------------------------------------------------- files


def per_map_npz(study: BaselineStudy) -> bytes:
    arrays: dict[str, np.ndarray] = {}
    for result in study.results:
        n = result.num_agents
        if result.method == "lower_bound":
            arrays[f"lower_bound/n{n}"] = np.asarray(result.lower_bound)
            arrays[f"tight_budget/n{n}"] = np.asarray(result.tight_budget)
            continue
        for budget, metrics in result.per_map.items():
            for field in metrics.__dataclass_fields__:
                arrays[f"{result.method}/n{n}/{budget}/{field}"] = np.asarray(
                    getattr(metrics, field)
                )
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def plot(path: Path, study: BaselineStudy, dpi: int = 120) -> Path:
    """Mean coverage vs steps, one panel per n, methods in fixed colours, mean LB dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    agents = study.num_agents
    fig = Figure(figsize=(3.2 * len(agents), 3.6), dpi=dpi)
    FigureCanvasAgg(fig)
    colours = dict(zip(BASELINE_METHODS, ("C7", "C1", "C2", "C0", "C4", "C3"), strict=True))
    axes = fig.subplots(1, len(agents), squeeze=False, sharey=True)[0]
    for ax, n in zip(axes, agents, strict=True):
        for steps in sorted({budget_steps(b) for b in study.meta["budgets"]} - {None}):
            ax.axvline(steps, color="0.75", linestyle=":", linewidth=1.0)
        for method in BASELINE_METHODS[:-1]:
            result = study.result(method, n)
            curve = result.mean_coverage_curve()
            ax.plot(np.arange(curve.shape[0]), curve, color=colours[method], label=method)
            t = result.summary["tight"].budget_steps_mean if "tight" in result.summary else None
            if t is not None:
                y = float(np.interp(t, np.arange(curve.shape[0]), curve))
                ax.plot([t], [y], marker="o", color=colours[method], markersize=4)
        lb = study.meta["lower_bound"][str(n)]["lb_mean"]
        ax.axvline(lb, color=colours["lower_bound"], linestyle="--", linewidth=1.0, label="mean LB")
        ax.set_title(f"n = {n}", fontsize=9)
        ax.set_xlabel("steps per agent")
        ax.set_ylim(0.0, 102.0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean coverage (%)")
    axes[-1].plot([], [], marker="o", linestyle="none", color="0.3", label="mean tight budget")
    axes[-1].legend(fontsize=7, loc="lower right")
    meta = study.meta
    fig.suptitle(
        f"held-out {meta['num_maps']} maps {meta['height']}x{meta['width']}, sha256"
        f" {meta['map_set_sha256'][:12]}; knowledge {meta['knowledge']}",
        fontsize=9,
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    atomic_write_bytes(path, buffer.getvalue())
    return path


# ---------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # A wide console when not on a terminal (logs, CI), so the tables are not wrapped.
    console = Console() if sys.stdout.isatty() else Console(width=150)
    out: Path = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.force:
        console.print(f"[red]{out} exists and is not empty; pass --force to overwrite it[/red]")
        return 2
    agents = tuple(args.agents) if args.agents else ((1, 2) if args.quick else (1, 2, 3, 4, 5))
    num_maps = args.num_maps or (50 if args.quick else 1000)
    config = ga_config_from(args)
    command = " ".join([Path(sys.argv[0]).name, *(sys.argv[1:] if argv is None else argv)])
    console.print(
        f"Held-out baselines ({'quick' if args.quick else 'full'}): n={list(agents)},"
        f" {num_maps} maps, knowledge {args.knowledge}, seed {args.seed}, GA"
        f" P={config.population_size} G={config.generations} M={config.num_maps}"
        f" T={config.rollout_steps}"
    )
    study = run_baselines(agents, num_maps, args.knowledge, None, config, args.seed, progress=True)
    meta = study.meta
    console.print(
        f"map set SHA-256 [bold]{meta['map_set_sha256']}[/bold] ({meta['num_maps']} maps,"
        f" {meta['height']}x{meta['width']}), knowledge {meta['knowledge']}"
    )
    print_table(
        console,
        "coverage @ T=100, % — mean [95% bootstrap CI over maps] (last row: the PAPER's numbers)",
        ("method", *(f"n={n}" for n in agents)),
        coverage_rows(study),
    )
    print_table(
        console,
        "greedy makespan/LB and steps to 100% (T=100), lower bound, GA cost",
        GREEDY_COLUMNS,
        greedy_rows(study),
        numeric=GREEDY_COLUMNS,
    )
    print_table(
        console,
        f"stalled maps: {meta['stalled_definition']}",
        ("method", *(f"n={n}" for n in agents)),
        stalled_rows(study),
    )
    console.print(
        f"GA wall time total {meta['ga_wall_time_total_s']:.1f} s; k per n"
        f" {meta['num_waypoints']}; study wall time {meta['wall_time_s']:.1f} s"
    )

    out.mkdir(parents=True, exist_ok=True)
    document_meta: dict[str, Any] = {
        **meta,
        "benchmark": "heldout_baselines",
        "mode": "quick" if args.quick else "full",
        "command": command,
        "paper_table1": {
            "ga_only_coverage_T100_range": list(PAPER_GA_RANGE),
            "note": "the paper's numbers, not ours; the protocol gives no per-n values",
        },
        "lower_bound_rows": LB_NOTE,
        "machine": machine_metadata(("jaxlib", "flax", "numpy")),
    }
    paths = [
        write_json(out / "results.json", study.results, meta=document_meta, per_map=False),
        out / "per_map.npz",
        out / "table.md",
        out / "coverage.png",
    ]
    atomic_write_bytes(paths[1], per_map_npz(study))
    atomic_write_bytes(paths[2], table_markdown(study, command).encode())
    plot(paths[3], study)
    for path in paths:
        console.print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
