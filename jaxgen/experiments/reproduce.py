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

from jaxgen._checks import check_choice, check_int
from jaxgen._io import atomic_write_text, git_provenance, json_safe, load_tree, save_tree
from jaxgen._signals import Interrupted
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.dqn import DQNConfig, run_training, save_policy
from jaxgen.env import canonical_observation, observation_parts
from jaxgen.evaluate import (
    BUDGETS,
    DEFAULT_HELDOUT,
    BudgetSummary,
    EpisodeMetrics,
    EvalResult,
    PairedComparison,
    paired_comparison,
    result_rows,
)
from jaxgen.experiments import methods
from jaxgen.experiments.family import (
    MapFamily,
    controllers,
    follower,
    ga_horizon,
    rollout_fitness,
    waypoints_for,
)
from jaxgen.experiments.hybrid import WAYPOINT_PROTOCOL, GAStage, run_ga_stage, run_hybrid
from jaxgen.experiments.progress import PieceProgress
from jaxgen.ga import GAConfig, GAHistory
from jaxgen.keys import STREAMS, eval_key


@dataclasses.dataclass(frozen=True)
class LearnedMethod:
    """A Q-learning row of the study.

    Attributes:
      name: the row's code name.
      waypoints: trained and evaluated with each seed's GA W* (GA+...) or with none.
      observation: ``"paper"`` (``ReproduceConfig.observation``, the paper's grid state),
        ``"variant"`` (``ReproduceConfig.variant_observation``, the project's best, chosen on
        validation maps) or a fixed observation name.
      double: the Double DQN target (the paper's) or plain DQN (an ablation).
    """

    name: str
    waypoints: bool
    observation: str = "paper"
    double: bool = True


# The paper's rows (its grid state) and ours (the hybrid with the best observation), then the
# ablations of ``--ablations``: DDQN-only with our observation, plain DQN vs Double DQN on the
# paper's state, and the egocentric window.
Q_METHODS = {
    m.name: m
    for m in (
        LearnedMethod("ddqn", False),
        LearnedMethod("ga_ddqn", True),
        LearnedMethod("ddqn+", False, "variant"),
        LearnedMethod("ga_ddqn+", True, "variant"),
        LearnedMethod("dqn", False, double=False),
        LearnedMethod("ga_dqn", True, double=False),
        LearnedMethod("ddqn_window", False, "window"),
        LearnedMethod("ga_ddqn_window", True, "window"),
    )
}
ABLATIONS = ("ddqn+", "dqn", "ga_dqn", "ddqn_window", "ga_ddqn_window")
METHODS = (
    "random_walk", "random_waypoints", "ga", "ddqn", "ga_ddqn", "ga_ddqn+", "greedy",
    "greedy_split", "lower_bound",
)  # fmt: skip
LEARNED = ("ga", *Q_METHODS)  # rows with an interval over training seeds
CLASSICAL = ("greedy", "greedy_split")  # the tight-protocol claims are made against the stronger
# Paired differences a - b that results.json and table1.md report at every n (and budget).
COMPARISONS = (
    ("ga_ddqn", "ddqn"), ("ga_ddqn", "ga"), ("ga_ddqn", "greedy"), ("ga_ddqn", "greedy_split"),
    ("ga_ddqn+", "ga_ddqn"), ("ga_ddqn+", "ga"), ("ga_ddqn+", "greedy"),
    ("ga_ddqn+", "greedy_split"), ("ga", "greedy"), ("greedy_split", "greedy"),
)  # fmt: skip
ABLATION_COMPARISONS = (
    ("ga_ddqn+", "ddqn+"), ("ddqn+", "ddqn"), ("ddqn", "dqn"), ("ga_ddqn", "ga_dqn"),
    ("ddqn", "ddqn_window"), ("ddqn+", "ddqn_window"), ("ga_ddqn", "ga_ddqn_window"),
    ("ga_ddqn_window", "ddqn_window"),
)  # fmt: skip
COMPARE_BUDGETS = ("T100", "tight")
RESULTS_SCHEMA = "jaxgen-reproduce-v2"
# The paper's Table 1 (10x10, coverage % at T = 100): ranges over n = 1..5 as the brief gives
# them.
PAPER_TABLE1 = {"ga": (63.0, 72.0), "ddqn": (72.0, 83.0), "ga_ddqn": (86.3, 94.5)}
# The paper's per-n GA+DDQN values (n = 1..5), as issue 12 quotes them; the target of the
# paper-state ga_ddqn row.
PAPER_GA_DDQN = {1: 86.3, 2: 89.4, 3: 88.6, 4: 92.1, 5: 94.5}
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
TRAIN_ENV_STEPS_EXPONENT = 0.35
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


