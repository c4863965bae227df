"""The study's fixed choices: the map family, k(n), the GA horizon, and the cached envs,
controllers and fitness functions every method of Table 1 is built from.

``MapFamily`` bundles the four values that define the maps of a study (family, H, W, density);
it draws the held-out set (``heldout``), the validation set (``validation``), the training maps of a seed (``training_maps``) and
gives the env parameters (``params``: the paper's T = 100).

Waypoints per agent count (``waypoints_for``): k(n) = min(4 n, max(1, H W // 8)), i.e.
4, 8, 12, 12, 12 on 10x10 for n = 1..5. The paper places a handful of waypoints per agent; four
per agent is one per quadrant of a lone agent's area. The cap of one waypoint per 8 cells (12 on
10x10, about one per 3x3 sensing footprint) stops k growing past the point where footprints
overlap: more waypoints then no longer spread the agents, they only lengthen the tours of the
follower (which visits its waypoints before exploring) and enlarge the GA's search space.

Envs, policies and fitness functions are cached (``functools.lru_cache``) so that a second study
in one process (a test, a notebook) reuses the compiled code: the harness and ``evolve`` cache
compilations per object.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxgen._checks import check_choice, check_float, check_int, is_int
from jaxgen.baselines import (
    Policy,
    greedy_frontier,
    greedy_split,
    oracle_env,
    oracle_planner,
    random_walk,
    waypoint_follower,
    waypoints_only,
)
from jaxgen.env import EnvParams, GridCoverage, GridMap
from jaxgen.evaluate import DEFAULT_HELDOUT, cached_map_set, family_generator, make_map_set
from jaxgen.evaluate.mapsets import DEFAULT_CACHE_DIR
from jaxgen.ga import FitnessFn, GAConfig, make_fitness
from jaxgen.keys import train_key

FAMILIES = ("random", "maze", "rooms")
WAYPOINTS_PER_AGENT = 4
CELLS_PER_WAYPOINT = 8  # caps k at H * W // 8: 12 on 10x10
PAPER_MAX_STEPS = 100  # T of the paper protocol


@dataclasses.dataclass(frozen=True)
class MapFamily:
    """The maps of a study: generator family, grid size and obstacle density (hashable).

    The default is the protocol's paper family (random obstacles, 10x10, density 0.2).
    """

    family: str = DEFAULT_HELDOUT["family"]
    height: int = DEFAULT_HELDOUT["height"]
    width: int = DEFAULT_HELDOUT["width"]
    density: float = DEFAULT_HELDOUT["density"]

    def __post_init__(self) -> None:
        check_choice("family", self.family, FAMILIES)
        object.__setattr__(self, "height", check_int("height", self.height, low=2))
        object.__setattr__(self, "width", check_int("width", self.width, low=2))
        density = check_float("density", self.density, low=0.0)
        if density >= 1.0:
            raise ValueError(f"density must be in [0, 1), got {density!r}")
        object.__setattr__(self, "density", density)

    @property
    def cells(self) -> int:
        return self.height * self.width

    @property
    def params(self) -> EnvParams:
        """Env parameters of the study: the family's density and the paper's T = 100."""
        return EnvParams(obstacle_density=self.density, max_steps=PAPER_MAX_STEPS)

    def heldout(
        self, num_maps: int, cache_dir: str | Path | None = None
    ) -> tuple[GridMap, dict[str, Any], str]:
        """The first ``num_maps`` maps of the protocol's held-out stream: (maps, meta, SHA-256)."""
        cache_dir = DEFAULT_CACHE_DIR / "mapsets" if cache_dir is None else Path(cache_dir)
        return cached_map_set(
            cache_dir, self.family, self.height, self.width, self.density, None,
            DEFAULT_HELDOUT["seed"], num_maps,
        )  # fmt: skip

    def validation(
        self, num_maps: int, cache_dir: str | Path | None = None
    ) -> tuple[GridMap, dict[str, Any], str]:
        """The first ``num_maps`` maps of the validation stream: (maps, meta, SHA-256).

        Every default, budget rule, horizon and architecture is chosen on these maps; the
        held-out set is read only for final numbers.
        """
        cache_dir = DEFAULT_CACHE_DIR / "mapsets" if cache_dir is None else Path(cache_dir)
        return cached_map_set(
            cache_dir, self.family, self.height, self.width, self.density, None,
            DEFAULT_HELDOUT["seed"], num_maps, stream="validation",
        )  # fmt: skip

    def maps(
        self, stream: str, num_maps: int, cache_dir: str | Path | None = None
    ) -> tuple[GridMap, dict[str, Any], str]:
        """``heldout`` or ``validation`` by name."""
        check_choice("stream", stream, ("heldout", "validation"))
        fn = self.heldout if stream == "heldout" else self.validation
        return fn(num_maps, cache_dir)

    def training_maps(self, seed: int, num_maps: int) -> GridMap:
        """M maps from the training stream of ``seed``, drawn with the held-out set's generator."""
        return _training_maps(seed, self, num_maps)

    def seed_training_maps(self, seeds: Sequence[int], num_maps: int) -> GridMap:
        """Every seed's ``training_maps``, stacked: arrays (S, M, H, W) (``run_ga_stage``'s
        ``seed_maps``: each seed's GA scores its plans on its own maps)."""
        return jax.tree.map(
            lambda *xs: np.stack(xs), *[self.training_maps(s, num_maps) for s in seeds]
        )


