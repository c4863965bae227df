"""The one policy signature shared by every controller (baselines, GA followers, DDQN) and the
rollout that runs any of them.

A policy is a pair of pure, *unbatched* functions over one environment (all its agents at once);
callers ``vmap`` them over environments, maps or population members:

    policy_state = policy.init(key, knowledge)
    actions, policy_state = policy.act(key, knowledge, obs, policy_state)

``knowledge`` is ``GridCoverage.agent_knowledge(state)`` (what the agents know, nothing more) and
``obs`` the env's ``Observation``; ``actions`` is int32[n]. A policy never reads the true map.
``make_rollout`` runs one episode of any policy as a single ``lax.scan`` (vmap it over maps);
``masked_uniform`` draws a uniform move among those not known to be blocked (random walk,
epsilon-greedy exploration).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxgen._pytree import pytree_dataclass
from jaxgen.env import EnvParams, EnvState, GridCoverage, GridMap, Knowledge, Observation, coverage

PolicyState = Any  # any pytree


class Policy(NamedTuple):
    """A named pair of pure functions (see the module docstring)."""

    name: str
    init: Callable[[jax.Array, Knowledge], PolicyState]
    act: Callable[[jax.Array, Knowledge, Observation, PolicyState], tuple[jax.Array, PolicyState]]


def masked_uniform(key: jax.Array, action_mask: jax.Array) -> jax.Array:
    """int32[...]: per row of ``action_mask`` (bool[..., 4]) a uniform allowed move, any if none is."""
    mask = jnp.where(jnp.any(action_mask, axis=-1, keepdims=True), action_mask, True)
    logits = jnp.where(mask, 0.0, -jnp.inf)
    return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)


@pytree_dataclass
class MoveHistory:
    """Where each agent was one and two moves ago: its own history, all an unstick rule reads."""

    previous_positions: jax.Array  # (n, 2) int32
    older_positions: jax.Array  # (n, 2) int32

    @classmethod
    def start(cls, knowledge: Knowledge) -> MoveHistory:
        return cls(knowledge.positions, knowledge.positions)

    def advance(self, knowledge: Knowledge) -> MoveHistory:
        """The history after this step's move (``knowledge`` is the state the move is made in)."""
        return MoveHistory(knowledge.positions, self.previous_positions)


def stuck_or_oscillating(knowledge: Knowledge, history: MoveHistory) -> jax.Array:
    """bool[n]: the agent did not move on its last step (blocked), or it is back where it was two
    steps ago (A-B-A) while it senses another agent or a mover.

    The deadlock test of the planners' unstick rule (``jaxgen.baselines.planning``), also used by
    ``jaxgen.dqn.q_policy``: two agents meeting head on in a corridor, or shuttling in step
    around each other, repeat the same moves forever under deterministic policies; a random
    allowed move with some probability breaks the symmetry. Alone, A-B-A is a legitimate return
    from a dead end, hence the second test needs another agent in view.
    """
    positions = knowledge.positions
    stuck = jnp.all(positions == history.previous_positions, axis=1) & (knowledge.time > 0)
    oscillating = (
        jnp.all(positions == history.older_positions, axis=1)
        & (knowledge.time > 1)
        & (jnp.any(knowledge.sees_agent, axis=1) | jnp.any(knowledge.sees_mover, axis=1))
    )
    return stuck | oscillating


@pytree_dataclass
class RolloutCarry:
    key: jax.Array
    obs: Observation
    state: EnvState
    policy_state: PolicyState


@pytree_dataclass
class Trace:
    """Per-step team totals, stacked over T steps (index t = after step t + 1)."""

    coverage: jax.Array  # (T,) float32, share of coverable cells covered
    collisions: jax.Array  # (T,) int32, blocked moves this step
    overlap: jax.Array  # (T,) int32, agent-steps ending on an already covered cell this step
    waypoints_reached: jax.Array  # (T,) int32, waypoints newly reached this step
    reward: jax.Array  # (T,) float32, team reward this step
    states: EnvState | None = None  # (T, ...) the state after each step, if recorded


RolloutFn = Callable[
    [jax.Array, GridMap, EnvParams, "jax.Array | None"], tuple[EnvState, EnvState, Trace]
]


def rollout_keys(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(reset, policy init, steps) keys of a rollout: callers that need the same start state
    (e.g. to compute a budget before rolling out) derive it with this."""
    key_reset, key_init, key_run = jax.random.split(key, 3)
    return key_reset, key_init, key_run


def make_rollout(
    env: GridCoverage, policy: Policy, num_steps: int, record_states: bool = False
) -> RolloutFn:
    """Returns ``rollout(key, grid_map, params, waypoints) -> (initial_state, final_state, trace)``.

    The episode runs exactly ``num_steps`` steps whatever ``params.max_steps`` says (the env flags
    truncation but keeps stepping), so one rollout serves every budget T <= num_steps; coverage
    never decreases once every cell is covered. ``waypoints`` may be None (random waypoints when the
    env has any). Pure and unbatched: ``vmap`` it over keys, maps and waypoints. With
    ``record_states`` the trace also stacks every state (``trace.states``; for pictures, GIFs).
    """
    if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"num_steps must be an integer >= 1, got {num_steps!r}")

    def rollout(
        key: jax.Array, grid_map: GridMap, params: EnvParams, waypoints: jax.Array | None = None
    ) -> tuple[EnvState, EnvState, Trace]:
        key_reset, key_init, key_run = rollout_keys(key)
        obs, state = env.reset_to(key_reset, grid_map, params, waypoints)
        policy_state = policy.init(key_init, env.agent_knowledge(state))

        def step(carry: RolloutCarry, _: None) -> tuple[RolloutCarry, Trace]:
            key, key_act, key_env = jax.random.split(carry.key, 3)
            knowledge = env.agent_knowledge(carry.state)
            actions, policy_state = policy.act(key_act, knowledge, carry.obs, carry.policy_state)
            obs, state, reward, _, _, info = env.step(key_env, carry.state, actions, params)
            trace = Trace(
                coverage=coverage(state).astype(jnp.float32),
                collisions=jnp.sum(info["blocked"]).astype(jnp.int32),
                overlap=jnp.sum(~info["new_cells"]).astype(jnp.int32),
                waypoints_reached=jnp.sum(info["waypoints_reached"]).astype(jnp.int32),
                reward=jnp.sum(reward),
                states=state if record_states else None,
            )
            return RolloutCarry(key, obs, state, policy_state), trace

        carry = RolloutCarry(key_run, obs, state, policy_state)
        carry, trace = jax.lax.scan(step, carry, None, length=num_steps)
        return state, carry.state, trace

    return rollout
