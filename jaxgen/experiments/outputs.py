"""What a Table 1 study writes: ``table1.md``, ``table1.csv``, ``results.json`` (schema
``RESULTS_SCHEMA``, documented in ``SCHEMA_DOC``), Figures 3-6, a coverage-vs-steps plot, a GIF of
one GA+DDQN episode, and the terminal summary (80 columns).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

import jaxgen
from jaxgen._io import atomic_write_bytes, atomic_write_text, json_safe
from jaxgen.dqn import q_policy
from jaxgen.env import render
from jaxgen.evaluate import bootstrap_ci, student_t_ci
from jaxgen.experiments.family import follower, waypoints_for
from jaxgen.experiments.hybrid import WAYPOINT_PROTOCOL
from jaxgen.experiments.methods import network
from jaxgen.experiments.reproduce import (
    COMPARE_BUDGETS,
    ENCODER_DOC,
    LEARNED,
    OBSERVATION_DOC,
    PAPER_FIGURES_3_4,
    PAPER_GA_DDQN,
    PAPER_TABLE1,
    RESULTS_SCHEMA,
    SCHEMA_DOC,
    ReproduceConfig,
    ReproduceResult,
    stronger_classical,
)
from jaxgen.keys import eval_key
from jaxgen.policy import make_rollout

# Readable method names for table1.md and the figures; table1.csv and results.json keep the code
# names. The Q-learning rows name what their network reads (``_label``).
METHOD_LABELS = {
    "random_walk": "random walk",
    "random_waypoints_only": "random waypoints only (the follower stops)",
    "random_waypoints": "random waypoints, then greedy frontier (ours)",
    "ga_waypoints": "GA waypoints only (the paper's GA)",
    "ga": "GA waypoints, then greedy frontier (ours)",
    "ddqn": "DDQN (paper)",
    "ga_ddqn": "GA+DDQN (paper)",
    "ddqn+": "DDQN+ (ours)",
    "ga_ddqn+": "GA+DDQN+ (ours)",
    "dqn": "DQN, plain target (ablation)",
    "ga_dqn": "GA+DQN, plain target (ablation)",
    "ddqn_window": "DDQN (ablation)",
    "ga_ddqn_window": "GA+DDQN (ablation)",
    "random_waypoints_ddqn": "random waypoints+DDQN (the paper's Fig. 3)",
    "greedy": "greedy frontier",
    "greedy_split": "greedy split (coordinated)",
    "lower_bound": "lower bound",
}


def _label(method: str, config: ReproduceConfig) -> str:
    """The readable name of ``method``; Q-learning rows say what their network reads."""
    label = METHOD_LABELS.get(method, method)
    observation = config.observation_of(method)
    encoder = config.encoder_of(method)
    if observation is None:
        return label
    return f"{label} [{observation}]" if encoder is None else f"{label} [{observation}, {encoder}]"


def paper_text(method: str, methods: Sequence[str]) -> str:
    """The paper's number(s) for a row: its Table 1 range over n = 1..5, and its Figures 3/4
    coverage (random vs GA waypoints, each with the DRL stage) where both rows of that pair are
    in ``methods``."""
    parts = []
    if (paper := PAPER_TABLE1.get(method)) is not None:
        parts.append(f"{paper[0]:g}–{paper[1]:g}")
    if method in PAPER_FIGURES_3_4 and all(m in methods for m in PAPER_FIGURES_3_4):
        figure = 4 if method == "ga_ddqn" else 3
        parts.append(f"Fig. {figure}: {PAPER_FIGURES_3_4[method]:g}")
    return "; ".join(parts)


def figures_pair_text() -> str:
    """The paper's Figures 3/4 difference: GA minus random waypoints, each with the DRL stage."""
    ga, rand = PAPER_FIGURES_3_4["ga_ddqn"], PAPER_FIGURES_3_4["random_waypoints_ddqn"]
    return f"{ga - rand:+.1f} (Figs. 4 − 3: {ga:g} − {rand:g})"


def _rows_of(config: ReproduceConfig) -> tuple[str, ...]:
    """The table rows of a run (every method but the lower bound, which has its own lines)."""
    return tuple(m for m in config.methods if m != "lower_bound")


def _fmt_cov(row: dict[str, Any] | None) -> str:
    if row is None or row["coverage_mean"] is None or not math.isfinite(row["coverage_mean"]):
        return "—"
    low, high = row["coverage_ci"]
    if row.get("ci_method") == "seed_range":  # the seeds' range, braces (see the key)
        return f"{row['coverage_mean']:.1f} {{{low:.1f}, {high:.1f}}}"
    return f"{row['coverage_mean']:.1f} [{low:.1f}, {high:.1f}]"


