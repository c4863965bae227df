"""The Table 1 study: every method of the protocol on the same maps, n = 1..5.

``run_reproduce(config, out)`` runs, for each agent count n, on ONE map set (the held-out set;
``stream="validation"`` for choices):

  * ``random_walk``, ``random_waypoints`` (k cells per map uniform over ALL grid cells: no
    knowledge of the map), ``greedy`` (nearest frontier, each agent on its own), and
    ``greedy_split`` (coordinated: each agent first takes frontier cells of its own part of a
    balanced split of the grid made from the start positions and grid size only): one run each,
    bootstrap intervals over maps.
  * ``ga``: Stage 1 of Algorithm 1 for every seed (one vmapped GA; each seed scores plans by
    follower rollouts on ITS OWN M training maps, over ``ga_horizon(n)`` steps), then the
    waypoint follower with that seed's W* on every map.
  * The Q-learning rows (``Q_METHODS``), S seeds vmapped, each naming what its network reads:
    ``ddqn`` (no waypoints) and ``ga_ddqn`` (each seed's W*, the same Stage 1 as ``ga``) with
    the paper's state ``observation="grid"``; ``ga_ddqn+`` with our ``variant_observation``
    (chosen on validation maps); with ``ablations`` also ``ddqn+`` (DDQN-only with our
    observation), plain DQN (``dqn``, ``ga_dqn``) and the egocentric window (``ddqn_window``,
    ``ga_ddqn_window``).
  * ``lower_bound``: the makespan lower bound of each map.

Learned rows (``ga`` and every Q-learning row) report the mean over seeds with a Student-t 95%
interval (``jaxgen.evaluate.combine_seeds``); their per-seed numbers are in ``results.json``.
``comparisons`` are paired differences on the same maps and seeds
(``jaxgen.evaluate.paired_comparison``); ``makespan_common`` compares makespan / LB on the maps
every method finishes. All methods at one n share the per-map rollout keys (common random
numbers). Q-policies act greedily (epsilon 0, invalid moves masked).

Output folder (``write_outputs``): ``table1.md``, ``table1.csv``, ``results.json`` (schema
``RESULTS_SCHEMA``, documented in ``SCHEMA_DOC``; with the git commit that made it),
``fig3_random_waypoints.png``, ``fig4_ga_waypoints.png``, ``fig5_ga_fitness.png``,
``fig6_coverage_vs_agents.png``, ``coverage_vs_steps.png``, ``hybrid_episode.gif``,
``policies/`` (every trained Q-policy, method x n x seed, as a ``jaxgen evaluate --policy`` file;
``results.json`` lists them), and ``parts/`` (one ``.npz`` per finished piece, never a pickle, so
an interrupted run resumes where it stopped; training pieces also keep orbax checkpoints there).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import sys
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen._io import atomic_write_text, git_provenance, json_safe
from jaxgen._signals import Interrupted
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.dqn import run_training, save_policy
from jaxgen.evaluate import (
    BUDGETS,
    BudgetSummary,
    EpisodeMetrics,
    EvalResult,
    PairedComparison,
    paired_comparison,
    result_rows,
)
from jaxgen.experiments import methods
from jaxgen.experiments.config import (  # noqa: F401  (re-exported: the study's names)
    ABLATIONS,
    CLASSICAL,
    LEARNED,
    METHODS,
    PAPER_DQN,
    PRESETS,
    Q_METHODS,
    TRAIN_ENV_STEPS_EXPONENT,
    WAYPOINTS_ONLY,
    EnvConfig,
    LearnedMethod,
    ReproduceConfig,
    preset,
    quick_config,
    tiny_config,
)
from jaxgen.experiments.family import (
    controllers,
    follower,
    rollout_fitness,
    waypoints_for,
)
from jaxgen.experiments.hybrid import WAYPOINT_PROTOCOL, GAStage, run_ga_stage, run_hybrid
from jaxgen.experiments.progress import PieceProgress
from jaxgen.experiments.store import PieceStore
from jaxgen.ga import GAHistory
from jaxgen.keys import eval_key

# Paired differences a - b that results.json and table1.md report at every n (and budget).
COMPARISONS = (
    ("ga_ddqn", "ddqn"), ("ga_ddqn", "ga"), ("ga_ddqn", "greedy"), ("ga_ddqn", "greedy_split"),
    ("ga_ddqn+", "ga_ddqn"), ("ga_ddqn+", "ga"), ("ga_ddqn+", "greedy"),
    ("ga_ddqn+", "greedy_split"), ("ga", "greedy"), ("greedy_split", "greedy"),
    ("ga_waypoints", "random_waypoints_only"), ("ga", "ga_waypoints"),
)  # fmt: skip
ABLATION_COMPARISONS = (
    ("ga_ddqn+", "ddqn+"), ("ddqn+", "ddqn"), ("ddqn", "dqn"), ("ga_ddqn", "ga_dqn"),
    ("ddqn", "ddqn_window"), ("ddqn+", "ddqn_window"), ("ga_ddqn", "ga_ddqn_window"),
    ("ga_ddqn_window", "ddqn_window"), ("ga_ddqn", "random_waypoints_ddqn"),
)  # fmt: skip
COMPARE_BUDGETS = ("T100", "tight")
RESULTS_SCHEMA = "jaxgen-reproduce-v2"
# The paper's Table 1 (10x10, coverage % at T = 100): ranges over n = 1..5 as the brief gives
# them.
PAPER_TABLE1 = {"ga_waypoints": (63.0, 72.0), "ddqn": (72.0, 83.0), "ga_ddqn": (86.3, 94.5)}
# The paper's per-n GA+DDQN values (n = 1..5), as issue 12 quotes them; the target of the
# paper-state ga_ddqn row.
PAPER_GA_DDQN = {1: 86.3, 2: 89.4, 3: 88.6, 4: 92.1, 5: 94.5}
# The paper's Figures 3 and 4 (coverage %, the brief's numbers): the hybrid with random waypoints
# and with the GA's; the rows of that pair here are random_waypoints_ddqn and ga_ddqn.
PAPER_FIGURES_3_4 = {"random_waypoints_ddqn": 57.8, "ga_ddqn": 87.8}
SCHEMA_DOC = {
    "schema": RESULTS_SCHEMA,
    "rows": "list, one object per (method, num_agents, budget)",
    "method": list(METHODS),
    "budget": list(BUDGETS),
    "coverage_mean": "% of coverable cells covered at the budget, mean (over seeds for learned "
    "methods, over maps otherwise); null for lower_bound",
    "coverage_ci": "[low, high] 95% interval in %: Student t over seeds (df = S - 1) for the "
    "learned methods (ga and the Q-learning rows), bootstrap over maps otherwise",
    "ci_over": "'seeds' or 'maps'",
    "ci_method": "'student_t' (over seeds), 'seed_range' (over seeds: the lowest and highest "
    "seed, where a Student-t interval would reach past 0 or 100%) or 'bootstrap' (over maps)",
    "observation": "what the Q-network reads (grid = the paper's knowledge map, window, hints,"
    " or a sum); null for rows without a Q-network",
    "encoder": "how the network encodes the grid state (meta.encoder_doc); null without one",
    "train_env_steps_per_seed": "env steps each seed of a Q-learning row trained for; null for "
    "the other rows",
    "steps_to_90, steps_to_100": "mean steps to 90% / 100% coverage, censored at the budget",
    "reached_90, reached_100": "share of maps reaching 90% / 100% within the budget",
    "overlap": "agent-steps ending on an already covered cell / (n T)",
    "collisions": "blocked moves per episode",
    "makespan_over_lb": "steps to 100% / LB on the maps that reach 100% (null if none); each "
    "method's own maps: compare methods with makespan_common",
    "comparisons": "paired differences a - b (coverage %, per n and budget): mean, 95% ci, "
    "interval ('student_t_over_seeds' when a learned method is involved: per seed the mean over"
    " maps of a - b, paired by seed; 'bootstrap_over_maps' otherwise), excludes_zero",
    "makespan_common": "per n, budget and group (all: every row but random_walk and "
    "lower_bound; ours_vs_planners: ga_ddqn+, ga, greedy, greedy_split): the maps that every "
    "method of the group covers fully, their count, and each method's mean makespan/LB on them",
    "policies": "every trained Q-policy (method x n x seed): a policy file relative to the "
    "results folder, for `jaxgen evaluate --policy FILE --agents n --maps M --seed eval_seed` "
    "(which gives that seed's coverage on these maps) and `jaxgen render --policy FILE`",
    "meta": "run metadata: config, seeds, map-set SHA-256 and stream, git commit, versions, wall"
    " times, waypoint protocol, observations",
}
OBSERVATION_DOC = {
    "grid": "the paper's DDQN state: the agent's whole knowledge map, allocentric H x W with 7 "
    "channels (unknown, known free not covered, known covered, known obstacle, own position, "
    "other agents in view, known unreached waypoints); Observation.map",
    "window": "the egocentric 9 x 9 window, 5 channels (known obstacle or off-grid, known "
    "covered, unknown, other agent in view, known unreached waypoint); Observation.grid",
    "hints": "13 features: per move whether it lies on a BFS shortest known path to the nearest "
    "cell not known covered / the nearest unreached waypoint, those distances, own row and "
    "column, share known covered; Observation.features",
    "target": "4 features: per move whether it lies on a BFS shortest known path to the greedy "
    "frontier planner's target (the first cell in row-major order among the nearest cells not "
    "known covered); Observation.target",
    "split": "4 features: the same towards greedy_split's target (the nearest cell not known "
    "covered in the agent's own part of the start-position split, else anywhere); "
    "Observation.split",
}


ENCODER_DOC = {
    "dense": "the knowledge map re-centred on the agent ((2H - 1) x (2W - 1) x 7, cells off the "
    "grid as obstacles), flattened into the MLP (2527 inputs on 10 x 10)",
    "multiscale": "the agent-centred knowledge map at 2 scales of 7 x 7 cells (scale 1 pools 3 x 3"
    " cells): the shares of unknown, covered, obstacle or off-grid, other agent and waypoint "
    "cells per block, 490 inputs on any grid size (jaxgen.dqn.network.multiscale_maps)",
}


# ------------------------------------------------------------------------------------ pieces

# The only types a stored piece may rebuild (``jaxgen._io.load_tree`` builds nothing else).
PART_CLASSES = {
    cls.__qualname__: cls for cls in (EvalResult, BudgetSummary, EpisodeMetrics, GAStage, GAHistory)
}


@dataclasses.dataclass
class ReproduceResult:
    """Everything the study made (``write_outputs`` turns it into files)."""

    config: ReproduceConfig
    results: list[EvalResult]
    ga_stages: dict[int, GAStage]
    params: dict[tuple[str, int], Any]  # (method, n) -> Q-network params with a seed axis
    meta: dict[str, Any]

    def result(self, method: str, num_agents: int) -> EvalResult:
        """The result of one method at one n."""
        return methods.find_result(self.results, method, num_agents)

    def rows(self) -> list[dict[str, Any]]:
        rows = result_rows(self.results)
        for row in rows:
            learned = row["method"] in LEARNED
            row["ci_over"] = "seeds" if learned else "maps"
            row["ci_method"] = (
                self.result(row["method"], row["num_agents"])
                .summary[row["budget"]]
                .coverage_ci_kind
                if learned
                else "bootstrap"
            )
            row["observation"] = self.config.observation_of(row["method"])
            row["encoder"] = self.config.encoder_of(row["method"])
            row["train_env_steps_per_seed"] = (
                self.config.dqn_config(row["num_agents"], row["method"]).env_steps
                if row["method"] in Q_METHODS
                else None
            )
        return rows

    def comparisons(self) -> list[PairedComparison]:
        """``COMPARISONS`` (and ``ABLATION_COMPARISONS``), a - b of coverage at T100 and tight,
        plus each ``+`` hybrid against the stronger classical baseline of its n and budget."""
        return compare_methods(self.results, self.config)

    def makespan_common(self) -> dict[str, Any]:
        """See ``common_makespan``."""
        return common_makespan(self.results, self.config)


def _pairs(config: ReproduceConfig) -> tuple[tuple[str, str], ...]:
    pairs = COMPARISONS + (ABLATION_COMPARISONS if config.ablations else ())
    return tuple((a, b) for a, b in pairs if a in config.methods and b in config.methods)


def stronger_classical(results: list[EvalResult], n: int, budget: str) -> str:
    """The classical planner (``CLASSICAL``) with the higher mean coverage at n and budget."""
    means = {m: methods.find_result(results, m, n).summary[budget].coverage_mean
             for m in CLASSICAL}  # fmt: skip
    return max(CLASSICAL, key=lambda m: means[m])


def compare_methods(results: list[EvalResult], config: ReproduceConfig) -> list[PairedComparison]:
    """Paired differences on the same maps and seeds (``jaxgen.evaluate.paired_comparison``)."""
    found = []
    budgets = [b for b in COMPARE_BUDGETS if b in config.budgets]
    for n in config.num_agents:
        key = eval_key(config.eval_seed, n)
        for budget in budgets:
            pairs = list(_pairs(config))
            if config.has_classical:
                strong = stronger_classical(results, n, budget)
                pairs += [(m, strong) for m in ("ga_ddqn+", "ga_ddqn")
                          if m in config.methods and (m, strong) not in pairs]  # fmt: skip
            for a, b in dict.fromkeys(pairs):
                salt = zlib.crc32(f"{a}-{b}-{budget}".encode())
                found.append(paired_comparison(
                    methods.find_result(results, a, n), methods.find_result(results, b, n),
                    jax.random.fold_in(key, salt), budget,
                ))  # fmt: skip
    return found


def common_makespan(results: list[EvalResult], config: ReproduceConfig) -> dict[str, Any]:
    """Makespan / LB on the maps that EVERY method of a group finishes, per n and budget.

    Groups: ``all`` (every row but random walk, which rarely finishes, and the lower bound)
    and ``ours_vs_planners`` (``ga_ddqn+``, GA-only and the two classical planners; the
    paper-state rows finish few maps, which can leave ``all`` with none). A learned row
    finishes a map when every seed does (its per-map ratio is the mean over seeds). Returns
    ``{"n=<n>": {budget: {group: {"methods": [...], "num_maps": m, "of": N,
    "makespan_over_lb": {method: mean}}}}}``; means are None when no map is common.
    """
    every = [m for m in config.methods if m not in ("random_walk", "lower_bound")]
    groups = {
        "all": every,
        "ours_vs_planners": [m for m in ("ga_ddqn+", "ga", *CLASSICAL) if m in every],
    }
    out: dict[str, Any] = {}
    for n in config.num_agents:
        per_budget: dict[str, Any] = {}
        for budget in config.budgets:
            ratios = {m: np.asarray(methods.find_result(results, m, n).per_map[budget]
                                    .makespan_over_lb, np.float64) for m in every}  # fmt: skip
            per_budget[budget] = {}
            for group, members in groups.items():
                common = np.all([np.isfinite(ratios[m]) for m in members], axis=0)
                per_budget[budget][group] = {
                    "methods": members,
                    "num_maps": int(common.sum()),
                    "of": int(common.size),
                    "makespan_over_lb": {
                        m: float(ratios[m][common].mean()) if common.any() else None
                        for m in members
                    },
                }
        out[f"n={n}"] = per_budget
    return out


def run_reproduce(
    config: ReproduceConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    cache_dir: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    mesh: Any = None,
    should_stop: Callable[[], bool] | None = None,
    keep_checkpoints: bool = False,
) -> ReproduceResult:
    """Runs the study into ``out`` (pieces in ``out/parts``; see the module docstring).

    Args:
      config: what to run.
      out: the results folder (must exist; the CLI checks it may be written).
      resume: reuse finished pieces in ``out/parts`` and resume training from its checkpoints;
        the saved config must equal ``config``.
      progress: rich progress bars.
      cache_dir: held-out map cache (default ``$JAXGEN_CACHE_DIR/mapsets``).
      log: called with one line per finished piece (default: the progress console).
      mesh: a ``jaxgen.distributed.make_mesh`` mesh: training seeds are split across its devices
        (the numbers do not depend on it, up to float32 round-off).
      should_stop: read before every piece and at every training chunk boundary (e.g.
        ``jaxgen._signals.StopRequest``); when True the run keeps what it has (finished pieces,
        a training checkpoint) and raises ``jaxgen._signals.Interrupted``.
      keep_checkpoints: keep each training piece's orbax checkpoints (``parts/ckpt-*``) after
        the piece is stored; by default they are deleted then (the piece holds the result).

    Raises:
      ValueError: ``resume`` with a different saved config, or pieces left from another run
        without ``resume``.
    """
    wall_start = time.perf_counter()
    out = Path(out)
    _check_saved_config(config, out, resume)
    if config.stream == "validation" and log is not None:
        log("maps: the validation stream (for choices; final numbers use the held-out set)")
    maps, map_meta, sha256 = config.map_family.maps(config.stream, config.num_maps, cache_dir)
    run = _Run(config, out, maps, sha256, resume, progress, log, mesh, should_stop)
    pieces = 1 + config.needs_ga + ("ga" in config.methods) + 2 * len(config.q_methods)
    pieces += any(m in config.methods for m in WAYPOINTS_ONLY) + ("ga_waypoints" in config.methods)
    with PieceProgress(progress, float(len(config.num_agents) * pieces)) as run.bar:
        for n in config.num_agents:
            run.agent_count(n, keep_checkpoints)
    ordered = [run.results[m, n] for m in config.methods for n in config.num_agents]
    meta = _meta(config, run, sha256, map_meta, resume)
    meta["wall_time_s"] = time.perf_counter() - wall_start
    params = {k: v["params"] for k, v in run.trained.items()}
    return ReproduceResult(config, ordered, run.ga_stages, params, meta)


def _check_saved_config(config: ReproduceConfig, out: Path, resume: bool) -> None:
    """Writes ``parts/config.json``, or checks that a resumed run has the same config."""
    config_path = out / "parts" / "config.json"
    config_json = json.dumps(json_safe(config.to_dict()), sort_keys=True)
    if config_path.exists():
        if not resume:
            raise ValueError(f"{out} holds pieces of an earlier run; pass resume to continue it")
        try:
            saved = ReproduceConfig.from_dict(json.loads(config_path.read_text()))
        except ValueError:
            saved = None
        if saved != config:
            raise ValueError(
                f"{out} holds a run with another config; resume needs the same options"
                f" (saved: {config_path})"
            )
    else:
        atomic_write_text(config_path, config_json)


class _Run:
    """The state of one study run: finished pieces (stored in ``out/parts`` as they finish, and
    reused on resume), their timings, and the results so far."""

    def __init__(self, config, out, maps, sha256, resume, progress, log, mesh, should_stop):
        self.config, self.out, self.maps, self.sha256 = config, out, maps, sha256
        self.resume, self.progress, self.log = resume, progress, log
        self.mesh, self.should_stop = mesh, should_stop
        self.parts = PieceStore(out / "parts", PART_CLASSES)
        self.bar: PieceProgress | None = None
        self.results: dict[tuple[str, int], EvalResult] = {}
        self.ga_stages: dict[int, GAStage] = {}
        self.ga_stages_waypoints_only: dict[int, GAStage] = {}
        self.trained: dict[tuple[str, int], Any] = {}
        self.policies: list[dict[str, Any]] = []
        # Seconds per piece, kept in parts/ so that a resumed run still reports what each
        # reused piece took when it was computed.
        self.timings_path = out / "parts" / "timings.json"
        exists = resume and self.timings_path.exists()
        self.saved_timings = json.loads(self.timings_path.read_text()) if exists else {}
        self.timings: dict[str, float] = {}
        self.reused: list[str] = []
        # The commit each piece was computed at (a resumed run may reuse pieces of an earlier
        # commit): parts/commits.json, else the earlier run's results.json for its pieces.
        self.provenance = git_provenance()
        self.commits_path = out / "parts" / "commits.json"
        self.saved_commits = _saved_commits(out, self.commits_path) if resume else {}
        self.commits: dict[str, dict[str, Any]] = {}

    def piece(self, name: str, n: int, fn: Callable[[], Any]) -> Any:
        """``fn()``'s value, computed and stored, or (on resume) read back from ``parts``."""
        tag = f"{name}-n{n}"
        value = self.parts.get(tag) if self.resume else None
        if value is None and self.should_stop is not None and self.should_stop():
            raise Interrupted(f"interrupted before n={n} {name}; finished pieces are kept")
        if value is None:
            self.bar.start(f"n={n} {name}")
            t0 = time.perf_counter()
            value = self.parts.put(tag, fn())
            self.timings[tag] = self.saved_timings[tag] = time.perf_counter() - t0
            atomic_write_text(self.timings_path, json.dumps(self.saved_timings, indent=1) + "\n")
            self.commits[tag] = self.saved_commits[tag] = self.provenance
            atomic_write_text(self.commits_path, json.dumps(self.saved_commits, indent=1) + "\n")
            text = _describe(name, n, value, self.timings[tag])
        else:
            self.timings[tag] = float(self.saved_timings.get(tag, 0.0))
            self.commits[tag] = self.saved_commits.get(tag, {"git_commit": None, "git_dirty": None})
            self.reused.append(tag)
            text = f"n={n} {name}: reused from {self.parts.path(tag).name}"
        self.bar.done(1.0, text)
        if self.log is not None:
            self.log(text)
        return value

    def agent_count(self, n: int, keep_checkpoints: bool) -> None:
        """The six pieces of one n: baselines, GA search, GA-only, and per learned method its
        training and its evaluation."""
        config = self.config
        family = config.map_family
        extra = {"study": "reproduce", "family": config.env.family, "density": config.env.density}
        if config.env.moving_obstacles:
            extra.update(moving_obstacles=config.env.moving_obstacles,
                         mover_rule=config.env.mover_rule)  # fmt: skip
        ev = methods.Evaluation(
            self.maps, self.sha256, family.params, n, config.env.knowledge, config.eval_seed,
            config.budgets, extra, config.env.movers,
        )  # fmt: skip
        for method, result in self.piece("baselines", n, lambda: _baselines(ev)).items():
            self.results[method, n] = result
        ga_config = config.ga_config(n)
        env_wp, _ = follower(config.env.height, config.env.width, n, ga_config.num_waypoints,
                             config.env.knowledge, movers=config.env.movers)  # fmt: skip
        fitness_fn, stage = None, None
        # Each seed's GA (either search) scores its plans on that seed's own training maps.
        seed_maps = None
        if config.needs_ga or "ga_waypoints" in config.methods:
            seed_maps = family.seed_training_maps(config.seeds, ga_config.num_maps)
        if config.needs_ga:
            fitness_fn = rollout_fitness(env_wp, ga_config, config.seeds[0], family)
            stage = self.piece("ga_search", n, lambda: run_ga_stage(
                fitness_fn, ga_config, config.seeds, n, seed_maps=seed_maps))  # fmt: skip
            self.ga_stages[n] = stage
        if "ga" in config.methods:
            self.results["ga", n] = self.piece(
                "ga", n, lambda: methods.ga(ev, stage.best, config.seeds)
            )
        if any(m in config.methods for m in WAYPOINTS_ONLY):
            stage_wo = None
            if "ga_waypoints" in config.methods:  # its own W*: the waypoints-only rollouts
                fitness_wo = rollout_fitness(env_wp, ga_config, config.seeds[0], family, False)
                stage_wo = self.piece("ga_search_waypoints_only", n, lambda: run_ga_stage(
                    fitness_wo, ga_config, config.seeds, n, seed_maps=seed_maps))  # fmt: skip
                self.ga_stages_waypoints_only[n] = stage_wo
            paper_ga = functools.partial(_waypoints_only, ev, config, stage_wo)
            for method, result in self.piece("paper_ga", n, paper_ga).items():
                self.results[method, n] = result
        env, _, _ = controllers(config.env.height, config.env.width, n, config.env.knowledge,
                                config.env.movers)  # fmt: skip
        for method in config.q_methods:
            spec = Q_METHODS[method]
            env_m = env_wp if spec.waypoints else env
            waypoints = self.waypoints_of(method, n, stage)
            ckpt = self.out / "parts" / f"ckpt-{method}-n{n}"
            train = functools.partial(self.train, method, env_m, n, ckpt, fitness_fn, stage,
                                      waypoints)  # fmt: skip
            training = self.piece(f"train_{method}", n, train)
            if not keep_checkpoints:  # the stored piece holds the trained parameters
                shutil.rmtree(ckpt, ignore_errors=True)
            self.trained[method, n] = training
            self.policies += self.write_policies(method, env_m, n, training["params"], waypoints)
            evaluate = functools.partial(
                methods.learned, ev, method, env_m, config.dqn_config(n, method),
                training["params"], config.seeds, waypoints,
                train_env_steps_per_seed=training["env_steps"], train_run_s=training["run_s"],
                observation=config.observation_of(method), double_q=spec.double,
            )  # fmt: skip
            self.results[method, n] = self.piece(method, n, evaluate)

    def waypoints_of(self, method: str, n: int, stage: GAStage | None) -> np.ndarray | None:
        """int32[S, k, 2], each seed's waypoints for a Q-learning row with them (its GA W*, or
        ``methods.seed_random_waypoints`` for ``waypoint_source="random"``); None without."""
        spec, config = Q_METHODS[method], self.config
        if not spec.waypoints:
            return None
        if spec.needs_ga:
            return np.asarray(stage.best, np.int32)
        k = config.ga_config(n).num_waypoints
        return methods.seed_random_waypoints(config.seeds, n, k, config.env.height,
                                             config.env.width)  # fmt: skip

    def write_policies(self, method, env, n, params, waypoints) -> list[dict[str, Any]]:
        """One policy file per seed (``jaxgen.dqn.save_policy``: the format ``jaxgen evaluate
        --policy`` and ``jaxgen render --policy`` read), with the seed's waypoints for rows
        with them, into ``out/policies/<method>-n<n>-seed<s>.msgpack``. Rewritten on resume
        (cheap)."""
        config = self.config
        spec = Q_METHODS[method]
        entries = []
        for i, seed in enumerate(config.seeds):
            one = jax.tree.map(lambda x, i=i: np.asarray(x)[i], params)
            extra: dict[str, Any] = {"method": method, "study": "reproduce",
                                     "observation": config.observation_of(method)}  # fmt: skip
            if spec.waypoints:
                extra["waypoints"] = np.asarray(waypoints[i]).tolist()
                extra["waypoint_source"] = spec.waypoint_source
            name = f"{method}-n{n}-seed{seed}.msgpack"
            save_policy(self.out / "policies" / name, one, config.dqn_config(n, method), env,
                        seed, extra)  # fmt: skip
            entries.append({"method": method, "num_agents": n, "seed": int(seed),
                            "file": f"policies/{name}", "waypoints": spec.waypoints})  # fmt: skip
        return entries

    def train(self, method, env, n, ckpt, fitness_fn, stage, waypoints) -> dict[str, Any]:
        """Trains a Q-learning row (``Q_METHODS``: no waypoints, each seed's W*, or each seed's
        random ``waypoints``) for every seed."""
        config, t0 = self.config, time.perf_counter()
        options = dict(
            env_params=config.map_family.params, checkpoint_dir=ckpt, resume=True,
            progress=self.progress, mesh=self.mesh, should_stop=self.should_stop,
            checkpoint_interval_s=60.0,
        )  # fmt: skip
        dqn_config = config.dqn_config(n, method)
        if not Q_METHODS[method].needs_ga:  # no waypoints, or random ones: no Stage 1
            tr = run_training(env, dqn_config, config.seeds, tag={"method": method},
                              waypoints=waypoints, **options)  # fmt: skip
        else:
            tr = run_hybrid(env, config.ga_config(n), dqn_config, fitness_fn, config.seeds,
                            ga_stage=stage, **options).training  # fmt: skip
        return {
            "params": jax.device_get(tr.params),
            "env_steps": tr.env_steps,
            "compile_s": tr.compile_s,
            "run_s": tr.run_s,
            "env_steps_per_s": tr.env_steps * len(config.seeds) / max(tr.run_s, 1e-9),
            "final_train_coverage": np.asarray(tr.metrics["episode_coverage"][-1]),
            "wall_time_s": time.perf_counter() - t0,
        }


