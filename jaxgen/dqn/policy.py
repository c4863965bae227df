"""Trained Q-networks as ``Policy`` objects, and saving/loading them with their provenance."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxgen._io import atomic_write_bytes
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.dqn.config import DQNConfig
from jaxgen.dqn.losses import masked_q
from jaxgen.dqn.network import QNetwork, action_scores, apply_q, q_network
from jaxgen.env import GridCoverage, Knowledge, Observation
from jaxgen.policy import MoveHistory, Policy, masked_uniform, stuck_or_oscillating

FORMAT = "jaxgen-qpolicy-v1"


def q_policy(
    network: QNetwork,
    params: Any,
    mask_actions: bool = True,
    epsilon: float = 0.0,
    name: str = "ddqn",
    unstick_prob: float = 0.0,
) -> Policy:
    """argmax_a Q(obs, a) (masked; minus the network's ``planner_bias`` term), epsilon-greedy
    with ``epsilon``, with the baselines' signature.

    A deterministic policy in a deterministic env repeats any loop it enters forever; a small
    ``epsilon`` (the usual DQN evaluation practice) breaks such loops. Results say which is used.
    ``unstick_prob`` > 0 adds the planners' unstick rule instead (``DQNConfig.unstick_prob``): an
    agent whose last move was blocked, or that is back where it was two steps ago while it senses
    another agent (``jaxgen.policy.stuck_or_oscillating``, its own position history, kept as the
    policy state), takes a uniformly random allowed move with that probability; elsewhere the
    policy is the greedy argmax. ``params`` may be traced (e.g. one seed's slice inside a
    ``vmap`` over seeds).
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
    if not 0.0 <= unstick_prob <= 1.0:
        raise ValueError(f"unstick_prob must be in [0, 1], got {unstick_prob!r}")

    def init(key: jax.Array, knowledge: Knowledge) -> MoveHistory | None:
        del key
        return MoveHistory.start(knowledge) if unstick_prob else None

    def act(key: jax.Array, knowledge: Knowledge, obs: Observation, state: MoveHistory | None):
        q = action_scores(network, apply_q(network, params, obs), obs)  # (n, A)
        if mask_actions:
            q = masked_q(q, obs.action_mask)
        greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
        if unstick_prob:
            key, key_random, key_unstick = jax.random.split(key, 3)
            unstick = stuck_or_oscillating(knowledge, state) & jax.random.bernoulli(
                key_unstick, unstick_prob, greedy.shape
            )
            greedy = jnp.where(unstick, masked_uniform(key_random, obs.action_mask), greedy)
            state = state.advance(knowledge)
        if epsilon == 0.0:
            return greedy, state
        key_explore, key_random = jax.random.split(key)
        explore = jax.random.bernoulli(key_explore, epsilon, greedy.shape)
        return jnp.where(explore, masked_uniform(key_random, obs.action_mask), greedy), state

    return Policy(name, init, act)


def env_spec(env: GridCoverage) -> dict[str, Any]:
    return {
        "height": env.height,
        "width": env.width,
        "num_agents": env.num_agents,
        "num_waypoints": env.num_waypoints,
        "view_radius": env.view_radius,
        "knowledge": env.knowledge,
        "obs_radius": env.obs_radius,
        # only with movers: files of the static env are as before
        **(
            {
                "moving_obstacles": env.num_movers,
                "mover_rule": env.mover_rule,
                "patrol_reach": env.patrol_reach,
            }
            if env.num_movers
            else {}
        ),  # fmt: skip
    }


def save_policy(
    path: str | os.PathLike,
    params: Any,
    config: DQNConfig,
    env: GridCoverage,
    seed: int,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Writes params + config + env spec + seed + version to one file, atomically."""
    path = Path(path)
    meta = {
        "format": FORMAT,
        "jaxgen_version": jaxgen_version,
        "jax_version": jax.__version__,
        "seed": int(seed),
        "config": config.to_dict(),
        "env": env_spec(env),
        **(extra or {}),
    }
    payload = {
        "meta": json.dumps(meta, sort_keys=True),
        "params": serialization.to_state_dict(jax.device_get(params)),
    }
    return atomic_write_bytes(path, serialization.msgpack_serialize(payload))


def load_policy(path: str | os.PathLike) -> tuple[Policy, GridCoverage, dict[str, Any]]:
    """Reads a saved policy: (policy, an env of the shape it was trained on, metadata).

    Raises:
      ValueError: the file is not a jaxgen policy or is corrupted.
    """
    path = Path(path)
    try:
        payload = serialization.msgpack_restore(path.read_bytes())
        meta = json.loads(payload["meta"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} is not a readable jaxgen policy file: {err}") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path} has format {meta.get('format')!r}, expected {FORMAT!r}")
    config = DQNConfig.from_dict(meta["config"])
    env = GridCoverage(**meta["env"])
    network = q_network(config, env.num_actions)
    obs, _ = jax.eval_shape(env.reset, jax.random.key(0), env.default_params)
    one = jax.tree.map(lambda x: jnp.zeros((1, *x.shape[1:]), x.dtype), obs)
    template = jax.eval_shape(network.init, jax.random.key(0), one)
    try:
        params = serialization.from_state_dict(template, payload["params"])
        params = jax.tree.map(jnp.asarray, params)
        for t, p in zip(jax.tree.leaves(template), jax.tree.leaves(params), strict=True):
            if t.shape != np.shape(p):
                raise ValueError(f"parameter shape {np.shape(p)} != expected {t.shape}")
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} holds parameters that do not fit its config: {err}") from None
    return (
        q_policy(network, params, config.mask_actions, unstick_prob=config.unstick_prob),
        env,
        meta,
    )
