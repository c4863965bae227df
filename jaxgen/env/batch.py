"""Env v2's batch-native core: one step of B environments at once, the batch as the last axis.

``GridCoverage.step_core`` is written for one environment and ``vmap``-ed; XLA's CPU backend then
puts the batch axis first and its loops run over the few cells of one grid row (a 10x10 grid is
10 packed words), so they hardly vectorise. Here every array has the batch as its **last** axis
(``BatchState``): each operation runs over B contiguous lanes, which XLA's CPU loops vectorise
(``bench/core_ceiling.py``'s sketch of this layout ran 4.6x jumanji's Cleaner where the vmapped step
ran 1.1x). The rules are exactly ``GridCoverage``'s (moves and the four blocking rules, coverage,
private/shared sensing, waypoints, rewards, termination, truncation, info), and
``tests/test_env_batch.py`` checks state, reward, done and info against the vmapped step bit for bit.

No Python loop over agents or environments: agents are a leading axis, the batch the trailing one.

Layouts (n agents, k waypoints, ``words = ceil(W / 32)`` packed words per row, B environments):
``BatchState`` holds ``EnvState``'s fields with the batch axis moved to the end and each packed
grid's H x words words flattened to R = H * words (see the packed helpers), each (row, column)
pair held as two arrays (``rows`` / ``cols``: a stacked (n, 2, B) array made the step 1.8x slower,
its slices fusing badly), and
``covered_by`` (int16[H, W], the first agent on each cell) is held as ``first_cover_bits``
(uint32[n, R, B], agent i's first-covered cells), which the step updates with the same word
operations as coverage instead of a scatter. ``batch_last`` / ``batch_first`` convert from / to a
batch of ``EnvState`` (leading axis B) exactly.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._pytree import pytree_dataclass
from jaxgen.env import constants, grid, movers
from jaxgen.env.types import EnvParams, EnvState

U32 = jnp.uint32
WORD = grid.WORD


@dataclasses.dataclass(frozen=True)
class CoreSpec:
    """The static part of an environment that its core step depends on (hashable: ``jax.jit``
    with the spec static shares one compiled program between equal specs)."""

    height: int
    width: int
    num_agents: int
    num_waypoints: int
    view_radius: int
    knowledge: str
    num_movers: int = 0
    mover_rule: str = "random"

    @property
    def words(self) -> int:
        return grid.num_words(self.width)

    @classmethod
    def of(cls, env) -> CoreSpec:
        """The spec of a ``GridCoverage``."""
        return cls(
            env.height, env.width, env.num_agents, env.num_waypoints, env.view_radius,
            env.knowledge, env.num_movers, env.mover_rule,
        )  # fmt: skip


@pytree_dataclass
class BatchState:
    """A batch of episodes, batch axis last (see the module docstring for the layouts)."""

    obstacle_bits: jax.Array  # (R, B) uint32, R = H * words
    covered_bits: jax.Array  # (R, B) uint32, R = H * words
    first_cover_bits: jax.Array  # (n, R, B) uint32
    rows: jax.Array  # (n, B) int32, EnvState.positions[:, 0]
    cols: jax.Array  # (n, B) int32, EnvState.positions[:, 1]
    start_rows: jax.Array  # (n, B) int32
    start_cols: jax.Array  # (n, B) int32
    region_bits: jax.Array  # (n, R, B) uint32
    seen_bits: jax.Array  # (n, R, B) uint32
    known_covered_bits: jax.Array  # (n, R, B) uint32
    wp_rows: jax.Array  # (k, B) int32, EnvState.waypoints[:, 0]
    wp_cols: jax.Array  # (k, B) int32
    waypoint_reached: jax.Array  # (k, B) bool
    known_reached: jax.Array  # (n, k, B) bool
    time: jax.Array  # (B,) int32
    collisions: jax.Array  # (n, B) int32
    overlap: jax.Array  # (n, B) int32
    num_coverable: jax.Array  # (B,) int32
    mover_rows: jax.Array  # (m, B) int32, EnvState.mover_positions[:, 0]
    mover_cols: jax.Array  # (m, B) int32
    mover_phase: jax.Array  # (m, B) int32
    mover_heading: jax.Array  # (m, B) int32
    mover_cycles: jax.Array  # (m, L, 2, B) int32
    mover_lengths: jax.Array  # (m, B) int32
    mover_key: jax.Array  # (2, B) uint32

    @property
    def batch_size(self) -> int:
        return self.time.shape[-1]


def _last(x: jax.Array) -> jax.Array:
    return jnp.moveaxis(x, 0, -1)


def _first(x: jax.Array) -> jax.Array:
    return jnp.moveaxis(x, -1, 0)


_PACKED = ("obstacle_bits", "covered_bits", "region_bits", "seen_bits", "known_covered_bits")
_PAIRS = {
    "positions": ("rows", "cols"),
    "start_positions": ("start_rows", "start_cols"),
    "waypoints": ("wp_rows", "wp_cols"),
    "mover_positions": ("mover_rows", "mover_cols"),
}


def batch_last(states: EnvState) -> BatchState:
    """A ``BatchState`` from a batch of ``EnvState`` (leading axis B)."""
    n = states.positions.shape[-2]
    agent = jnp.arange(n, dtype=states.covered_by.dtype)
    first_cover = states.covered_by[:, None] == agent[None, :, None, None]  # (B, n, H, W)
    fields = {f.name: getattr(states, f.name) for f in dataclasses.fields(EnvState)}
    del fields["covered_by"]
    fields["first_cover_bits"] = grid.pack_bits(first_cover)
    for pair, (row, col) in _PAIRS.items():
        value = fields.pop(pair)
        fields[row], fields[col] = value[..., 0], value[..., 1]
    for name in (*_PACKED, "first_cover_bits"):  # (..., H, words) -> (..., R)
        fields[name] = fields[name].reshape(*fields[name].shape[:-2], -1)
    return BatchState(**{name: _last(value) for name, value in fields.items()})


def batch_first(state: BatchState, width: int) -> EnvState:
    """The batch of ``EnvState`` (leading axis B) that ``state`` holds; ``width``: the grid's."""
    words = grid.num_words(width)
    fields = {f.name: _first(getattr(state, f.name)) for f in dataclasses.fields(BatchState)}
    for name in (*_PACKED, "first_cover_bits"):  # (..., R) -> (..., H, words)
        fields[name] = fields[name].reshape(*fields[name].shape[:-1], -1, words)
    for pair, (row, col) in _PAIRS.items():
        fields[pair] = jnp.stack([fields.pop(row), fields.pop(col)], axis=-1)
    first_cover = grid.unpack_bits(fields.pop("first_cover_bits"), width)  # (B, n, H, W)
    n = first_cover.shape[1]
    agent = jnp.arange(n, dtype=jnp.int16)[None, :, None, None]
    covered_by = jnp.max(jnp.where(first_cover, agent, jnp.int16(-1)), axis=1)
    return EnvState(covered_by=covered_by, **fields)


