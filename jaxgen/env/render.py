"""Pictures of ``EnvState``: a still figure, an atomically written PNG and an animated GIF.

The style follows DeepGen's Figures 3 and 4: obstacles black, covered cells shaded in a light
colour of the agent that covered them first, uncovered free cells white, thin grid lines,
waypoints as blue dots (hollow and faded once reached; a blue cross where a waypoint lies on an
obstacle: it can never be reached, and agents drop it once they sense it), start cells outlined in
green, moving obstacles as grey squares and agents as numbered discs at their current cells.
Row 0 is the top of the picture.
``legend=True`` adds a key of every encoding to the right of the grid (``legend_handles``).

Nothing on the hot path imports this module; matplotlib is imported lazily inside the functions
and only its non-interactive Agg canvas is used (no pyplot, so no global figure state).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from jaxgen._io import atomic_path
from jaxgen.env.types import EnvState

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

OBSTACLE_RGB = (0.0, 0.0, 0.0)
FREE_RGB = (1.0, 1.0, 1.0)
UNKNOWN_COVERER_RGB = (0.85, 0.85, 0.85)  # covered, but no agent recorded (should not happen)
WAYPOINT_COLOUR = "tab:blue"
REACHED_ALPHA = 0.45  # a reached waypoint is drawn hollow and faded
START_COLOUR = "tab:green"
GRID_COLOUR = "0.75"
MOVER_COLOUR = "0.45"  # moving obstacles: grey squares with a black edge
LIGHTEN = 0.55  # share of white mixed into an agent's colour for the cells it covered
CELL_INCHES = 0.45  # figure size per cell, clipped to a sensible total size below
TITLE_INCHES = 0.35  # room above the grid for the title (one line)
TITLE_LINE_INCHES = 0.2  # per further title line
LEGEND_INCHES = 3.3  # room right of the grid for the legend
LEGEND_FONTSIZE = 8.0


# tab10 indices in the order agents get them: blue (waypoints) and green (start cells) come last,
# so small teams never share a colour with those markers.
AGENT_PALETTE_ORDER = (1, 4, 3, 5, 6, 9, 8, 7, 0, 2)


def agent_colours(num_agents: int) -> np.ndarray:
    """float[num_agents, 3]: the full-strength colour of each agent (tab10, cycled)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    order = AGENT_PALETTE_ORDER
    return np.array([cmap(order[i % len(order)])[:3] for i in range(num_agents)], np.float64)


def _lighten(rgb: np.ndarray, amount: float = LIGHTEN) -> np.ndarray:
    return rgb + (1.0 - rgb) * amount


def _as_numpy(state: EnvState) -> dict[str, np.ndarray]:
    """The fields the picture needs, as host numpy arrays."""
    fields = (
        "obstacles",
        "covered",
        "covered_by",
        "positions",
        "start_positions",
        "waypoints",
        "waypoint_reached",
        "time",
        "num_coverable",
        "mover_positions",
    )
    return {name: np.asarray(jax.device_get(getattr(state, name))) for name in fields}


def _check_unbatched(frame: dict[str, np.ndarray], what: str) -> None:
    if frame["obstacles"].ndim != 2:
        raise ValueError(
            f"{what} needs a single state with obstacles of shape (H, W), got "
            f"{frame['obstacles'].shape}; index a batched state first"
        )


def cell_colours(frame: dict[str, np.ndarray]) -> np.ndarray:
    """float[H, W, 3] RGB picture of the map: obstacles, coverage by first coverer, free cells."""
    obstacles, covered, covered_by = frame["obstacles"], frame["covered"], frame["covered_by"]
    num_agents = frame["positions"].shape[0]
    palette = _lighten(agent_colours(num_agents))  # (n, 3)
    owner = covered_by.astype(np.int64)
    known_owner = (owner >= 0) & (owner < num_agents)
    image = np.empty(obstacles.shape + (3,), dtype=np.float64)
    image[...] = FREE_RGB
    image[covered & ~known_owner] = UNKNOWN_COVERER_RGB
    shaded = covered & known_owner
    image[shaded] = palette[owner[shaded]]
    image[obstacles] = OBSTACLE_RGB
    return image


def coverage_percent(frame: dict[str, np.ndarray]) -> float:
    """Share of coverable cells covered, in percent (host version of ``types.coverage``)."""
    covered = int(np.sum(frame["covered"] & ~frame["obstacles"]))
    return 100.0 * covered / max(int(frame["num_coverable"]), 1)


