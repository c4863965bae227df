"""The Table 1 study on top of the library: its config tree and presets (``config``), map
family and fixed choices (``family``), one function per method (``methods``), the GA+DDQN
hybrid (``hybrid``), the baselines-only study (``baselines``), the full study (``reproduce``)
over a resumable store of pieces (``store``), and what it writes (``outputs``).

    from jaxgen.experiments import quick_config, run_reproduce, write_outputs
    study = run_reproduce(quick_config(), "results/mine")   # the folder must exist
    write_outputs(study, "results/mine")                    # tables, results.json, figures
"""

from jaxgen.experiments import methods
from jaxgen.experiments.baselines import (
    BASELINE_METHODS,
    DEFAULT_GA_CONFIG,
    BaselineStudy,
    run_baselines,
)
from jaxgen.experiments.config import (
    PRESETS,
    EnvConfig,
    EvaluateConfig,
    GARunConfig,
    TrainConfig,
    preset,
    tiny_config,
)
from jaxgen.experiments.family import (
    CELLS_PER_WAYPOINT,
    FAMILIES,
    WAYPOINTS_PER_AGENT,
    MapFamily,
    controllers,
    follower,
    ga_horizon,
    rollout_fitness,
    shared_maps,
    waypoints_for,
)
from jaxgen.experiments.hybrid import (
    WAYPOINT_PROTOCOL,
    GAStage,
    HybridOutput,
    HybridResult,
    check_hybrid,
    make_hybrid,
    run_ga_stage,
    run_hybrid,
)
from jaxgen.experiments.methods import Evaluation, lower_bound, stalled_share
from jaxgen.experiments.outputs import (
    METHOD_LABELS,
    results_json,
    summary_key,
    summary_table,
    table1_csv,
    table1_markdown,
    write_outputs,
)
from jaxgen.experiments.reproduce import (
    ABLATIONS,
    COMPARISONS,
    LEARNED,
    METHODS,
    PAPER_GA_DDQN,
    PAPER_TABLE1,
    Q_METHODS,
    RESULTS_SCHEMA,
    SCHEMA_DOC,
    LearnedMethod,
    ReproduceConfig,
    ReproduceResult,
    common_makespan,
    compare_methods,
    quick_config,
    run_reproduce,
)
from jaxgen.experiments.store import PieceStore
from jaxgen.keys import eval_key, ga_key, hybrid_keys

__all__ = [
    "ABLATIONS",
    "BASELINE_METHODS",
    "COMPARISONS",
    "LearnedMethod",
    "PAPER_GA_DDQN",
    "Q_METHODS",
    "common_makespan",
    "compare_methods",
    "CELLS_PER_WAYPOINT",
    "DEFAULT_GA_CONFIG",
    "EnvConfig",
    "EvaluateConfig",
    "GARunConfig",
    "TrainConfig",
    "PRESETS",
    "PieceStore",
    "preset",
    "tiny_config",
    "FAMILIES",
    "LEARNED",
    "METHODS",
    "METHOD_LABELS",
    "PAPER_TABLE1",
    "RESULTS_SCHEMA",
    "SCHEMA_DOC",
    "WAYPOINTS_PER_AGENT",
    "WAYPOINT_PROTOCOL",
    "BaselineStudy",
    "Evaluation",
    "GAStage",
    "HybridOutput",
    "HybridResult",
    "MapFamily",
    "ReproduceConfig",
    "ReproduceResult",
    "check_hybrid",
    "controllers",
    "eval_key",
    "follower",
    "ga_horizon",
    "ga_key",
    "hybrid_keys",
    "lower_bound",
    "make_hybrid",
    "methods",
    "quick_config",
    "results_json",
    "rollout_fitness",
    "run_baselines",
    "run_ga_stage",
    "run_hybrid",
    "run_reproduce",
    "shared_maps",
    "stalled_share",
    "summary_key",
    "summary_table",
    "table1_csv",
    "table1_markdown",
    "waypoints_for",
    "write_outputs",
]
