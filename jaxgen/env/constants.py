"""Action, channel and feature layout of the grid-coverage environment."""

import numpy as np

# Actions: index -> (row delta, column delta). Row 0 is the top of the grid.
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
NUM_ACTIONS = 4
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)  # (4, 2)
ACTION_NAMES = ("up", "down", "left", "right")

# Observation grid channels.
CHANNELS = ("obstacle", "covered", "unknown", "agent", "waypoint")
CH_OBSTACLE, CH_COVERED, CH_UNKNOWN, CH_AGENT, CH_WAYPOINT = range(len(CHANNELS))

# Channels of the allocentric knowledge map (``Observation.map``): the paper's DDQN state, every
# cell of the grid as the agent knows it. Exactly one of the first four is set per cell.
MAP_CHANNELS = (
    "unknown",  # not sensed yet
    "free",  # known free, not known to be covered
    "covered",  # known covered
    "obstacle",  # known obstacle
    "self",  # the agent's own position
    "agent",  # another agent in view now
    "waypoint",  # a waypoint the agent does not know to be reached (not on a known obstacle)
)
(
    MAP_UNKNOWN,
    MAP_FREE,
    MAP_COVERED,
    MAP_OBSTACLE,
    MAP_SELF,
    MAP_AGENT,
    MAP_WAYPOINT,
) = range(len(MAP_CHANNELS))

# Named inputs of a Q-network (``DQNConfig.observation``): which ``Observation`` field each reads.
#   grid   -> Observation.map      the paper's state: the whole knowledge map, allocentric
#   window -> Observation.grid     an egocentric S x S window (a jaxgen variant)
#   hints  -> Observation.features the 13 shortest-path hint features (a jaxgen variant)
#   target -> Observation.target   per move, towards the greedy planner's target (a jaxgen variant)
#   split  -> Observation.split    per move, towards greedy_split's target (a jaxgen variant)
# Sums such as "grid+hints" feed both (in this order: grid, window, hints, target, split).
OBSERVATION_PARTS = {
    "grid": "map",
    "window": "grid",
    "hints": "features",
    "target": "target",
    "split": "split",
}
# The parts that are per-agent feature vectors (the others are maps: grid, window).
VECTOR_PARTS = ("hints", "target", "split")
# The parts with a per-move planner cost (0 on a shortest path to a planner's target), in the
# order the planner prior / bias prefers them (dqn.network.planner_step): greedy_split's target,
# greedy's target, then the hints' nearest not-known-covered cell.
PLANNER_PARTS = ("split", "target", "hints")

# Observation feature vector layout.
FEATURES = (
    # For each move: 0 if the neighbour lies on a shortest known path to the nearest cell the agent
    # does not know to be covered, 0.5 if one step longer, 1 if two or more, blocked or no such cell.
    "frontier_up",
    "frontier_down",
    "frontier_left",
    "frontier_right",
    # The same towards the nearest waypoint the agent does not know to be reached.
    "waypoint_up",
    "waypoint_down",
    "waypoint_left",
    "waypoint_right",
    "frontier_distance",  # BFS distance to the nearest such cell / (H + W), clipped to 1
    "waypoint_distance",  # same for waypoints (1 when none is left)
    "row",  # row / (H - 1)
    "col",  # column / (W - 1)
    "known_covered_fraction",  # cells known covered / cells not known to be obstacles
)
NUM_FEATURES = len(FEATURES)
# The per-move frontier features (up, down, left, right) and the nearest-frontier distance.
FRONTIER_STEP = slice(FEATURES.index("frontier_up"), FEATURES.index("frontier_right") + 1)
FRONTIER_DISTANCE = FEATURES.index("frontier_distance")

# ``Observation.target`` (the observation part ``target``), per move up, down, left, right: 0 if
# the neighbour lies on a shortest known path to the greedy frontier planner's target, 0.5 if one
# step longer, 1 if two or more, blocked or no target. The target is the first cell in row-major
# order among the nearest cells (BFS through cells not known to be obstacles, other agents
# ignored, as for the hints) that the agent does not know to be covered: the cell
# ``baselines.greedy_frontier`` heads for when no other agent is in view.
TARGET_FEATURES = ("target_up", "target_down", "target_left", "target_right")
NUM_TARGET_FEATURES = len(TARGET_FEATURES)

# ``Observation.split`` (the observation part ``split``): the same per-move values towards the
# target of ``baselines.greedy_split``: the first cell in row-major order among the nearest cells
# not known covered in the agent's own part of ``grid.split_regions`` (a balanced split of the
# grid built from the team's start positions and the grid size only, what greedy_split uses),
# else among all cells not known covered (other agents ignored, as for ``target``).
SPLIT_FEATURES = ("split_up", "split_down", "split_left", "split_right")
NUM_SPLIT_FEATURES = len(SPLIT_FEATURES)

KNOWLEDGE_MODES = ("private", "shared")
START_MODES = ("corner", "random")