def waypoints_on_obstacles(frame: dict[str, np.ndarray]) -> np.ndarray:
    """bool[k]: waypoints on an obstacle cell (never reachable; agents drop them once sensed)."""
    wp = frame["waypoints"].astype(np.int64)
    if wp.shape[0] == 0:
        return np.zeros((0,), bool)
    return frame["obstacles"][wp[:, 0], wp[:, 1]].astype(bool)


def legend_handles(frame: dict[str, np.ndarray]) -> tuple[list[Any], list[str]]:
    """(handles, labels) of a key to every encoding of the picture of ``frame``.

    One entry per agent (its disc and the shade of the cells it covered first), obstacle, free
    uncovered cell, start cell, and, when there are waypoints, open and reached waypoints and (only
    if there is one) a waypoint on an obstacle.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    num_agents = frame["positions"].shape[0]
    colours = agent_colours(num_agents)
    handles: list[Any] = []
    labels: list[str] = []
    for i in range(num_agents):
        disc = Line2D([], [], linestyle="none", marker="o", markersize=9,
                      markerfacecolor=colours[i], markeredgecolor="black", markeredgewidth=0.8)  # fmt: skip
        shade = Patch(facecolor=_lighten(colours[i]), edgecolor=GRID_COLOUR)
        handles.append((disc, shade))
        labels.append(f"agent {i} (disc) / cells it covered first")
    handles.append(Patch(facecolor=OBSTACLE_RGB, edgecolor=GRID_COLOUR))
    labels.append("obstacle")
    handles.append(Patch(facecolor=FREE_RGB, edgecolor=GRID_COLOUR))
    labels.append("free cell, not yet covered")
    if np.any(frame["covered"] & (frame["covered_by"] < 0) & ~frame["obstacles"]):
        handles.append(Patch(facecolor=UNKNOWN_COVERER_RGB, edgecolor=GRID_COLOUR))
        labels.append("covered, coverer not recorded")
    handles.append(Patch(facecolor="none", edgecolor=START_COLOUR, linewidth=1.8))
    labels.append("start cell")
    if frame["mover_positions"].shape[0] > 0:
        handles.append(Line2D([], [], linestyle="none", marker="s", markersize=8,
                              markerfacecolor=MOVER_COLOUR, markeredgecolor="black"))  # fmt: skip
        labels.append("moving obstacle")
    if frame["waypoints"].shape[0] > 0:
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=6,
                              color=WAYPOINT_COLOUR))  # fmt: skip
        labels.append("waypoint, not yet reached")
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=6,
                              markerfacecolor="none", markeredgecolor=WAYPOINT_COLOUR,
                              alpha=REACHED_ALPHA))  # fmt: skip
        labels.append("waypoint, reached")
        if np.any(waypoints_on_obstacles(frame)):
            handles.append(Line2D([], [], linestyle="none", marker="X", markersize=8,
                                  markerfacecolor=WAYPOINT_COLOUR, markeredgecolor="white",
                                  markeredgewidth=0.8))  # fmt: skip
            labels.append("waypoint on an obstacle\n(unreachable; dropped once sensed)")
    return handles, labels


def _add_legend(ax: Axes, frame: dict[str, np.ndarray]) -> None:
    from matplotlib.legend_handler import HandlerTuple

    handles, labels = legend_handles(frame)
    ax.legend(
        handles,
        labels,
        loc="upper left",
        bbox_to_anchor=(1.03, 1.0),
        borderaxespad=0.0,
        fontsize=LEGEND_FONTSIZE,
        frameon=False,
        handler_map={tuple: HandlerTuple(ndivide=None, pad=0.3)},
        handlelength=2.6,
    )


def default_title(frame: dict[str, np.ndarray]) -> str:
    """``t=12  coverage=43.5%  n=3``."""
    n = frame["positions"].shape[0]
    return f"t={int(frame['time'])}  coverage={coverage_percent(frame):.1f}%  n={n}"


class _Picture:
    """The artists of one picture, built once and updated in place (so animation is cheap)."""

    def __init__(self, ax: Axes, frame: dict[str, np.ndarray], title_loc: str = "center"):
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle, Rectangle

        self.ax = ax
        height, width = frame["obstacles"].shape
        num_agents = frame["positions"].shape[0]
        num_waypoints = frame["waypoints"].shape[0]
        self.image = ax.imshow(
            cell_colours(frame), origin="upper", interpolation="nearest", zorder=0
        )
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)  # row 0 at the top
        # Thin grid lines on the cell borders as one collection (cheaper to draw than ticks).
        xs, ys = np.arange(width + 1) - 0.5, np.arange(height + 1) - 0.5
        borders = [[(x, ys[0]), (x, ys[-1])] for x in xs] + [[(xs[0], y), (xs[-1], y)] for y in ys]
        ax.add_collection(LineCollection(borders, colors=GRID_COLOUR, linewidths=0.5, zorder=1))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_aspect("equal")

        self.starts = [
            ax.add_patch(
                Rectangle(
                    (0.0, 0.0), 0.84, 0.84, fill=False, edgecolor=START_COLOUR, lw=1.8, zorder=2
                )
            )
            for _ in range(num_agents)
        ]
        self.waypoints = [
            ax.add_patch(Circle((0.0, 0.0), 0.17, lw=1.2, zorder=3)) for _ in range(num_waypoints)
        ]
        self.blocked_waypoints, self.movers = self._markers(self._cell_points(height, width))
        colours = agent_colours(num_agents)
        self.agents = [
            ax.add_patch(
                Circle((0.0, 0.0), 0.34, facecolor=colours[i], edgecolor="black", lw=0.8, zorder=4)
            )
            for i in range(num_agents)
        ]
        fontsize = self._label_size(height, width)
        self.labels = [
            ax.text(
                0.0,
                0.0,
                str(i),
                ha="center",
                va="center",
                color="white",
                fontsize=fontsize,
                fontweight="bold",
                zorder=5,
            )
            for i in range(num_agents)
        ]
        self.title = ax.set_title("", loc=title_loc)

    def _markers(self, cell_points: float) -> tuple[Any, Any]:
        """The two marker lines: waypoints on obstacles (crosses) and movers (grey squares)."""
        (blocked_waypoints,) = self.ax.plot(
            [], [], linestyle="none", marker="X", markersize=float(np.clip(0.5 * cell_points, 4, 14)),
            markerfacecolor=WAYPOINT_COLOUR, markeredgecolor="white", markeredgewidth=0.8, zorder=3,
        )  # fmt: skip
        (movers,) = self.ax.plot(
            [], [], linestyle="none", marker="s", markersize=float(np.clip(0.6 * cell_points, 4, 20)),
            markerfacecolor=MOVER_COLOUR, markeredgecolor="black", markeredgewidth=0.8, zorder=4,
        )  # fmt: skip
        return blocked_waypoints, movers

    def _cell_points(self, height: int, width: int) -> float:
        """Side of one drawn cell, in points."""
        bbox = self.ax.get_position()
        fig_w, fig_h = self.ax.figure.get_size_inches()
        return 72.0 * min(bbox.width * fig_w / width, bbox.height * fig_h / height)

    def _label_size(self, height: int, width: int) -> float:
        """Font size (points) that fits an agent's number inside its disc."""
        return float(np.clip(0.4 * self._cell_points(height, width), 4.0, 14.0))

    def update(self, frame: dict[str, np.ndarray], title: str | None) -> None:
        self.image.set_data(cell_colours(frame))
        for patch, (row, col) in zip(self.starts, frame["start_positions"], strict=True):
            patch.set_xy((col - 0.42, row - 0.42))
        on_obstacle = waypoints_on_obstacles(frame)
        for patch, (row, col), reached, blocked in zip(
            self.waypoints, frame["waypoints"], frame["waypoint_reached"], on_obstacle, strict=True
        ):
            patch.set_center((col, row))
            patch.set_visible(not blocked)  # drawn as a cross instead
            if reached:  # hollow and faded
                patch.set_facecolor("none")
                patch.set_edgecolor(WAYPOINT_COLOUR)
                patch.set_alpha(REACHED_ALPHA)
            else:
                patch.set_facecolor(WAYPOINT_COLOUR)
                patch.set_edgecolor(WAYPOINT_COLOUR)
                patch.set_alpha(1.0)
        for patch, label, (row, col) in zip(
            self.agents, self.labels, frame["positions"], strict=True
        ):
            patch.set_center((col, row))
            label.set_position((col, row))
        blocked = frame["waypoints"][on_obstacle]
        self.blocked_waypoints.set_data(blocked[:, 1], blocked[:, 0])
        movers = frame["mover_positions"]
        self.movers.set_data(movers[:, 1], movers[:, 0])
        self.title.set_text(default_title(frame) if title is None else title)


