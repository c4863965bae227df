"""Vectorised grid primitives: 4-neighbour dilation and BFS distance fields.

Everything here works on a single ``(H, W)`` grid; callers ``vmap`` over agents, maps or
environments. BFS is repeated dilation inside ``lax.while_loop`` (one step per BFS layer),
never a Python loop over cells.

The BFS runs on bit-packed rows (``pack_rows``: 32 cells per uint32 word, so a 10x10 grid is 10
words and a 64x64 grid 128): a layer is a few shifts and ORs per word instead of several passes
over H x W booleans. It is the observation's main cost (two BFS per agent per step), and packing
made the full env step about 2x faster at 10x10 and 2.5x at 32x32 (``bench/env_throughput.py``).
Results are the same integers as the boolean formulation (``dilate``), which the tests keep as
the reference.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._jit import one_program_when_eager

# Larger than any distance on a grid that fits in memory, small enough that `UNREACHED + 1`
# does not overflow int32.
UNREACHED = jnp.iinfo(jnp.int32).max // 2


def dilate(mask: jax.Array) -> jax.Array:
    """Cells that are in ``mask`` or 4-adjacent to a cell in it. ``mask``: bool[H, W]."""
    padded = jnp.pad(mask, 1)
    return (
        mask
        | padded[:-2, 1:-1]  # neighbour above
        | padded[2:, 1:-1]  # neighbour below
        | padded[1:-1, :-2]  # neighbour left
        | padded[1:-1, 2:]  # neighbour right
    )


WORD = 32  # cells per packed word
ALL_BITS = 0xFFFFFFFF


def num_words(width: int) -> int:
    """uint32 words per packed row of ``width`` cells."""
    return -(-width // WORD)


def pack_bits(mask: jax.Array) -> jax.Array:
    """bool[..., H, W] -> uint32[..., H, ceil(W / 32)]: bit j of word k of a row is column
    32 k + j. Bits past the width are 0 (the padding invariant every packed mask keeps)."""
    mask = jnp.asarray(mask)
    *lead, w = mask.shape
    words = num_words(w)
    per_word = min(w, WORD)  # a grid narrower than a word is not padded to 32 columns
    pad = [(0, 0)] * len(lead) + [(0, words * per_word - w)]
    bits = jnp.pad(mask.astype(jnp.uint32), pad).reshape(*lead, words, per_word)
    shifts = jnp.arange(per_word, dtype=jnp.uint32).reshape((1,) * (len(lead) + 1) + (per_word,))
    bits = bits << shifts
    return jnp.sum(bits, axis=-1, dtype=jnp.uint32)  # distinct bits: the sum is their OR


def unpack_bits(packed: jax.Array, width: int) -> jax.Array:
    """The inverse of ``pack_bits``: uint32[..., H, ceil(W / 32)] -> bool[..., H, width]."""
    per_word = min(width, WORD)
    shifts = jnp.arange(per_word, dtype=jnp.uint32).reshape((1,) * packed.ndim + (per_word,))
    bits = (packed[..., None] >> shifts) & 1
    return bits.reshape(*packed.shape[:-1], -1)[..., :width].astype(bool)


# Called eagerly (EnvState's views, a notebook), each is one compiled program per shape.
pack_bits = one_program_when_eager(pack_bits)
unpack_bits = one_program_when_eager(unpack_bits, static_argnums=(1,))


def pack_rows(mask: jax.Array) -> jax.Array:
    """bool[H, W] -> uint32[H, ceil(W / 32)] (``pack_bits`` of one grid)."""
    return pack_bits(mask)


def unpack_rows(packed: jax.Array, width: int) -> jax.Array:
    """The inverse of ``pack_rows``: uint32[H, ceil(W / 32)] -> bool[H, width]."""
    return unpack_bits(packed, width)


def full_bits(height: int, width: int) -> jax.Array:
    """uint32[H, words]: every cell of the grid set (the padding bits clear)."""
    return pack_bits(jnp.ones((height, width), bool))


def read_bits(packed: jax.Array, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """bool[m]: cells (rows[i], cols[i]) of one packed grid uint32[H, words] (in-bounds cells)."""
    word = packed[rows, cols // WORD]
    return ((word >> (cols % WORD).astype(jnp.uint32)) & 1).astype(bool)


def cell_bits(rows: jax.Array, cols: jax.Array, height: int, width: int) -> jax.Array:
    """uint32[m, H, words]: one packed grid per cell (rows[i], cols[i]) with that cell set."""
    words = num_words(width)
    hit = (jnp.arange(height)[None, :, None] == rows[:, None, None]) & (
        jnp.arange(words)[None, None, :] == (cols // WORD)[:, None, None]
    )
    bit = jnp.uint32(1) << (cols % WORD).astype(jnp.uint32)
    return jnp.where(hit, bit[:, None, None], jnp.zeros((1, 1, 1), jnp.uint32))


def box_bits(rows: jax.Array, cols: jax.Array, radius: int, height: int, width: int) -> jax.Array:
    """uint32[m, H, words]: per centre (rows[i], cols[i]), the cells within Chebyshev distance
    ``radius`` that lie on the grid."""
    words = num_words(width)
    first = jnp.arange(words, dtype=jnp.int32)[None, :] * WORD  # column of each word's bit 0
    lo = jnp.maximum(cols[:, None] - radius, 0) - first  # (m, words), bit offsets in the word
    hi = jnp.minimum(cols[:, None] + radius, width - 1) - first
    empty = (hi < 0) | (lo > WORD - 1)
    lo_bits = jnp.uint32(ALL_BITS) << jnp.clip(lo, 0, WORD - 1).astype(jnp.uint32)
    hi_bits = jnp.uint32(ALL_BITS) >> (WORD - 1 - jnp.clip(hi, 0, WORD - 1)).astype(jnp.uint32)
    row_mask = jnp.where(empty, jnp.uint32(0), lo_bits & hi_bits)  # (m, words)
    near = jnp.abs(jnp.arange(height)[None, :] - rows[:, None]) <= radius  # (m, H)
    return jnp.where(near[:, :, None], row_mask[:, None, :], jnp.zeros((1, 1, 1), jnp.uint32))


def window_bits(
    packed: jax.Array, row: jax.Array, col: jax.Array, radius: int, width: int, fill: jax.Array
) -> jax.Array:
    """bool[S, S, C], S = 2 radius + 1: the cells within Chebyshev distance ``radius`` of (row, col)
    of C packed grids uint32[C, H, words], read from the words; off-grid cells read ``fill``
    (bool[C]). The same values as padding the unpacked grids and slicing, without building the
    padded H x W x C booleans (under ``vmap`` that slice is a gather over S x S x C elements; here
    it is one over S x C words)."""
    size = 2 * radius + 1
    _, height, words = packed.shape  # (C, H, words)
    offsets = jnp.arange(size, dtype=jnp.int32) - radius
    rows, cols = row + offsets, col + offsets  # (S,) each
    row_ok = (rows >= 0) & (rows < height)
    col_ok = (cols >= 0) & (cols < width)
    picked = jnp.moveaxis(packed[:, jnp.clip(rows, 0, height - 1)], 0, 1)  # (S, C, words)
    safe_cols = jnp.clip(cols, 0, width - 1)
    if words == 1:
        word = picked[:, None, :, 0]  # (S, 1, C), broadcast over the S columns
    else:  # the word holding each column: a select over the few words of a row
        which = safe_cols[:, None] // WORD == jnp.arange(words, dtype=jnp.int32)[None, :]
        word = any_bits(jnp.where(which[None, :, None], picked[:, None], jnp.uint32(0)), 3)
    shift = (safe_cols % WORD).astype(jnp.uint32)[None, :, None]
    bits = ((word >> shift) & 1).astype(bool)  # (S, S, C): built in the output's layout
    on_grid = row_ok[:, None] & col_ok[None, :]
    return jnp.where(on_grid[..., None], bits, fill[None, None, :])


def marked_bits(rows: jax.Array, cols: jax.Array, mark: jax.Array, height: int, width: int):
    """uint32[H, words]: the packed grid with cell (rows[i], cols[i]) set where ``mark[i]``
    (``zeros.at[rows, cols].max(mark)``, packed, without a scatter)."""
    cells = cell_bits(rows, cols, height, width)  # (m, H, words)
    return any_bits(jnp.where(mark[:, None, None], cells, jnp.uint32(0)))


def any_bits(packed: jax.Array, axis: int = 0) -> jax.Array:
    """Bitwise OR over one axis of packed grids."""
    return jax.lax.reduce(packed, jnp.uint32(0), jax.lax.bitwise_or, (axis % packed.ndim,))


def count_bits(packed: jax.Array) -> jax.Array:
    """int32[...]: set cells of packed grids uint32[..., H, words]."""
    counts = jax.lax.population_count(packed).astype(jnp.int32)
    return jnp.sum(counts, axis=(-2, -1))


def dilate_packed(packed: jax.Array) -> jax.Array:
    """``dilate`` on packed rows. Bits past the grid's width may come out set: mask them (e.g.
    with a packed ``passable``, whose padding bits are 0)."""
    zero_row = jnp.zeros_like(packed[:1])
    zero_word = jnp.zeros_like(packed[:, :1])
    below = jnp.concatenate([packed[1:], zero_row])  # row r gets row r + 1
    above = jnp.concatenate([zero_row, packed[:-1]])  # row r gets row r - 1
    # Column c gets c - 1 (a left shift within the word, plus bit 31 of the previous word) and
    # c + 1 (a right shift, plus bit 0 of the next word).
    from_left = (packed << 1) | jnp.concatenate([zero_word, packed[:, :-1] >> 31], axis=1)
    from_right = (packed >> 1) | jnp.concatenate([packed[:, 1:] << 31, zero_word], axis=1)
    return packed | below | above | from_left | from_right


def _bfs_layer(reached: jax.Array, passable: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(newly reached cells, anything new?) of one BFS layer on packed rows."""
    grown = dilate_packed(reached) & passable & ~reached
    return grown, jnp.any(grown != 0)