# The paper rows' encoder and update rate, chosen on validation maps (studies/paper_encoders.py):
# the multiscale egocentric maps (490 inputs instead of the centred map's 2527) with one
# update per 256 env steps (train_every 1) instead of per 512.
PAPER_DQN = (("encoder", "multiscale"), ("train_every", 1))


def _ga_default() -> GAConfig:
    return GAConfig(population_size=16, generations=10, num_maps=4, rollout_steps=100)


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """What ``jaxgen reproduce`` runs (defaults: the protocol's full study).

    Attributes:
      num_agents: agent counts n.
      seeds: training seeds of every learned method (5 in the protocol).
      num_maps: held-out maps (the first N of the protocol's held-out stream).
      knowledge: "private" (the paper's) or "shared".
      height, width, density, family: the map family (default: the paper family).
      budgets: budget names (must include T100).
      ga: Stage 1 settings; ``num_waypoints`` becomes k(n) and ``rollout_steps`` the GA horizon.
      dqn: Stage 2 settings; ``total_env_steps`` becomes ``train_env_steps(n)``.
      observation: what the paper's rows (``ddqn``, ``ga_ddqn``, the ablations on the paper's
        state) feed the Q-network: ``"grid"``, the paper's state (the agent's whole knowledge
        map). Kept as an option for experiments; Table 1 uses the default.
      variant_observation: the observation of our row ``ga_ddqn+`` (and the ablation
        ``ddqn+``), chosen on validation maps (``studies/observation_choice.py``).
      variant_dqn: ``DQNConfig`` fields that our rows (``ga_ddqn+``, ``ddqn+``) set on top of
        ``dqn`` (a mapping, kept as sorted (field, value) pairs), chosen on validation maps
        (``studies/dqn_variants.py``); the paper's rows keep ``dqn`` as it is. Not
        ``total_env_steps``, ``observation`` or ``double``, which every row sets itself.
        Chosen with ``variant_observation`` ``hints+target`` first: ``planner_bias`` 1 (the
        action choice is Q - 1 x the per-move cost towards greedy's target cell;
        ``jaxgen.dqn.network.action_scores``). On validation maps (DDQN-only, 3 seeds,
        paired; ``studies/results/dqn_variants_plus.json``, ``ablation_plus.md``) it is above
        ``hints`` alone by +5.17 / +1.93 / +1.31 points at n = 1 / 2 / 3 (intervals above 0)
        and +0.80 / +0.24 (n.s.) at n = 4 / 5; twice the updates per env step on top of it
        (``train_every`` 1) changed nothing (-0.23 to +0.02, n.s.), so it is not kept.
        ``unstick_prob`` 1 (the evaluated policy takes a random allowed move whenever it is
        blocked or shuttling next to another agent; ``jaxgen.dqn.q_policy``), same protocol,
        the same trained parameters evaluated both ways (``bench/results/
        dqn_variants_unstick.json``, ``ablation_unstick.md``): +1.02 / +0.87 / +0.47 (n.s.) /
        +0.22 at n = 2..5, nothing at n = 1 (one agent is never blocked by a known cell);
        0.5, the greedy planners' value, gave +0.98 / +0.76 / +0.35 / +0.18.
        ``variant_observation`` ``hints+split`` (before: ``hints+target``, the configuration of
        ``bench/results/reproduce_plus/``): the
        same bias 1 and unstick rule, towards greedy_split's target instead of greedy's (each
        agent first finishes its own part of the split). On validation maps (3 seeds, paired;
        ``studies/results/dqn_variants_split.json``): at T = 100 -0.03 / -0.25 / -0.28 / -0.03
        at n = 2..5, all n.s.; on the tight budget +5.40 / +12.96 / +12.14 / +12.91, every
        interval above 0 (n = 1: the split is the whole grid, the same target). The rule it
        was kept by: not worse at T = 100 (no interval below 0) and better on the tight
        budget (every interval above 0). Its observation costs one more BFS per agent and step.
      only: run only these rows (a subset of ``methods``; None: all), and ``lower_bound``
        (the tight budget's reference). The baselines piece is always computed (it is cheap
        and gives the planners' rows), the GA search only when a row needs W*. Comparisons are
        made among the rows that are there.
      ablations: also run ``ABLATIONS`` (plain DQN, the window observation).
      stream: ``"heldout"`` (final numbers) or ``"validation"`` (every choice is made there).
      train_env_steps: env steps per seed at n = 1; n agents get
        ``train_env_steps / n ** 0.35`` (rounded to whole chunks): each env step gives n
        transitions to the shared network, but a larger team needs a policy that also handles
        the other agents (measured: DDQN-only n = 3 needs ~2.8M env steps for 99%, n = 5 ~1M).
      eval_seed: seed of the held-out rollout keys (shared by all methods at one n).
    """

    num_agents: tuple[int, ...] = (1, 2, 3, 4, 5)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    num_maps: int = 1000
    knowledge: str = "private"
    height: int = DEFAULT_HELDOUT["height"]
    width: int = DEFAULT_HELDOUT["width"]
    density: float = DEFAULT_HELDOUT["density"]
    family: str = DEFAULT_HELDOUT["family"]
    budgets: tuple[str, ...] = BUDGETS
    ga: GAConfig = dataclasses.field(default_factory=_ga_default)
    dqn: DQNConfig = dataclasses.field(default_factory=DQNConfig)
    train_env_steps: int = 3_000_000
    eval_seed: int = 0
    observation: str = "grid"
    variant_observation: str = "hints+split"
    variant_dqn: Any = (("planner_bias", 1.0), ("unstick_prob", 1.0))
    paper_dqn: Any = PAPER_DQN
    only: tuple[str, ...] | None = None
    ablations: bool = False
    stream: str = "heldout"

    def __post_init__(self) -> None:
        agents = tuple(self.num_agents)
        if not agents or any(
            isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 for n in agents
        ):
            raise ValueError(f"num_agents must be integers >= 1, got {self.num_agents!r}")
        if len(set(agents)) != len(agents):
            raise ValueError(f"num_agents must be distinct, got {self.num_agents!r}")
        cells = self.height * self.width
        if max(agents) > cells // 2:
            raise ValueError(
                f"num_agents={max(agents)} is too many for a {self.height}x{self.width} grid"
                f" (at most {cells // 2}, half its cells)"
            )
        seeds = tuple(self.seeds)
        if (
            not seeds
            or len(set(seeds)) != len(seeds)
            or any(
                isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in seeds
            )
        ):
            raise ValueError(f"seeds must be distinct integers >= 0, got {self.seeds!r}")
        for name in ("num_maps", "train_env_steps"):
            check_int(name, getattr(self, name), low=1)
        if self.knowledge not in ("private", "shared"):
            raise ValueError(f"knowledge must be 'private' or 'shared', got {self.knowledge!r}")
        if "T100" not in self.budgets or any(b not in BUDGETS for b in self.budgets):
            raise ValueError(
                f"budgets must be among {BUDGETS} and include 'T100', got {self.budgets}"
            )
        if not isinstance(self.ga, GAConfig) or self.ga.fitness != "rollout":
            raise ValueError("ga must be a GAConfig with fitness='rollout'")
        if not isinstance(self.dqn, DQNConfig):
            raise ValueError(f"dqn must be a DQNConfig, got {type(self.dqn).__name__}")
        for name in ("observation", "variant_observation"):
            object.__setattr__(self, name, canonical_observation(getattr(self, name)))
        check_choice("stream", self.stream, STREAMS)
        if not isinstance(self.ablations, bool):
            raise ValueError(f"ablations must be True or False, got {self.ablations!r}")
        object.__setattr__(self, "num_agents", tuple(int(n) for n in agents))
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        object.__setattr__(self, "budgets", tuple(self.budgets))
        object.__setattr__(self, "variant_dqn", _variant_pairs(self.variant_dqn))
        object.__setattr__(self, "paper_dqn", _variant_pairs(self.paper_dqn, "paper_dqn"))
        if self.only is not None:
            every = self._all_methods
            only = tuple(self.only)
            bad = [m for m in only if m not in every]
            if not only or bad:
                raise ValueError(
                    f"only must name rows among {', '.join(every)}, got {list(only)!r}"
                    + (" (ablation rows need ablations=True)" if set(bad) & set(ABLATIONS) else "")
                )
            object.__setattr__(self, "only", only)
        for n in self.num_agents:
            for method in self.q_methods:  # a budget too small for one chunk fails here
                self.dqn_config(n, method)

    @property
    def map_family(self) -> MapFamily:
        """The study's maps (family, H, W, density)."""
        return MapFamily(self.family, self.height, self.width, self.density)

    @property
    def _all_methods(self) -> tuple[str, ...]:
        if not self.ablations:
            return METHODS
        cut = METHODS.index("greedy")
        return METHODS[:cut] + ABLATIONS + METHODS[cut:]

    @property
    def methods(self) -> tuple[str, ...]:
        """The rows of this run: ``METHODS``, with ``ABLATIONS`` before the planners, or the
        ones of ``only`` in that order."""
        if self.only is None:
            return self._all_methods
        return tuple(m for m in self._all_methods if m in self.only or m == "lower_bound")

    @property
    def has_classical(self) -> bool:
        """Whether both classical planners are rows (``only`` may leave one out): the
        comparisons against the stronger of them need both."""
        return all(m in self.methods for m in CLASSICAL)

    @property
    def needs_ga(self) -> bool:
        """Whether a row of this run needs the GA's W* (GA-only or a row with waypoints)."""
        return "ga" in self.methods or any(Q_METHODS[m].waypoints for m in self.q_methods)

    @property
    def q_methods(self) -> tuple[str, ...]:
        """The Q-learning rows of this run, in row order."""
        return tuple(m for m in self.methods if m in Q_METHODS)

    def observation_of(self, method: str) -> str | None:
        """What ``method``'s Q-network reads (None for rows without one)."""
        if method not in Q_METHODS:
            return None
        spec = Q_METHODS[method].observation
        if spec == "paper":
            return self.observation
        return self.variant_observation if spec == "variant" else spec

    def encoder_of(self, method: str) -> str | None:
        """How ``method``'s Q-network encodes the paper's ``grid`` state (None for rows whose
        network does not read it, or that have none)."""
        observation = self.observation_of(method)
        if observation is None or "grid" not in observation_parts(observation):
            return None
        return self.dqn_config(self.num_agents[0], method).encoder

    def variant_fields(self, observation: str | None = None) -> dict[str, Any]:
        """Our rows' ``DQNConfig`` fields, ``observation`` and ``variant_dqn``, for a run that
        may name another observation: with one other than ``variant_observation`` the planner
        bias is dropped (it reads the variant observation's features). What ``jaxgen train``
        defaults to, and ``jaxgen reproduce --variant-observation`` starts from."""
        fields = {"observation": self.variant_observation, **dict(self.variant_dqn)}
        if observation is not None and canonical_observation(observation) != fields["observation"]:
            fields["observation"] = canonical_observation(observation)
            fields.pop("planner_bias", None)
        return fields

    def dqn_config(self, num_agents: int, method: str = "ddqn") -> DQNConfig:
        """Stage 2 config of a Q-learning row for n agents (``total_env_steps`` scaled, whole
        chunks; its observation and target; our rows also ``variant_dqn``)."""
        config = self.dqn
        if Q_METHODS[method].observation == "variant" and self.variant_dqn:
            config = dataclasses.replace(config, **dict(self.variant_dqn))
        if Q_METHODS[method].observation == "paper" and self.paper_dqn:
            config = dataclasses.replace(config, **dict(self.paper_dqn))
        config = config.with_env_steps(self.train_env_steps / num_agents**TRAIN_ENV_STEPS_EXPONENT)
        return dataclasses.replace(
            config, observation=self.observation_of(method), double=Q_METHODS[method].double
        )

    def ga_config(self, num_agents: int) -> GAConfig:
        """Stage 1 config for n agents (k(n), the GA horizon)."""
        k = waypoints_for(num_agents, self.height, self.width)
        horizon = ga_horizon(
            num_agents, self.height, self.width, self.density, self.ga.rollout_steps
        )
        return self.ga.replace(num_waypoints=k, rollout_steps=horizon)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["ga"] = dataclasses.asdict(self.ga)
        out["dqn"] = self.dqn.to_dict()
        out["num_agents"] = list(self.num_agents)
        out["seeds"] = list(self.seeds)
        out["budgets"] = list(self.budgets)
        out["variant_dqn"] = dict(self.variant_dqn)
        out["paper_dqn"] = dict(self.paper_dqn)
        out["only"] = None if self.only is None else list(self.only)
        return out