# ---------------------------------------------------------------------- packed helpers
#
# A packed grid of one env is its H x words words flattened row-major into R = H * words words
# (word w of row r at r * words + w), so every packed batch is a 2-D (R, B) array (3-D with an
# agent axis): on 10 x 10 exactly the (H, B) layout of ``bench/core_ceiling.py``'s sketch. Cells
# are read and written through a one-hot over R (B-wide selects), not gathers or scatters.


def _word_index(spec: CoreSpec, rows: jax.Array, cols: jax.Array) -> jax.Array:
    return rows * spec.words + cols // WORD if spec.words > 1 else rows


def _cell_index(spec: CoreSpec, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """int32: the row-major index of each cell, so that two cells compare in one test."""
    return rows * spec.width + cols


def _read(spec: CoreSpec, bits: jax.Array, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """bool[m, B]: cell (rows[i, b], cols[i, b]) of each env's packed grid ``bits`` (R, B)."""
    at = jnp.arange(bits.shape[0], dtype=jnp.int32)[None, :, None]
    hit = at == _word_index(spec, rows, cols)[:, None, :]  # (m, R, B)
    word = jax.lax.reduce(jnp.where(hit, bits[None], U32(0)), U32(0), jax.lax.bitwise_or, (1,))
    return ((word >> (cols % WORD).astype(U32)) & 1).astype(bool)


def cell_bits(spec: CoreSpec, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """uint32[m, R, B]: one packed grid per cell (rows[i, b], cols[i, b])."""
    at = jnp.arange(spec.height * spec.words, dtype=jnp.int32)[None, :, None]
    hit = at == _word_index(spec, rows, cols)[:, None, :]
    bit = U32(1) << (cols % WORD).astype(U32)  # (m, B)
    return jnp.where(hit, bit[:, None, :], U32(0))


def _boxes(spec: CoreSpec, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """uint32[m, R, B]: per centre, the on-grid cells within Chebyshev ``view_radius``
    (``grid.box_bits`` in this layout)."""
    r, words = spec.view_radius, spec.words
    flat = np.arange(spec.height * words)
    row_of = jnp.asarray(flat // words, jnp.int32)[None, :, None]  # (1, R, 1)
    lo = jnp.maximum(cols - r, 0)[:, None, :]  # (m, 1, B), columns
    hi = jnp.minimum(cols + r, spec.width - 1)[:, None, :]
    if words > 1:  # offsets within each word
        first = jnp.asarray(flat % words * WORD, jnp.int32)[None, :, None]
        lo, hi = lo - first, hi - first
        empty = (hi < 0) | (lo > WORD - 1)
        lo, hi = jnp.clip(lo, 0, WORD - 1), jnp.clip(hi, 0, WORD - 1)
    lo_bits = U32(grid.ALL_BITS) << lo.astype(U32)
    hi_bits = U32(grid.ALL_BITS) >> (WORD - 1 - hi).astype(U32)
    near = jnp.abs(row_of - rows[:, None, :]) <= r  # (m, R, B)
    if words > 1:
        near = near & ~empty
    return jnp.where(near, lo_bits & hi_bits, U32(0))


def any_bits(x: jax.Array, axis: int = 0) -> jax.Array:
    return jax.lax.reduce(x, U32(0), jax.lax.bitwise_or, (axis,))


def count_bits(bits: jax.Array) -> jax.Array:
    """int32[..., B]: set cells of packed grids (..., R, B)."""
    return jnp.sum(jax.lax.population_count(bits).astype(jnp.int32), axis=-2)


# ---------------------------------------------------------------------- the step


def _targets(actions, rows, cols):
    """(valid, target rows, target cols), each (n, B): the cells the agents' actions point at."""
    valid = (actions >= 0) & (actions < constants.NUM_ACTIONS)
    action = jnp.clip(actions, 0, constants.NUM_ACTIONS - 1)
    # constants.MOVES as selects (a table lookup would be a per-lane gather): 0 up, 1 down,
    # 2 left, 3 right.
    tr = rows + jnp.where(action == 0, -1, jnp.where(action == 1, 1, 0))
    tc = cols + jnp.where(action == 2, -1, jnp.where(action == 3, 1, 0))
    return valid, tr, tc


def _resolve_moves(spec: CoreSpec, obstacle_bits, rows, cols, actions, mover_rows, mover_cols):
    """``GridCoverage._resolve_moves`` for a batch: (new rows, new cols, moved), each (n, B)."""
    n = spec.num_agents
    valid, tr, tc = _targets(actions, rows, cols)
    inside = (tr >= 0) & (tr < spec.height) & (tc >= 0) & (tc < spec.width)
    safe_r = jnp.clip(tr, 0, spec.height - 1)
    safe_c = jnp.clip(tc, 0, spec.width - 1)
    proposes = valid & inside & ~_read(spec, obstacle_bits, safe_r, safe_c)  # rule 1
    if spec.num_movers:  # a mover's new cell blocks as an obstacle does
        target = _cell_index(spec, safe_r, safe_c)
        on_mover = target[:, None] == _cell_index(spec, mover_rows, mover_cols)[None]  # (n, m, B)
        proposes &= ~jnp.any(on_mover, axis=1)
    same = (tr[:, None] == tr[None]) & (tc[:, None] == tc[None])  # (n, n, B)
    lower = jnp.tril(jnp.ones((n, n), bool), k=-1)[..., None]  # [i, j]: j < i
    vertex_lost = jnp.any(same & lower & proposes[None], axis=1)  # rule 2
    enters = (tr[:, None] == rows[None]) & (tc[:, None] == cols[None])  # [i, j]: target_i == pos_j
    swap = enters & jnp.swapaxes(enters, 0, 1) & proposes[None]
    moving = proposes & ~vertex_lost & ~jnp.any(swap, axis=1)  # rule 3

    def stay_blocks(_, moving):  # rule 4, to its fixed point (at most n rounds change anything)
        return moving & ~jnp.any(enters & ~moving[None], axis=1)

    # Rolled, unlike GridCoverage's: in this layout a round is one B-wide pass, and unrolled
    # XLA fused the rounds into every consumer of ``moving``, recomputing the chain (the step
    # ran 1.7x faster rolled at 10 x 10, n = 3, B = 4096).
    moving = jax.lax.fori_loop(0, n, stay_blocks, moving)
    return jnp.where(moving, tr, rows), jnp.where(moving, tc, cols), moving


def _option_free(spec: CoreSpec, blocked, mr, mc) -> jax.Array:
    """bool[m, 5, B]: per mover, whether each of ``movers.MOVER_MOVES`` (stay, up, down, left,
    right) leads to a cell on the grid that is not set in ``blocked`` (R, B); staying always.
    On one-word rows (W <= 32) the three rows around the mover are read once and the five
    options are bits of them; wider rows read each option's word."""
    h, w = spec.height, spec.width
    if spec.words == 1:
        up_r, dn_r = jnp.maximum(mr - 1, 0), jnp.minimum(mr + 1, h - 1)
        rows = _read_words(spec, blocked, jnp.concatenate([up_r, mr, dn_r]))  # (3m, B)
        up, mid, down = jnp.split(rows, 3)
        c = mc.astype(U32)
        bit = lambda word, col: ((word >> col) & 1) == 0  # noqa: E731 - free there
        left = (mc > 0) & bit(mid, jnp.maximum(mc - 1, 0).astype(U32))
        right = (mc < w - 1) & bit(mid, jnp.minimum(mc + 1, w - 1).astype(U32))
        options = [jnp.ones_like(left), (mr > 0) & bit(up, c), (mr < h - 1) & bit(down, c)]
        return jnp.stack([*options, left, right], axis=1)
    moves = jnp.asarray(movers.MOVER_MOVES)  # (5, 2)
    opt_r = mr[:, None] + moves[None, :, 0, None]  # (m, 5, B)
    opt_c = mc[:, None] + moves[None, :, 1, None]
    inside = (opt_r >= 0) & (opt_r < h) & (opt_c >= 0) & (opt_c < w)
    safe_r, safe_c = jnp.clip(opt_r, 0, h - 1), jnp.clip(opt_c, 0, w - 1)
    m, b = mr.shape
    hit = _read(spec, blocked, safe_r.reshape(-1, b), safe_c.reshape(-1, b)).reshape(m, 5, b)
    return (inside & ~hit).at[:, 0].set(True)


def _read_words(spec: CoreSpec, bits: jax.Array, rows: jax.Array) -> jax.Array:
    """uint32[k, B]: word 0 of row rows[i, b] of each env's packed grid (one-word rows)."""
    at = jnp.arange(bits.shape[0], dtype=jnp.int32)[None, :, None]
    picked = jnp.where(at == rows[:, None, :], bits[None], U32(0))
    return jax.lax.reduce(picked, U32(0), jax.lax.bitwise_or, (1,))


def _patrol_targets(spec: CoreSpec, state: BatchState, occupants_r, occupants_c):
    """(rows, cols, proposes) (m, B): each patrol's next cell on its cycle
    (``movers.patrol_targets``) and whether it proposes to enter it.

    A cycle's cells are free cells of the static map, each next to the one before
    (``movers.check_cycle``, ``movers.draw_patrols``), so the next cell is on the grid, not a
    static obstacle and not the mover's own: it proposes unless an occupant (an agent's cell
    or target, a mover's cell) is there, found by comparing cells instead of reading a packed
    grid (per lane, a read of a row is a select over every row)."""
    nxt = movers.next_phase(state.mover_phase, state.mover_heading, state.mover_lengths)
    length = state.mover_cycles.shape[1]
    at = jnp.arange(length, dtype=jnp.int32)[None, :, None] == nxt[:, None]  # (m, L, B)
    cycles = state.mover_cycles
    gr = jnp.where(at, cycles[:, :, 0], 0).sum(1)
    gc = jnp.where(at, cycles[:, :, 1], 0).sum(1)
    target = _cell_index(spec, gr, gc)
    held = target[:, None] == _cell_index(spec, occupants_r, occupants_c)[None]  # (m, o, B)
    return gr, gc, ~jnp.any(held, axis=1)


# Grids of at most this many cells are read as a few flat words by the random walkers.
FLAT_WORDS = 4


def _flat_free(spec: CoreSpec, obstacle_bits, occupants_r, occupants_c, mr, mc) -> jax.Array:
    """bool[m, 5, B]: ``_option_free`` of the walkers, for grids of at most ``FLAT_WORDS`` * 32
    cells: the static map and the occupants' cells as the few words of the row-major cell
    index, so that a cell's read is a select among them, not among every row."""
    h, w = spec.height, spec.width
    count = -(-h * w // WORD)
    flat = [jnp.zeros_like(obstacle_bits[0]) for _ in range(count)]
    for r in range(h):  # the rows' bits at their offsets (static shifts)
        start = r * w
        j, off = divmod(start, WORD)
        flat[j] = flat[j] | (obstacle_bits[r] << U32(off))
        if off + w > WORD:
            flat[j + 1] = flat[j + 1] | (obstacle_bits[r] >> U32(WORD - off))
    index = _cell_index(spec, occupants_r, occupants_c)  # (o, B)
    bit, word = U32(1) << (index % WORD).astype(U32), index // WORD
    for j in range(count):
        flat[j] = flat[j] | any_bits(jnp.where(word == j, bit, U32(0)))

    def taken(cell):  # (m, B) cell indices on the grid -> bool
        part = flat[count - 1]
        for j in range(count - 2, -1, -1):
            part = jnp.where(cell // WORD == j, flat[j], part)
        return ((part >> (cell % WORD).astype(U32)) & 1) == 1

    cell = _cell_index(spec, mr, mc)
    up = (mr > 0) & ~taken(jnp.maximum(cell - w, 0))
    down = (mr < h - 1) & ~taken(jnp.minimum(cell + w, h * w - 1))
    left = (mc > 0) & ~taken(jnp.maximum(cell - 1, 0))
    right = (mc < w - 1) & ~taken(jnp.minimum(cell + 1, h * w - 1))
    return jnp.stack([jnp.ones_like(up), up, down, left, right], axis=1)


def _walker_targets(spec: CoreSpec, state: BatchState, words, occupants_r, occupants_c):
    """(rows, cols, proposes) (m, B): each random walker's choice (``movers.random_targets``)
    among staying and the moves into cells on the grid that are not static obstacles nor an
    occupant's (an agent's cell or target, a mover's cell), and whether it moves."""
    mr, mc = state.mover_rows, state.mover_cols
    if spec.words == 1 and spec.height * spec.width <= FLAT_WORDS * WORD:
        free = _flat_free(spec, state.obstacle_bits, occupants_r, occupants_c, mr, mc)
    else:
        blocked = state.obstacle_bits | any_bits(cell_bits(spec, occupants_r, occupants_c))
        free = _option_free(spec, blocked, mr, mc)
    choice = movers.choose_allowed(words, free)  # (m, B)
    # ``movers.MOVER_MOVES`` (stay, up, down, left, right) as selects (a lookup is a gather).
    dr = jnp.where(choice == 1, -1, jnp.where(choice == 2, 1, 0))
    dc = jnp.where(choice == 3, -1, jnp.where(choice == 4, 1, 0))
    # Every option but staying was checked free: a walker proposes its move.
    return mr + dr, mc + dc, choice != 0


# Threefry-2x32's rotations, four rounds per injection (Salmon et al. 2011; jax's threefry2x32).
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry2x32(k1, k2, x1, x2) -> tuple[jax.Array, jax.Array]:
    """The Threefry-2x32 hash of the counters (``x1``, ``x2``) under the key (``k1``, ``k2``),
    uint32 arrays that broadcast: the same bits as ``jax.extend.random.threefry2x32_p``
    (``tests/test_env_batch.py``), written out here because its CPU lowering rolls the 20
    rounds into a loop of 5, whose state goes through memory between iterations; unrolled,
    XLA fuses the whole hash into one pass over the batch lanes."""
    k3 = k1 ^ k2 ^ U32(0x1BD11BDA)
    keys = (k1, k2, k3)
    x1, x2 = x1 + k1, x2 + k2
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = (x2 << U32(r)) | (x2 >> U32(32 - r))
            x2 = x1 ^ x2
        x1 = x1 + keys[(i + 1) % 3]
        x2 = x2 + keys[(i + 2) % 3] + U32(i + 1)
    return x1, x2


def _walker_words(key_data: jax.Array, m: int) -> tuple[jax.Array, jax.Array]:
    """(next key data uint32[2, B], words uint32[m, B]): per lane ``movers.split_mover_key``
    and then ``jax.random.bits(key, (m,))``, as ``GridCoverage._step_movers`` draws them.

    Under ``vmap`` over the trailing batch axis these two threefry draws were a third of the
    random walkers' step; here they are the same threefry hash (``threefry2x32``, with the
    counters of jax's partitionable threefry: a split's keys are the hash of counters (0, i),
    ``bits`` XORs the two halves of the hash of (0, i)) applied to the batch-last arrays
    directly. The same bits (``tests/test_env_batch.py`` checks them against the single-env
    step); with ``jax_threefry_partitionable`` off (other counters) it
    falls back to ``vmap``."""
    if not jax.config.jax_threefry_partitionable:

        def draw(lane):
            nxt, key = movers.split_mover_key(lane)
            return nxt, jax.random.bits(key, (m,), jnp.uint32)

        return jax.vmap(draw, in_axes=-1, out_axes=-1)(key_data)

    def hash_(k1, k2, count: int):  # (B,) keys -> the two halves of the hash of (0, i), (count, B)
        index = jnp.arange(count, dtype=U32)[:, None]
        return threefry2x32(k1[None], k2[None], jnp.zeros_like(index), index)

    s1, s2 = hash_(key_data[0], key_data[1], 2)  # the split: key i = (s1[i], s2[i])
    w1, w2 = hash_(s1[1], s2[1], m)
    return jnp.stack([s1[0], s2[0]]), w1 ^ w2


def _step_movers(spec: CoreSpec, state: BatchState, actions) -> BatchState:
    """``GridCoverage._step_movers`` for a batch (the same words per lane, the same rules).

    The cells a mover may not enter (static obstacles, the agents' cells and the cells they
    propose, the movers' own cells): for random walkers one grid per lane, built once, whose
    reads are the options (a few flat words on small grids, ``_flat_free``, else the packed
    rows; ``movers.resolve_movers``' "held by another mover" is the movers' cells in it: a
    moving walker's target is never its own cell); for patrols, whose next cell is known,
    comparisons with the occupants' cells (``_patrol_targets``)."""
    m = spec.num_movers
    if spec.mover_rule == "patrol":  # patrols draw nothing (as GridCoverage._step_movers)
        key_data, words = state.mover_key, None
    else:
        key_data, words = _walker_words(state.mover_key, m)
    valid, tr, tc = _targets(actions, state.rows, state.cols)
    on_grid = valid & (tr >= 0) & (tr < spec.height) & (tc >= 0) & (tc < spec.width)
    tr, tc = jnp.where(on_grid, tr, state.rows), jnp.where(on_grid, tc, state.cols)
    mr, mc = state.mover_rows, state.mover_cols
    occupants_r = jnp.concatenate([state.rows, tr, mr])
    occupants_c = jnp.concatenate([state.cols, tc, mc])
    # ``movers.resolve_movers``: a move into a taken cell, a cell another mover holds, or the
    # target of a lower-index mover that enters it, is not made.
    if spec.mover_rule == "patrol":
        gr, gc, proposes = _patrol_targets(spec, state, occupants_r, occupants_c)
    else:
        gr, gc, proposes = _walker_targets(spec, state, words, occupants_r, occupants_c)
    same = (gr[:, None] == gr[None]) & (gc[:, None] == gc[None])  # (m, m, B)
    lower = jnp.tril(jnp.ones((m, m), bool), k=-1)[..., None]
    moved = proposes & ~jnp.any(same & lower & proposes[None], axis=1)
    state = state.replace(
        mover_rows=jnp.where(moved, gr, mr), mover_cols=jnp.where(moved, gc, mc), mover_key=key_data
    )
    if spec.mover_rule == "patrol":
        nxt = movers.next_phase(state.mover_phase, state.mover_heading, state.mover_lengths)
        state = state.replace(
            mover_phase=jnp.where(moved, nxt, state.mover_phase),
            mover_heading=jnp.where(moved, state.mover_heading, -state.mover_heading),
        )
    return state


def _sense(spec: CoreSpec, state: BatchState) -> BatchState:
    """``GridCoverage._sense`` for a batch."""
    rows, cols = state.rows, state.cols
    in_view = _boxes(spec, rows, cols)  # (n, R, B)
    gap_r = jnp.abs(rows[:, None] - state.wp_rows[None])  # (n, k, B)
    gap_c = jnp.abs(cols[:, None] - state.wp_cols[None])
    wp_in_view = (gap_r <= spec.view_radius) & (gap_c <= spec.view_radius)
    if spec.knowledge == "shared":
        in_view = jnp.broadcast_to(any_bits(in_view)[None], in_view.shape)
        wp_in_view = jnp.broadcast_to(jnp.any(wp_in_view, axis=0)[None], wp_in_view.shape)
    if spec.num_waypoints > 0:
        on_obstacle = _read(spec, state.obstacle_bits, state.wp_rows, state.wp_cols)
        wp_done = state.waypoint_reached | on_obstacle
    else:
        wp_done = state.waypoint_reached
    return state.replace(
        seen_bits=state.seen_bits | in_view,
        known_covered_bits=(in_view & state.covered_bits[None])
        | (~in_view & state.known_covered_bits),
        known_reached=jnp.where(wp_in_view, wp_done[None], state.known_reached),
    )


def coverage(state: BatchState) -> jax.Array:
    """float32[B]: share of coverable cells covered."""
    covered = count_bits(state.covered_bits & ~state.obstacle_bits)
    return covered / jnp.maximum(state.num_coverable, 1)


@functools.partial(jax.jit, static_argnums=0)
def step_core(
    spec: CoreSpec, state: BatchState, actions: jax.Array, params: EnvParams
) -> tuple[BatchState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """One synchronous move of all agents in every env: ``GridCoverage.step_core``, batched.

    Args:
      spec: the static env (``CoreSpec.of(env)``).
      state: the batch, batch axis last.
      actions: int32[n, B]. An action outside 0..3 is a blocked move, as inside jit there.
      params: shared by the whole batch (its fields are scalars, traced or not).

    Returns:
      (state, reward float32[n, B], terminated bool[B], truncated bool[B], info) with info's
      ``coverage`` float32[B], ``new_cells`` bool[n, B], ``blocked`` bool[n, B] and
      ``waypoints_reached`` int32[n, B]: ``GridCoverage.step_core``'s, batch axis last.
    """
    if spec.num_movers:  # the movers first (``GridCoverage._step_movers``)
        state = _step_movers(spec, state, actions)
    rows, cols, moved = _resolve_moves(
        spec, state.obstacle_bits, state.rows, state.cols, actions, state.mover_rows,
        state.mover_cols,
    )  # fmt: skip
    was_covered = _read(spec, state.covered_bits, rows, cols)  # (n, B)
    cells = cell_bits(spec, rows, cols)  # (n, R, B)
    new_cell = ~was_covered
    # Agents stand on distinct cells, so "the first agent on a newly covered cell" is the agent
    # whose cell it is.
    first_cover = state.first_cover_bits | jnp.where(new_cell[:, None, :], cells, U32(0))
    at_waypoint = (rows[:, None] == state.wp_rows[None]) & (cols[:, None] == state.wp_cols[None])
    newly_reached = at_waypoint & ~state.waypoint_reached[None]
    reached_count = jnp.sum(newly_reached, axis=1)  # (n, B)
    blocked = ~moved
    reward = params.step_reward(reached_count, new_cell, blocked, was_covered)
    state = state.replace(
        covered_bits=state.covered_bits | any_bits(cells),
        first_cover_bits=first_cover,
        rows=rows,
        cols=cols,
        waypoint_reached=state.waypoint_reached | jnp.any(newly_reached, axis=0),
        time=state.time + 1,
        collisions=state.collisions + blocked,
        overlap=state.overlap + was_covered,
    )
    state = _sense(spec, state)
    full = grid.full_bits(spec.height, spec.width).reshape(-1, 1)  # (R, 1): every cell set
    terminated = jnp.all((state.covered_bits | state.obstacle_bits) == full, axis=0)
    truncated = (state.time >= params.max_steps) & ~terminated
    info = {
        "coverage": coverage(state),
        "new_cells": new_cell,
        "blocked": blocked,
        "waypoints_reached": reached_count,
    }
    return state, reward, terminated, truncated, info
