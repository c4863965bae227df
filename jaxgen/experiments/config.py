"""The study's config tree: ``ReproduceConfig`` (the study) over ``EnvConfig`` (the maps and
what the agents know), ``jaxgen.ga.GAConfig`` (Stage 1) and ``jaxgen.dqn.DQNConfig`` (Stage 2),
with the presets ``full`` (the protocol's study, the default), ``quick`` (``scripts/reproduce``)
and ``tiny`` (a smoke run of a minute or two).

All nodes are frozen dataclasses that validate themselves; ``jaxgen.config`` gives the tree its
one override syntax (``--set dqn.lr=3e-4 ga.population_size=32 env.knowledge=shared``) and its
dict form: every ``results.json`` records ``meta.config`` and ``ReproduceConfig.from_dict``
rebuilds the same config from it (``jaxgen reproduce --config results.json``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxgen import config as config_tree
from jaxgen._checks import check_choice, check_int
from jaxgen.dqn import DQNConfig
from jaxgen.env import canonical_observation, observation_parts
from jaxgen.env.movers import MOVER_RULES, check_mover_count
from jaxgen.evaluate import BUDGETS, DEFAULT_HELDOUT
from jaxgen.experiments.family import MapFamily, ga_horizon, waypoints_for
from jaxgen.ga import GAConfig
from jaxgen.keys import STREAMS

KNOWLEDGE = ("private", "shared")


def check_seeds(seeds: Any) -> tuple[int, ...]:
    """``seeds`` as a tuple of ints; ValueError unless they are distinct integers >= 0."""
    items = tuple(seeds)
    if (
        not items
        or len(set(items)) != len(items)
        or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in items)
    ):
        raise ValueError(f"seeds must be distinct integers >= 0, got {seeds!r}")
    return tuple(int(s) for s in items)


class _Tree:
    """``to_dict`` / ``from_dict`` of a config tree (``jaxgen.config``) for its dataclasses."""

    def to_dict(self) -> dict[str, Any]:
        """The whole tree as JSON types (``jaxgen.config.to_dict``; ``from_dict`` reads it)."""
        return config_tree.to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        """The tree ``to_dict`` wrote (a ``dqn`` node through ``DQNConfig.from_dict``, which
        also reads older policy files' fields)."""
        data = dict(data)
        if isinstance(data.get("dqn"), Mapping):
            data["dqn"] = DQNConfig.from_dict(data["dqn"])
        return config_tree.from_dict(cls, data)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The study's environment: the map family and what the agents know.

    Attributes:
      family, height, width, density: the map family (default: the protocol's paper family,
        random obstacles on 10 x 10 at density 0.2; ``jaxgen.experiments.MapFamily``).
      knowledge: ``"private"`` (the paper's: each agent remembers what it saw) or ``"shared"``
        (the team shares one knowledge map).
      moving_obstacles, mover_rule: k moving obstacles and their rule (``"random"`` walk or
        ``"patrol"``; ``GridCoverage``); 0 (default): the paper's static env.
    """

    family: str = DEFAULT_HELDOUT["family"]
    height: int = DEFAULT_HELDOUT["height"]
    width: int = DEFAULT_HELDOUT["width"]
    density: float = DEFAULT_HELDOUT["density"]
    knowledge: str = "private"
    moving_obstacles: int = 0
    mover_rule: str = "random"

    def __post_init__(self) -> None:
        family = self.map_family  # validates family, height, width, density
        object.__setattr__(self, "height", family.height)
        object.__setattr__(self, "width", family.width)
        object.__setattr__(self, "density", family.density)
        if self.knowledge not in KNOWLEDGE:
            raise ValueError(f"knowledge must be 'private' or 'shared', got {self.knowledge!r}")
        check_mover_count(self.moving_obstacles, self.height * self.width, 1)
        if self.mover_rule not in MOVER_RULES:
            raise ValueError(f"mover_rule must be one of {MOVER_RULES}, got {self.mover_rule!r}")

    @property
    def movers(self) -> tuple[int, str]:
        """(count, rule): the ``movers`` argument of ``controllers`` / ``follower``."""
        return (self.moving_obstacles, self.mover_rule)

    @property
    def map_family(self) -> MapFamily:
        """The maps (family, H, W, density)."""
        return MapFamily(self.family, self.height, self.width, self.density)


@dataclasses.dataclass(frozen=True)
class LearnedMethod:
    """A Q-learning row of the study.

    Attributes:
      name: the row's code name.
      waypoints: trained and evaluated with each seed's waypoint configuration (GA+...) or
        with none.
      waypoint_source: where that configuration comes from: ``"ga"``, each seed's W* (Stage 1);
        ``"random"``, k cells uniform over all H x W cells drawn from the seed's key
        (``random_waypoints_ddqn``: the GA stage's ablation, the paper's Figure 3 beside its
        Figure 4).
      observation: ``"paper"`` (``ReproduceConfig.observation``, the paper's grid state),
        ``"variant"`` (``ReproduceConfig.variant_observation``, the project's best, chosen on
        validation maps) or a fixed observation name.
      double: the Double DQN target (the paper's) or plain DQN (an ablation).
    """

    name: str
    waypoints: bool
    observation: str = "paper"
    double: bool = True
    waypoint_source: str = "ga"

    def __post_init__(self) -> None:
        check_choice("waypoint_source", self.waypoint_source, ("ga", "random"))

    @property
    def needs_ga(self) -> bool:
        """Whether the row is trained with each seed's GA W*."""
        return self.waypoints and self.waypoint_source == "ga"


# The paper's rows (its grid state) and ours (the hybrid with the best observation), then the
# ablations of ``--ablations``: DDQN-only with our observation, plain DQN vs Double DQN on the
# paper's state, the egocentric window, and random waypoints instead of W* (the paper's Figures
# 3 and 4: random vs GA waypoints, each with the DRL stage).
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
        LearnedMethod("random_waypoints_ddqn", True, waypoint_source="random"),
    )
}
ABLATIONS = ("ddqn+", "dqn", "ga_dqn", "ddqn_window", "ga_ddqn_window", "random_waypoints_ddqn")
METHODS = (
    "random_walk", "random_waypoints_only", "random_waypoints", "ga_waypoints", "ga", "ddqn",
    "ga_ddqn", "ga_ddqn+", "greedy", "greedy_split", "lower_bound",
)  # fmt: skip
# The paper's GA column and its random reference: the follower stops after its last waypoint
# (``ga`` and ``random_waypoints`` go on as greedy frontier: our variants).
WAYPOINTS_ONLY = ("random_waypoints_only", "ga_waypoints")
LEARNED = ("ga_waypoints", "ga", *Q_METHODS)  # rows with an interval over training seeds
CLASSICAL = ("greedy", "greedy_split")  # the tight-protocol claims are made against the stronger

TRAIN_ENV_STEPS_EXPONENT = 0.35

# The paper rows' encoder and update rate, chosen on validation maps (studies/paper_encoders.py):
# the multiscale egocentric maps (490 inputs instead of the centred map's 2527) with one
# update per 256 env steps (train_every 1) instead of per 512.
PAPER_DQN = (("encoder", "multiscale"), ("train_every", 1))


def _ga_default() -> GAConfig:
    return GAConfig(population_size=16, generations=10, num_maps=4, rollout_steps=100)


@dataclasses.dataclass(frozen=True)
class ReproduceConfig(_Tree):
    """What ``jaxgen reproduce`` runs (defaults: the protocol's full study).

    Attributes:
      num_agents: agent counts n.
      seeds: training seeds of every learned method (5 in the protocol).
      num_maps: held-out maps (the first N of the protocol's held-out stream).
      env: the maps and what the agents know (``EnvConfig``; default: the paper family, private
        knowledge).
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
        the same trained parameters evaluated both ways (``studies/results/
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
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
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

    # Mapping fields of DQNConfig fields (``jaxgen.config``: ``variant_dqn.planner_bias=1``).
    CONFIG_MAPPINGS = {"variant_dqn": DQNConfig, "paper_dqn": DQNConfig}

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"env must be an EnvConfig, got {type(self.env).__name__}")
        agents = tuple(self.num_agents)
        if not agents or any(
            isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 for n in agents
        ):
            raise ValueError(f"num_agents must be integers >= 1, got {self.num_agents!r}")
        if len(set(agents)) != len(agents):
            raise ValueError(f"num_agents must be distinct, got {self.num_agents!r}")
        cells = self.env.height * self.env.width
        if max(agents) > cells // 2:
            raise ValueError(
                f"num_agents={max(agents)} is too many for a {self.env.height}x{self.env.width} grid"
                f" (at most {cells // 2}, half its cells)"
            )
        seeds = check_seeds(self.seeds)
        for name in ("num_maps", "train_env_steps"):
            check_int(name, getattr(self, name), low=1)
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
        object.__setattr__(self, "seeds", seeds)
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
        return self.env.map_family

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
        return "ga" in self.methods or any(Q_METHODS[m].needs_ga for m in self.q_methods)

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
        env = self.env
        k = waypoints_for(num_agents, env.height, env.width)
        horizon = ga_horizon(num_agents, env.height, env.width, env.density, self.ga.rollout_steps)
        return self.ga.replace(num_waypoints=k, rollout_steps=horizon)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReproduceConfig:
        """The config a ``results.json`` records (``meta.config``), also from before the ``env``
        node (the map family and knowledge were top-level fields then)."""
        data = dict(data)
        legacy = {k: data.pop(k) for k in ("family", "height", "width", "density", "knowledge")
                  if k in data}  # fmt: skip
        if legacy:
            data["env"] = {**legacy, **dict(data.get("env", {}))}
        return super().from_dict(data)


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


def tiny_config(**overrides: Any) -> ReproduceConfig:
    """The ``tiny`` preset: the full study's settings at n = 1 with 2 seeds, 8 maps, a 4 x 1 GA on
    2 maps, B = 8 envs and 18k env steps per seed: every row in a few minutes (a smoke run, far
    from trained; the end-to-end tests run it)."""
    settings: dict[str, Any] = dict(
        num_agents=(1,),
        seeds=(0, 1),
        num_maps=8,
        ga=_ga_default().replace(population_size=4, generations=1, num_maps=2),
        dqn=DQNConfig(num_envs=8, pool_size=8),
        train_env_steps=18_000,
    )
    settings.update(overrides)
    return ReproduceConfig(**settings)


@dataclasses.dataclass(frozen=True)
class GARunConfig(_Tree):
    """What ``jaxgen ga`` runs: Stage 1 alone, S seeds vmapped, each on its own training maps.

    Attributes:
      num_agents: n.
      seeds: GA seeds.
      env: the maps and what the agents know.
      ga: the GA; ``num_waypoints`` becomes k(n) and ``rollout_steps`` the GA horizon of n
        (``ga_config``), as in the study.
    """

    num_agents: int = 1
    seeds: tuple[int, ...] = (0,)
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    ga: GAConfig = dataclasses.field(
        default_factory=lambda: GAConfig(
            population_size=32, generations=20, num_maps=8, rollout_steps=100
        )
    )

    def __post_init__(self) -> None:
        check_int("num_agents", self.num_agents, low=1)
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        if not isinstance(self.ga, GAConfig) or self.ga.fitness != "rollout":
            raise ValueError("ga must be a GAConfig with fitness='rollout'")
        self.ga_config()  # k(n) must fit the grid

    def ga_config(self) -> GAConfig:
        """The GA as it runs: k(n) waypoints, the GA horizon of n."""
        env, n = self.env, self.num_agents
        k = waypoints_for(n, env.height, env.width)
        horizon = ga_horizon(n, env.height, env.width, env.density, self.ga.rollout_steps)
        return self.ga.replace(num_waypoints=k, rollout_steps=horizon)


@dataclasses.dataclass(frozen=True)
class EvaluateConfig(_Tree):
    """What ``jaxgen evaluate`` runs: one method, or a policy file, on held-out (or your) maps.

    Attributes:
      num_agents: n (a policy file's own n).
      method: a baseline (``jaxgen.cli.study.EVALUATE_METHODS``) or ``"policy"``.
      seed: the evaluation seed (the rollout keys).
      num_maps: the first M maps (None: 1000 held-out maps, or every map of ``map_file``).
      policy: a policy file (``jaxgen train`` / ``jaxgen reproduce``), or None.
      map_file: a map file to evaluate on instead of the held-out maps, or None.
      env: the maps and what the agents know (a map file sets the grid size).
    """

    num_agents: int = 1
    method: str = "greedy"
    seed: int = 0
    num_maps: int | None = None
    policy: str | None = None
    map_file: str | None = None
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        check_int("num_agents", self.num_agents, low=1)
        check_int("seed", self.seed, low=0)
        if self.num_maps is not None:
            check_int("num_maps", self.num_maps, low=1)


def _train_dqn() -> DQNConfig:
    """``jaxgen train``'s default network and budget: Table 1's ``+`` rows' configuration (their
    observation and ``variant_dqn``), B = 256 envs and a reset pool of as many start states, 1M
    env steps per seed."""
    study = ReproduceConfig()
    return DQNConfig(
        total_env_steps=1_000_000, num_envs=256, pool_size=256, **study.variant_fields()
    )


@dataclasses.dataclass(frozen=True)
class TrainConfig(_Tree):
    """What ``jaxgen train`` runs: the shared Double DQN for n agents, S seeds vmapped.

    Attributes:
      num_agents: n.
      seeds: training seeds.
      waypoints: ``"none"`` (DDQN) or ``"ga"`` (each seed's GA W* first, then GA+DDQN).
      env: the maps and what the agents know.
      ga: Stage 1 with ``waypoints="ga"`` (k(n) waypoints, the GA horizon of n; the study's).
      dqn: the network and its training; ``total_env_steps`` is the budget per seed, rounded
        to the warm-up plus whole chunks when the run starts (``DQNConfig.with_env_steps``).
    """

    num_agents: int = 1
    seeds: tuple[int, ...] = (0,)
    waypoints: str = "none"
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    ga: GAConfig = dataclasses.field(default_factory=_ga_default)
    dqn: DQNConfig = dataclasses.field(default_factory=_train_dqn)

    def __post_init__(self) -> None:
        check_int("num_agents", self.num_agents, low=1)
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        check_choice("waypoints", self.waypoints, ("none", "ga"))
        if not isinstance(self.dqn, DQNConfig):
            raise ValueError(f"dqn must be a DQNConfig, got {type(self.dqn).__name__}")
        self.dqn.with_env_steps(self.dqn.total_env_steps)  # a budget below one chunk fails here


# The presets of ``jaxgen reproduce --preset`` (``full``: the protocol's study).
PRESETS = {"full": ReproduceConfig, "quick": quick_config, "tiny": tiny_config}


def preset(name: str) -> ReproduceConfig:
    """The config of a preset (``PRESETS``); ValueError naming the presets for another name."""
    check_choice("preset", name, tuple(PRESETS))
    return PRESETS[name]()