def distance_field(passable: jax.Array, sources: jax.Array) -> jax.Array:
    """Multi-source BFS distance (4-neighbour moves) through ``passable`` cells.

    Args:
      passable: bool[H, W], cells a path may enter.
      sources: bool[H, W], cells at distance 0. A source need not be passable (the distance
        is defined from it; paths leave it through passable cells).
    Returns:
      int32[H, W]: the number of moves from the nearest source, ``UNREACHED`` where no path
      exists. (For the distances of a few cells only, ``distances_at`` stops earlier.)
    """
    width = passable.shape[1]
    sources = sources.astype(bool)
    open_bits = pack_rows(passable.astype(bool))

    def cond(carry):
        return carry[2]  # something new was reached in the last layer

    def body(carry):
        dist, reached, _, layer = carry
        grown, changed = _bfs_layer(reached, open_bits)
        dist = jnp.where(unpack_rows(grown, width), layer + 1, dist)
        return dist, reached | grown, changed, layer + 1

    dist0 = jnp.where(sources, 0, UNREACHED).astype(jnp.int32)
    init = (dist0, pack_rows(sources), jnp.array(True), jnp.int32(0))
    dist, _, _, _ = jax.lax.while_loop(cond, body, init)
    return dist


def reachable(passable: jax.Array, sources: jax.Array) -> jax.Array:
    """bool[H, W]: passable cells connected to ``sources`` (sources included)."""
    open_bits = pack_rows(passable.astype(bool))

    def body(carry):
        reached, _ = carry
        grown, changed = _bfs_layer(reached, open_bits)
        return reached | grown, changed

    init = (pack_rows(sources.astype(bool)), jnp.array(True))
    reached, _ = jax.lax.while_loop(lambda carry: carry[1], body, init)
    return unpack_rows(reached, passable.shape[1])


