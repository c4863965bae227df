"""What every adapter shares: the wrapped env with its params (from arguments or a registered
name), the JAX adapters' pooled env and flat observations, and an RGB picture of a state."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.env import (
    AutoReset,
    EnvParams,
    GridCoverage,
    ResetPool,
    canonical_observation,
    constants,
    make,
    observation_parts,
)
from jaxgen.env.types import EnvState

DEFAULT_OBSERVATION = "window+hints"  # the JAX adapters' default observation choice


def make_core(
    height: int,
    width: int,
    num_agents: int,
    num_waypoints: int,
    knowledge: str,
    max_steps: int,
    density: float,
    view_radius: int = 1,
) -> tuple[GridCoverage, EnvParams]:
    """The paper-family env and its params (validated; ValueError names a bad value)."""
    core = GridCoverage(
        height, width, num_agents, num_waypoints=num_waypoints, view_radius=view_radius,
        max_steps=max_steps, knowledge=knowledge,
    )  # fmt: skip
    params = core.default_params.replace(obstacle_density=float(density), max_steps=int(max_steps))
    core.validate_params(params)
    return core, params


def check_render_mode(render_mode: str | None) -> None:
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")


def render_rgb(state: EnvState) -> np.ndarray:
    """uint8[h, w, 3] picture of one state (``jaxgen.env.render``)."""
    from jaxgen.env import render

    fig = render.render(state)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def resolve_env(
    env: GridCoverage | str, params: EnvParams | None, overrides: dict
) -> tuple[GridCoverage, EnvParams]:
    """An adapter's env from a registered name (with ``make`` overrides) or a ``GridCoverage``."""
    if isinstance(env, str):
        env, default = make(env, **overrides)
        params = default if params is None else params
    elif isinstance(env, GridCoverage):
        if overrides:
            raise ValueError(
                f"overrides {', '.join(sorted(overrides))} apply to a registered name only;"
                " build the GridCoverage with them instead"
            )
        params = env.default_params if params is None else params
    else:
        raise ValueError(f"env must be a registered name or a GridCoverage, got {env!r}")
    env.validate_params(params)
    return env, params


def flat_size(env: GridCoverage, observation: str) -> int:
    """Length of one agent's flat observation (see ``flatten_observation``)."""
    sizes = {
        "grid": env.height * env.width * len(constants.MAP_CHANNELS),
        "window": env.obs_side * env.obs_side * len(constants.CHANNELS),
        "hints": constants.NUM_FEATURES,
        "target": constants.NUM_TARGET_FEATURES,
        "split": constants.NUM_SPLIT_FEATURES,
    }
    return sum(sizes[part] for part in observation_parts(observation))


def flatten_observation(obs, observation: str):
    """float32[..., n, d]: each agent's ``observation`` parts (``observation_parts`` order:
    the knowledge map, the window, the hints, the target moves), each flattened, concatenated.
    The action mask is not part of it (the adapters hand it out as the available actions)."""
    lead = obs.action_mask.shape[:-1]  # (..., n)
    fields = [getattr(obs, constants.OBSERVATION_PARTS[p]) for p in observation_parts(observation)]
    parts = [jnp.reshape(value, (*lead, -1)).astype(jnp.float32) for value in fields]
    return jnp.concatenate(parts, axis=-1)


class PooledEnv(NamedTuple):
    """What the JAX adapters run on: the env, its params, the canonical observation choice, the
    auto-reset wrapper that keeps only that observation, its reset pool, and the flat size."""

    core: GridCoverage
    params: EnvParams
    observation: str
    auto: AutoReset
    pool: ResetPool
    size: int


def pooled_env(
    env: GridCoverage, params: EnvParams, observation: str, pool_size: int, pool_seed: int
) -> PooledEnv:
    """``env`` with a ``pool_size`` reset pool drawn from ``pool_seed`` under ``params``."""
    observation = canonical_observation(observation)
    auto = AutoReset(env, observation)
    pool = auto.make_pool(jax.random.key(pool_seed), params, pool_size)
    return PooledEnv(env, params, observation, auto, pool, flat_size(env, observation))