def _fmt_makespan(row: dict[str, Any] | None, unit: str = "") -> str:
    """``1.21x (37%)``: makespan / LB and the share of maps reaching 100%; "—" when none does."""
    share = row["reached_100"] if row else None
    ratio = row["makespan_over_lb"] if row else None
    if not share or ratio is None or not math.isfinite(ratio):
        return "— (no map at 100%)"
    percent = 100.0 * share
    share_text = f"{percent:.0f}%" if percent >= 1.0 else f"{percent:.2g}%"
    return f"{ratio:.2f}{unit} ({share_text})"


def table1_markdown(result: ReproduceResult) -> str:
    """Table 1 (coverage@T100) with the paper's numbers beside ours, the tight protocol, the
    paired differences and makespan on common maps."""
    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    lines = _md_header(result) + _md_paper_protocol(result, rows)
    if "tight" in result.config.budgets:
        lines += _md_tight_protocol(result, rows)
    lines += _md_comparisons(result) + _md_makespan_common(result)
    lines += [
        "",
        f"Waypoints: {WAYPOINT_PROTOCOL}.",
        "",
        "The paper's numbers come from the paper, not from this run: the ranges over n = 1..5"
        " of its Table 1, and its per-n GA+DDQN values.",
        "",
    ]
    return "\n".join(lines)


def _md_header(result: ReproduceResult) -> list[str]:
    """Title, provenance line and the key of method names and observations."""
    config, meta = result.config, result.meta
    key = ", ".join(f"{_label(m, config)} (`{m}`)" for m in config.methods)
    seen = sorted({o for m in config.q_methods for o in config.observation_of(m).split("+")})
    obs = "; ".join(f"`{o}` = {OBSERVATION_DOC[o]}" for o in seen)
    used = sorted({e for m in config.q_methods if (e := config.encoder_of(m))})
    encoders = "; ".join(f"`{e}` = {ENCODER_DOC[e]}" for e in used)
    reused = (
        f" (this run, which reused {len(meta['pieces_reused'])} finished pieces; all pieces"
        f" took {meta['study_time_s']:.0f} s when computed)."
        if meta.get("pieces_reused")
        else "."
    )
    commit = meta.get("git_commit")
    provenance = (
        f"git commit `{commit[:12]}`{' (uncommitted changes)' if meta.get('git_dirty') else ''}"
        if commit
        else "git commit unknown"
    ) + reused_commits(meta)
    stream = "held-out" if config.stream == "heldout" else "VALIDATION (not final numbers)"
    return [
        "# Table 1 — coverage (%) of the coverable cells, 10x10 paper family"
        if (config.env.height, config.env.width) == (10, 10)
        else f"# Table 1 — coverage (%), {config.env.height}x{config.env.width}",
        "",
        f"jaxgen {meta['jaxgen_version']}, {provenance}, jax {meta['jax_version']};"
        f" {config.num_maps} {stream} maps, SHA-256 `{meta['map_set_sha256']}`; knowledge"
        f" {config.env.knowledge}; seeds {list(config.seeds)}; eval seed {config.eval_seed};"
        f" wall time {meta['wall_time_s']:.0f} s" + reused,
        "",
        "Intervals: learned rows (GA and every Q-learning row) show the mean over the"
        f" {len(config.seeds)} training seeds with a Student-t 95% interval"
        f" (df = {len(config.seeds) - 1}) in [brackets], or the seeds' lowest and highest value"
        " in {braces} where that interval would reach past 0 or 100%; the other rows the mean"
        " over maps with a 95% bootstrap interval over maps.",
        "",
        f"Methods (code name in the CSV and JSON): {key}. The Q-network's input is in square"
        f" brackets, with its encoder of the grid state: {obs}; {encoders}. The paper's rows (`ddqn`, `ga_ddqn`) use the paper's state (`grid`);"
        f" ours (`ga_ddqn+`) uses `{config.variant_observation}`{_variant_text(config)},"
        " chosen on validation maps (`studies/observation_choice.py`, `studies/dqn_variants.py`). `greedy_split`: each agent first takes frontier cells of its own part of a"
        " balanced split of the grid made at t = 0 from the start positions and the grid size"
        " only (what the follower gets). Random waypoints: uniform over all grid cells.",
    ]


def _variant_text(config: ReproduceConfig) -> str:
    """' with planner_bias = 1, train_every = 1' for our rows' ``variant_dqn`` ('' if none)."""
    if not config.variant_dqn:
        return ""
    return " with " + ", ".join(f"{k} = {v}" for k, v in config.variant_dqn)