# Set by each row itself (its budget, observation and target), so not by ``variant_dqn``.
_ROW_FIELDS = ("total_env_steps", "observation", "double")


def _variant_pairs(value: Any, name: str = "variant_dqn") -> tuple[tuple[str, Any], ...]:
    """``variant_dqn`` (or ``paper_dqn``, ``name``) as sorted (field, value) pairs (hashable, one
    order in results.json); raises ValueError naming a field that is not a ``DQNConfig`` field
    or is set per row."""
    items = value.items() if isinstance(value, dict) else value
    try:
        pairs = dict(items)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a mapping of DQNConfig fields, got {value!r}") from None
    fields = {f.name for f in dataclasses.fields(DQNConfig)} - set(_ROW_FIELDS)
    bad = sorted(k for k in pairs if k not in fields)
    if bad:
        raise ValueError(
            f"{name}: {', '.join(map(repr, bad))} is not a DQNConfig field that a row may"
            f" set (not {', '.join(_ROW_FIELDS)})"
        )
    defaults = {f.name: f.default for f in dataclasses.fields(DQNConfig)}
    for key, v in pairs.items():  # 1 for a float field is 1.0 (one spelling in results.json)
        if isinstance(defaults[key], float) and isinstance(v, int) and not isinstance(v, bool):
            pairs[key] = float(v)
    return tuple(sorted(pairs.items()))


