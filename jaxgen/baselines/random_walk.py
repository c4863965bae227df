"""Random walk: each agent picks uniformly among the moves it does not know to be blocked."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxgen.baselines.base import Policy
from jaxgen.env import Knowledge, Observation


def masked_uniform(key: jax.Array, action_mask: jax.Array) -> jax.Array:
    """int32[...]: per row of ``action_mask`` (bool[..., 4]) a uniform allowed move, any if none is."""
    mask = jnp.where(jnp.any(action_mask, axis=-1, keepdims=True), action_mask, True)
    logits = jnp.where(mask, 0.0, -jnp.inf)
    return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)


def random_walk() -> Policy:
    def init(key: jax.Array, knowledge: Knowledge) -> None:
        del key, knowledge

    def act(key: jax.Array, knowledge: Knowledge, obs: Observation, state: None):
        del knowledge
        return masked_uniform(key, obs.action_mask), state

    return Policy("random_walk", init, act)