def _md_paper_protocol(result: ReproduceResult, rows: dict) -> list[str]:
    config = result.config
    agents = config.num_agents
    lines = [
        "",
        "## Paper protocol (T = 100)",
        "",
        "| method | " + " | ".join(f"n={n}" for n in agents) + " | paper (n=1..5) |",
        "|---|" + "---|" * (len(agents) + 1),
    ]
    per_n = [PAPER_GA_DDQN.get(n) for n in agents]
    if any(v is not None for v in per_n):
        cells = ["—" if v is None else f"{v:g}" for v in per_n]
        lines.append("| GA+DDQN, the paper's per-n values | " + " | ".join(cells) + " | |")
    for method in _rows_of(config):
        paper = paper_text(method, config.methods)
        paper = f"{paper} (paper)" if paper else ""
        cells = [_fmt_cov(rows.get((method, n, "T100"))) for n in agents]
        lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + f" | {paper} |")
    lines.append(
        "| mean LB (steps) | "
        + " | ".join(f"{result.result('lower_bound', n).meta['lb_mean']:.1f}" for n in agents)
        + " | |"
    )
    return lines


def _tight_bound(result: ReproduceResult) -> str:
    """Per map, steps to 100% <= T = max(ceil(1.3 LB), 1), so makespan / LB <= ceil(1.3 LB) /
    LB: above 1.3 whenever 1.3 LB is not a whole number (LB = 7: T = 10, up to 1.43)."""
    bounds = []
    for n in result.config.num_agents:
        lb = result.result("lower_bound", n)
        positive = lb.lower_bound > 0
        if np.any(positive):
            bounds.append(float(np.max(lb.tight_budget[positive] / lb.lower_bound[positive])))
    return f"; on these maps at most {max(bounds):.2f}" if bounds else ""


def _md_tight_protocol(result: ReproduceResult, rows: dict) -> list[str]:
    config = result.config
    agents = config.num_agents
    header = _agents_header("method", agents)
    lines = [
        "",
        "## Tight protocol (T = ceil(1.3 LB) per map)",
        "",
        "coverage % [95% CI]; then makespan / LB: the mean over the maps that reach 100%"
        " within the budget (learned methods: the mean of the seeds' means), with the share"
        " of maps that do in brackets (learned: mean over seeds); — where no map does. On one"
        " map makespan / LB <= ceil(1.3 LB) / LB, which is above 1.3 when 1.3 LB is not a"
        f" whole number (e.g. LB = 7 gives T = 10, up to 1.43{_tight_bound(result)}), so values"
        " above 1.3 are possible.",
        "",
        *header,
    ]
    for method in _rows_of(config):
        cells = []
        for n in agents:
            row = rows.get((method, n, "tight"))
            cells.append(f"{_fmt_cov(row)}; {_fmt_makespan(row, 'x LB')}")
        lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Makespan / LB at T = 100 (each method's mean over the maps IT covers fully, so rows"
        " differ in their maps; share of maps that do). Compare methods with the common-maps"
        " table below:",
        "",
        *header,
    ]
    for method in _rows_of(config):
        cells = [_fmt_makespan(rows.get((method, n, "T100"))) for n in agents]
        lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + " |")
    return lines


def _agents_header(first: str, agents: tuple[int, ...]) -> list[str]:
    """The two header lines of a Markdown table with one column per agent count."""
    return ["| " + first + " | " + " | ".join(f"n={n}" for n in agents) + " |",
            "|---|" + "---|" * len(agents)]  # fmt: skip


def _fmt_diff(c: Any) -> str:
    mark = "" if c.excludes_zero else " (n.s.)"
    return f"{c.mean:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}]{mark}"


def _md_comparisons(result: ReproduceResult) -> list[str]:
    """The paired differences a - b, one table per budget."""
    config = result.config
    found = result.comparisons()
    lines = []
    for budget in [b for b in COMPARE_BUDGETS if b in config.budgets]:
        table = {(c.a, c.b, c.num_agents): c for c in found if c.budget == budget}
        pairs = list(dict.fromkeys((c.a, c.b) for c in found if c.budget == budget))
        lines += [
            "",
            f"## Paired differences, coverage at {'T = 100' if budget == 'T100' else 'the tight budget'}"
            " (percentage points)",
            "",
            "a − b, mean [95% interval] on the same maps; with a learned method: per training"
            " seed the mean over maps of a − b (paired by seed when both are learned), Student t"
            " over the seeds; two planners: bootstrap over maps. (n.s.): the interval includes"
            " 0, so no ranking is stated.",
            "",
            *_agents_header("a − b", config.num_agents),
        ]
        for a, b in pairs:
            cells = [_fmt_diff(table[a, b, n]) if (a, b, n) in table else "—"
                     for n in config.num_agents]  # fmt: skip
            lines.append(f"| `{a}` − `{b}` | " + " | ".join(cells) + " |")
        if config.has_classical:
            strong = [stronger_classical(result.results, n, budget) for n in config.num_agents]
            lines += ["", "Stronger classical baseline per n: " + ", ".join(
                f"n={n} `{m}`" for n, m in zip(config.num_agents, strong, strict=True)) + "."]  # fmt: skip
    return lines