def _saved_commits(out: Path, path: Path) -> dict[str, dict[str, Any]]:
    """Piece tag -> ``{"git_commit", "git_dirty"}`` of the run that computed it: ``path``
    (``parts/commits.json``), completed from ``out/results.json`` of an earlier run that did not
    keep it (its pieces not reused were computed at its own commit)."""
    saved = json.loads(path.read_text()) if path.exists() else {}
    earlier = out / "results.json"
    if earlier.exists():
        meta = json.loads(earlier.read_text()).get("meta", {})
        reused = set(meta.get("pieces_reused", ()))
        commit = {"git_commit": meta.get("git_commit"), "git_dirty": meta.get("git_dirty")}
        for tag in meta.get("piece_wall_time_s", {}):
            if tag not in reused:
                saved.setdefault(tag, commit)
    return saved


def _waypoints_only(
    ev: methods.Evaluation, config: ReproduceConfig, stage
) -> dict[str, EvalResult]:
    """The paper's GA column and its random reference (``WAYPOINTS_ONLY``): the rows of this run
    among them; ``stage``: the GA search with the waypoints-only rollout fitness."""
    found = {}
    if "random_waypoints_only" in config.methods:
        found["random_waypoints_only"] = methods.random_waypoints_only(ev)
    if "ga_waypoints" in config.methods:
        found["ga_waypoints"] = methods.ga_waypoints(
            ev, stage.best, config.seeds, ga_fitness="rollouts of the follower that stops"
        )
    return found


