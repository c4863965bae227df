"""Data types of the grid-coverage environment: frozen dataclasses that are pytrees."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxgen._pytree import pytree_dataclass
from jaxgen.env import grid
from jaxgen.env.constants import OBSERVATION_PARTS
from jaxgen.env.movers import MoverState


@pytree_dataclass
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


@pytree_dataclass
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

    def step_reward(
        self,
        waypoints_reached: jax.Array,
        new_cell: jax.Array,
        blocked: jax.Array,
        was_covered: jax.Array,
    ) -> jax.Array:
        """float32 per agent: alpha * waypoints newly reached + beta * new cell, minus the step
        cost, the collision penalty if blocked and the revisit penalty on a covered cell (the
        reward of ``GridCoverage.step`` and of env v2's ``step_core``; any matching shapes)."""
        return (
            self.waypoint_reward * waypoints_reached
            + self.coverage_reward * new_cell
            - self.step_cost
            - self.collision_penalty * blocked
            - self.revisit_penalty * was_covered
        ).astype(jnp.float32)


@pytree_dataclass
class EnvState:
    """Full state of one episode. n = num_agents, k = num_waypoints.

    The (H, W) masks are stored bit-packed, one uint32 word per 32 cells of a row
    (``jaxgen.env.grid.pack_bits``; a 10x10 grid is 10 words): the step's sensing, coverage and
    termination are a few word operations per row instead of passes over H x W booleans, and a
    state is 8x smaller (the n x H x W knowledge maps dominate it). The boolean views
    ``obstacles``, ``covered``, ``seen`` and ``known_covered`` are derived (properties), for
    rendering, planners and tests; ``replace`` accepts them too and packs them.

    Attributes:
      obstacle_bits: packed true map after reachability repair; every free cell is coverable.
      covered_bits: packed cells some agent has stood on.
      covered_by: index of the agent that covered each cell first, -1 if uncovered (rendering).
        Its shape (H, W) also gives the grid's width to the boolean views.
      positions: row, column of each agent.
      start_positions: where each agent started.
      region_bits: packed per-agent part of ``greedy_split``'s split of the grid
        (``grid.split_regions`` of ``start_positions``): a per-episode constant, computed at
        reset (and by ``replace`` when ``start_positions`` changes) because the split's two
        sorts cost ~50x a step's other work at B = 256 when the ``split`` observation read it.
      seen_bits: packed per-agent knowledge, cells the agent has sensed (pooled over agents in
        "shared").
      known_covered_bits: packed per-agent knowledge, cells the agent believes covered (as last
        sensed).
      waypoints: row, column of each waypoint.
      waypoint_reached: whether some agent has stood on the waypoint.
      known_reached: per-agent knowledge of ``waypoint_reached`` (as last sensed).
      time: steps taken so far.
      collisions: blocked moves per agent so far.
      overlap: per agent, steps that ended on an already covered cell.
      num_coverable: F, free reachable cells (start cells included).
      mover_positions: row, column of each moving obstacle (m = ``moving_obstacles``, 0 by
        default: then every ``mover_*`` field is empty and the env is the static one).
      mover_phase: each patrol mover's index on its cycle (0 for random walkers).
      mover_heading: +1 or -1, the direction each patrol mover walks its cycle.
      mover_cycles: the patrol cycles, padded to the longest (L = 1 for random walkers).
      mover_lengths: the length of each mover's own cycle (1 for random walkers).
      mover_key: the random walkers' key data, split once per step (``jaxgen.env.movers``).
    """

    obstacle_bits: jax.Array  # (H, words) uint32
    covered_bits: jax.Array  # (H, words) uint32
    covered_by: jax.Array  # (H, W) int16
    positions: jax.Array  # (n, 2) int32
    start_positions: jax.Array  # (n, 2) int32
    region_bits: jax.Array  # (n, H, words) uint32
    seen_bits: jax.Array  # (n, H, words) uint32
    known_covered_bits: jax.Array  # (n, H, words) uint32
    waypoints: jax.Array  # (k, 2) int32
    waypoint_reached: jax.Array  # (k,) bool
    known_reached: jax.Array  # (n, k) bool
    time: jax.Array  # () int32
    collisions: jax.Array  # (n,) int32
    overlap: jax.Array  # (n,) int32
    num_coverable: jax.Array  # () int32
    mover_positions: jax.Array  # (m, 2) int32
    mover_phase: jax.Array  # (m,) int32
    mover_heading: jax.Array  # (m,) int32
    mover_cycles: jax.Array  # (m, L, 2) int32
    mover_lengths: jax.Array  # (m,) int32
    mover_key: jax.Array  # (2,) uint32

    @property
    def width(self) -> int:
        return self.covered_by.shape[-1]

    @property
    def movers(self) -> MoverState:
        """The moving obstacles' dynamic state (``jaxgen.env.movers.MoverState``)."""
        return MoverState(self.mover_positions, self.mover_phase, self.mover_heading)

    @property
    def obstacles(self) -> jax.Array:
        """bool[H, W] (leading batch axes kept): the true (static) map."""
        return grid.unpack_bits(self.obstacle_bits, self.width)

    @property
    def covered(self) -> jax.Array:
        """bool[H, W]: cells some agent has stood on."""
        return grid.unpack_bits(self.covered_bits, self.width)

    @property
    def seen(self) -> jax.Array:
        """bool[n, H, W]: cells each agent has sensed."""
        return grid.unpack_bits(self.seen_bits, self.width)

    @property
    def known_covered(self) -> jax.Array:
        """bool[n, H, W]: cells each agent believes covered, as last sensed."""
        return grid.unpack_bits(self.known_covered_bits, self.width)


_PACKED_VIEWS = {
    "obstacles": "obstacle_bits",
    "covered": "covered_bits",
    "seen": "seen_bits",
    "known_covered": "known_covered_bits",
}


def _replace_state(self: EnvState, **updates) -> EnvState:
    """``dataclasses.replace``, where a boolean view (``obstacles=...``) is packed into its field
    and new ``start_positions`` (without ``region_bits``) give the split of the new starts."""
    for view, field in _PACKED_VIEWS.items():
        if view in updates:
            updates[field] = grid.pack_bits(jnp.asarray(updates.pop(view), bool))
    if "start_positions" in updates and "region_bits" not in updates:
        h, w = self.covered_by.shape[-2:]
        updates["region_bits"] = split_bits(jnp.asarray(updates["start_positions"]), h, w)
    return dataclasses.replace(self, **updates)


def split_bits(start_positions: jax.Array, height: int, width: int) -> jax.Array:
    """uint32[n, H, words]: ``grid.split_regions`` of the start positions, one packed part per
    agent (``EnvState.region_bits``)."""
    regions = grid.split_regions(start_positions, height, width)
    return grid.pack_bits(regions.reshape(-1, height, width))


# ``pytree_dataclass`` installs ``dataclasses.replace``; this one also takes the boolean views.
EnvState.replace = _replace_state


@pytree_dataclass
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
      target: float32[n, 4], per move towards the greedy frontier planner's target (observation
        ``"target"``), see ``constants.TARGET_FEATURES``.
      split: float32[n, 4], the same towards ``greedy_split``'s target (observation
        ``"split"``), see ``constants.SPLIT_FEATURES``.

    A consumer pays only for the fields it reads: inside ``jit``, XLA drops the computation of a
    field nobody uses (e.g. the BFS behind ``features`` for a network that reads ``map`` only).
    """

    grid: jax.Array  # (n, S, S, C) bool
    features: jax.Array  # (n, F) float32
    action_mask: jax.Array  # (n, 4) bool
    map: jax.Array  # (n, H, W, 7) bool
    target: jax.Array  # (n, 4) float32
    split: jax.Array  # (n, 4) float32

    def select(self, observation: str) -> Observation:
        """This observation with only the fields that ``observation`` (e.g. ``"grid+hints"``)
        reads; the others become empty arrays (last axis 0). ``action_mask`` is always kept.

        A replay buffer or a pool that stores the selected observation holds no bytes for the
        fields the network does not read, and XLA drops their computation.
        """
        keep = {OBSERVATION_PARTS[part] for part in observation_parts(observation)}
        dropped = (field for field in OBSERVATION_PARTS.values() if field not in keep)
        return self.replace(
            **{
                field: jnp.zeros((*value.shape[:-1], 0), value.dtype)
                for field, value in ((f, getattr(self, f)) for f in dropped)
            }
        )


def observation_parts(observation: str) -> tuple[str, ...]:
    """The parts of an observation name, in canonical order: ``"hints+grid"`` -> ("grid", "hints").

    Names: ``grid`` (the paper's state, ``Observation.map``), ``window`` (the egocentric window,
    ``Observation.grid``), ``hints`` (``Observation.features``), ``target``
    (``Observation.target``), ``split`` (``Observation.split``), or a sum of distinct parts
    joined by ``+``.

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