def _md_makespan_common(result: ReproduceResult) -> list[str]:
    """Makespan / LB on the maps every method of a group covers fully."""
    config = result.config
    common = result.makespan_common()
    lines = []
    for budget in [b for b in ("T100", "tight") if b in config.budgets]:
        groups = common[f"n={config.num_agents[0]}"][budget]
        for group, first in groups.items():
            what = ("all rows but random walk and the lower bound" if group == "all"
                    else "our hybrid, GA-only and the two classical planners")  # fmt: skip
            lines += [
                "",
                f"## Makespan / LB on common maps ({'T = 100' if budget == 'T100' else 'tight budget'};"
                f" {what})",
                "",
                "Mean steps to 100% / LB over the maps that every method of the group covers"
                " fully within the budget (a learned row: every seed). The last line says on how"
                " many maps.",
                "",
                *_agents_header("method", config.num_agents),
            ]
            for method in first["methods"]:
                cells = []
                for n in config.num_agents:
                    value = common[f"n={n}"][budget][group]["makespan_over_lb"][method]
                    cells.append("—" if value is None else f"{value:.2f}")
                lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + " |")
            counts = []
            for n in config.num_agents:
                entry = common[f"n={n}"][budget][group]
                counts.append(f"{entry['num_maps']} / {entry['of']}")
            lines.append("| common maps | " + " | ".join(counts) + " |")
    return lines


def table1_csv(result: ReproduceResult) -> str:
    """table1.csv: one line per (method, num_agents, budget) row, the columns of results.json's rows."""
    fields = [
        "method", "num_agents", "budget", "observation", "coverage_mean", "coverage_ci_low",
        "coverage_ci_high", "ci_over", "ci_method", "steps_to_90", "steps_to_100", "reached_90", "reached_100", "overlap",
        "collisions", "makespan_over_lb",
    ]  # fmt: skip
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in result.rows():
        flat = {k: row.get(k) for k in fields}
        flat["coverage_ci_low"], flat["coverage_ci_high"] = row["coverage_ci"]
        writer.writerow({k: ("" if v is None or (isinstance(v, float) and not math.isfinite(v))
                             else v) for k, v in flat.items()})  # fmt: skip
    return buffer.getvalue()


def results_json(result: ReproduceResult) -> str:
    """results.json (schema ``RESULTS_SCHEMA``): rows, comparisons, makespans, meta, per-seed values."""
    per_seed = {
        f"{r.method}-n{r.num_agents}": r.meta.get("per_seed")
        for r in result.results
        if r.method in LEARNED
    }
    document = {
        "schema": RESULTS_SCHEMA,
        "schema_doc": SCHEMA_DOC,
        "meta": result.meta,
        "rows": result.rows(),
        "comparisons": [c.to_dict() for c in result.comparisons()],
        "makespan_common": result.makespan_common(),
        "per_seed": per_seed,
        "policies": result.meta.get("policies", []),
    }
    return json.dumps(json_safe(document), indent=1, allow_nan=False) + "\n"


def write_outputs(result: ReproduceResult, out: str | Path, figures: bool = True) -> list[Path]:
    """Writes the tables, results.json and (``figures``) the PNGs and the GIF, each atomically."""
    out = Path(out)
    paths = []
    for name, text in (
        ("table1.md", table1_markdown(result)),
        ("table1.csv", table1_csv(result)),
        ("results.json", results_json(result)),
    ):
        atomic_write_text(out / name, text)
        paths.append(out / name)
    if figures:
        paths += _figures(result, out)
    return paths