def _new_figure(height: int, width: int, legend: bool = False, title_lines: int = 1) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scale = min(1.0, 12.0 / (CELL_INCHES * max(height, width)))  # cap the long side at ~12 in
    legend_w = LEGEND_INCHES if legend else 0.0
    title_h = TITLE_INCHES + TITLE_LINE_INCHES * max(title_lines - 1, 0)
    grid_w = max(CELL_INCHES * width * scale, 2.5)  # wide enough for the title
    fig_w = grid_w + legend_w + 0.2
    fig_h = max(CELL_INCHES * height * scale, 2.5 if legend else 0.0) + title_h + 0.2
    fig = Figure(figsize=(fig_w, fig_h), dpi=100)
    # Fixed margins instead of a layout engine: with one axes and no tick labels nothing needs
    # laying out, and savefig with a layout engine draws every frame twice.
    fig.subplots_adjust(
        left=0.1 / fig_w,
        right=1 - (legend_w + 0.1) / fig_w,
        bottom=0.1 / fig_h,
        top=1 - (title_h + 0.1) / fig_h,
    )
    FigureCanvasAgg(fig)
    return fig


def render(
    state: EnvState, ax: Axes | None = None, title: str | None = None, legend: bool = False
) -> Figure:
    """Draws one (unbatched) state.

    Args:
      state: the state to draw; its leaves must not have a batch or time axis.
      ax: axes to draw into; a new figure (Agg canvas) is made when None.
      title: axes title; default ``t=..  coverage=..%  n=..``.
      legend: add a key of every encoding right of the grid (``legend_handles``); a new figure
        is made wider for it.

    Returns:
      The figure holding the picture (``ax.figure`` when ``ax`` is given).

    Raises:
      ValueError: the state is batched.
    """
    frame = _as_numpy(state)
    _check_unbatched(frame, "render")
    if ax is None:
        height, width = frame["obstacles"].shape
        lines = 1 if title is None else title.count("\n") + 1
        ax = _new_figure(height, width, legend, lines).add_subplot()
    # With a legend the title starts at the grid's left edge, so a long one runs over the legend's
    # column instead of off the figure.
    _Picture(ax, frame, "left" if legend else "center").update(frame, title)
    if legend:
        _add_legend(ax, frame)
    return ax.figure


