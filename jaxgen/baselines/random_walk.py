"""Random walk: each agent picks uniformly among the moves it does not know to be blocked."""

from __future__ import annotations

import jax

from jaxgen.env import Knowledge, Observation
from jaxgen.policy import Policy, masked_uniform


def random_walk() -> Policy:
    def init(key: jax.Array, knowledge: Knowledge) -> None:
        del key, knowledge

    def act(key: jax.Array, knowledge: Knowledge, obs: Observation, state: None):
        del knowledge
        return masked_uniform(key, obs.action_mask), state

    return Policy("random_walk", init, act)