def distances_at(
    passable: jax.Array,
    sources: jax.Array,
    cells: jax.Array,
    cells_valid: jax.Array,
    slack: int | None = None,
) -> jax.Array:
    """BFS distance from ``sources`` to a few ``cells`` only: int32[m] (``UNREACHED`` if none).

    Cheaper than ``distance_field`` when only m cells matter (an agent's neighbours): the loop
    carries the reached mask and m numbers instead of a whole distance field, and stops as soon as
    every valid cell is reached or nothing new is.

    Args:
      passable: bool[H, W].
      sources: bool[H, W], distance 0.
      cells: int32[m, 2] in-bounds cells (row, column).
      cells_valid: bool[m]; invalid cells report ``UNREACHED`` and do not delay the stop.
      slack: if given, also stop ``slack`` layers after the first cell is reached; cells farther
        than (nearest + slack) then report ``UNREACHED``. Callers that only need the nearest
        cells (an argmin, or distances relative to the nearest, clipped) lose nothing, and under
        ``vmap`` the loop no longer runs to the farthest neighbour of the worst env.
    """
    return distances_at_packed(
        pack_rows(passable.astype(bool)), pack_rows(sources.astype(bool)), cells, cells_valid,
        slack,
    )  # fmt: skip


def distances_at_packed(
    open_bits: jax.Array,
    source_bits: jax.Array,
    cells: jax.Array,
    cells_valid: jax.Array,
    slack: int | None = None,
) -> jax.Array:
    """``distances_at`` on packed rows: ``open_bits`` and ``source_bits`` are uint32[H, words]
    (``pack_bits`` of passable and sources; the env keeps its masks packed, so it calls this)."""
    h, words = open_bits.shape
    rows, cols = cells[:, 0], cells[:, 1]
    # Reading m cells of packed rows: a one-hot select of (row, word), then the bit. Under vmap a
    # gather of m words per env and layer costs more on CPU than this masked OR-reduction.
    select = (rows[:, None, None] == jnp.arange(h)[None, :, None]) & (
        (cols // WORD)[:, None, None] == jnp.arange(words)[None, None, :]
    )  # (m, H, words)
    bit = (cols % WORD).astype(jnp.uint32)

    def read(packed):  # bool[m]: whether each cell is set in ``packed``
        picked = jnp.where(select, packed[None], jnp.uint32(0))
        word = jax.lax.reduce(picked, jnp.uint32(0), jax.lax.bitwise_or, (1, 2))
        return ((word >> bit) & 1).astype(bool)

    def cond(carry):
        _, dist, changed, layer = carry
        pending = changed & jnp.any(cells_valid & (dist >= UNREACHED))
        if slack is None:
            return pending
        nearest = jnp.min(jnp.where(cells_valid, dist, UNREACHED))
        return pending & ((nearest >= UNREACHED) | (layer < nearest + slack))

    def body(carry):
        reached, dist, _, layer = carry
        grown, changed = _bfs_layer(reached, open_bits)
        dist = jnp.where(read(grown) & (dist >= UNREACHED), layer + 1, dist)
        return reached | grown, dist, changed, layer + 1

    dist0 = jnp.where(read(source_bits), 0, UNREACHED).astype(jnp.int32)
    init = (source_bits, dist0, jnp.array(True), jnp.int32(0))
    _, dist, _, _ = jax.lax.while_loop(cond, body, init)
    return jnp.where(cells_valid, dist, UNREACHED)


def first_nearest_packed(
    open_bits: jax.Array, source_bits: jax.Array, target_bits: jax.Array
) -> jax.Array:
    """The first cell in row-major order among the ``target_bits`` cells nearest to
    ``source_bits`` (BFS through ``open_bits``): a packed one-hot uint32[H, words], all zeros
    when no target is reachable.

    This is the greedy frontier planner's target choice (``argmin`` of the BFS distance over the
    row-major flattened grid). Row-major order over (row, word, bit) is row-major order over
    (row, column), so the first set bit of the first non-zero word of the nearest layer is it.
    The loop stops at the first layer that holds a target.
    """

    def cond(carry):
        _, hit, changed = carry
        return changed & ~jnp.any(hit != 0)

    def body(carry):
        reached, _, _ = carry
        grown, changed = _bfs_layer(reached, open_bits)
        return reached | grown, grown & target_bits, changed

    init = (source_bits, source_bits & target_bits, jnp.array(True))
    _, hit, _ = jax.lax.while_loop(cond, body, init)
    flat = hit.reshape(-1)
    first = jnp.argmax(flat != 0)
    word = flat[first]
    lowest = word & (~word + jnp.uint32(1))  # the lowest set bit (0 when the word is 0)
    return jnp.zeros_like(flat).at[first].set(lowest).reshape(hit.shape)


def _mean_position(positions: jax.Array, size: int) -> jax.Array:
    """float32[2]: ``jnp.mean(positions.astype(jnp.float32), axis=0)`` with the same bits on
    every compiler.

    XLA computes that mean as ``sum * float32(1 / n)``; a compiler that contracts this
    multiplication into a later subtraction (an FMA, as XLA:CPU's older loop emitters,
    ``--xla_cpu_use_fusion_emitters=false``, do) computes ``row - centre`` without rounding the
    centre and moves the cells of the centre's row off angle 0, which changes the split. Here the
    rounded products are a constant table indexed by the integer sum (``optimization_barrier``
    does not stop the contraction: XLA removes it), so every compiler gives the default one's
    split.
    """
    n = positions.shape[0]
    sums = np.arange(n * size, dtype=np.float32) * (np.float32(1) / np.float32(n))
    return jnp.asarray(sums)[jnp.sum(positions.astype(jnp.int32), axis=0)]


def split_regions(positions: jax.Array, height: int, width: int) -> jax.Array:
    """bool[n, H * W]: a balanced split of the grid into n fan-shaped parts, one per agent.

    Uses only what the team knows at t = 0 (its start positions and the grid size, no map):
    every cell gets its angle around the mean start position; cells sorted by angle are cut
    into n runs of (almost) equal size, and the run of rank j goes to the agent whose own angle
    has rank j. From the protocol's corner starts the parts are n wedges spreading out of the
    corner, so each agent sweeps its own wedge.
    """
    n = positions.shape[0]
    cells = jnp.stack(jnp.meshgrid(jnp.arange(height), jnp.arange(width), indexing="ij"), -1)
    cells = cells.reshape(-1, 2).astype(jnp.float32)  # (H*W, 2)
    centre = _mean_position(positions, max(height, width))

    def angle(p):  # angle around the centre; rows grow downwards, so -row is "up"
        return jnp.arctan2(-(p[..., 0] - centre[0]), p[..., 1] - centre[1])

    rank_of_cell = jnp.argsort(jnp.argsort(angle(cells), stable=True), stable=True)
    part = (rank_of_cell * n) // (height * width)  # (H*W,) in 0..n-1, balanced
    agent_rank = jnp.argsort(jnp.argsort(angle(positions.astype(jnp.float32)), stable=True),
                             stable=True)  # fmt: skip
    return part[None, :] == agent_rank[:, None]
