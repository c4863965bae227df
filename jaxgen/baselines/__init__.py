"""Controllers and classical baselines, all with the one ``Policy`` signature (see ``base``)."""

from jaxgen.baselines.base import Policy, PolicyState
from jaxgen.baselines.random_walk import masked_uniform, random_walk
from jaxgen.baselines.rollout import RolloutCarry, Trace, make_rollout

__all__ = [
    "Policy",
    "PolicyState",
    "RolloutCarry",
    "Trace",
    "make_rollout",
    "masked_uniform",
    "random_walk",
]
