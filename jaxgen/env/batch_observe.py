"""Env v2's batch-native observation: ``GridCoverage.observe`` for a ``BatchState``, computing only
the parts asked for.

The parts are the observation names of ``jaxgen.env.types.observation_parts`` (``grid``: the
paper's knowledge map, ``window``, ``hints``, ``target``, ``split``), parsed once into a static
tuple; ``action_mask`` is always built. Every value equals the vmapped ``GridCoverage.observe``
bit for bit (``tests/test_env_batch.py``). The work runs batch-last, like the core step (each
operation over B lanes); the outputs are batch-first per agent, ``Observation``'s layout with a
leading B: what a network or a replay buffer consumes.

The BFS of the hints runs on every (agent, env) lane at once: one ``while_loop`` until every lane
is done, each lane frozen once its own stopping rule holds (the semantics of a vmapped loop,
without vmap's per-lane bookkeeping).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen.env import constants, grid
from jaxgen.env.batch import WORD, BatchState, CoreSpec, any_bits, cell_bits, count_bits
from jaxgen.env.types import EnvParams, Observation, observation_parts

U32 = jnp.uint32
UNREACHED = grid.UNREACHED


def parts_of(observation: str | None) -> tuple[str, ...]:
    """The static parts tuple of an observation name (None: every part)."""
    if observation is None:
        return tuple(constants.OBSERVATION_PARTS)
    return observation_parts(observation)


# ---------------------------------------------------------------------- packed lanes
#
# Per-agent packed grids are (n, R, B); a "lane" is one (agent, env) pair.


def _as_rows(spec: CoreSpec, bits: jax.Array) -> jax.Array:
    """(..., R, B) -> (..., H, words, B)."""
    return bits.reshape(*bits.shape[:-2], spec.height, spec.words, bits.shape[-1])


def _dilate(spec: CoreSpec, bits: jax.Array) -> jax.Array:
    """``grid.dilate_packed`` for (..., R, B) packed grids (padding bits may come out set)."""
    x = _as_rows(spec, bits)  # (..., H, words, B)
    zero_row = jnp.zeros_like(x[..., :1, :, :])
    below = jnp.concatenate([x[..., 1:, :, :], zero_row], axis=-3)
    above = jnp.concatenate([zero_row, x[..., :-1, :, :]], axis=-3)
    from_left, from_right = x << 1, x >> 1
    if spec.words > 1:
        zero_word = jnp.zeros_like(x[..., :1, :])
        from_left = from_left | jnp.concatenate([zero_word, x[..., :-1, :] >> 31], axis=-2)
        from_right = from_right | jnp.concatenate([x[..., 1:, :] << 31, zero_word], axis=-2)
    return (x | below | above | from_left | from_right).reshape(bits.shape)


# Picking one word per lane out of R (a row of a packed grid): a one-hot select-and-OR over the R
# words is as fast as a gather at 10 x 10 and fuses with its neighbours; its cost grows with R, a
# gather's does not (picking the 9 window rows of 5 channels, B lanes: 28-32 vs 31-33 ns per env
# at 10 x 10, n = 1; 1.8-1.9 vs 0.36-0.38 us at 32 x 32, n = 16; 134 vs 1.1 us at 64 x 64): grids
# of more than GATHER_WORDS words take the gather.
GATHER_WORDS = 16


def _read_lanes(spec: CoreSpec, bits: jax.Array, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """bool[n, m, B]: per lane, cells (rows[a, i, b], cols[a, i, b]) of its own grid (n, R, B)."""
    index = rows * spec.words + cols // WORD if spec.words > 1 else rows
    if bits.shape[1] > GATHER_WORDS:
        word = jnp.take_along_axis(bits, index, axis=1)  # (n, m, B)
    else:
        at = jnp.arange(bits.shape[1], dtype=jnp.int32)[None, None, :, None]
        hit = at == index[:, :, None, :]  # (n, m, R, B)
        word = any_bits(jnp.where(hit, bits[:, None], U32(0)), 2)  # (n, m, B)
    return ((word >> (cols % WORD).astype(U32)) & 1).astype(bool)


def _first_nearest(spec, open_bits, source_bits, target_bits):
    """``grid.first_nearest_packed`` per lane: a packed one-hot (n, R, B), zeros if none."""

    def cond(carry):
        _, _, active = carry
        return jnp.any(active)

    def body(carry):
        reached, hit, active = carry
        grown = _dilate(spec, reached) & open_bits & ~reached
        changed = jnp.any(grown != 0, axis=1)
        grown = jnp.where(active[:, None], grown, U32(0))
        hit = jnp.where(active[:, None], grown & target_bits, hit)
        return reached | grown, hit, active & changed & ~jnp.any(hit != 0, axis=1)

    hit0 = source_bits & target_bits
    init = (source_bits, hit0, ~jnp.any(hit0 != 0, axis=1))
    _, hit, _ = jax.lax.while_loop(cond, body, init)
    at = jnp.arange(hit.shape[1], dtype=jnp.int32)[None, :, None]
    first = jnp.argmax(hit != 0, axis=1)  # (n, B): the first non-zero word, row-major
    on_first = at == first[:, None]
    word = any_bits(jnp.where(on_first, hit, U32(0)), 1)  # (n, B)
    lowest = word & (~word + U32(1))
    return jnp.where(on_first, lowest[:, None], U32(0))


# ---------------------------------------------------------------------- the observation


def _marked(spec: CoreSpec, rows, cols, mark) -> jax.Array:
    """uint32[n, R, B]: per agent a, the packed grid of cells (rows[i], cols[i]) where
    mark[a, i] (rows, cols: (m, B); mark: (n, m, B))."""
    cells = cell_bits(spec, rows, cols)  # (m, R, B)
    return any_bits(jnp.where(mark[:, :, None, :], cells[None], U32(0)), 1)


def _window_rows(spec: CoreSpec, channels: jax.Array, rows, radius: int) -> jax.Array:
    """uint32[n, S, C, words, B]: per lane, the packed rows ``rows - radius .. rows + radius``
    (clipped to the grid) of its channels (n, C, R, B)."""
    offsets = jnp.arange(2 * radius + 1, dtype=jnp.int32) - radius
    wr = jnp.clip(rows[:, None, :] + offsets[None, :, None], 0, spec.height - 1)  # (n, S, B)
    x = _as_rows(spec, channels)  # (n, C, H, words, B)
    if spec.height * spec.words > GATHER_WORDS:  # see GATHER_WORDS
        n, c, _, words, b = x.shape
        index = jnp.broadcast_to(wr[:, :, None, None, None, :], (n, wr.shape[1], c, 1, words, b))
        return jnp.take_along_axis(x[:, None], index, axis=3)[:, :, :, 0]
    at = jnp.arange(spec.height, dtype=jnp.int32)[None, None, :, None]
    on_row = at == wr[:, :, None, :]  # (n, S, H, B)
    return any_bits(jnp.where(on_row[:, :, None, :, None, :], x[:, None], U32(0)), 3)


def _window(spec: CoreSpec, channels: jax.Array, rows, cols, radius: int) -> jax.Array:
    """bool (B, n, S, S, C): ``grid.window_bits`` per lane; channels (n, C, R, B).

    The rows are picked batch-last; the S columns of each window row are then shifted into the
    low S bits of one word, the words (S x C per agent) are moved to the batch-first layout and
    unpacked there, so the S x S x C booleans are built in the output's layout (building them
    batch-last and transposing the booleans took two thirds of the window's time at 10 x 10,
    n = 1, B = 4096). Windows wider than a word (S > 32) take ``_window_wide``.
    """
    size = 2 * radius + 1
    if size > WORD:
        return _to_batch_first(_window_wide(spec, channels, rows, cols, radius))
    picked = _window_rows(spec, channels, rows, radius)  # (n, S, C, words, B)
    start = cols - radius  # (n, B): the window's first column, maybe < 0
    first = jnp.floor_divide(start, WORD)  # the word holding it (-1 left of the grid)
    shift = (start - first * WORD).astype(U32)[:, None, None, :]  # in [0, 32)

    def word_at(index):  # (n, B) word index -> (n, S, C, B), zero off the grid's words
        hit = jnp.arange(spec.words, dtype=jnp.int32)[None, :, None] == index[:, None, :]
        return any_bits(jnp.where(hit[:, None, None], picked, U32(0)), 3)

    low, high = word_at(first), word_at(first + 1)
    # (low >> shift) | (high << (32 - shift)); shift = 0 takes low alone (a shift by 32 is not
    # defined for every backend)
    aligned = jnp.where(shift == 0, low, (low >> shift) | (high << (U32(WORD) - shift)))
    words = _to_batch_first(aligned)  # (B, n, S, C)
    j = jnp.arange(size, dtype=U32)[None, None, None, :, None]  # column j of the window: bit j
    bits = ((words[:, :, :, None, :] >> j) & 1).astype(bool)  # (B, n, S, S, C)
    offsets = jnp.arange(size, dtype=jnp.int32) - radius
    wr = _to_batch_first(rows)[:, :, None] + offsets[None, None, :]  # (B, n, S)
    wc = _to_batch_first(cols)[:, :, None] + offsets[None, None, :]
    on_grid = ((wr >= 0) & (wr < spec.height))[..., :, None] & ((wc >= 0) & (wc < spec.width))[
        ..., None, :
    ]  # (B, n, S, S)
    return jnp.where(on_grid[..., None], bits, _off_grid_fill()[None, None, None, None, :])


def _off_grid_fill() -> jax.Array:
    """bool[C]: what an off-grid cell reads in the window (a known obstacle)."""
    fill = np.zeros(len(constants.CHANNELS), bool)
    fill[constants.CH_OBSTACLE] = True
    return jnp.asarray(fill)


def _window_wide(spec: CoreSpec, channels: jax.Array, rows, cols, radius: int) -> jax.Array:
    """bool[n, S, S, C, B]: ``_window`` for windows wider than a word, built batch-last."""
    size = 2 * radius + 1
    offsets = jnp.arange(size, dtype=jnp.int32) - radius
    wr = rows[:, None, :] + offsets[None, :, None]  # (n, S, B)
    wc = cols[:, None, :] + offsets[None, :, None]
    picked = _window_rows(spec, channels, rows, radius)  # (n, S, C, words, B)
    safe_c = jnp.clip(wc, 0, spec.width - 1)  # (n, S, B)
    if spec.words == 1:
        word = picked[:, :, None, :, 0, :]  # (n, S, 1, C, B)
    else:
        which = (safe_c // WORD)[:, :, None, :] == jnp.arange(spec.words)[None, None, :, None]
        word = any_bits(
            jnp.where(which[:, None, :, None, :, :], picked[:, :, None], U32(0)), 4
        )  # (n, S, S, C, B)
    shift = (safe_c % WORD).astype(U32)[:, None, :, None, :]
    bits = ((word >> shift) & 1).astype(bool)  # (n, S, S, C, B)
    on_grid = ((wr >= 0) & (wr < spec.height))[:, :, None, :] & ((wc >= 0) & (wc < spec.width))[
        :, None, :, :
    ]  # (n, S, S, B)
    fill = _off_grid_fill()[None, None, None, :, None]
    return jnp.where(on_grid[:, :, :, None, :], bits, fill)


def _to_batch_first(x: jax.Array) -> jax.Array:
    """(n, ..., B) -> (B, n, ...)."""
    return jnp.moveaxis(x, -1, 0)


class _Known(NamedTuple):
    """What each agent knows, the packed grids (n, R, B) every observation part reads."""

    seen: jax.Array
    obstacle: jax.Array  # seen obstacles
    open: jax.Array  # on the grid and not a known obstacle
    covered: jax.Array  # seen and known covered
    others: jax.Array  # the other agents and the movers the agent sees
    waypoints: jax.Array  # the waypoints not known reached


class _Moves(NamedTuple):
    """The four neighbours of each agent (n, 4, B): clipped cells, and open ones."""

    rows: jax.Array
    cols: jax.Array
    open: jax.Array  # on the grid and not a known obstacle


def _known(spec: CoreSpec, state: BatchState) -> _Known:
    """Each agent's knowledge of its env, packed per lane."""
    n, b = spec.num_agents, state.batch_size
    rows, cols = state.rows, state.cols
    full = grid.full_bits(spec.height, spec.width).reshape(1, -1, 1)  # (1, R, 1)
    seen = state.seen_bits  # (n, R, B)
    known_obstacle = seen & state.obstacle_bits[None]
    open_bits = ~known_obstacle & full
    known_cov = state.known_covered_bits & seen
    if spec.knowledge == "shared":
        sees = ~jnp.eye(n, dtype=bool)[..., None] & jnp.ones((1, 1, b), bool)
    else:
        gap = jnp.maximum(
            jnp.abs(rows[:, None] - rows[None]), jnp.abs(cols[:, None] - cols[None])
        )  # (n, n, B)
        sees = (gap <= spec.view_radius) & ~jnp.eye(n, dtype=bool)[..., None]
    others = _marked(spec, rows, cols, sees)  # (n, R, B)
    if spec.num_movers:  # movers in view: the same current-only channel as agents
        mr, mc = state.mover_rows, state.mover_cols
        gap = jnp.maximum(jnp.abs(rows[:, None] - mr[None]), jnp.abs(cols[:, None] - mc[None]))
        sees_mover = gap <= spec.view_radius  # (n, m, B)
        if spec.knowledge == "shared":
            sees_mover = jnp.broadcast_to(jnp.any(sees_mover, axis=0)[None], sees_mover.shape)
        others = others | _marked(spec, mr, mc, sees_mover)
    wp_open = ~state.known_reached  # (n, k, B)
    wp_bits = _marked(spec, state.wp_rows, state.wp_cols, wp_open)
    return _Known(seen, known_obstacle, open_bits, known_cov, others, wp_bits)


