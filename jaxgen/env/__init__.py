"""The grid-coverage environment: ``GridCoverage``, its types, map generators and wrappers, and
env v2's batch path (``BatchEnv``: B environments at once, batch axis last)."""

from jaxgen.env import constants
from jaxgen.env.batch import BatchState, CoreSpec
from jaxgen.env.batch_env import BatchEnv, BatchPool
from jaxgen.env.env import GridCoverage
from jaxgen.env.maps import (
    FixedMaps,
    Maze,
    RandomObstacles,
    Rooms,
    from_ascii,
    make_generator,
    to_ascii,
)
from jaxgen.env.movers import MoverLayout, parse_moving_map
from jaxgen.env.registry import EnvSpec, make, moving_map_env, registered_environments, spec
from jaxgen.env.types import (
    EnvParams,
    EnvState,
    GridMap,
    Knowledge,
    Observation,
    canonical_observation,
    coverage,
    covered_cells,
    observation_parts,
)
from jaxgen.env.wrappers import AutoReset, ResetPool

__all__ = [
    "AutoReset",
    "BatchEnv",
    "BatchPool",
    "BatchState",
    "CoreSpec",
    "canonical_observation",
    "observation_parts",
    "EnvParams",
    "EnvSpec",
    "EnvState",
    "FixedMaps",
    "GridCoverage",
    "GridMap",
    "Knowledge",
    "Maze",
    "MoverLayout",
    "Observation",
    "RandomObstacles",
    "ResetPool",
    "Rooms",
    "constants",
    "coverage",
    "covered_cells",
    "from_ascii",
    "make",
    "make_generator",
    "moving_map_env",
    "parse_moving_map",
    "registered_environments",
    "spec",
    "to_ascii",
]