def save_png(state: EnvState, path: str | os.PathLike, dpi: int = 100, **kw: Any) -> Path:
    """Renders ``state`` (see ``render``; ``kw`` goes to it) and writes a PNG atomically.

    The picture is written to a temporary file in the same folder and moved onto ``path`` with
    ``os.replace``, so a reader never sees a half-written file.

    Returns:
      ``path`` as a ``Path``.
    """
    fig = render(state, **kw)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def frame_title(prefix: str, frame: dict[str, np.ndarray], last_step: int) -> str:
    """``<prefix> — step 37/100, coverage 81.2%``: the title of one animation frame."""
    step = f"step {int(frame['time'])}/{last_step}, coverage {coverage_percent(frame):.1f}%"
    return f"{prefix} — {step}" if prefix else step


def animate(
    states: EnvState,
    path: str | os.PathLike,
    fps: int = 4,
    dpi: int = 80,
    title: str | None = None,
    legend: bool = False,
) -> Path:
    """Writes an animated GIF of a trajectory, atomically (temporary file, then ``os.replace``).

    Args:
      states: states whose leaves have a leading time axis T (as stacked by ``lax.scan``).
      path: where the GIF goes.
      fps: frames per second.
      dpi: resolution of each frame.
      title: what each frame's title starts with; the frame's step and coverage follow it
        (``frame_title``: ``<title> — step 37/100, coverage 81.2%``). Default: ``t=..
        coverage=..%  n=..`` per frame.
      legend: add a key of every encoding right of the grid (as ``render``).

    Returns:
      ``path`` as a ``Path``.

    Raises:
      ValueError: ``states`` has no time axis, an empty one, or ``fps`` < 1.
    """
    from matplotlib.animation import PillowWriter

    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be an integer >= 1, got {fps!r}")
    frames = _as_numpy(states)
    if frames["obstacles"].ndim != 3 or frames["obstacles"].shape[0] < 1:
        raise ValueError(
            "animate needs states with a leading time axis, obstacles of shape (T, H, W) with"
            f" T >= 1, got {frames['obstacles'].shape}"
        )
    num_frames, height, width = frames["obstacles"].shape

    def frame_at(t: int) -> dict[str, np.ndarray]:
        return {name: value[t] for name, value in frames.items()}

    last_step = int(frames["time"][-1])
    fig = _new_figure(height, width, legend, 1 if title is None else title.count("\n") + 1)
    ax = fig.add_subplot()
    picture = _Picture(ax, frame_at(0), "left" if legend else "center")
    if legend:
        _add_legend(ax, frame_at(0))
    writer = PillowWriter(fps=int(fps))
    with atomic_path(path, ".gif") as tmp:
        with writer.saving(fig, str(tmp), dpi):
            for t in range(num_frames):
                frame = frame_at(t)
                picture.update(
                    frame, None if title is None else frame_title(title, frame, last_step)
                )
                writer.grab_frame()
    return Path(path)