def _moves(spec: CoreSpec, state: BatchState, known: _Known) -> tuple[_Moves, jax.Array]:
    """The agents' neighbours and the action mask (n, 4, B): open and no other agent seen."""
    h, w = spec.height, spec.width
    moves = constants.MOVES
    nr = state.rows[:, None, :] + jnp.asarray(moves[:, 0])[None, :, None]  # (n, 4, B)
    nc = state.cols[:, None, :] + jnp.asarray(moves[:, 1])[None, :, None]
    inside = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
    safe_r, safe_c = jnp.clip(nr, 0, h - 1), jnp.clip(nc, 0, w - 1)
    nbr_open = inside & ~_read_lanes(spec, known.obstacle, safe_r, safe_c)
    action_mask = nbr_open & ~_read_lanes(spec, known.others, safe_r, safe_c)  # (n, 4, B)
    return _Moves(safe_r, safe_c, nbr_open), action_mask


def _bfs_to_agent(spec: CoreSpec, known: _Known, me, targets, record, record0):
    """The BFS from ``targets`` (n, R, B) through the open cells, each lane stopping at the layer
    that reaches its agent's cell ``me`` (or once it stops growing).

    ``record(reached, grown, active, hit, rec) -> rec`` keeps what the caller needs of each layer
    (``reached``: the cells before it, ``grown``: the layer, frozen to zeros in finished lanes);
    ``record0`` is its value for the targets alone. Returns ``(reached, rec, d_a, a_reached)``:
    the cells reached when each lane stopped, d(A) per lane (n, B) and whether A was reached at
    all (n, 1, B).
    """

    def cond(carry):
        return jnp.any(carry[2])

    def body(carry):
        reached, rec, active, layer = carry
        grown = jnp.where(active[:, None], _dilate(spec, reached) & known.open & ~reached, U32(0))
        hit = jnp.any((grown & me) != 0, axis=1)  # (n, B)
        changed = jnp.any(grown != 0, axis=1)
        rec = record(reached, grown, active, hit, rec)
        return reached | grown, rec, active & changed & ~hit, layer + active

    at_target = jnp.any((targets & me) != 0, axis=1)
    init = (targets, record0, ~at_target, jnp.zeros(at_target.shape, jnp.int32))
    reached, rec, _, d_a = jax.lax.while_loop(cond, body, init)
    return reached, rec, d_a, jnp.any((reached & me) != 0, axis=1)[:, None]


