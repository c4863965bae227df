"""The multi-agent grid-coverage environment of DeepGen, as pure jittable functions."""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._checks import is_concrete
from jaxgen._jit import one_program_when_eager
from jaxgen.env import constants, grid, movers
from jaxgen.env.maps import MapGenerator, RandomObstacles, corner_mask, start_candidates
from jaxgen.env.types import (
    EnvParams,
    EnvState,
    GridMap,
    Knowledge,
    Observation,
    coverage,
    split_bits,
)


def _int_at_least(name: str, value: Any, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


class _KnownBits(NamedTuple):
    """One agent's knowledge as packed (H, words) grids (``GridCoverage._known_bits``)."""

    obstacle: jax.Array  # known obstacles
    open: jax.Array  # on the grid and not a known obstacle
    covered: jax.Array  # seen and known covered
    others: jax.Array  # the other agents in view
    waypoints: jax.Array  # the waypoints not known reached


class _AgentMoves(NamedTuple):
    """One agent's four neighbours (``GridCoverage._agent_moves``)."""

    cells: jax.Array  # int32[4, 2], clipped to the grid
    open: jax.Array  # bool[4]: on the grid and not a known obstacle
    action_mask: jax.Array  # bool[4]: open and no agent in view there


# Agent indices are stored as int16 in ``covered_by``.
MAX_AGENTS = 2**15 - 1


class GridCoverage:
    """Multi-agent coverage of an unknown grid world (DeepGen's environment).

    ``n`` agents move synchronously on an ``H x W`` grid with obstacles. A cell is covered once any
    agent has stood on it; start cells are covered at t = 0. The map is unknown: each agent senses
    the cells within Chebyshev distance ``view_radius`` of itself (obstacle or free, covered or not,
    agents there, waypoints there), at reset and after every step, and remembers what it sensed
    (``knowledge="private"``) or pools it into one team map (``knowledge="shared"``). Sensing is not
    occluded by obstacles. Agents know the waypoint positions from the start (they are the plan
    handed to them) but learn that one was reached only by sensing it (or by reaching it).

    Maps: ``map_generator(key, params)`` draws obstacles (default: the paper family, i.i.d. with
    ``params.obstacle_density``). Start cells are the ``n`` free cells nearest the bottom-left corner
    by BFS distance from the corner, ties broken row-major (``start="corner"``), or ``n`` distinct
    random free cells (``start="random"``); if the map marks start cells (``S``), only those are
    candidates. Cells not reachable from the start cells then become obstacles, so every free cell
    is coverable; F = ``state.num_coverable``.

    Actions: ``int32[n]``, 0 up, 1 down, 2 left, 3 right (row 0 is the top). All agents move at once.
    A move is blocked (the agent stays and one collision is counted) when

      1. it leaves the grid or enters an obstacle;
      2. a lower-index agent proposes the same target cell (vertex conflict);
      3. two agents would swap cells (edge conflict; both are blocked);
      4. the target's current occupant does not leave it. Rule 4 is applied repeatedly until
         nothing changes, so a chain of agents moving in line all move, and a blocked agent at the
         head of a chain blocks the whole chain. Cycles of three or more agents rotate.

    Inside jit, an action outside 0..3 is a blocked move (the agent stays, a collision is counted);
    the non-jitted ``step`` raises ``ValueError`` for it.

    Moving obstacles (``moving_obstacles=k``, 0 by default: then the env is exactly the static
    one): k movers start on distinct free cells no agent starts on and move once per step, before
    the agents' moves are resolved, by ``mover_rule`` (``jaxgen.env.movers``): ``"random"``, a
    seeded random walk (stay or one of the 4 moves, uniformly among the free ones), or
    ``"patrol"``, a closed walk drawn at reset (out ``patrol_reach`` cells and back), reversing
    where it is blocked. A mover never enters a static obstacle, an agent's cell, the cell an
    agent proposes to enter or another mover's cell; the agents then treat the movers' new cells
    as obstacles (rule 1), so agents and movers never share a cell and never swap. Movers draw
    from ``state.mover_key`` (split once per step), so the step stays deterministic given the
    state. Coverage counts the static coverable cells (a cell under a mover stays coverable and
    is covered once an agent stands on it); the static map never changes, so every free cell
    stays reachable. Agents sense the movers in view now, in the same current-only channel as
    other agents (the window's and the paper state's agent channel, the action mask,
    ``Knowledge.sees_mover``); a mover is never remembered and never a known obstacle.

    Observation (per agent, built from that agent's knowledge only; see ``Observation``):
      ``grid``: bool[S, S, 5], S = 2 * obs_radius + 1, egocentric window: known obstacle (off-grid
      counts as obstacle), known covered, unknown, other agent in view, known unreached waypoint.
      ``features``: float32[13], ``constants.FEATURES``: per move, whether it lies on a shortest path
      (through cells not known to be obstacles) to the nearest cell not known to be covered, and to
      the nearest waypoint not known to be reached; those distances; position; share known covered.
      There is deliberately no time feature: a policy is then the same at every step, so one
      rollout serves every budget T (the evaluation protocol reads several T from one episode).
      ``action_mask``: bool[4], moves not known to be blocked.
      ``map``: bool[H, W, 7], the paper's DDQN state: the agent's whole knowledge map,
      allocentric (``constants.MAP_CHANNELS``: unknown, known free not covered, known covered,
      known obstacle, own position, other agent in view, known unreached waypoint).
      Size per agent: S*S*5 + 13*4 + 4 + H*W*7 bytes: 1161 bytes for obs_radius=4 on 10x10.

    Reward (per agent, float32[n]; the team reward is the sum):
      ``waypoint_reward * (waypoints it newly reached) + coverage_reward * (new cells it covered)
      - step_cost - collision_penalty * (its move was blocked)
      - revisit_penalty * (it ended on an already covered cell)``.

    Termination: ``terminated`` when every coverable cell is covered; ``truncated`` when
    ``time >= params.max_steps`` and not terminated. The episode does not stop by itself: use
    ``jaxgen.env.AutoReset`` (or ignore steps after the end).
    """

    def __init__(
        self,
        height: int,
        width: int,
        num_agents: int,
        num_waypoints: int = 0,
        view_radius: int = 1,
        max_steps: int = 100,
        knowledge: str = "private",
        map_generator: MapGenerator | None = None,
        start: str = "corner",
        obs_radius: int = 4,
        moving_obstacles: int = 0,
        mover_rule: str = "random",
        patrol_reach: int = 4,
        mover_layout: movers.MoverLayout | None = None,
    ):
        self.height = _int_at_least("height", height, 2)
        self.width = _int_at_least("width", width, 2)
        cells = self.height * self.width
        self.num_agents = _int_at_least("num_agents", num_agents, 1, min(cells, MAX_AGENTS))
        self.num_waypoints = _int_at_least("num_waypoints", num_waypoints, 0, cells)
        self.view_radius = _int_at_least("view_radius", view_radius, 0)
        self.max_steps = _int_at_least("max_steps", max_steps, 1)
        self.obs_radius = _int_at_least("obs_radius", obs_radius, 1)
        if knowledge not in constants.KNOWLEDGE_MODES:
            raise ValueError(
                f"knowledge must be one of {constants.KNOWLEDGE_MODES}, got {knowledge!r}"
            )
        if start not in constants.START_MODES:
            raise ValueError(f"start must be one of {constants.START_MODES}, got {start!r}")
        self.knowledge, self.start = knowledge, start
        if mover_layout is not None:
            moving_obstacles, mover_rule = self._check_layout(
                mover_layout, moving_obstacles, mover_rule, map_generator
            )
        self.mover_layout = mover_layout
        self.num_movers = movers.check_mover_count(moving_obstacles, cells, self.num_agents)
        if mover_rule not in movers.MOVER_RULES:
            raise ValueError(f"mover_rule must be one of {movers.MOVER_RULES}, got {mover_rule!r}")
        self.mover_rule = mover_rule
        self.patrol_reach = _int_at_least("patrol_reach", patrol_reach, 1)
        occupants = self.num_agents + self.num_movers
        if map_generator is None:
            map_generator = RandomObstacles(self.height, self.width, min_reachable_cells=occupants)
        shape = (getattr(map_generator, "height", None), getattr(map_generator, "width", None))
        if shape != (self.height, self.width):
            raise ValueError(
                f"map_generator makes {shape[0]}x{shape[1]} maps, env is {self.height}x{self.width}"
            )
        min_free = getattr(map_generator, "min_free_cells", None)
        if min_free is not None and min_free < self.num_agents:
            raise ValueError(
                f"num_agents={self.num_agents} exceeds the free cells its maps can have"
                f" ({min_free} for {type(map_generator).__name__})"
            )
        min_open = getattr(map_generator, "min_open_cells", min_free)  # S-marked or not
        if self.num_movers and min_open is not None:
            movers.check_mover_count(self.num_movers, min_open, self.num_agents)
        self.map_generator = map_generator

    @staticmethod
    def _check_layout(layout, moving_obstacles, mover_rule, map_generator) -> tuple[int, str]:
        """(count, rule) of a hand-placed ``mover_layout`` after checks: it needs fixed maps
        (``FixedMaps``: a generator's random obstacles could land on a mover) and every map must
        accept it (``MoverLayout.check``); a count or rule given beside it must agree."""
        if not isinstance(layout, movers.MoverLayout):
            raise ValueError(f"mover_layout must be a MoverLayout, got {type(layout).__name__}")
        count = len(layout.cells)
        if moving_obstacles not in (0, count):
            raise ValueError(f"moving_obstacles={moving_obstacles!r}, but mover_layout has {count}")
        if mover_rule == "patrol" and layout.rule == "random":
            raise ValueError("mover_rule='patrol' needs patrol cycles in mover_layout")
        maps = getattr(map_generator, "maps", None)
        if maps is None:
            raise ValueError(
                "mover_layout needs fixed maps (map_generator=FixedMaps(...)), got"
                f" {type(map_generator).__name__}"
            )
        for obstacles, starts in zip(np.asarray(maps.obstacles), np.asarray(maps.starts),
                                     strict=True):  # fmt: skip
            layout.check(obstacles, starts)
        return count, layout.rule

    def _key(self) -> tuple:
        return (
            self.height, self.width, self.num_agents, self.num_waypoints, self.view_radius,
            self.max_steps, self.knowledge, self.start, self.obs_radius, self.map_generator,
            self.num_movers, self.mover_rule, self.patrol_reach, self.mover_layout,
        )  # fmt: skip

    def __eq__(self, other: object) -> bool:
        """Envs built with equal arguments (and equal map generators) are equal: the public
        entry points are jitted with the env static, so equal envs share compiled programs."""
        return type(other) is type(self) and other._key() == self._key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))

    @property
    def _full_bits(self) -> jax.Array:
        """uint32[H, words]: every cell set (a constant under jit)."""
        return grid.full_bits(self.height, self.width)

    def __repr__(self) -> str:
        return (
            f"GridCoverage(height={self.height}, width={self.width}, num_agents={self.num_agents},"
            f" num_waypoints={self.num_waypoints}, view_radius={self.view_radius},"
            f" knowledge={self.knowledge!r}, start={self.start!r}, obs_radius={self.obs_radius}"
            + (
                f", moving_obstacles={self.num_movers}, mover_rule={self.mover_rule!r}"
                + (f", patrol_reach={self.patrol_reach}" if self.mover_rule == "patrol" else "")
                if self.num_movers
                else ""
            )
            + ")"
        )

    # ------------------------------------------------------------------ public API

    @property
    def default_params(self) -> EnvParams:
        return EnvParams(max_steps=self.max_steps)

    @property
    def num_actions(self) -> int:
        return constants.NUM_ACTIONS

    @property
    def obs_side(self) -> int:
        return 2 * self.obs_radius + 1

    def validate_params(self, params: EnvParams) -> None:
        """Raises ``ValueError`` for out-of-range concrete parameters (traced ones are skipped)."""
        if not is_concrete(params):
            return
        density = np.asarray(params.obstacle_density)
        if np.any((density < 0) | (density >= 1)):
            raise ValueError(f"obstacle_density must be in [0, 1), got {density}")
        max_steps = np.asarray(params.max_steps)
        if np.any(max_steps < 1):
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")

    def reset(
        self, key: jax.Array, params: EnvParams, waypoints: jax.Array | None = None
    ) -> tuple[Observation, EnvState]:
        """Draws a map from the generator and starts an episode on it (see ``reset_to``)."""
        self.validate_params(params)
        self._validate_waypoints(waypoints)
        return _reset_jit(self, key, params, waypoints)

    def reset_to(
        self,
        key: jax.Array,
        grid_map: GridMap,
        params: EnvParams,
        waypoints: jax.Array | None = None,
    ) -> tuple[Observation, EnvState]:
        """Starts an episode on a given map.

        Args:
          key: used for random start cells and random waypoints.
          grid_map: the map; see ``GridMap``. It must offer at least ``num_agents`` candidate start
            cells (checked here for concrete maps; inside jit the caller guarantees it).
          params: environment parameters.
          waypoints: int32[k, 2] (row, column), or None for k distinct random coverable cells.
            A waypoint on an obstacle can never be reached; agents drop it once they sense it.
        """
        self.validate_map(grid_map)
        self._validate_waypoints(waypoints)
        self.validate_params(params)
        return _reset_to_jit(self, key, grid_map, params, waypoints)

    def step(
        self, key: jax.Array, state: EnvState, actions: jax.Array, params: EnvParams
    ) -> tuple[Observation, EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
        """One synchronous move of all agents.

        Returns:
          (obs, state, reward float32[n], terminated, truncated, info) where info holds
          ``coverage`` (after the step), ``new_cells`` bool[n], ``blocked`` bool[n] and
          ``waypoints_reached`` int32[n].
        """
        self._validate_actions(actions)
        return _step_jit(self, key, state, jnp.asarray(actions), params)

    def step_core(
        self, key: jax.Array, state: EnvState, actions: jax.Array, params: EnvParams
    ) -> tuple[EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
        """``step`` without building the observation: moves, collisions, coverage, sensing."""
        self._validate_actions(actions)
        return _step_core_jit(self, key, state, jnp.asarray(actions), params)

    def observe(self, state: EnvState, params: EnvParams) -> Observation:
        """Builds every agent's observation from its own knowledge."""
        return _observe_jit(self, state, params)

    # ------------------------------------------------------------------ pure implementations

    def _reset(self, key, params, waypoints):
        key_map, key_reset = jax.random.split(key)
        return self._reset_to(key_reset, self.map_generator(key_map, params), params, waypoints)

    def _reset_to(self, key, grid_map, params, waypoints):
        state = self._initial_state(key, grid_map, waypoints)
        return self._observe(state, params), state

    def _step(self, key, state, actions, params):
        state, reward, terminated, truncated, info = self._step_core(key, state, actions, params)
        return self._observe(state, params), state, reward, terminated, truncated, info

    def _step_core(
        self, key: jax.Array, state: EnvState, actions: jax.Array, params: EnvParams
    ) -> tuple[EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
        # The agents' dynamics are deterministic; random walkers draw from ``state.mover_key``
        # (so env v2's batch step, which takes no key, moves them the same). The key is kept
        # for the gymnax signature.
        del key
        state, mover_rows, mover_cols = self._step_movers(state, actions)
        positions, moved = self._resolve_moves(
            state.obstacle_bits, state.positions, actions, mover_rows, mover_cols
        )
        rows, cols = positions[:, 0], positions[:, 1]
        was_covered = grid.read_bits(state.covered_bits, rows, cols)
        new_cell = ~was_covered
        agent_ids = jnp.arange(self.num_agents, dtype=jnp.int16)
        covered = state.covered_bits | grid.any_bits(
            grid.cell_bits(rows, cols, self.height, self.width)
        )
        covered_by = state.covered_by.at[rows, cols].set(
            jnp.where(was_covered, state.covered_by[rows, cols], agent_ids)
        )
        at_waypoint = jnp.all(positions[:, None, :] == state.waypoints[None, :, :], axis=-1)
        newly_reached = at_waypoint & ~state.waypoint_reached[None, :]  # (n, k)
        blocked = ~moved
        reached_count = jnp.sum(newly_reached, axis=1)  # (n,)
        reward = params.step_reward(reached_count, new_cell, blocked, was_covered)
        state = state.replace(
            covered_bits=covered,
            covered_by=covered_by,
            positions=positions,
            waypoint_reached=state.waypoint_reached | jnp.any(newly_reached, axis=0),
            time=state.time + 1,
            collisions=state.collisions + blocked,
            overlap=state.overlap + was_covered,
        )
        state = self._sense(state)
        terminated = jnp.all((state.covered_bits | state.obstacle_bits) == self._full_bits)
        truncated = (state.time >= params.max_steps) & ~terminated
        info = {
            "coverage": coverage(state),
            "new_cells": new_cell,
            "blocked": blocked,
            "waypoints_reached": reached_count,
        }
        return state, reward, terminated, truncated, info

    def _agent_knowledge(self, state: EnvState) -> Knowledge:
        """The agents' knowledge: what a policy may read (pure; use it inside jit; called on a
        concrete state it runs as one compiled program)."""
        seen = state.seen
        return Knowledge(
            positions=state.positions,
            seen=seen,
            known_obstacle=seen & state.obstacles[None],
            known_covered=state.known_covered & seen,
            waypoints=state.waypoints,
            known_reached=state.known_reached,
            sees_agent=self._sees_agent(state.positions),
            time=state.time,
            movers=state.mover_positions,
            sees_mover=self._sees_mover(state.positions, state.mover_positions),
        )

    agent_knowledge = one_program_when_eager(_agent_knowledge, static_argnums=(0,))

    def _sees_agent(self, positions: jax.Array) -> jax.Array:
        """bool[n, n]: agent i senses agent j now (never itself).

        The same as reading ``_in_view`` at the agents' cells, from n x n position differences
        instead of n x H x W masks: privately, j is within Chebyshev ``view_radius`` of i; shared,
        every agent is in its own view and so in the team's.
        """
        others = ~jnp.eye(self.num_agents, dtype=bool)
        if self.knowledge == "shared":
            return others
        gap = jnp.abs(positions[:, None, :] - positions[None, :, :])  # (n, n, 2)
        return jnp.all(gap <= self.view_radius, axis=-1) & others

    def _sees_mover(self, positions: jax.Array, mover_positions: jax.Array) -> jax.Array:
        """bool[n, m]: agent i senses mover j now (within Chebyshev ``view_radius``; pooled over
        the team if shared). Movers are sensed, never remembered (a current-only part)."""
        gap = jnp.abs(positions[:, None, :] - mover_positions[None, :, :])  # (n, m, 2)
        sees = jnp.all(gap <= self.view_radius, axis=-1)
        if self.knowledge == "shared":
            sees = jnp.broadcast_to(jnp.any(sees, axis=0), sees.shape)
        return sees

    def _observe(self, state: EnvState, params: EnvParams) -> Observation:
        sees_agent = self._sees_agent(state.positions)  # (n, n)
        sees_mover = self._sees_mover(state.positions, state.mover_positions)  # (n, m)
        return jax.vmap(self._observe_agent, in_axes=(None, None, 0, 0, 0, 0, 0, 0, 0))(
            state,
            params,
            state.positions,
            state.seen_bits,
            state.known_covered_bits,
            state.known_reached,
            sees_agent,
            state.region_bits,
            sees_mover,
        )

    # ------------------------------------------------------------------ dynamics

    def _proposed_targets(self, positions: jax.Array, actions: jax.Array) -> jax.Array:
        """int32[n, 2]: the cell each agent proposes to enter (its own for an invalid action)."""
        valid_action = (actions >= 0) & (actions < constants.NUM_ACTIONS)
        moves = jnp.asarray(constants.MOVES)[jnp.clip(actions, 0, constants.NUM_ACTIONS - 1)]
        return positions + jnp.where(valid_action[:, None], moves, 0)

    def _step_movers(
        self, state: EnvState, actions: jax.Array
    ) -> tuple[EnvState, jax.Array, jax.Array]:
        """Moves the movers first (``jaxgen.env.movers``: they never enter an agent's cell nor
        the cell it proposes); returns the state and their new rows and columns, which the
        agents' moves then treat as obstacles (simultaneous moves: no swaps either way)."""
        if self.num_movers == 0:
            empty = jnp.zeros((0,), jnp.int32)
            return state, empty, empty
        if self.mover_rule == "random":
            key_data, key = movers.split_mover_key(state.mover_key)
        else:  # patrols draw nothing: their key stays as it is
            key_data, key = state.mover_key, None
        targets = self._proposed_targets(state.positions, actions)
        moved_state, _ = movers.step_movers(
            key, state.movers, self.mover_rule, state.obstacles, state.positions, targets,
            state.mover_cycles, state.mover_lengths,
        )  # fmt: skip
        state = state.replace(
            mover_positions=moved_state.positions,
            mover_phase=moved_state.phase,
            mover_heading=moved_state.heading,
            mover_key=key_data,
        )
        return state, moved_state.positions[:, 0], moved_state.positions[:, 1]

    def _resolve_moves(
        self,
        obstacle_bits: jax.Array,
        positions: jax.Array,
        actions: jax.Array,
        mover_rows: jax.Array | None = None,
        mover_cols: jax.Array | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        """Applies the blocking rules of the class docstring; returns (new positions, moved).
        ``obstacle_bits``: the packed true map; a target on a mover's (new) cell is blocked as
        an obstacle is (rule 1)."""
        n = self.num_agents
        valid_action = (actions >= 0) & (actions < constants.NUM_ACTIONS)
        moves = jnp.asarray(constants.MOVES)[jnp.clip(actions, 0, constants.NUM_ACTIONS - 1)]
        target = positions + moves  # (n, 2)
        inside = (
            (target[:, 0] >= 0)
            & (target[:, 0] < self.height)
            & (target[:, 1] >= 0)
            & (target[:, 1] < self.width)
        )
        # Clipping only keeps the gather in bounds; out-of-grid targets are already `~inside`.
        safe = jnp.clip(target, 0, jnp.array([[self.height - 1, self.width - 1]]))
        proposes = valid_action & inside & ~grid.read_bits(obstacle_bits, safe[:, 0], safe[:, 1])
        if mover_rows is not None and mover_rows.shape[0]:
            on_mover = (target[:, 0:1] == mover_rows[None]) & (target[:, 1:2] == mover_cols[None])
            proposes &= ~jnp.any(on_mover, axis=1)
        same_target = jnp.all(target[:, None, :] == target[None, :, :], axis=-1)  # (n, n)
        lower = jnp.tril(jnp.ones((n, n), bool), k=-1)  # [i, j]: j < i
        vertex_lost = jnp.any(same_target & lower & proposes[None, :], axis=1)  # rule 2
        enters = jnp.all(target[:, None, :] == positions[None, :, :], axis=-1)  # target_i == pos_j
        swap = enters & enters.T & proposes[None, :]
        moving = proposes & ~vertex_lost & ~jnp.any(swap, axis=1)  # rule 3

        def stay_blocks(_, moving):  # rule 4, to a fixed point (at most n rounds change anything)
            return moving & ~jnp.any(enters & ~moving[None, :], axis=1)

        # Unrolled: n is static and small, and under vmap a rolled loop of n tiny rounds costs
        # more in loop overhead than its work (the whole core step ran 1.6x slower rolled).
        moving = jax.lax.fori_loop(0, n, stay_blocks, moving, unroll=True)
        return jnp.where(moving[:, None], target, positions), moving

    def _in_view(self, positions: jax.Array) -> jax.Array:
        """bool[n, H, W]: cells each agent senses now (pooled over the team if shared)."""
        return grid.unpack_bits(self._in_view_bits(positions), self.width)

    def _in_view_bits(self, positions: jax.Array) -> jax.Array:
        """uint32[n, H, words]: packed cells each agent senses now (pooled over the team if
        shared): the Chebyshev box of radius ``view_radius`` around it, clipped to the grid."""
        in_view = grid.box_bits(
            positions[:, 0], positions[:, 1], self.view_radius, self.height, self.width
        )
        if self.knowledge == "shared":
            in_view = jnp.broadcast_to(grid.any_bits(in_view)[None], in_view.shape)
        return in_view

    def _sense(self, state: EnvState) -> EnvState:
        in_view = self._in_view_bits(state.positions)
        wp_rows, wp_cols = state.waypoints[:, 0], state.waypoints[:, 1]
        # Waypoint i is in agent a's view iff it lies in a's box (the same cells as ``in_view``,
        # read from k x n position differences instead of the packed masks).
        gap = jnp.abs(state.positions[:, None, :] - state.waypoints[None, :, :])  # (n, k, 2)
        wp_in_view = jnp.all(gap <= self.view_radius, axis=-1)  # (n, k)
        if self.knowledge == "shared":
            wp_in_view = jnp.broadcast_to(jnp.any(wp_in_view, axis=0), wp_in_view.shape)
        wp_done = state.waypoint_reached | grid.read_bits(state.obstacle_bits, wp_rows, wp_cols)
        return state.replace(
            seen_bits=state.seen_bits | in_view,
            known_covered_bits=(in_view & state.covered_bits[None])
            | (~in_view & state.known_covered_bits),
            known_reached=jnp.where(wp_in_view, wp_done[None], state.known_reached),
        )

    def _initial_state(
        self, key: jax.Array, grid_map: GridMap, waypoints: jax.Array | None
    ) -> EnvState:
        h, w, n, k = self.height, self.width, self.num_agents, self.num_waypoints
        key_start, key_wp = jax.random.split(key)
        free = ~grid_map.obstacles
        marked = grid_map.starts & free
        candidates = jnp.where(jnp.any(marked), marked, free).reshape(-1)
        if self.mover_layout is not None:  # agents never start on a hand-placed mover's cell
            cells = jnp.asarray(self.mover_layout.arrays()[0])
            candidates &= ~movers.cell_mask(cells, h, w).reshape(-1)
        if self.start == "corner":
            dist = grid.distance_field(free, corner_mask(h, w)).reshape(-1)
            # A stable sort over row-major cells breaks distance ties row-major, as the protocol says.
            order_key = jnp.where(candidates, jnp.minimum(dist, h * w), h * w + 1)
            start_index = jnp.argsort(order_key, stable=True)[:n]
        else:
            scores = jnp.where(candidates, jax.random.uniform(key_start, (h * w,)), -1.0)
            start_index = jax.lax.top_k(scores, n)[1]
        positions = jnp.stack([start_index // w, start_index % w], axis=1).astype(jnp.int32)
        start_cells = jnp.zeros((h * w,), bool).at[start_index].set(True).reshape(h, w)
        obstacles = ~grid.reachable(
            free, start_cells & free
        )  # repair: unreachable cells are obstacles
        if waypoints is None:
            scores = jnp.where(~obstacles.reshape(-1), jax.random.uniform(key_wp, (h * w,)), -1.0)
            wp_index = jax.lax.top_k(scores, k)[1] if k > 0 else jnp.zeros((0,), jnp.int32)
            waypoints = jnp.stack([wp_index // w, wp_index % w], axis=1)
        waypoints = jnp.asarray(waypoints, jnp.int32).reshape(k, 2)
        agent_ids = jnp.arange(n, dtype=jnp.int16)
        covered_by = (
            jnp.full((h, w), -1, jnp.int16).at[positions[:, 0], positions[:, 1]].set(agent_ids)
        )
        at_waypoint = jnp.all(positions[:, None, :] == waypoints[None, :, :], axis=-1)
        no_cells = jnp.zeros((n, h, grid.num_words(w)), jnp.uint32)
        state = EnvState(
            obstacle_bits=grid.pack_bits(obstacles),
            covered_bits=grid.pack_bits(start_cells),
            covered_by=covered_by,
            positions=positions,
            start_positions=positions,
            # greedy_split's parts, from the team's start positions and the grid size only.
            region_bits=split_bits(positions, h, w),
            seen_bits=no_cells,
            known_covered_bits=no_cells,
            waypoints=waypoints,
            waypoint_reached=jnp.any(at_waypoint, axis=0),
            known_reached=jnp.zeros((n, k), bool),
            time=jnp.int32(0),
            collisions=jnp.zeros((n,), jnp.int32),
            overlap=jnp.zeros((n,), jnp.int32),
            num_coverable=jnp.sum(~obstacles).astype(jnp.int32),
            **self._initial_movers(key, ~obstacles, positions),
        )
        return self._sense(state)

    def _initial_movers(self, key: jax.Array, free: jax.Array, positions: jax.Array) -> dict:
        """The ``mover_*`` fields at reset: ``num_movers`` distinct free cells no agent starts
        on (``movers.place_movers``), patrols drawn from them (``movers.draw_patrols``), keys
        folded from the reset key (so an env without movers draws exactly what it did); or the
        hand-placed ``mover_layout``'s cells and cycles."""
        m = self.num_movers
        k_place, k_patrol, walk_key = movers.episode_keys(key)
        if self.mover_layout is not None:
            cells, cycles, lengths = map(jnp.asarray, self.mover_layout.arrays())
        else:
            cells = movers.place_movers(k_place, free, positions, m)
            if self.mover_rule == "patrol" and m:
                cycles, lengths = movers.draw_patrols(k_patrol, free, cells, self.patrol_reach)
            else:
                cycles, lengths = cells[:, None, :], jnp.ones((m,), jnp.int32)
        return {
            "mover_positions": cells,
            "mover_phase": jnp.zeros((m,), jnp.int32),
            "mover_heading": jnp.ones((m,), jnp.int32),
            "mover_cycles": cycles,
            "mover_lengths": lengths,
            "mover_key": walk_key,
        }

    # ------------------------------------------------------------------ observation

    def _observe_agent(
        self,
        state: EnvState,
        params: EnvParams,
        position: jax.Array,  # (2,)
        seen_bits: jax.Array,  # (H, words) packed
        known_covered_bits: jax.Array,  # (H, words) packed
        known_reached: jax.Array,  # (k,)
        sees_agent: jax.Array,  # (n,)
        region_bits: jax.Array,  # (H, words) packed, the agent's part of the split
        sees_mover: jax.Array,  # (m,)
    ) -> Observation:
        """One agent's observation from its own knowledge (vmapped over agents by ``observe``).

        The window, the action mask and the BFS hints read the agent's knowledge as packed grids
        (``_known_bits``), the knowledge map as booleans (``_knowledge_map``); the layout is
        documented in the class docstring.
        """
        known = self._known_bits(
            state, seen_bits, known_covered_bits, known_reached, sees_agent, sees_mover
        )
        moves = self._agent_moves(position, known)
        target_step, split_step = self._agent_targets(position, known, moves, region_bits)
        knowledge_map = self._knowledge_map(
            state, position, seen_bits, known_covered_bits, known_reached, sees_agent, sees_mover
        )
        return Observation(
            grid=self._agent_window(position, seen_bits, known),
            features=self._agent_features(position, known, moves),
            action_mask=moves.action_mask,
            map=knowledge_map,
            target=target_step.astype(jnp.float32),
            split=split_step.astype(jnp.float32),
        )

    def _known_bits(
        self,
        state: EnvState,
        seen_bits: jax.Array,
        known_covered_bits: jax.Array,
        known_reached: jax.Array,
        sees_agent: jax.Array,
        sees_mover: jax.Array,
    ) -> _KnownBits:
        """One agent's knowledge as packed (H, words) grids (``_observe_agent``'s arguments).

        The BFS hints and the window run on the packed masks directly (no unpack / re-pack).
        Agents in view and unreached waypoints are ORs of one-cell grids here, for the window, the
        action mask and the waypoint hints, which read words; the knowledge map builds them as
        booleans (scatters), which XLA builds faster (the map path ran 1.7x slower from unpacked
        words in an A/B at B = 256).
        """
        h, w = self.height, self.width
        obstacle_bits = seen_bits & state.obstacle_bits  # known obstacles
        open_bits = ~obstacle_bits & self._full_bits
        known_cov_bits = known_covered_bits & seen_bits
        rows, cols = state.positions[:, 0], state.positions[:, 1]
        others_bits = grid.marked_bits(rows, cols, sees_agent, h, w)
        if self.num_movers:  # movers in view: the same current-only channel as agents
            m_rows, m_cols = state.mover_positions[:, 0], state.mover_positions[:, 1]
            others_bits = others_bits | grid.marked_bits(m_rows, m_cols, sees_mover, h, w)
        wp_open = ~known_reached
        wp_bits = grid.marked_bits(state.waypoints[:, 0], state.waypoints[:, 1], wp_open, h, w)
        return _KnownBits(obstacle_bits, open_bits, known_cov_bits, others_bits, wp_bits)

    def _agent_window(
        self, position: jax.Array, seen_bits: jax.Array, known: _KnownBits
    ) -> jax.Array:
        """The agent's (S, S, C) window of ``constants.CHANNELS``."""
        channel_bits = jnp.stack(
            [
                known.obstacle,
                known.covered,
                ~seen_bits,
                known.others,
                known.waypoints & ~known.obstacle,
            ]
        )  # (C, H, words), constants.CHANNELS
        # Off-grid cells read as known obstacles, nothing else.
        pad_value = jnp.zeros((len(constants.CHANNELS),), bool).at[constants.CH_OBSTACLE].set(True)
        return grid.window_bits(
            channel_bits, position[0], position[1], self.obs_radius, self.width, pad_value
        )

    def _agent_moves(self, position: jax.Array, known: _KnownBits) -> _AgentMoves:
        """The agent's four neighbours: clipped cells, open ones and the action mask."""
        h, w = self.height, self.width
        nbr = position[None, :] + jnp.asarray(constants.MOVES)  # (4, 2)
        inside = (nbr[:, 0] >= 0) & (nbr[:, 0] < h) & (nbr[:, 1] >= 0) & (nbr[:, 1] < w)
        safe = jnp.clip(nbr, 0, jnp.array([[h - 1, w - 1]]))
        nbr_open = inside & ~grid.read_bits(known.obstacle, safe[:, 0], safe[:, 1])
        action_mask = nbr_open & ~grid.read_bits(known.others, safe[:, 0], safe[:, 1])
        return _AgentMoves(safe, nbr_open, action_mask)

    def _towards(
        self, known: _KnownBits, moves: _AgentMoves, targets: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The step hint towards the packed ``targets`` (per move: 0 on a shortest path, 0.5 one
        longer, 1 otherwise) and the distance hint ((nearest + 1) / (H + W), at most 1)."""
        h, w = self.height, self.width
        # slack 2: the step hint clips at 2 more than the nearest
        d = grid.distances_at_packed(known.open, targets, moves.cells, moves.open, slack=2)
        best = jnp.min(d)
        step = jnp.where(d >= grid.UNREACHED, 1.0, jnp.clip(d - best, 0, 2) / 2.0)
        distance = jnp.where(best >= grid.UNREACHED, 1.0, (best + 1.0) / (h + w))
        return step, jnp.minimum(distance, 1.0)

    def _agent_features(
        self, position: jax.Array, known: _KnownBits, moves: _AgentMoves
    ) -> jax.Array:
        """The agent's 13 features: the frontier and waypoint hints, position, known coverage."""
        h, w = self.height, self.width
        frontier_step, frontier_dist = self._towards(known, moves, ~known.covered & known.open)
        if self.num_waypoints > 0:
            wp_step, wp_dist = self._towards(known, moves, known.waypoints & known.open)
        else:
            wp_step, wp_dist = jnp.ones((4,)), jnp.float32(1.0)
        known_cov_fraction = grid.count_bits(known.covered) / jnp.maximum(
            grid.count_bits(known.open), 1
        )
        return jnp.concatenate(
            [
                frontier_step,
                wp_step,
                jnp.stack(
                    [
                        frontier_dist,
                        wp_dist,
                        position[0] / (h - 1),
                        position[1] / (w - 1),
                        known_cov_fraction,
                    ]
                ),
            ]
        ).astype(jnp.float32)

    def _agent_targets(
        self, position: jax.Array, known: _KnownBits, moves: _AgentMoves, region_bits: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The step hints towards the nearest frontier cell and towards greedy_split's target."""
        frontier_bits = ~known.covered & known.open
        me_bits = grid.cell_bits(position[:1], position[1:], self.height, self.width)[0]
        nearest = grid.first_nearest_packed(known.open, me_bits, frontier_bits)
        target_step, _ = self._towards(known, moves, nearest)
        # greedy_split's target: the nearest such cell in the agent's own part, else ``nearest``.
        own = grid.first_nearest_packed(known.open, me_bits, frontier_bits & region_bits)
        split_step, _ = self._towards(known, moves, jnp.where(jnp.any(own != 0), own, nearest))
        return target_step, split_step

    def _knowledge_map(
        self,
        state: EnvState,
        position: jax.Array,
        seen_bits: jax.Array,
        known_covered_bits: jax.Array,
        known_reached: jax.Array,
        sees_agent: jax.Array,
        sees_mover: jax.Array,
    ) -> jax.Array:
        """The agent's (H, W, 7) knowledge map of ``constants.MAP_CHANNELS``, from booleans."""
        h, w = self.height, self.width
        seen = grid.unpack_bits(seen_bits, w)
        known_covered = grid.unpack_bits(known_covered_bits, w)
        known_obstacle = seen & state.obstacles
        rows, cols = state.positions[:, 0], state.positions[:, 1]
        others = jnp.zeros((h, w), bool).at[rows, cols].max(sees_agent)
        if self.num_movers:
            m_rows, m_cols = state.mover_positions[:, 0], state.mover_positions[:, 1]
            others = others.at[m_rows, m_cols].max(sees_mover)
        wp_map = (
            jnp.zeros((h, w), bool)
            .at[state.waypoints[:, 0], state.waypoints[:, 1]]
            .max(~known_reached)
        )
        me = jnp.zeros((h, w), bool).at[position[0], position[1]].set(True)
        known_cov = known_covered & seen
        return jnp.stack(
            [
                ~seen,
                seen & ~state.obstacles & ~known_cov,
                known_cov,
                known_obstacle,
                me,
                others,
                wp_map & ~known_obstacle,
            ],
            axis=-1,
        )  # (H, W, 7), constants.MAP_CHANNELS

    # ------------------------------------------------------------------ validation

    def _validate_actions(self, actions: jax.Array) -> None:
        if not is_concrete(actions):
            return
        values = np.asarray(actions)
        if values.shape != (self.num_agents,):
            raise ValueError(f"actions must have shape ({self.num_agents},), got {values.shape}")
        bad = values[(values < 0) | (values >= constants.NUM_ACTIONS)]
        if bad.size:
            raise ValueError(f"actions must be in 0..3 (up, down, left, right), got {bad.tolist()}")

    def validate_map(self, grid_map: GridMap) -> None:
        """Raises ``ValueError`` if a concrete map does not fit this env (traced maps are skipped)."""
        if not is_concrete(grid_map):
            return
        shape = tuple(np.shape(grid_map.obstacles))
        if shape != (self.height, self.width) or np.shape(grid_map.starts) != shape:
            raise ValueError(
                f"map must be {self.height}x{self.width} (obstacles and starts), got {shape}"
                f" and {tuple(np.shape(grid_map.starts))}"
            )
        available, has_marks = start_candidates(grid_map.obstacles, grid_map.starts)
        kind = "start cells 'S'" if has_marks else "free cells"
        if available < self.num_agents:
            raise ValueError(f"map has {available} {kind}, fewer than num_agents={self.num_agents}")
        if self.num_movers:
            free = int(np.sum(~np.asarray(grid_map.obstacles, bool)))
            movers.check_mover_count(self.num_movers, free, self.num_agents)

    def _validate_waypoints(self, waypoints: jax.Array | None) -> None:
        if waypoints is None or not is_concrete(waypoints):
            return
        wp = np.asarray(waypoints)
        if wp.shape != (self.num_waypoints, 2):
            raise ValueError(f"waypoints must have shape ({self.num_waypoints}, 2), got {wp.shape}")
        bad = (wp[:, 0] < 0) | (wp[:, 0] >= self.height) | (wp[:, 1] < 0) | (wp[:, 1] >= self.width)
        if bad.any():
            raise ValueError(
                f"waypoints {wp[bad].tolist()} lie outside the {self.height}x{self.width} grid"
            )


# Public entry points validate concrete inputs, then run these: compiled with the env static, so
# JAX's own cache keys them on equal envs (``GridCoverage.__eq__``), not on each object's bound
# methods. Called under a caller's jit they are simply inlined.
_static_env = functools.partial(jax.jit, static_argnums=0)


@_static_env
def _reset_jit(env, key, params, waypoints):
    return env._reset(key, params, waypoints)


@_static_env
def _reset_to_jit(env, key, grid_map, params, waypoints):
    return env._reset_to(key, grid_map, params, waypoints)


@_static_env
def _step_jit(env, key, state, actions, params):
    return env._step(key, state, actions, params)


@_static_env
def _step_core_jit(env, key, state, actions, params):
    return env._step_core(key, state, actions, params)


@_static_env
def _observe_jit(env, state, params):
    return env._observe(state, params)
