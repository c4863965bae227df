"""The evaluation harness every jaxgen result goes through (the protocol: ``docs/protocol.md``).

    maps, meta, sha256 = cached_map_set(cache_dir)          # default held-out set, 1000 maps
    result = evaluate_policy(env, policy, maps, params, key, map_set_sha256=sha256)
    write_json("results.json", result); write_markdown("results.md", result)
    plot_coverage("coverage.png", result)

Modules: ``mapsets`` (held-out sets, .npz + SHA-256; key streams: ``jaxgen.keys``), ``lower_bound`` (makespan LB,
tight budget), ``metrics`` (per-episode metrics, bootstrap CIs, paired differences), ``harness``
(``evaluate_policy``), ``report`` (JSON, Markdown, PNG).
"""

from jaxgen.evaluate.harness import (
    DEFAULT_CHUNK_SIZE,
    EvalResult,
    PairedComparison,
    combine_seeds,
    compare,
    evaluate_policy,
    evaluate_seeds,
    paired_comparison,
    validate_maps,
    validate_waypoints,
)
from jaxgen.evaluate.lower_bound import lower_bound_from_state, makespan_lower_bound, tight_budget
from jaxgen.evaluate.mapsets import (
    DEFAULT_HELDOUT,
    build_map_set,
    cached_map_set,
    default_heldout_set,
    family_generator,
    load_map_file,
    load_map_set,
    make_map_set,
    map_set_name,
    map_set_sha256,
    save_map_set,
    serialize_map_set,
)
from jaxgen.evaluate.metrics import (
    BUDGETS,
    PAPER_BUDGET,
    TIGHT,
    BudgetSummary,
    EpisodeMetrics,
    PairedDifference,
    bootstrap_ci,
    budget_steps,
    covered_curve,
    episode_metrics,
    paired_difference,
    steps_to_threshold,
    student_t_ci,
    summarize,
    t_quantile,
)
from jaxgen.evaluate.report import (
    ROW_KEYS,
    markdown_table,
    plot_coverage,
    result_rows,
    result_to_dict,
    to_json,
    write_json,
    write_markdown,
)

# The key streams live in jaxgen.keys; re-exported here for map-set users.
from jaxgen.keys import EVAL_STREAM, TRAIN_STREAM, heldout_key, train_key

__all__ = [
    "BUDGETS",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_HELDOUT",
    "EVAL_STREAM",
    "PAPER_BUDGET",
    "ROW_KEYS",
    "TIGHT",
    "TRAIN_STREAM",
    "BudgetSummary",
    "EpisodeMetrics",
    "EvalResult",
    "PairedDifference",
    "bootstrap_ci",
    "budget_steps",
    "build_map_set",
    "cached_map_set",
    "combine_seeds",
    "compare",
    "PairedComparison",
    "paired_comparison",
    "covered_curve",
    "default_heldout_set",
    "episode_metrics",
    "evaluate_policy",
    "evaluate_seeds",
    "family_generator",
    "heldout_key",
    "load_map_file",
    "load_map_set",
    "lower_bound_from_state",
    "make_map_set",
    "makespan_lower_bound",
    "map_set_name",
    "map_set_sha256",
    "markdown_table",
    "paired_difference",
    "plot_coverage",
    "result_rows",
    "result_to_dict",
    "save_map_set",
    "serialize_map_set",
    "steps_to_threshold",
    "summarize",
    "student_t_ci",
    "t_quantile",
    "tight_budget",
    "to_json",
    "train_key",
    "validate_maps",
    "validate_waypoints",
    "write_json",
    "write_markdown",
]