def _neighbour_distances(spec: CoreSpec, known: _Known, moves: _Moves, rows, cols, targets):
    """int32[n, 4, B]: ``grid.distances_at_packed(open, targets, moves, slack=2)`` per lane, as
    v1's observation computes it (the BFS distance from the ``targets`` to each of the agent's
    four neighbours, ``UNREACHED`` where a move is not open or the targets cannot be reached),
    from one BFS that stops at the agent's own cell (``_bfs_to_agent``).

    A neighbour N and the agent's cell A are adjacent open cells, so their distances from the
    targets differ by at most one: d(N) is d(A) - 1 if N was reached before A's layer, d(A) if
    in it, d(A) + 1 otherwise, and no N is reachable if A is not (slack 2 gives exact distances
    for all four, so the values are v1's). Each lane thus stops one layer earlier, and what the
    BFS keeps of the neighbours depends on how cheaply they are read:

    - up to ``GATHER_WORDS`` words (reads are selects over the words): A's layer, carried as a
      packed grid, and the neighbours read once at the end (the hints took 1.6x less time than
      reading them at every layer, 10 x 10, n = 1, B = 4096);
    - larger grids (reads are gathers): the neighbours read at every layer and coded when the
      BFS reaches A (0: before A's layer, 1: in it, 2: after); the carried grid was the cost
      there (1.7x faster at 32 x 32, n = 16, B = 1024; 2x slower at 10 x 10).

    The same bits either way (``tests/test_env_batch.py`` has grids of both kinds).
    """
    me = cell_bits(spec, rows, cols)  # (n, R, B): the agent's own cell

    def read(bits):
        return _read_lanes(spec, bits, moves.rows, moves.cols)  # (n, 4, B)

    if spec.height * spec.words > GATHER_WORDS:

        def code_at_a(reached, grown, active, hit, code):
            now = jnp.where(read(reached), 0, jnp.where(read(grown), 1, 2))
            return jnp.where((active & hit)[:, None], now, code)

        # A a target: d(A) = 0, each N at 0 (a target) or 1
        _, code, d_a, a_reached = _bfs_to_agent(
            spec, known, me, targets, code_at_a, jnp.where(read(targets), 1, 2)
        )
        d = d_a[:, None] - 1 + code
    else:

        def layer_of_a(reached, grown, active, hit, last):
            return jnp.where(active[:, None], grown, last)

        reached, last, d_a, a_reached = _bfs_to_agent(spec, known, me, targets, layer_of_a, targets)
        in_last = read(last)  # N in A's layer; before it: reached, less that layer
        before = read(reached) & ~in_last
        d_a = d_a[:, None]
        d = jnp.where(in_last, d_a, jnp.where(before, d_a - 1, d_a + 1))
    return jnp.where(moves.open & a_reached, d, UNREACHED)


