"""Moving obstacles ("movers"): the dynamics of the paper's future work, as pure functions.

A mover occupies one cell and moves once per step, at the same time as the agents, by one of two
rules (``MOVER_RULES``):

  * ``"random"``: a seeded random walk. Its options are staying and each of the 4 moves into a
    cell that is in the grid, not a static obstacle, not an agent's cell, not the cell an agent
    proposes to enter this step and not another mover's cell; it picks one uniformly.
  * ``"patrol"``: it walks a fixed closed walk of cells (``cycle``: each cell 4-adjacent to the
    next, the last to the first), one cell per step in its current heading. When the next cell
    is taken (the same cells as above), it stays this step and reverses its heading, so two
    movers, or a mover and an agent, that meet head on in a corridor part again.

The simultaneous-move semantics (``step_movers``, then the agents' own rules with the movers'
new cells as obstacles) keep every invariant of the env's collision rules:

  * movers never enter an agent's cell, nor the cell an agent proposes to enter; two movers
    never take the same cell (the lower index wins, as rule 2 of the agents' moves) and a mover
    never enters a cell another mover holds at the start of the step (so movers never swap);
  * agents cannot enter a mover's cell: the agents' moves are resolved against the movers' new
    cells, and since no mover enters a cell an agent holds or targets, no agent and mover swap
    either.

Why no mover seals a region for good: movers never change the static map, so every free cell
stays connected to every other through free cells; a mover only holds a cell for a while. A
random walker that has a free neighbour leaves its cell with probability at least 1/5 each step,
and a patrol mover that is blocked reverses and moves on; only agents that keep a mover boxed in
(their own choice) keep it in place.

Everything here is for one environment (``vmap`` for a batch); m = number of movers (static).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._pytree import pytree_dataclass
from jaxgen.env import constants

U32 = jnp.uint32

MOVER_RULES = ("random", "patrol")
# Stay, then the agents' four moves (``constants.MOVES``): a random walker's options.
MOVER_MOVES = np.concatenate([np.zeros((1, 2), np.int32), constants.MOVES])
# Folded into an episode's reset key for its movers' key (``mover_key``): any fixed number.
MOVER_SALT = 0x6D6F76


@pytree_dataclass
class MoverState:
    """The movers of one episode.

    Attributes:
      positions: int32[m, 2], row and column of each mover.
      phase: int32[m], the index of its cell on its patrol cycle (0 for random walkers).
      heading: int32[m], +1 or -1: the direction it walks its cycle (+1 for random walkers).
    """

    positions: jax.Array
    phase: jax.Array
    heading: jax.Array


def start_movers(positions: jax.Array) -> MoverState:
    """Movers at ``positions`` (int32[m, 2]; a patrol mover at the first cell of its cycle)."""
    positions = jnp.asarray(positions, jnp.int32).reshape(-1, 2)
    m = positions.shape[0]
    return MoverState(positions, jnp.zeros((m,), jnp.int32), jnp.ones((m,), jnp.int32))


def cell_mask(cells: jax.Array, height: int, width: int, valid: jax.Array | None = None):
    """bool[H, W]: the cells of ``cells`` (int32[c, 2]) that are on the grid (and ``valid``)."""
    cells = jnp.asarray(cells, jnp.int32).reshape(-1, 2)
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < height) & (cells[:, 1] >= 0)
    inside &= cells[:, 1] < width
    if valid is not None:
        inside &= valid
    flat = jnp.clip(cells[:, 0], 0, height - 1) * width + jnp.clip(cells[:, 1], 0, width - 1)
    mask = jnp.zeros((height * width,), bool).at[flat].max(inside)
    return mask.reshape(height, width)


def _taken(obstacles, agent_positions, agent_targets) -> jax.Array:
    """bool[H, W]: cells no mover may enter this step (static obstacles, the agents' cells and
    the cells they propose to enter)."""
    h, w = obstacles.shape
    return obstacles | cell_mask(agent_positions, h, w) | cell_mask(agent_targets, h, w)


def _mod3(w: jax.Array) -> jax.Array:
    """uint32 ``w % 3`` by digit sums (4 = 1 mod 3: the base-4 digits' sum, at most 48)."""
    x = jax.lax.population_count(w & U32(0x55555555)) + 2 * jax.lax.population_count(
        w & U32(0xAAAAAAAA)
    )
    return x - U32(3) * ((x * U32(43)) >> U32(7))  # x // 3 for x < 128


def _mod5(w: jax.Array) -> jax.Array:
    """uint32 ``w % 5`` by digit sums (16 = 1 mod 5: the base-16 digits' sum, at most 120)."""
    t = (w & U32(0x0F0F0F0F)) + ((w >> U32(4)) & U32(0x0F0F0F0F))  # four byte sums <= 30
    x = (t * U32(0x01010101)) >> U32(24)  # their sum (no carries: every partial sum < 256)
    return x - U32(5) * ((x * U32(205)) >> U32(10))  # x // 5 for x < 1024


def small_mod(words: jax.Array, count: jax.Array) -> jax.Array:
    """uint32: ``words % count`` for ``count`` in 1..5 (every other count gives ``words % 5``).

    The same bits as ``%``, without a division: CPUs have no vector integer division, and
    XLA:CPU makes each remainder its own pass over the batch (with the random words' whole
    hash copied into each); shifts, masks, popcounts and small multiplies fuse into one.
    Nested ``where``s, not ``jnp.select`` (a (value, index) reduction that XLA:CPU does not
    vectorise across the batch lanes)."""
    out = jnp.where(count == 4, words & U32(3), _mod5(words))
    out = jnp.where(count == 3, _mod3(words), out)
    out = jnp.where(count == 2, words & U32(1), out)
    return jnp.where(count == 1, U32(0), out)


def next_phase(phase: jax.Array, heading: jax.Array, lengths: jax.Array) -> jax.Array:
    """int32: ``(phase + heading) mod lengths`` for ``phase`` in [0, lengths) and ``heading``
    +1 or -1 (what patrols hold: phase 0 and heading +1 at reset, one step at a time), by
    wrapping once instead of an integer division (see ``small_mod``)."""
    nxt = phase + heading
    return jnp.where(nxt >= lengths, nxt - lengths, jnp.where(nxt < 0, nxt + lengths, nxt))


def choose_allowed(words: jax.Array, allowed: jax.Array) -> jax.Array:
    """int32[m, ...]: per mover, the index of the ``words % count``-th allowed option
    (``allowed``: bool[m, 5, ...], option 0 always allowed; ``words``: uint32[m, ...]).

    One random word per mover and step instead of a uniform score per option: the choice is
    uniform up to a bias below 2**-29 (5 does not divide 2**32), and env v2's batch step draws
    the same words per lane (``jaxgen.env.batch``), so both steps choose the same moves.
    """
    count = jnp.sum(allowed, axis=1, dtype=jnp.uint32)  # (m, ...), 1..5
    pick = small_mod(words, count).astype(jnp.int32)
    rank = jnp.cumsum(allowed, axis=1, dtype=jnp.int32) - 1  # (m, 5, ...)
    hit = allowed & (rank == pick[:, None])  # exactly one option per mover
    # The hit's index as a sum, not ``argmax`` (a (value, index) reduction, which XLA:CPU does
    # not vectorise across the batch lanes). The sum is also where XLA:CPU stores the choice:
    # written as elementwise selects, the whole chain (the random words' hash included) was
    # copied into each of its consumers, and the step ran 8x slower.
    index = jnp.arange(allowed.shape[1], dtype=jnp.int32).reshape((1, -1) + (1,) * (hit.ndim - 2))
    return jnp.sum(jnp.where(hit, index, 0), axis=1, dtype=jnp.int32)


def random_targets(key: jax.Array, movers: MoverState, taken: jax.Array) -> jax.Array:
    """int32[m, 2]: each random walker's choice, uniform over staying and its moves into cells
    that are on the grid, not ``taken`` and not held by a mover (``choose_allowed``)."""
    h, w = taken.shape
    positions = movers.positions
    options = positions[:, None, :] + jnp.asarray(MOVER_MOVES)[None]  # (m, 5, 2)
    inside = (options[..., 0] >= 0) & (options[..., 0] < h)
    inside &= (options[..., 1] >= 0) & (options[..., 1] < w)
    blocked = taken | cell_mask(positions, h, w)
    rows = jnp.clip(options[..., 0], 0, h - 1)
    cols = jnp.clip(options[..., 1], 0, w - 1)
    free = inside & ~blocked[rows, cols]
    free = free.at[:, 0].set(True)  # staying is always an option
    words = jax.random.bits(key, (positions.shape[0],), jnp.uint32)
    choice = choose_allowed(words, free)
    return jnp.take_along_axis(options, choice[:, None, None], axis=1)[:, 0]


def episode_keys(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(placement key, patrol key, walkers' key data uint32[2]) of an episode, from its reset
    key folded with ``MOVER_SALT`` (so the reset's other draws, and with them an env without
    movers, are unchanged)."""
    k_place, k_patrol, k_walk = jax.random.split(jax.random.fold_in(key, MOVER_SALT), 3)
    return k_place, k_patrol, jax.random.bits(k_walk, (2,), jnp.uint32)


def split_mover_key(key_data: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(next key data uint32[2], this step's key) from ``EnvState.mover_key``."""
    key = jax.random.wrap_key_data(key_data, impl="threefry2x32")
    nxt, now = jax.random.split(key)
    return jax.random.key_data(nxt), now


def patrol_targets(movers: MoverState, cycles: jax.Array, lengths: jax.Array) -> jax.Array:
    """int32[m, 2]: each patrol mover's next cell on its cycle (``cycles``: int32[m, L, 2], the
    first ``lengths[i]`` cells of row i; ``lengths``: int32[m])."""
    nxt = next_phase(movers.phase, movers.heading, lengths)
    return jnp.take_along_axis(cycles, nxt[:, None, None], axis=1)[:, 0]


def resolve_movers(
    positions: jax.Array, targets: jax.Array, taken: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(new positions int32[m, 2], moved bool[m]): a mover enters its target unless the target
    is off the grid, ``taken``, held by another mover at the start of the step, or also the
    target of a lower-index mover that enters it (then it stays)."""
    h, w = taken.shape
    m = positions.shape[0]
    inside = (targets[:, 0] >= 0) & (targets[:, 0] < h)
    inside &= (targets[:, 1] >= 0) & (targets[:, 1] < w)
    rows = jnp.clip(targets[:, 0], 0, h - 1)
    cols = jnp.clip(targets[:, 1], 0, w - 1)
    moves = jnp.any(targets != positions, axis=1)
    held = jnp.all(targets[:, None, :] == positions[None, :, :], axis=-1)  # target_i == pos_j
    proposes = moves & inside & ~taken[rows, cols] & ~jnp.any(held, axis=1)
    same = jnp.all(targets[:, None, :] == targets[None, :, :], axis=-1)
    lower = jnp.tril(jnp.ones((m, m), bool), k=-1)  # [i, j]: j < i
    moved = proposes & ~jnp.any(same & lower & proposes[None, :], axis=1)
    return jnp.where(moved[:, None], targets, positions), moved


def step_movers(
    key: jax.Array,
    movers: MoverState,
    rule: str,
    obstacles: jax.Array,
    agent_positions: jax.Array,
    agent_targets: jax.Array,
    cycles: jax.Array | None = None,
    lengths: jax.Array | None = None,
) -> tuple[MoverState, jax.Array]:
    """One step of every mover (the module docstring's rules); returns (movers, moved bool[m]).

    Args:
      key: the random walkers' key for this step (unused by patrols).
      rule: ``"random"`` or ``"patrol"`` (static).
      obstacles: bool[H, W], the static map.
      agent_positions: int32[n, 2], the agents' cells at the start of the step.
      agent_targets: int32[n, 2], the cells the agents propose to enter (off-grid ones ignored).
      cycles, lengths: the patrols (``patrol_targets``); needed for ``"patrol"``.
    """
    if rule not in MOVER_RULES:
        raise ValueError(f"rule must be one of {MOVER_RULES}, got {rule!r}")
    taken = _taken(obstacles, agent_positions, agent_targets)
    if rule == "random":
        targets = random_targets(key, movers, taken)
    else:
        if cycles is None or lengths is None:
            raise ValueError("the patrol rule needs cycles and lengths")
        targets = patrol_targets(movers, cycles, lengths)
    positions, moved = resolve_movers(movers.positions, targets, taken)
    if rule == "random":
        return movers.replace(positions=positions), moved
    nxt = next_phase(movers.phase, movers.heading, lengths)
    return (
        MoverState(
            positions=positions,
            phase=jnp.where(moved, nxt, movers.phase),
            heading=jnp.where(moved, movers.heading, -movers.heading),
        ),
        moved,
    )


def check_cycle(cycle: np.ndarray, obstacles: np.ndarray, name: str = "cycle") -> np.ndarray:
    """A patrol cycle as int32[L, 2] after checks (host side, for map files and callers).

    Raises:
      ValueError: fewer than 2 cells, a cell off the grid or on an obstacle, or two consecutive
        cells (the last and the first included) that are not 4-adjacent; the message names the
        cell.
    """
    cycle = np.asarray(cycle)
    obstacles = np.asarray(obstacles, bool)
    h, w = obstacles.shape
    if cycle.ndim != 2 or cycle.shape[1] != 2 or len(cycle) < 2:
        raise ValueError(f"{name} must be at least 2 (row, col) cells, got shape {cycle.shape}")
    for r, c in cycle.tolist():
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"{name} leaves the {h}x{w} grid at cell ({r}, {c})")
        if obstacles[r, c]:
            raise ValueError(f"{name} runs through an obstacle at cell ({r}, {c})")
    steps = np.abs(np.roll(cycle, -1, axis=0) - cycle).sum(axis=1)
    if np.any(steps != 1):
        i = int(np.argmax(steps != 1))
        a, b = cycle[i].tolist(), cycle[(i + 1) % len(cycle)].tolist()
        raise ValueError(f"{name}: cells {tuple(a)} and {tuple(b)} are not 4-adjacent")
    return cycle.astype(np.int32)


def pack_cycles(cycles: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(int32[m, L, 2], int32[m]): cycles of different lengths padded to the longest (each row
    repeats its last cell; ``lengths`` says how many are its own)."""
    if not cycles:
        return np.zeros((0, 1, 2), np.int32), np.zeros((0,), np.int32)
    longest = max(len(c) for c in cycles)
    out = np.stack([np.concatenate([c, np.repeat(c[-1:], longest - len(c), 0)]) for c in cycles])
    return out.astype(np.int32), np.array([len(c) for c in cycles], np.int32)


def check_mover_count(num_movers: int, free_cells: int, num_agents: int) -> int:
    """``num_movers`` after checks: an int >= 0 that leaves every agent a start cell.

    Raises:
      ValueError: naming the value and what the map can hold (free cells minus the agents).
    """
    if (
        isinstance(num_movers, bool)
        or not isinstance(num_movers, int | np.integer)
        or num_movers < 0
    ):
        raise ValueError(f"moving_obstacles must be an int >= 0, got {num_movers!r}")
    room = free_cells - num_agents
    if not 0 <= num_movers <= room:
        raise ValueError(
            f"moving_obstacles={num_movers} does not fit: the map has {free_cells} free cells and"
            f" {num_agents} agents, so at most {max(room, 0)} movers"
        )
    return int(num_movers)


def place_movers(
    key: jax.Array, free: jax.Array, agent_positions: jax.Array, num_movers: int
) -> jax.Array:
    """int32[m, 2]: ``num_movers`` distinct cells drawn uniformly among the ``free`` cells
    (bool[H, W]: free and reachable) that no agent starts on. The caller checks that there are
    enough (``check_mover_count``); inside jit a map with too few fills the rest with the
    highest-scored taken cells, so check first."""
    h, w = free.shape
    allowed = free & ~cell_mask(agent_positions, h, w)
    scores = jnp.where(allowed.reshape(-1), jax.random.uniform(key, (h * w,)), -1.0)
    index = jax.lax.top_k(scores, num_movers)[1] if num_movers > 0 else jnp.zeros((0,), int)
    return jnp.stack([index // w, index % w], axis=1).astype(jnp.int32)


def draw_patrols(
    key: jax.Array, free: jax.Array, starts: jax.Array, reach: int
) -> tuple[jax.Array, jax.Array]:
    """Patrol cycles from the map (the generator's rule): from each start, a walk of up to
    ``reach`` moves, each into a uniformly drawn 4-neighbour that is ``free`` and not yet on
    the walk (it ends early where there is none), walked out and back: the closed walk c_0 ..
    c_j, c_(j-1) .. c_1 of length 2 j. Returns (cycles int32[m, 2 reach, 2], lengths int32[m]);
    ``free``: bool[H, W], the free reachable cells (a start among them always has a free
    neighbour on a map of two or more such cells, so j >= 1)."""
    if reach < 1:
        raise ValueError(f"reach must be >= 1, got {reach!r}")
    h, w = free.shape
    moves = jnp.asarray(constants.MOVES)

    def one(key, start):
        def walk(carry, key):
            cell, visited, alive = carry
            options = cell[None] + moves  # (4, 2)
            inside = (options[:, 0] >= 0) & (options[:, 0] < h)
            inside &= (options[:, 1] >= 0) & (options[:, 1] < w)
            r = jnp.clip(options[:, 0], 0, h - 1)
            c = jnp.clip(options[:, 1], 0, w - 1)
            ok = inside & free[r, c] & ~visited[r, c] & alive
            scores = jnp.where(ok, jax.random.uniform(key, (4,)), -1.0)
            go = jnp.any(ok)
            nxt = jnp.where(go, options[jnp.argmax(scores)], cell)
            visited = visited.at[nxt[0], nxt[1]].set(True)
            return (nxt, visited, go), (nxt, go)

        visited = jnp.zeros((h, w), bool).at[start[0], start[1]].set(True)
        _, (cells, went) = jax.lax.scan(walk, (start, visited, True), jax.random.split(key, reach))
        j = jnp.sum(went).astype(jnp.int32)  # the walk stops for good at its first dead end
        out = jnp.concatenate([start[None], cells])  # c_0 .. c_reach (c_j repeated after j)
        back = jnp.arange(2 * reach)
        index = jnp.where(back <= j, back, 2 * j - back)  # out to c_j, then back to c_1
        index = jnp.where(back < 2 * j, index, 0)  # padding: the start (never walked)
        return out[jnp.clip(index, 0, reach)], jnp.maximum(2 * j, 1)

    keys = jax.random.split(key, starts.shape[0])
    return jax.vmap(one)(keys, jnp.asarray(starts, jnp.int32))


# ---------------------------------------------------------------------- fixed layouts (map files)


@dataclasses.dataclass(frozen=True)
class MoverLayout:
    """Movers placed by hand (a map file's ``M`` cells and ``patrol`` lines), hashable so an env
    that holds one stays a static jit argument.

    Attributes:
      cells: each mover's start cell (row, col).
      cycles: None for random walkers, else one patrol cycle per mover (its first cell is the
        mover's start; ``check_cycle`` rules).
    """

    cells: tuple[tuple[int, int], ...]
    cycles: tuple[tuple[tuple[int, int], ...], ...] | None = None

    @property
    def rule(self) -> str:
        return "random" if self.cycles is None else "patrol"

    def check(self, obstacles: np.ndarray, starts: np.ndarray | None = None) -> None:
        """Raises ``ValueError`` naming the cell: a mover off the grid, on an obstacle, on a
        marked start cell ``S`` or on another mover's cell; a bad cycle (``check_cycle``) or one
        that does not begin at its mover's cell."""
        obstacles = np.asarray(obstacles, bool)
        h, w = obstacles.shape
        for i, (r, c) in enumerate(self.cells):
            if not (0 <= r < h and 0 <= c < w):
                raise ValueError(f"mover {i} starts off the {h}x{w} grid at cell ({r}, {c})")
            if obstacles[r, c]:
                raise ValueError(f"mover {i} starts on an obstacle at cell ({r}, {c})")
            if starts is not None and np.asarray(starts, bool)[r, c]:
                raise ValueError(f"mover {i} starts on a start cell 'S' at ({r}, {c})")
        if len(set(self.cells)) != len(self.cells):
            raise ValueError(f"two movers start on the same cell: {list(self.cells)}")
        for i, cycle in enumerate(self.cycles or ()):
            check_cycle(np.asarray(cycle), obstacles, f"patrol {i}")
            if tuple(cycle[0]) != tuple(self.cells[i]):
                raise ValueError(
                    f"patrol {i} begins at {tuple(cycle[0])}, not at its mover's cell"
                    f" {tuple(self.cells[i])}"
                )

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cells int32[m, 2], cycles int32[m, L, 2], lengths int32[m]) for ``EnvState``."""
        cells = np.asarray(self.cells, np.int32).reshape(-1, 2)
        if self.cycles is None:
            return cells, cells[:, None, :], np.ones((len(cells),), np.int32)
        cycles, lengths = pack_cycles([np.asarray(c, np.int32) for c in self.cycles])
        return cells, cycles, lengths


def parse_moving_map(text: str) -> tuple[np.ndarray, np.ndarray, MoverLayout]:
    """A map with movers: the ASCII grid (``#`` obstacle, ``.`` free, ``S`` start, ``M`` a free
    cell where a mover starts), then optionally one ``patrol: r,c r,c ...`` line per mover (in
    the row-major order of the ``M`` cells; each cycle begins at its mover's cell). Without
    patrol lines the movers are random walkers.

    Returns:
      (obstacles bool[H, W], starts bool[H, W], layout); ``jaxgen.env.from_ascii`` rules for
      the grid (``M`` cells are free).

    Raises:
      ValueError: a malformed grid, a malformed patrol line, a patrol count other than the
        ``M`` count, or a layout ``MoverLayout.check`` refuses (naming the cell).
    """
    from jaxgen.env.maps import from_ascii  # here: maps imports types, which imports movers

    lines = [line.strip() for line in text.strip().splitlines()]
    grid_lines = [line for line in lines if not line.lower().startswith("patrol")]
    patrol_lines = [line for line in lines if line.lower().startswith("patrol")]
    chars = [list(line) for line in grid_lines]
    movers = [(r, c) for r, row in enumerate(chars) for c, ch in enumerate(row) if ch == "M"]
    grid_map = from_ascii("\n".join(line.replace("M", ".") for line in grid_lines))
    cycles = None
    if patrol_lines:
        cycles = []
        for line in patrol_lines:
            try:
                cells = [tuple(int(v) for v in cell.split(",")) for cell in
                         line.split(":", 1)[1].split()]  # fmt: skip
            except (IndexError, ValueError):
                raise ValueError(f"patrol line {line!r}: expected 'patrol: r,c r,c ...'") from None
            if any(len(cell) != 2 for cell in cells):
                raise ValueError(f"patrol line {line!r}: each cell is 'row,col'")
            cycles.append(tuple(cells))
        if len(cycles) != len(movers):
            raise ValueError(f"{len(cycles)} patrol lines for {len(movers)} mover cells 'M'")
        cycles = tuple(cycles)
    layout = MoverLayout(tuple(movers), cycles)
    obstacles, starts = np.asarray(grid_map.obstacles), np.asarray(grid_map.starts)
    layout.check(obstacles, starts)
    return obstacles, starts, layout