@functools.lru_cache(maxsize=64)
def _training_maps(seed: int, family: MapFamily, num_maps: int) -> GridMap:
    generator = family_generator(family.family, family.height, family.width)
    maps = make_map_set(train_key(seed), generator, family.params, num_maps)
    return jax.tree.map(np.asarray, maps)


GA_HORIZON_FACTOR = 1.3  # the tight budget's factor: T = ceil(1.3 LB)


def ga_horizon(
    num_agents: int,
    height: int,
    width: int,
    density: float,
    cap: int,
    factor: float = GA_HORIZON_FACTOR,
) -> int:
    """Rollout steps the GA scores a plan over: about the protocol's tight budget.

    ``min(cap, ceil(factor * (1 - density) * H * W / n))`` with ``factor`` = 1.3. At T = 100 almost every plan lets n >= 2
    agents cover all training maps, and since every agent-step either covers a new cell or
    counts as overlap, f = alpha * coverage - beta * overlap is then the same for all of them: the
    GA has nothing to select on (measured: best fitness flat from generation 0 for n = 2..5).
    Over a budget near the makespan lower bound, plans that spread the team score higher.

    Re-measured on VALIDATION maps (``studies/ga_horizon.py``: GA-only, 5 seeds, 200 validation
    maps, factors 1.0 / 1.3 / 2.0 / the full T; ``studies/results/ga_horizon.json``): the full T is
    below the rule on the tight budget at n = 3 (-3.5 [-6.7, -0.3]) and n = 4 (-6.3
    [-11.2, -1.5]) and a factor 2.0 at n = 4 (-2.5 [-4.9, -0.0]); 1.0 is not distinguishable
    from 1.3 at any n or budget. No factor beats the rule, so it stays.
    """
    return int(min(cap, math.ceil(factor * (1.0 - density) * height * width / num_agents)))