def _towards(
    spec: CoreSpec, state: BatchState, known: _Known, moves: _Moves, targets: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``GridCoverage._observe_agent``'s ``towards`` per lane: the step (n, 4, B) and distance
    (n, B) features towards the packed ``targets`` (n, R, B)."""
    h, w = spec.height, spec.width
    d = _neighbour_distances(spec, known, moves, state.rows, state.cols, targets)
    best = jnp.min(d, axis=1)  # (n, B)
    step = jnp.where(d >= UNREACHED, 1.0, jnp.clip(d - best[:, None], 0, 2) / 2.0)  # (n, 4, B)
    distance = jnp.where(best >= UNREACHED, 1.0, (best + 1.0) / (h + w))
    return step, jnp.minimum(distance, 1.0)


def _frontier(known: _Known) -> jax.Array:
    """The open cells not known covered, packed (n, R, B)."""
    return ~known.covered & known.open


def _window_part(spec: CoreSpec, state: BatchState, known: _Known, radius: int) -> jax.Array:
    """The ``window`` part, bool (B, n, S, S, C)."""
    channels = jnp.stack(
        [
            known.obstacle,
            known.covered,
            ~known.seen,
            known.others,
            known.waypoints & ~known.obstacle,
        ],
        axis=1,
    )  # (n, C, R, B), constants.CHANNELS
    return _window(spec, channels, state.rows, state.cols, radius)


def _hints_part(spec: CoreSpec, state: BatchState, known: _Known, moves: _Moves) -> jax.Array:
    """The ``hints`` part, float32 (B, n, 13): the steps and distances towards the frontier and
    the waypoints, the position and the known covered fraction."""
    h, w, n, b = spec.height, spec.width, spec.num_agents, state.batch_size
    frontier_step, frontier_dist = _towards(spec, state, known, moves, _frontier(known))
    if spec.num_waypoints > 0:
        wp_step, wp_dist = _towards(spec, state, known, moves, known.waypoints & known.open)
    else:
        wp_step, wp_dist = jnp.ones((n, 4, b)), jnp.ones((n, b), jnp.float32)
    fraction = count_bits(known.covered) / jnp.maximum(count_bits(known.open), 1)
    features = jnp.concatenate(
        [
            frontier_step,
            wp_step,
            jnp.stack(
                [frontier_dist, wp_dist, state.rows / (h - 1), state.cols / (w - 1), fraction],
                axis=1,
            ),
        ],
        axis=1,
    ).astype(jnp.float32)  # (n, 13, B)
    return _to_batch_first(features)


def _target_parts(
    spec: CoreSpec, state: BatchState, known: _Known, moves: _Moves, parts: tuple[str, ...]
) -> dict[str, jax.Array]:
    """The ``target`` and ``split`` parts asked for in ``parts``, float32 (B, n, 4) each: the
    step towards the nearest frontier cell, and towards the nearest one of the agent's region
    (the nearest frontier cell where its region has none)."""
    n, b = spec.num_agents, state.batch_size
    frontier = _frontier(known)
    me = _marked(
        spec, state.rows, state.cols, jnp.eye(n, dtype=bool)[..., None] & jnp.ones((1, 1, b), bool)
    )
    nearest = _first_nearest(spec, known.open, me, frontier)
    out = {}
    if "target" in parts:
        out["target"] = _to_batch_first(
            _towards(spec, state, known, moves, nearest)[0].astype(jnp.float32)
        )
    if "split" in parts:
        own = _first_nearest(spec, known.open, me, frontier & state.region_bits)
        has_own = jnp.any(own != 0, axis=1)[:, None]
        split = _towards(spec, state, known, moves, jnp.where(has_own, own, nearest))[0]
        out["split"] = _to_batch_first(split.astype(jnp.float32))
    return out


def _map_part(spec: CoreSpec, state: BatchState, known: _Known) -> jax.Array:
    """The ``grid`` part (the paper's knowledge map), bool (B, n, H, W, 7).

    Built batch-first from the packed words transposed (R words per lane): the H x W x 7
    booleans then come out in the output's layout (unpacking batch-last and transposing the
    booleans ran slower than the vmapped v1 map at B = 64).
    """
    h, w = spec.height, spec.width

    def unpack(bits):  # (n, R, B) or (R, B) -> bool (B, n, H, W) or (B, H, W)
        words = _to_batch_first(bits)
        return grid.unpack_bits(words.reshape(*words.shape[:-1], h, spec.words), w)

    seen_c, cov_c, obst_c = unpack(known.seen), unpack(known.covered), unpack(known.obstacle)
    true_obstacle = unpack(state.obstacle_bits)[:, None]
    rows_b, cols_b = _to_batch_first(state.rows), _to_batch_first(state.cols)  # (B, n)
    me_map = (jnp.arange(h)[None, None, :, None] == rows_b[:, :, None, None]) & (
        jnp.arange(w)[None, None, None, :] == cols_b[:, :, None, None]
    )  # (B, n, H, W)
    return jnp.stack(
        [
            ~seen_c,
            seen_c & ~true_obstacle & ~cov_c,
            cov_c,
            obst_c,
            me_map,
            unpack(known.others),
            unpack(known.waypoints) & ~obst_c,
        ],
        axis=-1,
    )  # (B, n, H, W, 7), constants.MAP_CHANNELS


@functools.partial(jax.jit, static_argnums=(0, 3, 4))
def observe(
    spec: CoreSpec,
    state: BatchState,
    params: EnvParams,
    obs_radius: int,
    parts: tuple[str, ...],
) -> Observation:
    """Every agent's observation in every env, only ``parts`` computed (``parts_of(name)``).

    Returns an ``Observation`` with a leading batch axis (B, n, ...); the fields of parts not
    asked for are empty (last axis 0), as ``Observation.select`` makes them.
    """
    del params  # the observation depends on the state only (kept for the step's signature)
    h, w, n, b = spec.height, spec.width, spec.num_agents, state.batch_size
    known = _known(spec, state)
    moves, action_mask = _moves(spec, state, known)
    side = 2 * obs_radius + 1
    empty = {  # the shapes ``Observation.select`` gives the parts not asked for
        "grid": jnp.zeros((b, n, side, side, 0), bool),
        "features": jnp.zeros((b, n, 0), jnp.float32),
        "map": jnp.zeros((b, n, h, w, 0), bool),
        "target": jnp.zeros((b, n, 0), jnp.float32),
        "split": jnp.zeros((b, n, 0), jnp.float32),
    }
    out = dict(empty, action_mask=_to_batch_first(action_mask))
    if "window" in parts:
        out["grid"] = _window_part(spec, state, known, obs_radius)
    if "hints" in parts:
        out["features"] = _hints_part(spec, state, known, moves)
    if "target" in parts or "split" in parts:
        out.update(_target_parts(spec, state, known, moves, parts))
    if "grid" in parts:
        out["map"] = _map_part(spec, state, known)
    return Observation(**out)
