"""Moving obstacles' dynamics (``jaxgen.env.movers``): each rule by hand, the invariants over
random situations (hypothesis), and the checks of patrol cycles."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxgen.env.movers import (
    MoverState,
    check_cycle,
    check_mover_count,
    draw_patrols,
    pack_cycles,
    place_movers,
    resolve_movers,
    start_movers,
    step_movers,
)

step = jax.jit(step_movers, static_argnames=("rule",))
place = jax.jit(place_movers, static_argnums=3)
patrols = jax.jit(draw_patrols, static_argnums=3)


def _cells(*cells):
    return jnp.asarray(cells, jnp.int32).reshape(-1, 2)


def test_random_walker_picks_uniformly_among_stay_and_its_free_untaken_moves():
    """3 x 3 free grid, a walker in the centre; an agent above it proposes to enter the cell on
    its left: the walker may stay, go down or go right, never up (the agent's cell) or left (the
    agent's target), each about a third of the time."""
    obstacles = jnp.zeros((3, 3), bool)
    movers = start_movers(_cells((1, 1)))
    seen = []
    for i in range(300):
        out, moved = step(jax.random.key(i), movers, "random", obstacles, _cells((0, 1)),
                          _cells((1, 0)))  # fmt: skip
        cell = tuple(np.asarray(out.positions[0]).tolist())
        assert bool(moved[0]) == (cell != (1, 1))
        seen.append(cell)
    counts = {c: seen.count(c) for c in set(seen)}
    assert set(counts) == {(1, 1), (2, 1), (1, 2)}
    assert all(70 <= v <= 130 for v in counts.values()), counts
    again = step(jax.random.key(7), movers, "random", obstacles, _cells((0, 1)), _cells((1, 0)))
    assert np.array_equal(again[0].positions, step(jax.random.key(7), movers, "random",
                          obstacles, _cells((0, 1)), _cells((1, 0)))[0].positions)  # fmt: skip


def test_random_walker_boxed_in_stays():
    obstacles = jnp.asarray([[1, 0, 1], [0, 0, 1], [1, 1, 1]], bool)
    movers = start_movers(_cells((1, 1)))
    for i in range(20):  # its free neighbours: (0, 1) is the agent's cell, (1, 0) its target
        out, moved = step(jax.random.key(i), movers, "random", obstacles, _cells((0, 1)),
                          _cells((1, 0)))  # fmt: skip
        assert not bool(moved[0]) and np.array_equal(out.positions, movers.positions)


def test_patrol_walks_its_cycle_and_reverses_when_blocked():
    """The closed walk (0,0) (0,1) (0,2) (0,1) along a corridor: one cell per step; an agent
    proposing to enter the next cell stops it for that step and turns it round."""
    obstacles = jnp.zeros((2, 4), bool)
    cycles, lengths = pack_cycles([check_cycle(np.array([[0, 0], [0, 1], [0, 2], [0, 1]]),
                                               np.zeros((2, 4), bool))])  # fmt: skip
    movers = start_movers(_cells((0, 0)))
    far, nowhere = _cells((1, 3)), _cells((1, 3))
    go = functools.partial(step, jax.random.key(0), rule="patrol", obstacles=obstacles,
                           cycles=jnp.asarray(cycles), lengths=jnp.asarray(lengths))  # fmt: skip
    path = []
    for _ in range(5):
        movers, moved = go(movers, agent_positions=far, agent_targets=nowhere)
        assert bool(moved[0])
        path.append(tuple(np.asarray(movers.positions[0]).tolist()))
    assert path == [(0, 1), (0, 2), (0, 1), (0, 0), (0, 1)]
    assert int(movers.phase[0]) == 1 and int(movers.heading[0]) == 1
    # An agent below (0, 2) proposes to enter it: the patrol stays at (0, 1) and reverses.
    movers, moved = go(movers, agent_positions=_cells((1, 2)), agent_targets=_cells((0, 2)))
    assert not bool(moved[0]) and np.array_equal(movers.positions, _cells((0, 1)))
    assert int(movers.phase[0]) == 1 and int(movers.heading[0]) == -1
    movers, moved = go(movers, agent_positions=far, agent_targets=nowhere)
    assert bool(moved[0]) and np.array_equal(movers.positions, _cells((0, 0)))


def test_two_patrols_head_on_stay_then_part():
    obstacles = jnp.zeros((1, 4), bool)
    corridor = np.array([[0, 0], [0, 1], [0, 2], [0, 3], [0, 2], [0, 1]])
    cycles, lengths = pack_cycles([check_cycle(corridor, np.zeros((1, 4), bool))] * 2)
    movers = MoverState(_cells((0, 1), (0, 2)), jnp.asarray([1, 4]), jnp.asarray([1, 1]))
    kwargs = dict(cycles=jnp.asarray(cycles), lengths=jnp.asarray(lengths))
    far = _cells((0, 3))[:0]  # no agents
    movers, moved = step(jax.random.key(0), movers, "patrol", obstacles, far, far, **kwargs)
    assert not np.any(moved) and np.array_equal(movers.heading, [-1, -1])
    movers, moved = step(jax.random.key(0), movers, "patrol", obstacles, far, far, **kwargs)
    assert np.all(moved) and np.array_equal(movers.positions, _cells((0, 0), (0, 3)))


def test_vertex_conflict_goes_to_the_lower_index_and_a_held_cell_is_not_entered():
    taken = jnp.zeros((3, 3), bool)
    positions, moved = resolve_movers(_cells((0, 0), (0, 2)), _cells((0, 1), (0, 1)), taken)
    assert np.array_equal(moved, [True, False])
    assert np.array_equal(positions, _cells((0, 1), (0, 2)))
    # Mover 0 targets mover 1's cell while mover 1 leaves it: still blocked (movers never chain).
    positions, moved = resolve_movers(_cells((0, 0), (0, 1)), _cells((0, 1), (0, 2)), taken)
    assert np.array_equal(moved, [False, True])


@pytest.mark.parametrize(
    "cycle, match",
    [
        ([[0, 0]], "at least 2"),
        ([[0, 0], [0, 1], [1, 1]], "not 4-adjacent"),  # the last and the first
        ([[0, 0], [0, 1], [0, 2], [0, 1]], "obstacle at cell \\(0, 2\\)"),
        ([[0, 2], [0, 3]], "leaves the 2x3 grid at cell \\(0, 3\\)"),
    ],
)
def test_check_cycle_refuses_bad_patrols_naming_the_cell(cycle, match):
    obstacles = np.zeros((2, 3), bool)
    obstacles[0, 2] = "obstacle" in match
    with pytest.raises(ValueError, match=match):
        check_cycle(np.array(cycle), obstacles)


# Few shapes (each compiles once): 2 x 2 agent and mover counts, many maps and keys.
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1), agents=st.sampled_from([1, 3]), movers=st.sampled_from([1, 4])
)
def test_random_walk_invariants(seed, agents, movers):
    """Over random maps, agents, their proposals and walkers: movers end on distinct free cells,
    never on an agent's cell nor entering its target, each at most one move from where it was,
    never into a cell another mover held."""
    rng = np.random.default_rng(seed)
    h, w = 5, 6
    obstacles = rng.random((h, w)) < 0.2
    free = np.argwhere(~obstacles)
    if len(free) < agents + movers:
        return
    cells = free[rng.choice(len(free), agents + movers, replace=False)]
    agent_pos, mover_pos = cells[:agents], cells[agents:]
    moves = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
    targets = agent_pos + moves[rng.integers(0, 4, agents)]
    state = start_movers(jnp.asarray(mover_pos))
    for t in range(6):
        new, moved = step(jax.random.key(seed + t), state, "random", jnp.asarray(obstacles),
                          jnp.asarray(agent_pos), jnp.asarray(targets))  # fmt: skip
        old, out = np.asarray(state.positions), np.asarray(new.positions)
        assert len({tuple(c) for c in out.tolist()}) == movers
        assert not obstacles[out[:, 0], out[:, 1]].any()
        step_len = np.abs(out - old).sum(axis=1)
        assert set(step_len.tolist()) <= {0, 1}
        assert np.array_equal(np.asarray(moved), step_len == 1)
        # Never on an agent's cell; never ENTERS the cell an agent proposes (a mover already
        # there stays, and the agent's move into it is blocked).
        assert not {tuple(c) for c in agent_pos.tolist()} & {tuple(c) for c in out.tolist()}
        entered = {tuple(c) for c in out[step_len == 1].tolist()}
        assert not entered & {tuple(c) for c in targets.tolist()}
        held = {tuple(c) for c in old.tolist()}
        assert all(tuple(o) == tuple(p) or tuple(o) not in held
                   for o, p in zip(out.tolist(), old.tolist(), strict=True))  # fmt: skip
        state = new


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1), movers=st.sampled_from([1, 3]), reach=st.sampled_from([1, 4])
)
def test_placed_movers_and_drawn_patrols_are_valid(seed, movers, reach):
    """Movers start on distinct free cells no agent starts on; each drawn patrol is a closed
    walk of free cells from its mover's start (``check_cycle`` accepts it) of length 2 j, j <=
    reach, that walks out and back."""
    from jaxgen.env.grid import reachable

    rng = np.random.default_rng(seed)
    obstacles = rng.random((6, 5)) < 0.25
    obstacles[5, 0] = False
    corner = np.zeros((6, 5), bool)
    corner[5, 0] = True
    free = np.asarray(reachable(jnp.asarray(~obstacles), jnp.asarray(corner)))
    agents = np.array([[5, 0]])
    if free.sum() < movers + 2:
        return
    check_mover_count(movers, int(free.sum()), 1)
    starts = np.asarray(place(jax.random.key(seed), jnp.asarray(free), agents, movers))
    assert len({tuple(c) for c in starts.tolist()}) == movers
    assert free[starts[:, 0], starts[:, 1]].all() and (5, 0) not in {
        tuple(c) for c in starts.tolist()
    }
    cycles, lengths = patrols(jax.random.key(seed + 1), jnp.asarray(free), starts, reach)
    cycles, lengths = np.asarray(cycles), np.asarray(lengths)
    assert cycles.shape == (movers, 2 * reach, 2)
    for cycle, length, start in zip(cycles, lengths, starts, strict=True):
        assert 2 <= length <= 2 * reach and length % 2 == 0
        walk = check_cycle(cycle[:length], ~free)
        assert tuple(walk[0]) == tuple(start)
        j = length // 2
        assert np.array_equal(walk[j + 1 :], walk[1:j][::-1])  # out, then the same cells back
        assert len({tuple(c) for c in walk[: j + 1].tolist()}) == j + 1  # the way out is simple


