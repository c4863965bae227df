"""Configuration of the Double DQN trainer."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from jaxgen._checks import check_int
from jaxgen.env import canonical_observation, constants, observation_parts

# How the paper's state reaches the Q-network's MLP (``jaxgen.dqn.network``).
ENCODERS = ("dense", "multiscale")


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of ``make_train`` (frozen and hashable: it is static under jit).

    Defaults are for the paper family (10x10, density 0.2, T = 100) on a 2-core CPU.

    Re-measured on VALIDATION maps (``studies/observation_choice.py``, 200 validation maps, 3 seeds,
    the study's budget: 3.08M env steps per seed at n = 1, 2.06M at n = 3; greedy policy,
    coverage@T=100 with a Student-t 95% interval; ``studies/results/observation_choice.json``):
    ``observation="hints"`` 92.8% [88.6, 97.1] / 97.8% [97.0, 98.5] (n = 1 / n = 3); the paper's
    state ``grid`` 82.8% [80.1, 85.4] / 95.1% [94.3, 95.9] through the centred network, 40.6% at
    n = 1 as the raw allocentric map (``centre_grid=False``); ``grid+hints`` 88.9% / 94.5%.
    Paired by seed, every alternative is below ``hints`` with an interval that excludes 0, so
    ``hints`` stays the default (and the observation of Table 1's ``ga_ddqn+`` row); ``grid``
    is still rising at the end of its budget.

    Earlier choices, measured on the first 200 maps of the held-out set before the validation
    stream existed and NOT re-measured on validation maps (so they are weaker evidence): the
    egocentric window added to the hints 89% / 97% (vs 93% / 99%); a 16-channel conv torso on
    the window was 6x slower per update on this CPU; gamma 0.9 with a hard target copy every
    1000 updates beat gamma 0.95 / every 250 (86%) and lr 3e-4 (88%); potential-based shaping
    (``shaping``) did not help, so it is off; B = 256 envs learns as well as B = 64 per second
    of training (93.7% vs 93.2% after ~55 s) at twice the env-steps/s.

    Attributes:
      num_envs: B, environments stepped in parallel (each env step adds n agent transitions).
      total_env_steps: environment steps in the whole run, warm-up included, rounded down to
        whole chunks (see ``num_chunks``).
      chunk_iterations: iterations per jitted chunk (progress, checkpoints, metrics granularity);
        one iteration = ``train_every`` env steps of all B envs, then ``updates_per_train`` updates.
      buffer_size: replay capacity in agent transitions (FIFO ring).
      batch_size: transitions per minibatch update.
      learning_starts: env steps before the first update (warm-up with epsilon-greedy acting).
      train_every: iterations between training phases.
      updates_per_train: minibatch updates in each training phase.
      lr: Adam learning rate.
      max_grad_norm: global-norm gradient clipping.
      gamma: discount in [0, 1).
      epsilon_start, epsilon_end: epsilon-greedy schedule end points (start >= end).
      epsilon_decay_steps: env steps of the linear decay.
      target_update_period: updates between hard target copies (``tau`` = 1); unused with
        ``tau`` < 1, where every update takes one Polyak step.
      tau: target update rate in (0, 1].
      huber_delta: Huber loss threshold.
      mask_actions: exclude moves known to be blocked from acting and from the target's argmax.
      hidden: widths of the MLP head.
      conv_channels: channels of the conv torso over each spatial input (empty: MLP only).
      observation: what the Q-network reads (``jaxgen.dqn.network``): ``"grid"`` (the paper's
        state: the agent's whole knowledge map), ``"window"`` (egocentric window), ``"hints"``
        (the 13 shortest-path hint features), ``"target"`` (per move towards greedy's target
        cell) or a sum such as ``"grid+hints"``. The replay
        buffer stores only what it names.
      centre_grid: the network re-centres the knowledge map (observation ``grid``) on the
        agent's own cell before its MLP (``jaxgen.dqn.network``); False feeds the raw
        allocentric map.
      double: the Double DQN target (the paper's: the online network picks the next action,
        the target network values it); False gives the plain DQN target max_a Q_target (an
        ablation).
      pool_size: start states kept for auto-reset (``train_every`` slots are redrawn every
        iteration, i.e. one per env step).
      shaping: weight c of potential-based reward shaping, Phi(s) = -c * (BFS distance from the
        agent to its nearest cell not known to be covered, read from the observation). Adding
        gamma * Phi(s') - Phi(s) to the reward leaves the optimal policy unchanged (Ng et al.,
        1999) and gives a dense signal between new cells. 0 disables it. Reported returns and
        coverage are always the env's own.
      planner_prior: weight k of the greedy-planner prior in the Q-network's output,
        Q = f - k * step (``jaxgen.dqn.network.QNetwork``), where step is the ``target``
        features when ``observation`` has them, otherwise the hints' per-move frontier
        features; needs ``target`` or ``hints`` in ``observation``. 0 (the default) disables it.
      planner_bias: weight k of the same planner cost in the action *choice* only: actions are
        argmax_a Q - k * step when acting, evaluating and selecting the double-Q target's
        action, while Q itself is trained on the plain TD target of that biased policy
        (``jaxgen.dqn.network.action_scores``). Needs ``target`` or ``hints``; 0 (the default)
        disables it.
      unstick_prob: the evaluated policy's unstick rule, the greedy planners' own
        (``jaxgen.dqn.q_policy``): an agent whose last move was blocked, or that is back where
        it was two steps ago while it senses another agent, takes a uniformly random allowed
        move with this probability (agents meeting head on, or shuttling in step around each
        other, otherwise repeat the same greedy moves forever). It reads the agent's own
        position history (the policy state); training's epsilon-greedy acting does not use it.
        0 (the default) disables it.
      encoder: how the paper's state (observation part ``grid``) reaches the MLP
        (``jaxgen.dqn.network``): ``"dense"`` (the centred map flattened, or the raw map with
        ``centre_grid=False``) or ``"multiscale"`` (agent-centred maps at ``num_scales`` scales
        of ``scale_size`` x ``scale_size`` pooled cells: a fixed-size input on any grid).
      scale_size: side of each multiscale stack (odd).
      num_scales: number of multiscale stacks (scale l pools 3**l x 3**l cells).
    """

    num_envs: int = 256
    total_env_steps: int = 1_000_000
    chunk_iterations: int = 500
    buffer_size: int = 100_000
    batch_size: int = 256
    learning_starts: int = 10_000
    train_every: int = 2
    updates_per_train: int = 1
    lr: float = 1e-3
    max_grad_norm: float = 10.0
    gamma: float = 0.9
    epsilon_start: float = 1.0
    epsilon_end: float = 0.02
    epsilon_decay_steps: int = 200_000
    target_update_period: int = 1000
    tau: float = 1.0
    huber_delta: float = 1.0
    mask_actions: bool = True
    hidden: tuple[int, ...] = (128, 64)
    conv_channels: tuple[int, ...] = ()
    pool_size: int = 1024
    shaping: float = 0.0
    observation: str = "hints"
    double: bool = True
    centre_grid: bool = True
    planner_prior: float = 0.0
    planner_bias: float = 0.0
    unstick_prob: float = 0.0
    encoder: str = "dense"
    scale_size: int = 7
    num_scales: int = 2

    def __post_init__(self) -> None:
        """Checks every field and canonicalises ``observation``.

        Raises ValueError for the first bad field, in the order of the checks: the counts, the
        rates and the epsilon schedule, the sizes against each other, then the network and
        observation fields.
        """
        _check_counts(self)
        _check_rates(self)
        _check_sizes(self)
        _check_network(self)

    @property
    def warmup_iterations(self) -> int:
        """Acting-only env steps (of all B envs) before learning starts."""
        return -(-self.learning_starts // self.num_envs)

    @property
    def warmup_env_steps(self) -> int:
        return self.warmup_iterations * self.num_envs

    @property
    def chunk_env_steps(self) -> int:
        return self.chunk_iterations * self.train_every * self.num_envs

    @property
    def num_chunks(self) -> int:
        """Chunks after the warm-up: the remaining env steps rounded down to whole chunks."""
        return (self.total_env_steps - self.warmup_env_steps) // self.chunk_env_steps

    @property
    def env_steps(self) -> int:
        """Env steps the run really takes."""
        return self.warmup_env_steps + self.num_chunks * self.chunk_env_steps

    def with_env_steps(self, env_steps: float) -> DQNConfig:
        """This config with ``total_env_steps`` = warm-up + the whole chunks nearest to
        ``env_steps`` (at least one chunk)."""
        chunks = max(1, round((env_steps - self.warmup_env_steps) / self.chunk_env_steps))
        return dataclasses.replace(
            self, total_env_steps=self.warmup_env_steps + chunks * self.chunk_env_steps
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def parse_field(cls, name: str, text: str) -> Any:
        """One field's value from command-line text, by the field's type: ``true`` / ``false``
        for a bool, ``256-128`` for a tuple of widths, a number for an int or a float field,
        the text itself for a str. Raises ValueError naming the field and what it takes."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise ValueError(f"{name!r} is not a DQNConfig field")
        default = fields[name].default
        try:
            if isinstance(default, bool):
                if text not in ("true", "false"):
                    raise ValueError
                return text == "true"
            if isinstance(default, tuple):
                return tuple(int(v) for v in text.split("-") if v)
            if isinstance(default, int):
                number = float(text)
                if not number.is_integer():
                    raise ValueError
                return int(number)
            if isinstance(default, float):
                return float(text)
        except ValueError:
            kind = {bool: "true or false", tuple: "widths such as 256-128", int: "an integer",
                    float: "a number"}[type(default)]  # fmt: skip
            raise ValueError(f"DQNConfig.{name} takes {kind}, got {text!r}") from None
        return text

    @classmethod
    def from_dict(cls, data: dict) -> DQNConfig:
        data = dict(data)
        if "use_grid" in data:  # policy files from before named observations
            use_grid = data.pop("use_grid")
            data.setdefault("observation", "window+hints" if use_grid else "hints")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - fields
        if unknown:
            raise ValueError(f"unknown DQNConfig fields: {sorted(unknown)}")
        for name in ("hidden", "conv_channels"):
            if name in data:
                data[name] = tuple(data[name])
        return cls(**data)


def _check_counts(config: DQNConfig) -> None:
    """The integer counts: each >= 1, ``learning_starts`` >= 0."""
    for name in (
        "num_envs",
        "total_env_steps",
        "chunk_iterations",
        "buffer_size",
        "batch_size",
        "train_every",
        "updates_per_train",
        "epsilon_decay_steps",
        "target_update_period",
        "pool_size",
        "num_scales",
        "scale_size",
    ):
        check_int(name, getattr(config, name), low=1)
    if config.learning_starts < 0:
        raise ValueError(f"learning_starts must be >= 0, got {config.learning_starts!r}")


def _check_rates(config: DQNConfig) -> None:
    """The float fields: the optimiser's, the target's, the loss's, the weights and
    probabilities, and the epsilon schedule (its end points, then their order)."""
    if not (config.lr > 0 and math.isfinite(config.lr)):
        raise ValueError(f"lr must be > 0, got {config.lr!r}")
    if not 0.0 <= config.gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {config.gamma!r}")
    if not 0.0 < config.tau <= 1.0:
        raise ValueError(f"tau must be in (0, 1], got {config.tau!r}")
    if config.max_grad_norm <= 0:
        raise ValueError(f"max_grad_norm must be > 0, got {config.max_grad_norm!r}")
    if not (config.shaping >= 0 and math.isfinite(config.shaping)):
        raise ValueError(f"shaping must be a finite number >= 0, got {config.shaping!r}")
    for name in ("planner_prior", "planner_bias"):
        value = getattr(config, name)
        if not (value >= 0 and math.isfinite(value)):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if not 0.0 <= config.unstick_prob <= 1.0:
        raise ValueError(f"unstick_prob must be in [0, 1], got {config.unstick_prob!r}")
    if config.huber_delta <= 0:
        raise ValueError(f"huber_delta must be > 0, got {config.huber_delta!r}")
    for name in ("epsilon_start", "epsilon_end"):
        value = getattr(config, name)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    if config.epsilon_end > config.epsilon_start:
        raise ValueError(
            f"epsilon schedule is inverted: epsilon_end={config.epsilon_end} > "
            f"epsilon_start={config.epsilon_start}"
        )


def _check_sizes(config: DQNConfig) -> None:
    """The sizes against each other: the minibatch fits the buffer, the run covers the warm-up
    and one chunk."""
    if config.batch_size > config.buffer_size:
        raise ValueError(
            f"batch_size={config.batch_size} must be <= buffer_size={config.buffer_size}"
        )
    if config.total_env_steps < config.learning_starts:
        raise ValueError(
            f"total_env_steps={config.total_env_steps} must be >= "
            f"learning_starts={config.learning_starts}"
        )
    if config.total_env_steps < config.warmup_env_steps + config.chunk_env_steps:
        raise ValueError(
            f"total_env_steps={config.total_env_steps} must cover the warm-up "
            f"({config.warmup_env_steps} env steps) and one chunk ({config.chunk_env_steps})"
        )


def _check_network(config: DQNConfig) -> None:
    """The network and observation fields; canonicalises ``config.observation`` (after the
    ``hidden`` check, before the checks that read its parts)."""
    if not config.hidden or any(int(h) < 1 for h in config.hidden):
        raise ValueError(f"hidden must be a non-empty tuple of widths >= 1, got {config.hidden!r}")
    object.__setattr__(config, "observation", canonical_observation(config.observation))
    parts = observation_parts(config.observation)
    for name in ("planner_prior", "planner_bias"):
        if getattr(config, name) and not set(constants.PLANNER_PARTS) & set(parts):
            raise ValueError(
                f"{name}={getattr(config, name)} reads the 'split', the 'target' or the hints'"
                f" frontier features, but observation={config.observation!r} has none of them"
            )
    for name in ("double", "centre_grid"):
        if not isinstance(getattr(config, name), bool):
            raise ValueError(f"{name} must be True or False, got {getattr(config, name)!r}")
    if config.encoder not in ENCODERS:
        raise ValueError(f"encoder must be one of {ENCODERS}, got {config.encoder!r}")
    if config.scale_size % 2 == 0:
        raise ValueError(
            f"scale_size must be odd (the agent is the centre), got {config.scale_size}"
        )
    if config.encoder == "multiscale" and not config.centre_grid:
        raise ValueError("encoder='multiscale' is agent-centred: it needs centre_grid=True")
    if any(int(c) < 1 for c in config.conv_channels):
        raise ValueError(f"conv_channels must be widths >= 1, got {config.conv_channels!r}")
