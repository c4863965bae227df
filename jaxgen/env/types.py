"""Data types of the grid-coverage environment (all ``flax.struct`` dataclasses, i.e. pytrees)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxgen.env.constants import OBSERVATION_PARTS


@struct.dataclass
class GridMap:
    """A map before agents are placed.

    Attributes:
      obstacles: bool[H, W], True where a cell is blocked.
      starts: bool[H, W], cells marked as allowed start cells (``S`` in ASCII maps). All False
        means "no preference": start cells then follow the protocol (nearest the bottom-left
        corner, or random free cells).
    """

    obstacles: jax.Array  # (H, W) bool
    starts: jax.Array  # (H, W) bool


@struct.dataclass
class EnvParams:
    """Tunable numbers of the environment. All fields are traced: a sweep is a ``vmap``.

    Attributes:
      obstacle_density: probability that a cell is an obstacle in the random map family, [0, 1).
      waypoint_reward: alpha, reward per waypoint an agent newly reaches.
      coverage_reward: beta, reward per new cell an agent covers.
      step_cost: subtracted from every agent's reward every step.
      collision_penalty: subtracted when an agent's move is blocked.
      revisit_penalty: subtracted when an agent ends its step on an already covered cell.
      max_steps: T, steps per agent before the episode is truncated.
    """

    obstacle_density: float | jax.Array = 0.2
    waypoint_reward: float | jax.Array = 1.0
    coverage_reward: float | jax.Array = 1.0
    step_cost: float | jax.Array = 0.0
    collision_penalty: float | jax.Array = 0.1
    revisit_penalty: float | jax.Array = 0.05
    max_steps: int | jax.Array = 100


@struct.dataclass
class EnvState:
    """Full state of one episode. n = num_agents, k = num_waypoints.

    Attributes:
      obstacles: true map after reachability repair; every free cell is coverable.
      covered: cells some agent has stood on.
      covered_by: index of the agent that covered each cell first, -1 if uncovered (rendering).
      positions: row, column of each agent.
      start_positions: where each agent started.
      seen: per-agent knowledge, cells the agent has sensed (pooled over agents in "shared").
      known_covered: per-agent knowledge, cells the agent believes covered (as last sensed).
      waypoints: row, column of each waypoint.
      waypoint_reached: whether some agent has stood on the waypoint.
      known_reached: per-agent knowledge of ``waypoint_reached`` (as last sensed).
      time: steps taken so far.
      collisions: blocked moves per agent so far.
      overlap: per agent, steps that ended on an already covered cell.
      num_coverable: F, free reachable cells (start cells included).
    """

    obstacles: jax.Array  # (H, W) bool
    covered: jax.Array  # (H, W) bool
    covered_by: jax.Array  # (H, W) int16
    positions: jax.Array  # (n, 2) int32
    start_positions: jax.Array  # (n, 2) int32
    seen: jax.Array  # (n, H, W) bool
    known_covered: jax.Array  # (n, H, W) bool
    waypoints: jax.Array  # (k, 2) int32
    waypoint_reached: jax.Array  # (k,) bool
    known_reached: jax.Array  # (n, k) bool
    time: jax.Array  # () int32
    collisions: jax.Array  # (n,) int32
    overlap: jax.Array  # (n,) int32
    num_coverable: jax.Array  # () int32


@struct.dataclass
class Observation:
    """What each agent observes; every field has a leading agent axis (n).

    Attributes:
      grid: bool[n, S, S, C], egocentric window of side S = 2 * obs_radius + 1 centred on the
        agent, channels in ``constants.CHANNELS`` order: known obstacle (off-grid counts as
        obstacle), known covered, unknown, other agent in view now, known unreached waypoint.
      features: float32[n, NUM_FEATURES], see ``constants.FEATURES``.
      action_mask: bool[n, 4], moves not known to be blocked (edge, known obstacle, an agent in view
        standing on the target cell).
      map: bool[n, H, W, 7], the agent's whole knowledge map, allocentric (the paper's DDQN state,
        observation ``"grid"``), channels in ``constants.MAP_CHANNELS`` order: unknown, known
        free not covered, known covered, known obstacle (one of these four per cell), own
        position, other agent in view now, known unreached waypoint.

    A consumer pays only for the fields it reads: inside ``jit``, XLA drops the computation of a
    field nobody uses (e.g. the BFS behind ``features`` for a network that reads ``map`` only).
    """

    grid: jax.Array  # (n, S, S, C) bool
    features: jax.Array  # (n, F) float32
    action_mask: jax.Array  # (n, 4) bool
    map: jax.Array  # (n, H, W, 7) bool

    def select(self, observation: str) -> Observation:
        """This observation with only the fields that ``observation`` (e.g. ``"grid+hints"``)
        reads; the others become empty arrays (last axis 0). ``action_mask`` is always kept.

        A replay buffer or a pool that stores the selected observation holds no bytes for the
        fields the network does not read, and XLA drops their computation.
        """
        keep = {OBSERVATION_PARTS[part] for part in observation_parts(observation)}
        return self.replace(
            **{
                field: jnp.zeros((*value.shape[:-1], 0), value.dtype)
                for field, value in (("grid", self.grid), ("features", self.features),
                                     ("map", self.map))
                if field not in keep
            }
        )  # fmt: skip


def observation_parts(observation: str) -> tuple[str, ...]:
    """The parts of an observation name, in canonical order: ``"hints+grid"`` -> ("grid", "hints").

    Names: ``grid`` (the paper's state, ``Observation.map``), ``window`` (the egocentric window,
    ``Observation.grid``), ``hints`` (``Observation.features``), or a sum of distinct parts joined
    by ``+``.

    Raises:
      ValueError: naming the value and the allowed parts.
    """
    parts = observation.split("+") if isinstance(observation, str) else [None]
    if not parts or any(p not in OBSERVATION_PARTS for p in parts) or len(set(parts)) != len(parts):
        raise ValueError(
            f"observation must be one of {tuple(OBSERVATION_PARTS)} or a sum of distinct ones"
            f" joined by '+' (e.g. 'grid+hints'), got {observation!r}"
        )
    return tuple(p for p in OBSERVATION_PARTS if p in parts)


def canonical_observation(observation: str) -> str:
    """The canonical spelling of an observation name (``"hints+grid"`` -> ``"grid+hints"``)."""
    return "+".join(observation_parts(observation))


@struct.dataclass
class Knowledge:
    """What the agents know (n = num_agents, k = num_waypoints): the only part of the state a
    policy may read. ``GridCoverage.agent_knowledge(state)`` builds it; nothing here reveals a cell an
    agent has not sensed.

    Attributes:
      positions: each agent's own position (agents always know where they are).
      seen: cells each agent has sensed (pooled over agents in "shared" knowledge).
      known_obstacle: sensed cells that are obstacles (off-grid is implicit).
      known_covered: cells each agent believes covered, as last sensed.
      waypoints: the waypoint plan, known to every agent from the start.
      known_reached: per agent, waypoints it knows to be reached (or sensed to be on an obstacle).
      sees_agent: [i, j] agent i currently senses agent j (never itself); all pairs in "shared".
      time: steps taken so far.
    """

    positions: jax.Array  # (n, 2) int32
    seen: jax.Array  # (n, H, W) bool
    known_obstacle: jax.Array  # (n, H, W) bool
    known_covered: jax.Array  # (n, H, W) bool
    waypoints: jax.Array  # (k, 2) int32
    known_reached: jax.Array  # (n, k) bool
    sees_agent: jax.Array  # (n, n) bool
    time: jax.Array  # () int32


def coverage(state: EnvState) -> jax.Array:
    """Share of coverable cells covered, in [0, 1]. Works on batched states too."""
    covered = jnp.sum(state.covered & ~state.obstacles, axis=(-2, -1))
    return covered / jnp.maximum(state.num_coverable, 1)
