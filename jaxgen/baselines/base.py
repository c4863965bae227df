"""The one policy signature shared by every controller: baselines, GA followers and DDQN.

A policy is a pair of pure, *unbatched* functions over one environment (all its agents at once);
callers ``vmap`` them over environments, maps or population members:

    policy_state = policy.init(key, knowledge)
    actions, policy_state = policy.act(key, knowledge, obs, policy_state)

``knowledge`` is ``GridCoverage.agent_knowledge(state)`` (what the agents know, nothing more) and ``obs``
the env's ``Observation``; ``actions`` is int32[n]. A policy never reads the true map.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from jaxgen.env.types import Knowledge, Observation

PolicyState = Any  # any pytree


class Policy(NamedTuple):
    """A named pair of pure functions (see the module docstring)."""

    name: str
    init: Callable[[jax.Array, Knowledge], PolicyState]
    act: Callable[[jax.Array, Knowledge, Observation, PolicyState], tuple[jax.Array, PolicyState]]