def _figures(result: ReproduceResult, out: Path) -> list[Path]:
    """Figures 3-6, coverage vs steps and the GIF; the episodes run on held-out map 0 at the
    middle agent count."""
    config = result.config
    n_fig = config.num_agents[len(config.num_agents) // 2]
    episode = _Episode(config, n_fig)
    paths = _fig_waypoints(result, episode, out)
    if config.needs_ga:  # a run of some rows only (``only``) may have no GA stage
        paths.append(_fig_ga_fitness(result, out / "fig5_ga_fitness.png"))
    paths.append(_fig_coverage_vs_agents(result, out / "fig6_coverage_vs_agents.png"))
    paths.append(_fig_coverage_vs_steps(result, out / "coverage_vs_steps.png"))
    if "ga_ddqn" in config.methods:
        paths.append(_gif(result, episode, out / "hybrid_episode.gif"))
    return paths


class _Episode:
    """One T = 100 episode on held-out map 0 with n agents and k(n) waypoints, the figures'."""

    def __init__(self, config: ReproduceConfig, n: int) -> None:
        maps, _, _ = config.map_family.heldout(config.num_maps)
        self.grid_map = jax.tree.map(lambda x: x[0], maps)
        self.params = config.map_family.params
        self.n = n
        self.k = waypoints_for(n, config.env.height, config.env.width)
        self.env, self.follower = follower(
            config.env.height, config.env.width, n, self.k, config.env.knowledge
        )
        self.key = jax.random.fold_in(eval_key(config.eval_seed, n), 0)

    def __call__(self, policy, waypoints, record: bool = False):
        rollout = make_rollout(self.env, policy, 100, record_states=record)
        return jax.jit(rollout)(self.key, self.grid_map, self.params, waypoints)


def _colours(methods) -> dict[str, str]:
    return {m: f"C{i}" for i, m in enumerate(methods)}


def _fig_waypoints(result: ReproduceResult, episode: _Episode, out: Path) -> list[Path]:
    """fig3 (random waypoints) and fig4 (GA W*): the follower's final state, with a legend."""
    config, paths = result.config, []
    figures = [("fig3_random_waypoints.png", f"{episode.k} random waypoints + follower", None)]
    if episode.n in result.ga_stages:
        figures.append(("fig4_ga_waypoints.png", f"GA W* (seed {config.seeds[0]}) + follower",
                        result.ga_stages[episode.n].best[0]))  # fmt: skip
    for name, label, wp in figures:
        _, final, _ = episode(episode.follower, wp)
        cov = 100.0 * float(jaxgen.coverage(final))
        title = f"{label}\nheld-out map 0, n={episode.n}: coverage {cov:.1f}% at T=100"
        paths.append(render.save_png(final, out / name, title=title, legend=True))
    return paths


def _fig_ga_fitness(result: ReproduceResult, path: Path) -> Path:
    """fig5: GA fitness per generation (best so far solid, population mean dashed), mean over
    seeds, one colour per n. The rollouts of n agents last ``ga_horizon`` (about 1.3 F / n
    steps): the same agent-steps of the team at every n, so the curves compare how well n agents
    spend equal effort (the paper's Fig. 5, at a horizon it does not state, rises with n)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    config = result.config
    fig = Figure(figsize=(7.0, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    handles = []
    for n in config.num_agents:
        hist = result.ga_stages[n].history
        best = np.asarray(hist.best, np.float64).mean(0)  # (G + 1,), mean over seeds
        mean = np.asarray(hist.mean, np.float64).mean(0)
        generations = np.arange(best.shape[0])
        (line,) = ax.plot(generations, best, marker="o", markersize=3, label=f"n={n}")
        ax.plot(generations, mean, linestyle="--", color=line.get_color())
        handles.append(line)
    handles += [
        Line2D([], [], color="0.3", linestyle="-", label="best so far (solid)"),
        Line2D([], [], color="0.3", linestyle="--", label="population mean (dashed)"),
    ]
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation (0 = initial population)")
    ax.set_ylabel(
        f"fitness = {config.ga.alpha:g} coverage − {config.ga.beta:g} overlap (training maps)"
    )
    horizons = ", ".join(str(config.ga_config(n).rollout_steps) for n in config.num_agents)
    ax.set_title(
        f"GA fitness vs generation (mean over {len(config.seeds)} seeds); rollouts of"
        f" {horizons} steps:\nthe same agent-steps (about 1.3 x free cells) at every n",
        fontsize=9,
    )
    ax.legend(handles=handles, fontsize=8, loc="lower right")
    _save_fig(fig, path)
    return path


def _fig_coverage_vs_agents(result: ReproduceResult, path: Path) -> Path:
    """fig6: coverage vs n per budget (95% CI); one legend for the figure, below the panels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    config = result.config
    methods = _rows_of(config)
    colours = _colours(methods)
    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    budgets = [b for b in ("T100", "tight") if b in config.budgets]
    budget_text = {"T100": "T = 100", "tight": "T = ceil(1.3 LB) per map"}
    fig = Figure(figsize=(5.5 * len(budgets), 4.8), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(budgets), sharey=True, squeeze=False)[0]
    for ax, budget in zip(axes, budgets, strict=True):
        for method in methods:
            mean = np.array([rows[method, n, budget]["coverage_mean"] for n in config.num_agents])
            ci = np.array([rows[method, n, budget]["coverage_ci"] for n in config.num_agents])
            ax.errorbar(config.num_agents, mean, yerr=[mean - ci[:, 0], ci[:, 1] - mean],
                        marker="o", capsize=3, color=colours[method],
                        label=_label(method, config))  # fmt: skip
        ax.set_xlabel("agents n")
        ax.set_xticks(list(config.num_agents))
        ax.set_title(f"budget {budget_text.get(budget, budget)}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage % (mean, 95% CI)")
    fig.suptitle(
        "Coverage vs team size (learned rows: Student-t 95% over seeds; others: bootstrap over"
        " maps)",
        fontsize=10,
    )
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)  # fmt: skip
    _save_fig(fig, path)
    return path


