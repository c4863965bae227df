"""Checks that every controller must pass: ``check_policy(env, policy)``.

The baseline, GA (waypoint follower) and DDQN tests all call it, so a new controller gets the same
contract checked in one line:

    from jaxgen.testing import check_policy
    check_policy(env, greedy_frontier(env))

It records short episodes of the policy on one map (a ``lax.scan`` like ``make_rollout``'s, with
its key derivation, jitted and vmapped over keys), then checks that

1. every action is int32, one per agent, in ``[0, NUM_ACTIONS)``;
2. it is vmappable and deterministic in its key: ``jax.jit(policy.act)`` on one team, outside the
   vmapped scan, repeats the recorded actions for the same key;
3. it never reads the true map: at every recorded step, flipping every cell that no agent has
   sensed yet (obstacle <-> free, covered <-> uncovered) in the state leaves what it is given
   (``env.agent_knowledge``, ``env.observe``) and its actions bit-equal. (A policy that closes
   over a map of its own is beyond any such check.)
4. it compiles once: the jitted episode over several keys traces ``init`` and ``act`` once for two
   calls with new keys and new parameter values (``chex.assert_max_traces``; the check clears
   chex's trace counter first).

A failed check raises ``AssertionError`` naming the policy and the property.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxgen._jit import one_program_when_eager
from jaxgen.baselines import Policy, rollout_keys
from jaxgen.env import EnvParams, EnvState, GridCoverage, GridMap, Observation, constants

__all__ = ["check_policy", "hide_unseen"]


@struct.dataclass
class _Step:
    """One recorded decision: the inputs of ``policy.act``, its actions, and its actions with the
    unsensed cells of the state flipped (``hide_unseen``)."""

    key: jax.Array  # the act key
    state: EnvState  # the state the action was chosen in
    obs: Observation
    policy_state: Any
    actions: jax.Array  # (n,)
    actions_flipped: jax.Array  # (n,) the same decision in the flipped world
    inputs_equal: jax.Array  # () knowledge and observation equal in the flipped world
    num_unseen: jax.Array  # () cells no agent has sensed (flipped)


def hide_unseen(state: EnvState) -> tuple[EnvState, jax.Array]:
    """(state with every cell no agent has sensed flipped, number of such cells).

    Flipped: obstacle <-> free and covered <-> uncovered. Nothing an agent may know changes, so
    ``env.agent_knowledge`` and ``env.observe`` of the result must equal those of ``state``.
    """
    unseen = ~jnp.any(state.seen, axis=0)
    other = state.replace(obstacles=state.obstacles ^ unseen, covered=state.covered ^ unseen)
    return other, jnp.sum(unseen)


def _recorded_episode(env: GridCoverage, policy: Policy, num_steps: int, probe: Policy):
    """(key, map, params, waypoints) -> _Step stacked over ``num_steps``; keys as in make_rollout.

    ``probe`` (the same policy, not trace-counted) decides again in the flipped world, in the
    same program, so any difference is the policy's (or the env's) doing.
    """

    def episode(key, grid_map, params, waypoints):
        key_reset, key_init, key_run = rollout_keys(key)
        obs, state = env.reset_to(key_reset, grid_map, params, waypoints)
        policy_state = policy.init(key_init, env.agent_knowledge(state))

        def step(carry, key_step):
            obs, state, policy_state = carry
            key_act, key_env = jax.random.split(key_step)
            knowledge = env.agent_knowledge(state)
            actions, next_policy_state = policy.act(key_act, knowledge, obs, policy_state)
            other, num_unseen = hide_unseen(state)
            knowledge_other, obs_other = env.agent_knowledge(other), env.observe(other, params)
            flipped, _ = probe.act(key_act, knowledge_other, obs_other, policy_state)
            same = jax.tree.map(
                lambda a, b: jnp.all(a == b), (knowledge, obs), (knowledge_other, obs_other)
            )
            inputs_equal = jnp.all(jnp.stack(jax.tree.leaves(same)))
            record = _Step(
                key_act, state, obs, policy_state, actions, flipped, inputs_equal, num_unseen
            )
            obs, state, *_ = env.step(key_env, state, actions, params)
            return (obs, state, next_policy_state), record

        keys = jax.random.split(key_run, num_steps)
        _, steps = jax.lax.scan(step, (obs, state, policy_state), keys)
        return steps

    return episode


def _index(tree: Any, i: int, t: int) -> Any:
    return jax.tree.map(lambda x: x[i, t], tree)


_index = one_program_when_eager(_index, static_argnums=(1, 2))


def check_policy(
    env: GridCoverage,
    policy: Policy,
    grid_map: GridMap | None = None,
    params: EnvParams | None = None,
    waypoints: jax.Array | None = None,
    *,
    num_steps: int = 8,
    num_keys: int = 3,
    key: jax.Array | None = None,
) -> None:
    """Checks the contract of the module docstring for ``policy`` in ``env``.

    (Longer than 60 lines: the four checks run in sequence on one recorded episode, each with
    its own assertion message; splitting them would re-run the episode per check.)

    Args:
      env: the environment; keep it tiny (e.g. 6 x 7), each check compiles a few programs.
      policy: the controller.
      grid_map: the map (default: one drawn by ``env.map_generator``). The agents must leave some
        cell unsensed during the first ``num_steps`` steps, or the true-map check has nothing to
        flip (``ValueError``).
      params: environment parameters (default ``env.default_params``).
      waypoints: int32[k, 2], or None for the env's random waypoints.
      num_steps: steps recorded per episode.
      num_keys: episodes (keys) per batch, at least 2.
      key: PRNG key of the episodes (default ``jax.random.key(0)``).

    Raises:
      AssertionError: the policy breaks the contract.
      ValueError: bad arguments, or no recorded state leaves a cell unsensed.
    """
    if num_keys < 2 or num_steps < 1:
        raise ValueError(f"need num_keys >= 2 and num_steps >= 1, got {num_keys}, {num_steps}")
    params = env.default_params if params is None else params
    key = jax.random.key(0) if key is None else key
    key_map, key_a, key_b = jax.random.split(key, 3)
    if grid_map is None:
        grid_map = env.map_generator(key_map, params)
    name = policy.name
    n = env.num_agents
    keys = jax.random.split(key_a, num_keys)

    # 4 (set up first). The episode traces ``init`` and ``act`` once, whatever the later calls.
    chex.clear_trace_counter()  # assert_max_traces counts by source: earlier checks share it

    def init_once(key, knowledge):
        return policy.init(key, knowledge)

    def act_once(key, knowledge, obs, policy_state):
        return policy.act(key, knowledge, obs, policy_state)

    counted = Policy(
        name, chex.assert_max_traces(init_once, n=1), chex.assert_max_traces(act_once, n=1)
    )
    episode = _recorded_episode(env, counted, num_steps, policy)
    batched = jax.jit(jax.vmap(episode, in_axes=(0, None, None, None)))
    steps = batched(keys, grid_map, params, waypoints)
    # New keys and new parameter values reuse the traced episode (else AssertionError).
    other = params.replace(
        coverage_reward=params.coverage_reward * 2, step_cost=params.step_cost + 0.5
    )
    more = batched(jax.random.split(key_b, num_keys), grid_map, other, waypoints)

    # 1. int32[n] actions in [0, NUM_ACTIONS).
    for batch in (more, steps):
        actions = np.asarray(batch.actions)  # ends as the first batch's actions
        assert actions.shape == (num_keys, num_steps, n), (name, "actions shape", actions.shape)
        assert actions.dtype == np.int32, (name, "actions dtype", actions.dtype)
        bad = actions[(actions < 0) | (actions >= constants.NUM_ACTIONS)]
        assert bad.size == 0, (name, "actions outside [0, NUM_ACTIONS)", bad.tolist())

    # 2. vmappable and deterministic in its key: ``jit(act)`` on one agent team, outside the
    # vmapped scan, repeats the recorded actions (twice).
    act = jax.jit(policy.act)
    for i, t in sorted({(0, 0), (num_keys - 1, num_steps - 1)}):
        step = _index(steps, i, t)
        knowledge = env.agent_knowledge(step.state)
        for _ in range(2):
            again, _ = act(step.key, knowledge, step.obs, step.policy_state)
            assert np.array_equal(np.asarray(again), actions[i, t]), (name, "same key", i, t)

    # 3. never reads the true map: flipping the unsensed cells changes no action.
    if not np.any(np.asarray(steps.num_unseen) > 0):
        raise ValueError(
            f"the agents sensed every cell in {num_steps} steps: nothing to flip; use a larger"
            " map, a smaller view_radius or fewer steps"
        )
    leaks = np.argwhere(~np.asarray(steps.inputs_equal))
    assert leaks.size == 0, (name, "knowledge/observation reveal unsensed cells at", leaks)
    flipped = np.asarray(steps.actions_flipped)
    differ = np.argwhere(np.any(flipped != actions, axis=-1))
    assert differ.size == 0, (name, "actions depend on unsensed cells at (key, step)", differ)