def test_mover_count_is_checked_naming_the_value():
    assert check_mover_count(3, 10, 2) == 3
    for bad, match in ((9, "moving_obstacles=9 does not fit.*at most 8"), (-1, "must be an int >= 0, got -1"),
                       (True, "an int >= 0"), (1.5, "an int >= 0")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            check_mover_count(bad, 10, 2)


def test_division_free_remainders_equal_the_remainders():
    """``small_mod`` (digit sums for 3 and 5, masks for 2 and 4) and ``next_phase`` (one wrap)
    are ``%`` and ``jnp.mod`` on every case they are used for: edge words, every residue's
    neighbours, random words; counts 1..5; phases of cycles of 1..12 cells, both headings."""
    from jaxgen.env.movers import next_phase, small_mod

    rng = np.random.default_rng(0)
    edges = [0, 1, 2, 3, 4, 5, 0x55555555, 0xAAAAAAAA, 0x0F0F0F0F, 0xF0F0F0F0, 2**31 - 1, 2**31]
    tail = 2**32 - 1 - np.arange(64, dtype=np.uint64)
    words = np.concatenate([
        np.asarray(edges, np.uint64), np.arange(4096, dtype=np.uint64), tail,
        rng.integers(0, 2**32, 200_000, dtype=np.uint64),
    ]).astype(np.uint32)  # fmt: skip
    for count in range(1, 6):
        got = jax.jit(small_mod)(words, jnp.full(words.shape, count, jnp.uint32))
        np.testing.assert_array_equal(np.asarray(got), words % np.uint32(count))
    lengths = np.repeat(np.arange(1, 13), np.arange(1, 13))
    phase = np.concatenate([np.arange(n) for n in range(1, 13)])
    for heading in (1, -1):
        got = next_phase(jnp.asarray(phase), jnp.full(phase.shape, heading), jnp.asarray(lengths))
        np.testing.assert_array_equal(np.asarray(got), np.mod(phase + heading, lengths))
