"""jaxgen: DeepGen (GA waypoints + Double DQN) multi-agent coverage in JAX."""

from jaxgen._version import __version__
from jaxgen.env import (  # noqa: E402
    AutoReset,
    EnvParams,
    EnvState,
    GridCoverage,
    GridMap,
    Observation,
    coverage,
    from_ascii,
    make,
    registered_environments,
)

__all__ = [
    "AutoReset",
    "EnvParams",
    "EnvState",
    "GridCoverage",
    "GridMap",
    "Observation",
    "__version__",
    "coverage",
    "from_ascii",
    "make",
    "registered_environments",
]
