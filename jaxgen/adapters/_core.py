"""What every adapter shares: the wrapped env with its params, and an RGB picture of a state."""

from __future__ import annotations

import numpy as np

from jaxgen.env import EnvParams, GridCoverage
from jaxgen.env.types import EnvState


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
