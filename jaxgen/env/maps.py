"""Map generators: pure, jittable ``key, params -> GridMap`` callables, plus ASCII maps.

Every generator fixes the grid shape in its constructor (shapes are static) and reads tunable
numbers (the obstacle density) from ``EnvParams`` at call time (traced). The environment applies
the protocol's start placement and reachability repair afterwards, so a generator only decides
where obstacles are.
"""

from __future__ import annotations

import hashlib
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.env import grid
from jaxgen.env.types import EnvParams, GridMap


def _check_size(height: int, width: int) -> None:
    for name, value in (("height", height), ("width", width)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {value!r}")


def start_candidates(obstacles: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Host-side count of the cells agents may start on, per map (any leading axes).

    The env's rule: the free cells marked ``S`` if a map marks any, else all free cells.

    Returns:
      (count int[...], whether the map marks start cells bool[...]).
    """
    free = ~np.asarray(obstacles, bool)
    marked = np.asarray(starts, bool) & free
    has_marks = marked.any(axis=(-2, -1))
    count = np.where(has_marks, marked.sum(axis=(-2, -1)), free.sum(axis=(-2, -1)))
    return count, has_marks


class MapGenerator(Protocol):
    """``generator(key, params) -> GridMap`` with arrays of shape ``(height, width)``."""

    height: int
    width: int
    # Optional: a lower bound on the free cells of every map it makes, so that the env can reject
    # too many agents up front instead of failing silently inside jit.
    min_free_cells: int

    def __call__(self, key: jax.Array, params: EnvParams) -> GridMap: ...


class _ValueEquality:
    """Equality and hash by ``_key()``: equal generators are interchangeable, so an env built
    from an equal generator is an equal env, and ``jax.jit`` (the env static) reuses its compiled
    programs instead of compiling them again for every new object."""

    def _key(self) -> tuple:
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other._key() == self._key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))


def corner_mask(height: int, width: int) -> jax.Array:
    """bool[H, W], True only at the bottom-left corner (row H-1, column 0)."""
    return jnp.zeros((height, width), bool).at[height - 1, 0].set(True)


class RandomObstacles(_ValueEquality):
    """The paper family: i.i.d. obstacles with probability ``params.obstacle_density``.

    The bottom-left corner is always free. A draw whose free component around the corner holds
    fewer than ``min_reachable_fraction`` of the free cells (or fewer than ``min_reachable_cells``)
    is rejected and redrawn with a fresh key, up to ``max_tries`` times; the last draw is then
    replaced by an empty map so the generator never fails inside jit. This keeps degenerate maps
    (a corner walled in by two obstacles) out of the family; the rejection is part of the family's
    definition and slightly lowers the effective density of accepted maps.
    """

    def __init__(
        self,
        height: int,
        width: int,
        min_reachable_cells: int = 1,
        min_reachable_fraction: float = 0.5,
        max_tries: int = 64,
    ):
        _check_size(height, width)
        if not 0.0 <= min_reachable_fraction <= 1.0:
            raise ValueError(
                f"min_reachable_fraction must be in [0, 1], got {min_reachable_fraction!r}"
            )
        if not 1 <= min_reachable_cells <= height * width:
            raise ValueError(
                f"min_reachable_cells must be in [1, {height * width}], got {min_reachable_cells!r}"
            )
        if max_tries < 1:
            raise ValueError(f"max_tries must be >= 1, got {max_tries!r}")
        self.height, self.width = height, width
        self.min_reachable_cells = min_reachable_cells
        self.min_free_cells = min_reachable_cells
        self.min_reachable_fraction = min_reachable_fraction
        self.max_tries = max_tries

    def _key(self) -> tuple:
        return (
            self.height, self.width, self.min_reachable_cells, self.min_reachable_fraction,
            self.max_tries,
        )  # fmt: skip

    def _draw(self, key: jax.Array, density: jax.Array) -> tuple[jax.Array, jax.Array]:
        corner = corner_mask(self.height, self.width)
        obstacles = jax.random.bernoulli(key, density, (self.height, self.width)) & ~corner
        free = ~obstacles
        size = jnp.sum(grid.reachable(free, corner))
        ok = (size >= self.min_reachable_cells) & (
            size >= self.min_reachable_fraction * jnp.sum(free)
        )
        return obstacles, ok

    def __call__(self, key: jax.Array, params: EnvParams) -> GridMap:
        density = jnp.asarray(params.obstacle_density, jnp.float32)

        def cond(carry):
            _, _, ok, tries = carry
            return ~ok & (tries < self.max_tries)

        def body(carry):
            key, _, _, tries = carry
            key, draw_key = jax.random.split(key)
            obstacles, ok = self._draw(draw_key, density)
            return key, obstacles, ok, tries + 1

        empty = jnp.zeros((self.height, self.width), bool)
        _, obstacles, ok, _ = jax.lax.while_loop(
            cond, body, (key, empty, jnp.array(False), jnp.int32(0))
        )
        obstacles = jnp.where(ok, obstacles, empty)
        return GridMap(obstacles=obstacles, starts=jnp.zeros_like(obstacles))


class Maze(_ValueEquality):
    """Perfect mazes (a uniformly random depth-first spanning tree; exactly one path between cells).

    Maze cells sit on rows ``H-1, H-3, ...`` and columns ``0, 2, ...`` so that the bottom-left corner
    is a maze cell; carving removes the wall between a cell and the neighbour it moves to. On even
    sizes the last row or column is solid wall (which reachability repair leaves as obstacles).
    Ignores ``params.obstacle_density``.
    """

    def __init__(self, height: int, width: int):
        _check_size(height, width)
        self.height, self.width = height, width
        self.cell_rows = (height + 1) // 2
        self.cell_cols = (width + 1) // 2
        self.min_free_cells = 2 * self.cell_rows * self.cell_cols - 1  # cells + carved walls

    def _key(self) -> tuple:
        return (self.height, self.width)

    def __call__(self, key: jax.Array, params: EnvParams) -> GridMap:
        del params
        rows, cols = self.cell_rows, self.cell_cols
        num_cells = rows * cols
        moves = jnp.array([[-1, 0], [1, 0], [0, -1], [0, 1]], jnp.int32)

        def to_grid(cell):  # maze cell (i, j) -> grid (H-1-2i, 2j)
            return jnp.array([self.height - 1 - 2 * cell[0], 2 * cell[1]])

        start = jnp.array([0, 0], jnp.int32)
        visited = jnp.zeros((rows, cols), bool).at[0, 0].set(True)
        stack = jnp.zeros((num_cells, 2), jnp.int32).at[0].set(start)
        free = jnp.zeros((self.height, self.width), bool).at[self.height - 1, 0].set(True)

        # Depth-first backtracker: every iteration either pushes a new cell or pops one, so
        # 2 * num_cells iterations always finish the walk. A fixed trip count keeps it a fori_loop.
        def body(_, carry):
            key, visited, stack, depth, free = carry
            key, pick_key = jax.random.split(key)
            top = stack[jnp.maximum(depth - 1, 0)]
            nbrs = top[None, :] + moves  # (4, 2)
            inside = (
                (nbrs[:, 0] >= 0) & (nbrs[:, 0] < rows) & (nbrs[:, 1] >= 0) & (nbrs[:, 1] < cols)
            )
            clipped = jnp.clip(nbrs, 0, jnp.array([[rows - 1, cols - 1]]))
            open_nbr = inside & ~visited[clipped[:, 0], clipped[:, 1]] & (depth > 0)
            scores = jnp.where(open_nbr, jax.random.uniform(pick_key, (4,)), -1.0)
            choice = jnp.argmax(scores)
            push = jnp.any(open_nbr)
            nxt = clipped[choice]
            wall = (to_grid(top) + to_grid(nxt)) // 2
            cell = to_grid(nxt)
            visited = visited.at[nxt[0], nxt[1]].set(visited[nxt[0], nxt[1]] | push)
            free = free.at[wall[0], wall[1]].set(free[wall[0], wall[1]] | push)
            free = free.at[cell[0], cell[1]].set(free[cell[0], cell[1]] | push)
            stack = stack.at[jnp.minimum(depth, num_cells - 1)].set(
                jnp.where(push, nxt, stack[jnp.minimum(depth, num_cells - 1)])
            )
            depth = jnp.where(push, depth + 1, jnp.maximum(depth - 1, 0))
            return key, visited, stack, depth, free

        init = (key, visited, stack, jnp.int32(1), free)
        _, _, _, _, free = jax.lax.fori_loop(0, 2 * num_cells, body, init)
        return GridMap(obstacles=~free, starts=jnp.zeros_like(free))


class Rooms(_ValueEquality):
    """Rooms and doors: walls every ``room_size + 1`` cells, one random door in each wall segment.

    Wall lines are counted from the bottom-left corner, so the corner is inside a room. Every wall
    segment between two neighbouring rooms gets exactly one door, so all rooms are connected.
    Ignores ``params.obstacle_density``.
    """

    def __init__(self, height: int, width: int, room_size: int = 4):
        _check_size(height, width)
        if not isinstance(room_size, (int, np.integer)) or room_size < 1:
            raise ValueError(f"room_size must be an integer >= 1, got {room_size!r}")
        self.height, self.width, self.room_size = height, width, room_size
        # Every map of this family has the same number of free cells: grid - walls + one door
        # per wall segment.
        wall_row = (np.arange(height)[::-1] % (room_size + 1)) == room_size
        wall_col = (np.arange(width) % (room_size + 1)) == room_size

        def runs(open_cells):
            return int(np.sum(open_cells & ~np.concatenate([[False], open_cells[:-1]])))

        walls = int((wall_row[:, None] | wall_col[None, :]).sum())
        doors = int(wall_row.sum()) * runs(~wall_col) + int(wall_col.sum()) * runs(~wall_row)
        self.min_free_cells = height * width - walls + doors

    def _key(self) -> tuple:
        return (self.height, self.width, self.room_size)

    def __call__(self, key: jax.Array, params: EnvParams) -> GridMap:
        del params
        h, w, s = self.height, self.width, self.room_size
        rows = jnp.arange(h)[:, None]
        cols = jnp.arange(w)[None, :]
        rows_from_bottom = h - 1 - rows
        wall_row = (rows_from_bottom % (s + 1)) == s  # (H, 1)
        wall_col = (cols % (s + 1)) == s  # (1, W)
        walls = wall_row | wall_col
        # Doors: for a horizontal wall line, one door per room column segment, at a random offset
        # inside the segment; likewise for vertical lines. Offsets are drawn for every segment of
        # every line in one call.
        # A segment at the far edge can be shorter than s; its door is drawn inside it.
        key_h, key_v = jax.random.split(key)
        segs_h, segs_v = w // (s + 1) + 1, h // (s + 1) + 1
        len_h = jnp.clip(w - jnp.arange(segs_h) * (s + 1), 1, s)
        len_v = jnp.clip(h - jnp.arange(segs_v) * (s + 1), 1, s)
        off_h = (jax.random.uniform(key_h, (h, segs_h)) * len_h[None, :]).astype(jnp.int32)
        off_v = (jax.random.uniform(key_v, (w, segs_v)) * len_v[None, :]).astype(jnp.int32)
        seg_h = cols // (s + 1)  # (1, W) segment index along a horizontal line
        pos_h = cols % (s + 1)
        door_h = wall_row & ~wall_col & (pos_h == off_h[rows, seg_h])
        seg_v = rows_from_bottom // (s + 1)  # (H, 1)
        pos_v = rows_from_bottom % (s + 1)
        door_v = wall_col & ~wall_row & (pos_v == off_v[cols, seg_v])
        obstacles = walls & ~door_h & ~door_v
        return GridMap(obstacles=obstacles, starts=jnp.zeros_like(obstacles))


class FixedMaps(_ValueEquality):
    """Samples uniformly from a given stack of maps (e.g. a held-out set or hand-built maps)."""

    def __init__(self, maps: GridMap):
        obstacles = np.asarray(maps.obstacles)
        if obstacles.ndim == 2:
            maps = jax.tree.map(lambda x: jnp.asarray(x)[None], maps)
            obstacles = obstacles[None]
        if obstacles.ndim != 3 or obstacles.shape[0] < 1:
            raise ValueError(f"maps must have shape (N, H, W) with N >= 1, got {obstacles.shape}")
        _check_size(int(obstacles.shape[1]), int(obstacles.shape[2]))
        self.maps = jax.tree.map(jnp.asarray, maps)
        self.num_maps, self.height, self.width = obstacles.shape
        per_map, _ = start_candidates(obstacles, np.asarray(maps.starts).reshape(obstacles.shape))
        self.min_free_cells = int(per_map.min())
        # Free cells whether marked S or not: the cells movers may start on (GridCoverage).
        self.min_open_cells = int((~obstacles).sum(axis=(1, 2)).min())
        # Equal maps make equal generators: keyed on a digest of their bits, not the arrays.
        digest = hashlib.sha256(np.packbits(obstacles).tobytes())
        digest.update(np.packbits(np.asarray(self.maps.starts, bool)).tobytes())
        self._digest = (tuple(obstacles.shape), digest.hexdigest())

    def _key(self) -> tuple:
        return self._digest

    def __call__(self, key: jax.Array, params: EnvParams) -> GridMap:
        del params
        index = jax.random.randint(key, (), 0, self.num_maps)
        return jax.tree.map(lambda x: x[index], self.maps)


def from_ascii(text: str) -> GridMap:
    """Parses a map: ``#`` obstacle, ``.`` free, ``S`` free start cell; one line per row.

    Leading and trailing blank lines and surrounding whitespace on each line are ignored.

    Raises:
      ValueError: an empty map, ragged rows, a character other than ``#.S``, a side < 2, or no ``S``.
    """
    if not isinstance(text, str):
        raise ValueError(f"ASCII map must be a str, got {type(text).__name__}")
    lines = [line.strip() for line in text.strip().splitlines()]
    if not lines or not lines[0]:
        raise ValueError("ASCII map is empty")
    width = len(lines[0])
    for row, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"ASCII map is ragged: row {row} has {len(line)} cells, row 0 has {width}"
            )
        bad = set(line) - set("#.S")
        if bad:
            raise ValueError(
                f"ASCII map row {row} uses {''.join(sorted(bad))!r}; allowed are '#', '.', 'S'"
            )
    _check_size(len(lines), width)
    chars = np.array([list(line) for line in lines])
    starts = chars == "S"
    if not starts.any():
        raise ValueError("ASCII map has no start cell 'S'")
    return GridMap(obstacles=jnp.asarray(chars == "#"), starts=jnp.asarray(starts))


def to_ascii(obstacles: jax.Array, positions: jax.Array | None = None) -> str:
    """Inverse of :func:`from_ascii` for display: agents (if given) are drawn as ``S``."""
    chars = np.where(np.asarray(obstacles), "#", ".").astype("<U1")
    if positions is not None:
        for r, c in np.asarray(positions):
            chars[r, c] = "S"
    return "\n".join("".join(row) for row in chars)


def make_generator(name: str, height: int, width: int, **kwargs) -> MapGenerator:
    """Generator by family name: ``random``, ``maze`` or ``rooms``."""
    families = {"random": RandomObstacles, "maze": Maze, "rooms": Rooms}
    if name not in families:
        raise ValueError(f"unknown map family {name!r}; allowed: {', '.join(families)}")
    return families[name](height, width, **kwargs)