@pytree_dataclass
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
      movers: the moving obstacles' cells now (m, 2); a policy may read only those it senses.
      sees_mover: [i, j] agent i currently senses mover j (pooled over the team in "shared").
    """

    positions: jax.Array  # (n, 2) int32
    seen: jax.Array  # (n, H, W) bool
    known_obstacle: jax.Array  # (n, H, W) bool
    known_covered: jax.Array  # (n, H, W) bool
    waypoints: jax.Array  # (k, 2) int32
    known_reached: jax.Array  # (n, k) bool
    sees_agent: jax.Array  # (n, n) bool
    time: jax.Array  # () int32
    movers: jax.Array  # (m, 2) int32
    sees_mover: jax.Array  # (n, m) bool

    def dynamic_obstacles(self) -> jax.Array:
        """bool[n, H, W]: per agent, the cells it senses held now by another agent or a mover
        (the current-only obstacles; the static ones are ``known_obstacle``)."""
        h, w = self.seen.shape[-2:]

        def one(sees_agent, sees_mover):
            cells = jnp.zeros((h, w), bool).at[self.positions[:, 0], self.positions[:, 1]]
            cells = cells.max(sees_agent)
            if self.movers.shape[0]:
                cells = cells.at[self.movers[:, 0], self.movers[:, 1]].max(sees_mover)
            return cells

        return jax.vmap(one)(self.sees_agent, self.sees_mover)


def covered_cells(state: EnvState) -> jax.Array:
    """int32[...]: coverable cells covered so far. Works on batched states too."""
    return grid.count_bits(state.covered_bits & ~state.obstacle_bits)


def coverage(state: EnvState) -> jax.Array:
    """Share of coverable cells covered, in [0, 1]. Works on batched states too."""
    return covered_cells(state) / jnp.maximum(state.num_coverable, 1)