def quick_config(**overrides: Any) -> ReproduceConfig:
    """The ``--quick`` study: n = 1, 3, 5, 2 seeds, 100 maps, a small GA, short training.

    A first look in a few minutes; its learned methods are far from converged (see the full run).
    """
    settings: dict[str, Any] = dict(
        num_agents=(1, 3, 5),
        seeds=(0, 1),
        num_maps=100,
        ga=GAConfig(population_size=8, generations=4, num_maps=2, rollout_steps=100),
        dqn=DQNConfig(chunk_iterations=100, learning_starts=5_000, epsilon_decay_steps=100_000),
        train_env_steps=600_000,
    )
    settings.update(overrides)
    return ReproduceConfig(**settings)


# ------------------------------------------------------------------------------------ pieces


# The only types a stored piece may rebuild (``jaxgen._io.load_tree`` builds nothing else).
PART_CLASSES = {
    cls.__qualname__: cls for cls in (EvalResult, BudgetSummary, EpisodeMetrics, GAStage, GAHistory)
}


class _Parts:
    """One ``.npz`` per finished piece in ``out/parts`` (``jaxgen._io.save_tree``: arrays plus a
    JSON structure, written atomically), for ``--resume``. Never a pickle: resuming a results
    folder received from someone else must not run code. ``*.pkl`` pieces of older versions are
    not read (those pieces are recomputed)."""

    def __init__(self, out: Path):
        self.dir = out / "parts"
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, name: str) -> Path:
        return self.dir / f"{name}.npz"

    def get(self, name: str) -> Any:
        path = self.path(name)
        if not path.exists():
            return None
        return load_tree(path, PART_CLASSES)

    def put(self, name: str, value: Any) -> Any:
        save_tree(self.path(name), value)
        return value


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
        if config_path.read_text() != config_json:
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
        self.parts = _Parts(out)
        self.bar: PieceProgress | None = None
        self.results: dict[tuple[str, int], EvalResult] = {}
        self.ga_stages: dict[int, GAStage] = {}
        self.trained: dict[tuple[str, int], Any] = {}
        self.policies: list[dict[str, Any]] = []
        # Seconds per piece, kept in parts/ so that a resumed run still reports what each
        # reused piece took when it was computed.
        self.timings_path = out / "parts" / "timings.json"
        exists = resume and self.timings_path.exists()
        self.saved_timings = json.loads(self.timings_path.read_text()) if exists else {}
        self.timings: dict[str, float] = {}
        self.reused: list[str] = []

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
            text = _describe(name, n, value, self.timings[tag])
        else:
            self.timings[tag] = float(self.saved_timings.get(tag, 0.0))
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
        ev = methods.Evaluation(
            self.maps, self.sha256, family.params, n, config.knowledge, config.eval_seed,
            config.budgets,
            {"study": "reproduce", "family": config.family, "density": config.density},
        )  # fmt: skip
        for method, result in self.piece("baselines", n, lambda: _baselines(ev)).items():
            self.results[method, n] = result
        ga_config = config.ga_config(n)
        env_wp, _ = follower(config.height, config.width, n, ga_config.num_waypoints,
                             config.knowledge)  # fmt: skip
        fitness_fn, stage = None, None
        if config.needs_ga:
            # Each seed's GA scores its plans on that seed's own training maps.
            fitness_fn = rollout_fitness(env_wp, ga_config, config.seeds[0], family)
            seed_maps = family.seed_training_maps(config.seeds, ga_config.num_maps)
            stage = self.piece("ga_search", n, lambda: run_ga_stage(
                fitness_fn, ga_config, config.seeds, n, seed_maps=seed_maps))  # fmt: skip
            self.ga_stages[n] = stage
        if "ga" in config.methods:
            self.results["ga", n] = self.piece(
                "ga", n, lambda: methods.ga(ev, stage.best, config.seeds)
            )
        env, _, _ = controllers(config.height, config.width, n, config.knowledge)
        for method in config.q_methods:
            spec = Q_METHODS[method]
            env_m = env_wp if spec.waypoints else env
            ckpt = self.out / "parts" / f"ckpt-{method}-n{n}"
            train = functools.partial(self.train, method, env_m, n, ckpt, fitness_fn, stage)
            training = self.piece(f"train_{method}", n, train)
            if not keep_checkpoints:  # the stored piece holds the trained parameters
                shutil.rmtree(ckpt, ignore_errors=True)
            self.trained[method, n] = training
            self.policies += self.write_policies(method, env_m, n, training["params"], stage)
            evaluate = functools.partial(
                methods.learned, ev, method, env_m, config.dqn_config(n, method),
                training["params"], config.seeds, stage.best if spec.waypoints else None,
                train_env_steps_per_seed=training["env_steps"], train_run_s=training["run_s"],
                observation=config.observation_of(method), double_q=spec.double,
            )  # fmt: skip
            self.results[method, n] = self.piece(method, n, evaluate)

    def write_policies(self, method, env, n, params, stage) -> list[dict[str, Any]]:
        """One policy file per seed (``jaxgen.dqn.save_policy``: the format ``jaxgen evaluate
        --policy`` and ``jaxgen render --policy`` read), with the seed's W* for GA rows, into
        ``out/policies/<method>-n<n>-seed<s>.msgpack``. Rewritten on resume (cheap)."""
        config = self.config
        spec = Q_METHODS[method]
        entries = []
        for i, seed in enumerate(config.seeds):
            one = jax.tree.map(lambda x, i=i: np.asarray(x)[i], params)
            extra: dict[str, Any] = {"method": method, "study": "reproduce",
                                     "observation": config.observation_of(method)}  # fmt: skip
            if spec.waypoints:
                extra["waypoints"] = np.asarray(stage.best[i]).tolist()
            name = f"{method}-n{n}-seed{seed}.msgpack"
            save_policy(self.out / "policies" / name, one, config.dqn_config(n, method), env,
                        seed, extra)  # fmt: skip
            entries.append({"method": method, "num_agents": n, "seed": int(seed),
                            "file": f"policies/{name}", "waypoints": spec.waypoints})  # fmt: skip
        return entries

    def train(self, method, env, n, ckpt, fitness_fn, stage) -> dict[str, Any]:
        """Trains a Q-learning row (``Q_METHODS``: no waypoints, or each seed's W*) for every
        seed."""
        config, t0 = self.config, time.perf_counter()
        options = dict(
            env_params=config.map_family.params, checkpoint_dir=ckpt, resume=True,
            progress=self.progress, mesh=self.mesh, should_stop=self.should_stop,
            checkpoint_interval_s=60.0,
        )  # fmt: skip
        dqn_config = config.dqn_config(n, method)
        if not Q_METHODS[method].waypoints:
            tr = run_training(env, dqn_config, config.seeds, tag={"method": method}, **options)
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
        "knowledge": config.knowledge,
        "waypoint_protocol": WAYPOINT_PROTOCOL,
        "num_waypoints": {str(n): waypoints_for(n, config.height, config.width) for n in agents},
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
        "policies": run.policies,
        "piece_wall_time_s": run.timings,  # reused pieces: the time they took when computed
        "pieces_reused": run.reused,
        "study_time_s": sum(run.timings.values()),
        "resumed": resume,
        "ci": "95%; learned rows (ga and the Q-learning rows): Student t over seeds (df = S - 1);"
        " the others: bootstrap over maps",
        "q_policy": "greedy (epsilon 0), invalid moves masked",
        "paper_table1": {
            "coverage_T100_range_over_n_1_to_5": {m: list(v) for m, v in PAPER_TABLE1.items()},
            "note": "the paper's numbers (ranges over n = 1..5), not ours",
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
    if isinstance(value, dict) and "random_walk" in value:
        text = ", ".join(
            f"{m} {r.summary['T100'].coverage_mean:.1f}%"
            for m, r in value.items()
            if m != "lower_bound"
        )
        return f"n={n} baselines: {text} ({seconds:.1f} s)"
    if isinstance(value, GAStage):
        return f"n={n} GA: best training fitness {value.best_fitness.mean():.3f} ({seconds:.1f} s)"
    if isinstance(value, dict) and "env_steps" in value:
        return (
            f"n={n} {name}: {value['env_steps']} env steps/seed,"
            f" {value['env_steps_per_s']:.0f} env-steps/s ({seconds:.1f} s)"
        )
    return f"n={n} {name} ({seconds:.1f} s)"
