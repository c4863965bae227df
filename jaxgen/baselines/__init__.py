"""Controllers and classical baselines, all with the one ``Policy`` signature (``jaxgen.policy``).

``Policy``, ``make_rollout`` and friends live in ``jaxgen.policy``; they are re-exported here
because every baseline user needs them next to the controllers.
"""

from jaxgen.baselines.oracle import oracle_env, oracle_planner, plan_tours
from jaxgen.baselines.planning import (
    PlannerState,
    assign_waypoints,
    greedy_frontier,
    greedy_split,
    make_planner,
    split_regions,
    waypoint_follower,
    waypoints_only,
)
from jaxgen.baselines.random_walk import random_walk
from jaxgen.baselines.routing import RoutePlans, routing_oracle
from jaxgen.policy import (
    Policy,
    PolicyState,
    RolloutCarry,
    Trace,
    make_rollout,
    masked_uniform,
    rollout_keys,
)

__all__ = [
    "PlannerState",
    "Policy",
    "PolicyState",
    "RolloutCarry",
    "RoutePlans",
    "Trace",
    "assign_waypoints",
    "greedy_frontier",
    "greedy_split",
    "make_planner",
    "make_rollout",
    "masked_uniform",
    "oracle_env",
    "oracle_planner",
    "plan_tours",
    "random_walk",
    "rollout_keys",
    "routing_oracle",
    "split_regions",
    "waypoint_follower",
    "waypoints_only",
]
