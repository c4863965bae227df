"""Named environments: ``make(name, **overrides) -> (env, params)``, as gymnax, xminigrid, navix
and jumanji do it.

Every name fixes a map family of the protocol (``docs/protocol.md``) (generator, grid size, obstacle density) and the
knowledge mode; the agent count, waypoints, sensing, budget and rewards are overrides::

    env, params = jaxgen.make("Coverage-Paper-v0", num_agents=5)
    obs, state = env.reset(jax.random.key(0), params)

Names (``registered_environments()``):

============================== ======== ======= ======= ========= ====
name                           family   size    density knowledge T
============================== ======== ======= ======= ========= ====
Coverage-Paper-v0              random   10x10   0.2     private   100
Coverage-Paper-Shared-v0       random   10x10   0.2     shared    100
Coverage-Random-10x10-p0.1-v0  random   10x10   0.1     private   100
Coverage-Random-10x10-p0.3-v0  random   10x10   0.3     private   100
Coverage-Random-16x16-v0       random   16x16   0.2     private   256
Coverage-Random-32x32-v0       random   32x32   0.2     private   1024
Coverage-Random-7x13-v0        random   7x13    0.2     private   100
Coverage-Maze-11x11-v0         maze     11x11   -       private   121
Coverage-Rooms-14x14-v0        rooms    14x14   -       private   196
============================== ======== ======= ======= ========= ====

Moving obstacles (``moving_obstacles=k`` movers, ``docs/moving.md``): the same families with
k movers that walk at random (``mover_rule="random"``) or patrol a cycle drawn at reset
(``"patrol"``):

===================================== ======== ======= ======= ====== ======
name                                  family   size    density movers rule
===================================== ======== ======= ======= ====== ======
Coverage-Moving-10x10-k2-v0           random   10x10   0.2     2      random
Coverage-Moving-10x10-k4-v0           random   10x10   0.2     4      random
Coverage-Moving-Patrol-10x10-k2-v0    random   10x10   0.2     2      patrol
Coverage-Moving-Patrol-10x10-k4-v0    random   10x10   0.2     4      patrol
Coverage-Moving-Maze-11x11-k2-v0      maze     11x11   -       2      random
Coverage-Moving-Rooms-14x14-k4-v0     rooms    14x14   -       4      random
Coverage-Moving-Patrol-Rooms-14x14-k4-v0 rooms 14x14   -       4      patrol
===================================== ======== ======= ======= ====== ======

``-Shared`` variants exist for every name (``Coverage-Maze-11x11-Shared-v0``, ...). The default
agent count is 3 and the default T is ``max(100, H * W)`` (the paper's T = 100 on 10x10, one step
per cell on larger maps). Maze and rooms maps ignore the obstacle density.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

import jax.numpy as jnp

from jaxgen._checks import check_int
from jaxgen.env.env import GridCoverage
from jaxgen.env.maps import FixedMaps, MapGenerator, RandomObstacles, make_generator
from jaxgen.env.movers import parse_moving_map
from jaxgen.env.types import EnvParams, GridMap

DEFAULT_NUM_AGENTS = 3


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What a registered name fixes: the map family, grid size, density and knowledge mode."""

    name: str
    family: str
    height: int
    width: int
    density: float
    knowledge: str
    movers: int = 0
    mover_rule: str = "random"

    @property
    def max_steps(self) -> int:
        """Default T: the paper's 100 on 10x10, one step per cell on larger grids."""
        return max(100, self.height * self.width)

    def generator(self, num_agents: int) -> MapGenerator:
        if self.family == "random":
            cells = num_agents + self.movers
            return RandomObstacles(self.height, self.width, min_reachable_cells=cells)
        return make_generator(self.family, self.height, self.width)


_BASE = (
    ("Coverage-Paper", "random", 10, 10, 0.2),
    ("Coverage-Random-10x10-p0.1", "random", 10, 10, 0.1),
    ("Coverage-Random-10x10-p0.3", "random", 10, 10, 0.3),
    ("Coverage-Random-16x16", "random", 16, 16, 0.2),
    ("Coverage-Random-32x32", "random", 32, 32, 0.2),
    ("Coverage-Random-7x13", "random", 7, 13, 0.2),
    ("Coverage-Maze-11x11", "maze", 11, 11, 0.0),
    ("Coverage-Rooms-14x14", "rooms", 14, 14, 0.0),
)
# Moving obstacles (issue 36): stem, family, size, density, movers, rule.
_MOVING = (
    ("Coverage-Moving-10x10-k2", "random", 10, 10, 0.2, 2, "random"),
    ("Coverage-Moving-10x10-k4", "random", 10, 10, 0.2, 4, "random"),
    ("Coverage-Moving-Patrol-10x10-k2", "random", 10, 10, 0.2, 2, "patrol"),
    ("Coverage-Moving-Patrol-10x10-k4", "random", 10, 10, 0.2, 4, "patrol"),
    ("Coverage-Moving-Maze-11x11-k2", "maze", 11, 11, 0.0, 2, "random"),
    ("Coverage-Moving-Rooms-14x14-k4", "rooms", 14, 14, 0.0, 4, "random"),
    ("Coverage-Moving-Patrol-Rooms-14x14-k4", "rooms", 14, 14, 0.0, 4, "patrol"),
)