def _fig_coverage_vs_steps(result: ReproduceResult, path: Path, x_max: int = 100) -> Path:
    """Mean coverage curve over maps with a 95% bootstrap band over maps, one panel per n.

    The rollouts run to each n's longest budget (T = 100, or max ceil(1.3 LB) when larger), so
    all panels share the x-range 0..``x_max``, the paper's budget.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    config = result.config
    methods = _rows_of(config)
    colours = _colours(methods)
    fig = Figure(figsize=(3.6 * len(config.num_agents) + 0.4, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(config.num_agents), sharey=True, squeeze=False)[0]
    band_key = jax.random.key(config.eval_seed)
    for ax, n in zip(axes, config.num_agents, strict=True):
        for method in methods:
            curve = result.result(method, n).coverage_curve[:, : x_max + 1].astype(np.float64)
            steps = np.arange(curve.shape[1])
            low, high = bootstrap_ci(curve, jax.random.fold_in(band_key, n))
            ax.fill_between(steps, low, high, color=colours[method], alpha=0.2, linewidth=0)
            ax.plot(steps, curve.mean(0), color=colours[method], lw=1.3,
                    label=_label(method, config))  # fmt: skip
        if "tight" in config.budgets:
            _mark_tight(ax, float(result.result("lower_bound", n).tight_budget.mean()), x_max)
        ax.set(title=f"n={n}", xlabel="step t", xlim=(0, x_max), ylim=(0, 101))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage % (mean over maps)")
    handles, labels = axes[0].get_legend_handles_labels()
    if "tight" in config.budgets:
        handles.append(Line2D([], [], color="0.4", linestyle=":", lw=1.0))
        labels.append("mean tight budget ceil(1.3 LB)")
    fig.suptitle(
        f"Coverage vs steps, {config.num_maps} held-out maps (x: steps 0..{x_max}, the paper's"
        " budget); bands: 95% bootstrap CI over maps\n(learned rows: curve averaged over"
        f" {len(config.seeds)} seeds per map first; seed-to-seed spread is in Table 1)",
        fontsize=9,
    )
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    _save_fig(fig, path)
    return path


def _mark_tight(ax: Any, tight: float, x_max: int) -> None:
    """A dotted line at the mean tight budget, or a note when it lies past the x-range."""
    if tight <= x_max:
        ax.axvline(tight, color="0.4", linestyle=":", lw=1.0)
    else:
        ax.text(0.98, 0.03, f"mean ceil(1.3 LB) = {tight:.0f} > {x_max}", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, color="0.3")  # fmt: skip


def _gif(result: ReproduceResult, episode: _Episode, path: Path) -> Path:
    """One GA+DDQN episode (seed 0's policy and W*), step and coverage in each frame's title."""
    config = result.config
    params_q = jax.tree.map(lambda x: x[0], result.params["ga_ddqn", episode.n])
    dqn = config.dqn_config(episode.n, "ga_ddqn")
    policy = q_policy(
        network(episode.env, dqn), params_q, dqn.mask_actions, unstick_prob=dqn.unstick_prob
    )
    initial, _, trace = episode(policy, result.ga_stages[episode.n].best[0], record=True)
    frames = jax.tree.map(
        lambda a, b: np.concatenate([np.asarray(a)[None], np.asarray(b)]), initial, trace.states
    )
    title = f"{_label('ga_ddqn', config)}, n={episode.n}, seed {config.seeds[0]}"
    return render.animate(frames, path, fps=6, title=title, legend=True)


def _save_fig(fig: Any, path: Path) -> None:
    buffer = io.BytesIO()
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


# Short names for the terminal table (80 columns); the key under it gives the full labels.
SHORT_LABELS = {
    "random_walk": "walk",
    "random_waypoints_only": "rand wp",
    "random_waypoints": "rand wp+",
    "ga_waypoints": "GA",
    "ga": "GA+",
    "ddqn": "DDQN",
    "ga_ddqn": "GA+DDQN",
    "ddqn+": "DDQN+",
    "ga_ddqn+": "GA+DDQN+",
    "dqn": "DQN",
    "ga_dqn": "GA+DQN",
    "ddqn_window": "DDQN win",
    "ga_ddqn_window": "GA+DDQN win",
    "random_waypoints_ddqn": "rand+DDQN",
    "greedy": "greedy",
    "greedy_split": "split",
}


def _fmt_short(row: dict[str, Any] | None) -> str:
    """``mean±h`` with h the larger side of the 95% interval (bootstrap intervals need not be
    symmetric, so h never understates either side)."""
    if row is None or row["coverage_mean"] is None or not math.isfinite(row["coverage_mean"]):
        return "—"
    mean = row["coverage_mean"]
    low, high = row["coverage_ci"]
    mark = "*" if row.get("ci_method") == "seed_range" else ""
    return f"{mean:.1f}±{max(mean - low, high - mean):.1f}{mark}"


def summary_key(result: ReproduceResult) -> str:
    """The key of ``summary_table``'s short names, one line."""
    key = ", ".join(
        f"{SHORT_LABELS[m]} = {_label(m, result.config)}" for m in _rows_of(result.config)
    )
    return (
        f"Key: {key}; h = the larger side of the 95% interval (learned rows: Student t over"
        " seeds; * = the seeds' range instead, where that interval would pass 0 or 100%;"
        " others: bootstrap over maps); paper = the range over n = 1..5 that the paper"
        " reports."
    )


def summary_table(result: ReproduceResult) -> Any:
    """A rich table of coverage@T100 (method x n) with the paper's ranges, for the terminal.

    Fits 80 columns for n = 1..5 (a log file or a narrow terminal gets no wrapped cells):
    short method names (``summary_key`` gives the full ones), cells ``mean±h`` (the exact
    intervals are in table1.md / results.json).
    """
    from rich import box
    from rich.table import Table

    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    methods = _rows_of(result.config)
    table = Table(
        title="Table 1: coverage % at T=100, mean±h",
        box=box.SIMPLE_HEAD,
        title_justify="left",
        pad_edge=False,
        show_edge=False,
        padding=(0, 1, 0, 0),  # one space + the divider: 5 agent counts fit 80 columns
    )
    table.add_column("method", no_wrap=True)
    for n in result.config.num_agents:
        table.add_column(f"n={n}", justify="right", no_wrap=True)
    table.add_column("paper", justify="right", no_wrap=True)
    for method in methods:
        table.add_row(
            SHORT_LABELS[method],
            *[_fmt_short(rows.get((method, n, "T100"))) for n in result.config.num_agents],
            paper_text(method, methods),
        )
    return table


# ------------------------------------------------------------------------ README's Table 1

README_TABLE_START = (
    "<!-- table1: generated by scripts/readme_table1.py from {path}; do not edit -->"
)
README_TABLE_END = "<!-- /table1 -->"


def reused_commits(meta: dict[str, Any]) -> str:
    """`` (N pieces reused from commit `abc1234`)``-style text for the pieces of a resumed run
    that an earlier commit computed (``meta["piece_commits"]``), or "" when every piece is of
    the run's own commit (or the file predates the record)."""
    own = (meta.get("git_commit"), meta.get("git_dirty"))
    others: dict[str, int] = {}
    for c in meta.get("piece_commits", {}).values():
        if (c.get("git_commit"), c.get("git_dirty")) != own:
            name = f"`{c['git_commit'][:7]}`" if c.get("git_commit") else "an unknown commit"
            name += " (uncommitted changes)" if c.get("git_dirty") else ""
            others[name] = others.get(name, 0) + 1
    if not others:
        return ""
    parts = ", ".join(f"{k} pieces from {name}" for name, k in others.items())
    return f" (reused: {parts}, `meta.piece_commits`)"


def pair_runs(a: dict[str, Any], method_a: str, b: dict[str, Any], method_b: str) -> list[dict]:
    """Paired differences ``method_a - method_b`` of two learned rows that live in two study
    results documents (``results.json``), per n and budget (T = 100, tight): per training seed
    the mean over maps of a - b, Student t over the shared seeds, as one run pairs two learned
    rows. Exact when both runs evaluated on the same map set with the same training and
    evaluation seeds (then seed s's mean of a - b is its mean of a minus its mean of b, which
    ``per_seed`` records).

    Raises:
      ValueError: the runs differ in map set, seeds or evaluation seed, or no n has both rows.
    """
    for key in ("map_set_sha256", "seeds", "eval_seed"):
        if a["meta"][key] != b["meta"][key]:
            raise ValueError(f"the two runs differ in meta.{key}: {a['meta'][key]!r} vs"
                             f" {b['meta'][key]!r}")  # fmt: skip
    out = []
    agents = sorted(
        {int(k.rsplit("-n", 1)[1]) for k in a["per_seed"] if k.startswith(method_a + "-n")}
    )
    for n in agents:
        sa, sb = a["per_seed"].get(f"{method_a}-n{n}"), b["per_seed"].get(f"{method_b}-n{n}")
        if sa is None or sb is None:
            continue
        for budget in COMPARE_BUDGETS:
            by_seed = {r["seed"]: r[budget]["coverage_mean"] for r in sb}
            diffs = [r[budget]["coverage_mean"] - by_seed[r["seed"]] for r in sa]
            mean, low, high = student_t_ci(diffs)
            out.append({"a": method_a, "b": method_b, "num_agents": n, "budget": budget,
                        "mean": mean, "ci": [low, high], "num_seeds": len(diffs),
                        "excludes_zero": bool(low > 0 or high < 0)})  # fmt: skip
    if not out:
        raise ValueError(f"no n has both {method_a!r} and {method_b!r} in per_seed")
    return out


# The committed studies README's Table 1 is made from: the full study, then runs whose rows it
# adds (rows of methods the full study does not have; paired with its rows by seed).
README_TABLE_SOURCES = (
    "bench/results/reproduce_full/results.json",
    "bench/results/reproduce_fig34/results.json",
)


def _fmt_pair(c: dict[str, Any] | None) -> str:
    if c is None:
        return "—"
    mark = "" if c["excludes_zero"] else " n.s."
    return f"{c['mean']:+.1f} [{c['ci'][0]:+.1f}, {c['ci'][1]:+.1f}]{mark}"


def readme_table1(
    doc: dict[str, Any], path: str, extra: Sequence[tuple[dict[str, Any], str]] = ()
) -> str:
    """The README's Table 1, made from a study's ``results.json`` document ``doc`` (read from
    ``path``, which the table names): coverage at T = 100 of every row with its interval, the
    paper's numbers beside them, and the paired ``ga_ddqn - ddqn`` difference, between the
    markers that ``scripts/readme_table1.py`` replaces and a test compares. ``extra``: (document,
    path) of other runs on the same maps and seeds whose rows of methods ``doc`` lacks are
    added, named, and paired by seed where they form the paper's Figures 3/4 pair."""
    meta = doc["meta"]
    agents = [int(n) for n in meta["config"]["num_agents"]]
    rows = {(r["method"], r["num_agents"]): r for r in doc["rows"] if r["budget"] == "T100"}
    encoders = dict(meta.get("encoders", {}))
    methods_in = list(dict.fromkeys(r["method"] for r in doc["rows"]))
    source_of = dict.fromkeys(methods_in, doc)
    added = []
    for other, other_path in extra:
        new = [m for m in dict.fromkeys(r["method"] for r in other["rows"])
               if m not in source_of and m != "lower_bound"]  # fmt: skip
        for m in new:
            source_of[m] = other
            rows.update({(m, r["num_agents"]): r for r in other["rows"]
                         if r["method"] == m and r["budget"] == "T100"})  # fmt: skip
            encoders.setdefault(m, other["meta"].get("encoders", {}).get(m))
            anchor = next((a for a in ("ga_ddqn+", "greedy") if a in methods_in), None)
            methods_in.insert(len(methods_in) if anchor is None else methods_in.index(anchor), m)
        if new:  # (the file records its commit; the README keeps few hashes)
            added.append(f"{', '.join(f'`{m}`' for m in new)} from `{other_path}` (the same"
                         " maps and seeds)")  # fmt: skip
    seeds = len(meta["seeds"])
    commit = meta["git_commit"][:7] + (" (uncommitted changes)" if meta["git_dirty"] else "")
    lines = [
        README_TABLE_START.format(path=path),
        f"Coverage (%) at T = 100, {meta['num_maps']} {meta['map_stream']} maps of the paper "
        f"family, knowledge {meta['knowledge']}, commit `{commit}`{reused_commits(meta)}"
        + (f"; rows {'; '.join(added)}" if added else "")
        + ". Learned rows: mean over "
        f"{seeds} training seeds [Student-t 95%, df = {seeds - 1}] (or {{the seeds' range}} "
        "where that interval would pass 0 or 100%); others: mean [bootstrap 95% over maps]. "
        "The network's input and encoder follow the method's name.",
        "",
        "| method | " + " | ".join(f"n={n}" for n in agents) + " | paper |",
        "|---|" + "---|" * (len(agents) + 1),
        "| GA+DDQN, the paper's per-n values | "
        + " | ".join(f"{PAPER_GA_DDQN[n]:g}" if n in PAPER_GA_DDQN else "—" for n in agents)
        + " | |",
    ]
    for method in (m for m in methods_in if m != "lower_bound"):
        first = rows.get((method, agents[0]), {})
        inputs = [x for x in (first.get("observation"), encoders.get(method)) if x]
        label = METHOD_LABELS.get(method, method) + (f" ({', '.join(inputs)})" if inputs else "")
        cells = [_fmt_cov(rows.get((method, n))) for n in agents]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper_text(method, methods_in)} |")
    pairs = [(("ga_ddqn", "ddqn"), "")]
    if all(m in source_of for m in PAPER_FIGURES_3_4):
        pairs.append((("ga_ddqn", "random_waypoints_ddqn"), figures_pair_text()))
    for (a, b), paper in pairs:
        if a not in source_of or b not in source_of:
            continue
        found = pair_runs(source_of[a], a, source_of[b], b)
        diffs = {c["num_agents"]: c for c in found if c["budget"] == "T100"}
        cells = [_fmt_pair(diffs.get(n)) for n in agents]
        lines.append(f"| `{a}` − `{b}`, paired by seed | " + " | ".join(cells) + f" | {paper} |")
    lines.append(README_TABLE_END)
    return "\n".join(lines)