def _baselines(ev: methods.Evaluation) -> dict[str, EvalResult]:
    found = {
        "random_walk": methods.random_walk(ev),
        "random_waypoints": methods.random_waypoints(ev),
        "greedy": methods.greedy(ev),
        "greedy_split": methods.greedy_split(ev),
    }
    found["lower_bound"] = methods.lower_bound(found["random_walk"], ev.key)
    return found


def _meta(config: ReproduceConfig, run: _Run, sha256: str, map_meta: dict, resume: bool) -> dict:
    """``results.json``'s ``meta`` (without the total wall time)."""
    agents = config.num_agents
    return {
        "schema": RESULTS_SCHEMA,
        "command": "reproduce",
        "argv": list(sys.argv),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "devices": None if run.mesh is None else int(run.mesh.devices.size),
        "config": config.to_dict(),
        "seeds": list(config.seeds),
        "eval_seed": config.eval_seed,
        "map_set_sha256": sha256,
        "map_set": map_meta,
        "map_stream": config.stream,
        **git_provenance(),
        "observations": {m: config.observation_of(m) for m in config.q_methods},
        "observation_doc": OBSERVATION_DOC,
        "encoders": {m: config.encoder_of(m) for m in config.q_methods},
        "encoder_doc": ENCODER_DOC,
        "num_maps": config.num_maps,
        "knowledge": config.env.knowledge,
        "waypoint_protocol": WAYPOINT_PROTOCOL,
        "num_waypoints": {
            str(n): waypoints_for(n, config.env.height, config.env.width) for n in agents
        },
        "ga_horizon": {str(n): config.ga_config(n).rollout_steps for n in agents},
        "train_env_steps_per_seed": {str(n): config.dqn_config(n).env_steps for n in agents},
        "greedy_split": "each agent first takes frontier cells of its own part of a balanced "
        "split of the grid into n wedges around the mean start position (start positions and "
        "grid size only, as the follower gets)",
        "random_waypoints": "k cells per map uniform over all H x W cells, independent of the map",
        "training": {
            f"{m}-n{n}": {k: v for k, v in t.items() if k != "params"}
            for (m, n), t in run.trained.items()
        },
        "ga": {str(n): s.to_dict() for n, s in run.ga_stages.items()},
        "ga_waypoints_only": {str(n): s.to_dict() for n, s in run.ga_stages_waypoints_only.items()},
        "ga_waypoints_fitness": "rollouts of the follower that stops after its last waypoint (the"
        " ga row's W* comes from rollouts of the follower that goes on as greedy frontier); chosen"
        " on validation maps, studies/results/ga_fitness.json",
        "policies": run.policies,
        "piece_wall_time_s": run.timings,  # reused pieces: the time they took when computed
        "pieces_reused": run.reused,
        "piece_commits": run.commits,  # the commit each piece was computed at
        "study_time_s": sum(run.timings.values()),
        "resumed": resume,
        "ci": "95%; learned rows (ga and the Q-learning rows): Student t over seeds (df = S - 1);"
        " the others: bootstrap over maps",
        "q_policy": "greedy (epsilon 0), invalid moves masked",
        "paper_table1": {
            "coverage_T100_range_over_n_1_to_5": {m: list(v) for m, v in PAPER_TABLE1.items()},
            "figures_3_4_coverage": PAPER_FIGURES_3_4,
            "note": "the paper's numbers (ranges over n = 1..5; Figures 3/4: random vs GA"
            " waypoints with the DRL stage), not ours",
        },
        "jaxgen_version": jaxgen_version,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
    }


def _describe(name: str, n: int, value: Any, seconds: float) -> str:
    if isinstance(value, EvalResult):
        s = value.summary["T100"]
        return (
            f"n={n} {name}: coverage@T100 {s.coverage_mean:.1f}% [{s.coverage_ci[0]:.1f},"
            f" {s.coverage_ci[1]:.1f}] ({seconds:.1f} s)"
        )
    if isinstance(value, dict) and value and all(isinstance(r, EvalResult) for r in value.values()):
        text = ", ".join(
            f"{m} {r.summary['T100'].coverage_mean:.1f}%"
            for m, r in value.items()
            if m != "lower_bound"
        )
        return f"n={n} {name}: {text} ({seconds:.1f} s)"
    if isinstance(value, GAStage):
        return f"n={n} GA: best training fitness {value.best_fitness.mean():.3f} ({seconds:.1f} s)"
    if isinstance(value, dict) and "env_steps" in value:
        return (
            f"n={n} {name}: {value['env_steps']} env steps/seed,"
            f" {value['env_steps_per_s']:.0f} env-steps/s ({seconds:.1f} s)"
        )
    return f"n={n} {name} ({seconds:.1f} s)"