_SPECS: dict[str, EnvSpec] = {}
for _stem, _family, _h, _w, _p, *_moving in (*_BASE, *_MOVING):
    for _suffix, _knowledge in (("", "private"), ("-Shared", "shared")):
        _name = f"{_stem}{_suffix}-v0"
        _SPECS[_name] = EnvSpec(_name, _family, _h, _w, _p, _knowledge, *_moving)

# Overrides make() accepts: GridCoverage's constructor arguments (the map family stays the name's)
# and EnvParams' fields.
ENV_OVERRIDES = (
    "num_agents", "num_waypoints", "view_radius", "max_steps", "knowledge", "start", "obs_radius",
    "moving_obstacles", "mover_rule", "patrol_reach",
)  # fmt: skip
PARAM_OVERRIDES = tuple(f.name for f in dataclasses.fields(EnvParams) if f.name != "max_steps")


def registered_environments() -> tuple[str, ...]:
    """Every name ``make`` accepts, in registration order."""
    return tuple(_SPECS)


def spec(name: str) -> EnvSpec:
    """The ``EnvSpec`` of a registered name.

    Raises:
      ValueError: unknown name; the message lists close matches (or every name).
    """
    if not isinstance(name, str) or name not in _SPECS:
        close = difflib.get_close_matches(str(name), _SPECS, n=3, cutoff=0.5)
        lowered = {n.lower(): n for n in _SPECS}
        if isinstance(name, str) and name.lower() in lowered:
            close = [lowered[name.lower()]]
        hint = (
            f"did you mean {' or '.join(map(repr, close))}?"
            if close
            else f"registered: {', '.join(_SPECS)}"
        )
        raise ValueError(f"unknown environment {name!r}; {hint}")
    return _SPECS[name]


def make(name: str, **overrides: Any) -> tuple[GridCoverage, EnvParams]:
    """The env and params of a registered name, with ``overrides`` applied.

    Args:
      name: one of ``registered_environments()``.
      **overrides: ``GridCoverage`` arguments (``num_agents`` (default 3), ``num_waypoints``,
        ``view_radius``, ``max_steps``, ``knowledge``, ``start``, ``obs_radius``,
        ``moving_obstacles``, ``mover_rule``, ``patrol_reach``) and ``EnvParams``
        fields (``obstacle_density``, ``waypoint_reward``, ``coverage_reward``, ``step_cost``,
        ``collision_penalty``, ``revisit_penalty``).

    Returns:
      ``(env, params)``: a ``GridCoverage`` (gymnax-style ``reset(key, params)`` /
      ``step(key, state, action, params)``, jittable and vmappable) and its ``EnvParams``.

    Raises:
      ValueError: an unknown name (with close matches), an unknown override (with the allowed
        ones), or a bad value (named by ``GridCoverage`` / ``EnvParams`` validation).
    """
    env_spec = spec(name)
    unknown = sorted(set(overrides) - set(ENV_OVERRIDES) - set(PARAM_OVERRIDES))
    if unknown:
        raise ValueError(
            f"unknown override(s) {', '.join(unknown)} for {name!r}; allowed:"
            f" {', '.join(ENV_OVERRIDES + PARAM_OVERRIDES)}"
        )
    env_kwargs = {k: overrides[k] for k in ENV_OVERRIDES if k in overrides}
    env_kwargs.setdefault("num_agents", DEFAULT_NUM_AGENTS)
    env_kwargs.setdefault("max_steps", env_spec.max_steps)
    env_kwargs.setdefault("knowledge", env_spec.knowledge)
    env_kwargs.setdefault("moving_obstacles", env_spec.movers)
    env_kwargs.setdefault("mover_rule", env_spec.mover_rule)
    # checked here because the map generator needs them before GridCoverage checks them
    num_agents = check_int("num_agents", env_kwargs["num_agents"], low=1)
    movers = check_int("moving_obstacles", env_kwargs["moving_obstacles"], low=0)
    generator = dataclasses.replace(env_spec, movers=movers).generator(num_agents)
    env = GridCoverage(env_spec.height, env_spec.width, map_generator=generator, **env_kwargs)
    param_kwargs = {k: overrides[k] for k in PARAM_OVERRIDES if k in overrides}
    for key, value in param_kwargs.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key} must be a number, got {value!r}")
    param_kwargs.setdefault("obstacle_density", env_spec.density)
    params = env.default_params.replace(**param_kwargs)
    env.validate_params(params)
    return env, params


def moving_map_env(text: str, num_agents: int = 1, **kwargs: Any) -> GridCoverage:
    """The env of one map with hand-placed movers (``jaxgen.env.movers.parse_moving_map``:
    the ASCII grid with ``M`` mover cells, then optional ``patrol: r,c r,c ...`` lines)::

        env = moving_map_env(open("corridor.txt").read(), num_agents=2)

    ``kwargs``: further ``GridCoverage`` arguments (``view_radius``, ``max_steps``, ...).

    Raises:
      ValueError: a malformed map or patrol, a mover off the free cells or on a start cell.
    """
    obstacles, starts, layout = parse_moving_map(text)
    grid_map = GridMap(obstacles=jnp.asarray(obstacles), starts=jnp.asarray(starts))
    h, w = obstacles.shape
    return GridCoverage(
        h, w, num_agents, map_generator=FixedMaps(grid_map), mover_layout=layout, **kwargs
    )
