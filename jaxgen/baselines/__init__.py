"""Controllers and classical baselines, all with the one ``Policy`` signature (see ``base``)."""

from jaxgen.baselines.base import Policy, PolicyState
from jaxgen.baselines.planning import (
    PlannerState,
    assign_waypoints,
    greedy_frontier,
    make_planner,
    waypoint_follower,
)
from jaxgen.baselines.random_walk import masked_uniform, random_walk
from jaxgen.baselines.rollout import RolloutCarry, Trace, make_rollout, rollout_keys

__all__ = [
    "PlannerState",
    "Policy",
    "PolicyState",
    "RolloutCarry",
    "Trace",
    "assign_waypoints",
    "greedy_frontier",
    "make_planner",
    "make_rollout",
    "masked_uniform",
    "random_walk",
    "rollout_keys",
    "waypoint_follower",
]