def waypoints_for(
    num_agents: int,
    height: int = 10,
    width: int = 10,
    num_waypoints: int | Mapping[int, int] | None = None,
) -> int:
    """k for n agents: the module's rule (None), a fixed k (int), or ``num_waypoints[n]``.

    Raises:
      ValueError: k is not an integer in [1, H * W], or the mapping lacks n.
    """
    if num_waypoints is None:
        k = min(WAYPOINTS_PER_AGENT * num_agents, max(1, height * width // CELLS_PER_WAYPOINT))
    elif isinstance(num_waypoints, Mapping):
        if num_agents not in num_waypoints:
            raise ValueError(f"num_waypoints has no entry for num_agents={num_agents}")
        k = num_waypoints[num_agents]
    else:
        k = num_waypoints
    if not is_int(k) or not 1 <= k <= height * width:
        raise ValueError(f"num_waypoints must be an integer in [1, {height * width}], got {k!r}")
    return int(k)


# An env's moving obstacles as (count, rule) (``GridCoverage(moving_obstacles, mover_rule)``);
# (0, "random"): none, the paper's static env.
NO_MOVERS = (0, "random")


def _movers(movers: tuple[int, str]) -> dict[str, Any]:
    return {"moving_obstacles": movers[0], "mover_rule": movers[1]}


@functools.lru_cache(maxsize=32)
def controllers(
    height: int, width: int, num_agents: int, knowledge: str, movers: tuple[int, str] = NO_MOVERS
) -> tuple[Any, ...]:
    """(env without waypoints, random walk, greedy frontier); ``movers``: (count, rule)."""
    env = GridCoverage(height, width, num_agents, knowledge=knowledge, **_movers(movers))
    return env, random_walk(), greedy_frontier(env)


@functools.lru_cache(maxsize=32)
def split_planner(env: GridCoverage) -> Policy:
    """The coordinated ``greedy_split`` planner of ``env`` (one object per env: one compile)."""
    return greedy_split(env)


@functools.lru_cache(maxsize=32)
def oracle(
    height: int, width: int, num_agents: int, movers: tuple[int, str] = NO_MOVERS
) -> tuple[GridCoverage, Policy]:
    """(oracle env, oracle planner): the centralised planner that knows the whole (static) map
    at t = 0 (``jaxgen.baselines.oracle_planner``), in an env that differs from the others' only
    in what the agents know (with movers: it senses them as the others do, but plans without
    them)."""
    env = oracle_env(GridCoverage(height, width, num_agents, **_movers(movers)))
    return env, oracle_planner(env)


@functools.lru_cache(maxsize=32)
def follower(
    height: int,
    width: int,
    num_agents: int,
    num_waypoints: int,
    knowledge: str,
    then_frontier: bool = True,
    movers: tuple[int, str] = NO_MOVERS,
) -> tuple[GridCoverage, Policy]:
    """(env with k waypoints, waypoint follower); ``then_frontier=False``: the follower that
    stops after its last waypoint (``waypoints_only``, the paper's GA column)."""
    env = GridCoverage(
        height, width, num_agents, num_waypoints=num_waypoints, knowledge=knowledge,
        **_movers(movers),
    )  # fmt: skip
    return env, waypoint_follower(env) if then_frontier else waypoints_only(env)


@functools.lru_cache(maxsize=32)
def rollout_fitness(
    env: GridCoverage, config: GAConfig, seed: int, family: MapFamily, then_frontier: bool = True
) -> FitnessFn:
    """Follower-rollout fitness on the M fixed training maps of ``seed``; ``then_frontier=False``:
    rollouts of the follower that stops after its last waypoint (``waypoints_only``: the fitness
    of the ``ga_waypoints`` row, chosen on validation maps by ``studies/ga_fitness.py``)."""
    train_maps = family.training_maps(seed, config.num_maps)
    policy = None if then_frontier else waypoints_only
    return make_fitness(config, env=env, maps=train_maps, params=family.params,
                        policy_factory=policy)  # fmt: skip


def _rows(maps: GridMap) -> set[bytes]:
    obstacles = np.asarray(maps.obstacles, bool)
    starts = np.asarray(maps.starts, bool)
    flat = np.concatenate(
        [obstacles.reshape(len(obstacles), -1), starts.reshape(len(starts), -1)], 1
    )
    return {row.tobytes() for row in flat}


def shared_maps(a: GridMap, b: GridMap) -> int:
    """How many distinct maps of ``a`` also occur (same obstacles and starts) in ``b``."""
    return len(_rows(a) & _rows(b))
