"""The shared Q-network: what it reads is a named observation (``DQNConfig.observation``).

Inputs (``jaxgen.env.constants.OBSERVATION_PARTS``), in this order when summed:

  * ``grid``: the paper's DDQN state, the agent's whole knowledge map ``Observation.map``
    (H x W x 7, allocentric): flattened into the MLP, or through the conv torso first.
  * ``window``: the egocentric S x S window ``Observation.grid`` (S x S x 5), the same way.
  * ``hints``: the 13 shortest-path hint features ``Observation.features``.
  * ``target``: 4 per-move features towards the greedy frontier planner's target
    ``Observation.target`` (``constants.TARGET_FEATURES``).
  * ``split``: the same towards ``greedy_split``'s target ``Observation.split``
    (``constants.SPLIT_FEATURES``).

The spatial parts are flattened and concatenated with the hints, then an MLP head gives Q(s, .).
``centre_grid`` (the default): before that, the network re-centres the knowledge map on the
agent's own cell (read from the map's ``self`` channel): a parameter-free shift into a
(2H - 1) x (2W - 1) frame whose centre is the agent, cells off the grid marked as known
obstacles. The input is still the whole map (nothing is cropped or added), but a move's
neighbourhood is at the same input position wherever the agent stands, which an MLP on the raw
allocentric map has to learn separately for every cell (measured on validation maps: 40.6% vs
see ``studies/results/observation_choice.json``). ``conv_channels`` adds 3x3 'SAME' conv layers
over each spatial part where that pays (larger grids).

Encoders of the paper's state (``encoder``; the ``grid`` observation itself is the same):

  * ``"dense"`` (the incumbent): the centred (2H - 1) x (2W - 1) x 7 map, flattened into the
    MLP (2527 inputs on 10 x 10).
  * ``"multiscale"``: egocentric maps at a few scales, as in Jonnarth et al., "Learning
    Coverage Paths in Unknown Environments with Deep Reinforcement Learning" (ICML 2024): the
    knowledge map centred on the agent, read as ``num_scales`` stacks of ``scale_size`` x
    ``scale_size`` cells, scale l pooling 3**l x 3**l cells into one (the share of each of the
    five informative planes: unknown, covered, obstacle or off-grid, other agent, waypoint; known
    free is the planes' baseline and the agent's own cell is always the centre). Full
    resolution nearby, coarser further out, a fixed-size input (2 x 7 x 7 x 5 = 490 on any grid;
    two scales see 21 x 21 cells around the agent, the whole map on grids up to 11 x 11), so the
    same network runs on grid sizes it was not trained on. An MLP reads the stacks: on this CPU
    XLA's convolutions of such small maps cost more than the dense layer they would replace (a
    conv torso was measured 6x slower per update, ``DQNConfig``'s docstring).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxgen.env import Observation, constants, observation_parts


class QNetwork(nn.Module):
    """Q(s, .) for one agent's observation; batch over leading axes.

    Attributes:
      num_actions: output width (4).
      hidden: MLP widths after the torso.
      conv_channels: 3x3 'SAME' conv layers over each spatial input (empty: flatten it).
      observation: what the network reads (``"grid"``, ``"window"``, ``"hints"`` or a sum such
        as ``"grid+hints"``; see the module docstring).
      centre_grid: re-centre the knowledge map on the agent first (see the module docstring).
      planner_prior: weight k of a fixed greedy-planner prior added to the output:
        Q(s, a) = f(s, a) - k * frontier_step(a), with ``frontier_step`` the hints' first four
        features (0 for a move on a shortest known path to the nearest cell the agent does not
        know to be covered, 0.5 one step longer, 1 otherwise). The prior has no parameters and
        reads the agent's own observation; TD learning trains f around it, so the Q-values it
        converges to are the same, but wherever f has not learned to tell the moves apart (the
        late-episode states whose nearest uncovered cell is far, where gamma**distance makes the
        moves' true Q-values nearly equal) the policy breaks the tie towards the greedy
        planner's move. 0 (the default) adds nothing. Needs ``hints`` in ``observation``.
      planner_bias: weight of the planner cost in the action choice (``action_scores``).
      encoder: how the ``grid`` part reaches the MLP: ``"dense"`` (the centred map, or the raw
        one with ``centre_grid=False``) or ``"multiscale"`` (see the module docstring).
      scale_size, num_scales: the multiscale stacks' side (odd) and count.
    """

    num_actions: int
    hidden: Sequence[int] = (128, 64)
    conv_channels: Sequence[int] = ()
    observation: str = "hints"
    centre_grid: bool = True
    planner_prior: float = 0.0
    planner_bias: float = 0.0
    encoder: str = "dense"
    scale_size: int = 7
    num_scales: int = 2

    @nn.compact
    def __call__(self, obs: Observation) -> jax.Array:
        lead = obs.action_mask.shape[:-1]
        inputs = []
        for part in observation_parts(self.observation):
            value = getattr(obs, constants.OBSERVATION_PARTS[part])
            if part in constants.VECTOR_PARTS:
                inputs.append(value.reshape((-1, value.shape[-1])).astype(jnp.float32))
                continue
            g = value.reshape((-1, *value.shape[-3:]))  # (M, H', W', C)
            if part == "grid" and self.encoder == "multiscale":
                g = multiscale_batch(g, self.scale_size, self.num_scales)  # (M, L, S, S, 5)
            elif part == "grid" and self.centre_grid:  # centre_on_agent's floats
                g = code_floats(jax.vmap(centred_codes)(g), g.shape[-1])
            else:
                g = g.astype(jnp.float32)
            for channels in self.conv_channels:
                g = nn.relu(nn.Conv(channels, (3, 3), padding="SAME")(g))
            inputs.append(g.reshape((g.shape[0], -1)))
        x = jnp.concatenate(inputs, axis=-1) if len(inputs) > 1 else inputs[0]
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        q = nn.Dense(self.num_actions)(x).reshape((*lead, self.num_actions))
        if self.planner_prior:
            q = q - self.planner_prior * planner_step(self.observation, obs).astype(q.dtype)
        return q


def planner_step(observation: str, obs: Observation) -> jax.Array:
    """float[..., A]: the per-move planner cost the prior and the bias read: the ``split``
    features when ``observation`` has them, else the ``target`` features, else the hints'
    frontier features (0 on a shortest path, 0.5 one step longer, 1 otherwise)."""
    parts = observation_parts(observation)
    part = next(p for p in constants.PLANNER_PARTS if p in parts)  # DQNConfig checks there is one
    if part == "hints":
        return obs.features[..., constants.FRONTIER_STEP]
    return getattr(obs, constants.OBSERVATION_PARTS[part])


def action_scores(network: QNetwork, q: jax.Array, obs: Observation) -> jax.Array:
    """What actions are chosen by (acting, evaluation and the double-Q target's argmax):
    Q - planner_bias * planner_step, or Q itself when the bias is 0.

    Unlike ``planner_prior`` (part of the network's output, so TD learning regresses it and
    learns to cancel it), the bias only changes which action the policy picks; Q is trained to
    evaluate that biased policy (the double-Q target evaluates the biased choice with the target
    network's plain Q)."""
    if not network.planner_bias:
        return q
    return q - network.planner_bias * planner_step(network.observation, obs).astype(q.dtype)


def q_network(config: Any, num_actions: int = constants.NUM_ACTIONS) -> QNetwork:
    """The Q-network a ``DQNConfig`` describes (widths, conv torso, observation, centring, prior,
    bias)."""
    return QNetwork(
        num_actions,
        tuple(config.hidden),
        tuple(config.conv_channels),
        config.observation,
        config.centre_grid,
        config.planner_prior,
        config.planner_bias,
        config.encoder,
        config.scale_size,
        config.num_scales,
    )


def centre_on_agent(knowledge_map: jax.Array) -> jax.Array:
    """bool[H, W, 7] -> bool[2H - 1, 2W - 1, 7]: the map shifted so that the agent's own cell
    (channel ``self``) is the centre; cells beyond the grid read as known obstacles.

    The shift runs on one uint8 code per cell (the 7 channels as bits) and is unpacked after
    it: under ``vmap`` the per-agent ``dynamic_slice`` is a gather, which XLA's CPU backend
    emits element by element, so gathering 1 code instead of 7 bools per cell made the
    centring ~3.6x faster (B = 512; the same bools, compared in the tests), and the centring
    was about half of the paper-state rows' training time."""
    codes = centred_codes(knowledge_map)
    return code_bits(codes, knowledge_map.shape[-1]) != 0  # (2H - 1, 2W - 1, C)


def centred_codes(knowledge_map: jax.Array, size: int | None = None) -> jax.Array:
    """uint8[S, S'] with S = 2H - 1, S' = 2W - 1 (or ``size`` x ``size``, odd): ``centre_on_agent``'s
    window as one code per cell (bit c set iff channel c is), before the channels are unpacked;
    the agent's cell is the centre, cells beyond the grid are known obstacles."""
    h, w, c = knowledge_map.shape
    fh, fw = (2 * h - 1, 2 * w - 1) if size is None else (size, size)
    if c > 8:
        raise ValueError(
            f"centre_on_agent packs the channels into uint8: got {c} channels, at most 8"
        )
    flat = jnp.argmax(knowledge_map[..., constants.MAP_SELF].reshape(-1))
    row, col = flat // w, flat % w
    bits = jnp.left_shift(jnp.uint8(1), jnp.arange(c, dtype=jnp.uint8)).reshape((1, 1, c))
    code = jnp.sum(jnp.where(knowledge_map, bits, jnp.uint8(0)), axis=-1, dtype=jnp.uint8)
    off_grid = jnp.uint8(1 << constants.MAP_OBSTACLE)
    ph, pw = (fh - 1) // 2, (fw - 1) // 2
    padded = jnp.pad(code, ((ph, ph), (pw, pw)), constant_values=off_grid)
    return jax.lax.dynamic_slice(padded, (row, col), (fh, fw))


# The knowledge-map planes the multiscale encoder pools (known free is their baseline: exactly
# one of unknown / free / covered / obstacle holds per cell; the agent's own cell is the centre).
MULTISCALE_PLANES = (
    constants.MAP_UNKNOWN,
    constants.MAP_COVERED,
    constants.MAP_OBSTACLE,
    constants.MAP_AGENT,
    constants.MAP_WAYPOINT,
)
SCALE_FACTOR = 3  # scale l pools 3**l x 3**l cells: odd blocks keep the agent at the centre


def multiscale_maps(knowledge_map: jax.Array, size: int = 7, scales: int = 2) -> jax.Array:
    """bool[H, W, 7] -> float32[scales, size, size, 5]: the agent-centred knowledge map at
    ``scales`` resolutions (module docstring, ``"multiscale"``); entry [l, i, j, p] is the share
    of the 3**l x 3**l cells of block (i, j) of scale l that have plane ``MULTISCALE_PLANES[p]``
    set (off-grid cells count as obstacles). One map of ``multiscale_batch``."""
    return multiscale_batch(knowledge_map[None], size, scales)[0]


# Bits per plane in a cell's packed word: 5 planes x 4 bits, so the counts of up to 15 cells
# sum in one uint32 add per cell (the 3 x 3 blocks of scale 1 count at most 9).
_FIELD = 4


def multiscale_batch(maps: jax.Array, size: int = 7, scales: int = 2) -> jax.Array:
    """bool[M, H, W, 7] -> float32[M, scales, size, size, 5]: ``multiscale_maps`` of M maps.

    Written for the batch rather than vmapped, and as one uint32 word per cell holding the five
    planes in 4-bit fields: a block's counts of all five planes are then one sum of words, not
    five sums of bits, and the agent-centred crop moves one word per cell. The agent's cell is
    read as the sum of the ``self`` plane's cell indices (the map has exactly one; a map with
    none reads as cell 0, as ``argmax`` does), which XLA's CPU backend vectorises and an
    ``argmax`` (a variadic reduction) it does not. The same floats as the vmapped per-map form
    it replaced (the counts are the same integers, converted and scaled as before); with the
    bit-packed replay buffer, the paper rows' training chunk ran 1.25x faster
    (``bench/results/train_ab_ddqn_n1.json``)."""
    if size < 1 or size % 2 == 0 or scales < 1:
        raise ValueError(f"multiscale needs an odd size >= 1 and scales >= 1, got {size}, {scales}")
    m, h, w, _ = maps.shape
    frame = size * SCALE_FACTOR ** (scales - 1)
    words = jnp.zeros((m, h, w), jnp.uint32)
    for p, plane in enumerate(MULTISCALE_PLANES):  # a static loop over the 5 planes
        words = words | (maps[..., plane].astype(jnp.uint32) << (_FIELD * p))
    own = maps[..., constants.MAP_SELF].reshape(m, h * w)
    flat = jnp.sum(jnp.where(own, jnp.arange(h * w, dtype=jnp.int32), 0), axis=1)
    row, col = flat // w, flat % w
    off_grid = jnp.uint32(1 << (_FIELD * MULTISCALE_PLANES.index(constants.MAP_OBSTACLE)))
    pad = (frame - 1) // 2
    padded = jnp.pad(words, ((0, 0), (pad, pad), (pad, pad)), constant_values=off_grid)
    framed = jax.vmap(lambda x, r, c: jax.lax.dynamic_slice(x, (r, c), (frame, frame)))(
        padded, row, col
    )  # (M, frame, frame), the agent at the centre
    fields = jnp.arange(len(MULTISCALE_PLANES), dtype=jnp.uint32).reshape(1, 1, 1, -1) * _FIELD
    levels = []
    for level in range(scales):  # a static loop over the few scales, each a crop and a pool
        block = SCALE_FACTOR**level
        start = (frame - size * block) // 2
        crop = framed[:, start : start + size * block, start : start + size * block]
        if block * block < 1 << _FIELD:  # every plane's count fits its field: sum the words
            rows = crop.reshape(m, size, block, size * block).sum(axis=2, dtype=jnp.uint32)
            cells = rows.reshape(m, size, size, block).sum(axis=3, dtype=jnp.uint32)
            counts = (cells[..., None] >> fields) & jnp.uint32((1 << _FIELD) - 1)
        else:  # scale 2 and beyond: unpack the planes first, then sum each
            bits = (crop[..., None] >> fields) & jnp.uint32(1)
            rows = bits.reshape(m, size, block, size * block, -1).sum(axis=2, dtype=jnp.int32)
            counts = rows.reshape(m, size, size, block, -1).sum(axis=3, dtype=jnp.int32)
        levels.append(counts.astype(jnp.float32) * (1.0 / (block * block)))
    return jnp.stack(levels, axis=1)


def code_floats(codes: jax.Array, channels: int) -> jax.Array:
    """float32[..., channels]: 1.0 where bit c of the uint8 code is set, else 0.0 (the same
    values as ``(codes[..., None] & (1 << c)) != 0`` cast to float32).

    Built as the floats' bit patterns (0 or 0x3F800000, the pattern of 1.0) and bitcast: XLA's
    CPU backend emits the bool-to-float ``convert`` of the unpacked channels element by
    element; this way the input conversion of the paper-state rows' training took ~23% less
    time (XLA's profile of a training chunk, n = 1, 2 seeds; the same parameters after 8
    chunks), about 3% of the chunk."""
    pattern = code_bits(codes, channels).astype(jnp.uint32) * jnp.uint32(0x3F800000)
    return jax.lax.bitcast_convert_type(pattern, jnp.float32)


def code_bits(codes: jax.Array, channels: int) -> jax.Array:
    """uint8[..., channels]: bit c of each uint8 code (0 or 1), the channels that
    ``centred_codes`` packed, unpacked (``centre_on_agent`` and ``code_floats`` read them)."""
    return code_bits_of(codes, range(channels))


def code_bits_of(codes: jax.Array, channels: Sequence[int]) -> jax.Array:
    """uint8[..., len(channels)]: bits ``channels`` of each uint8 code (0 or 1), by shifts (a
    channel list taken from all the bits would be a gather, which XLA's CPU backend emits
    element by element)."""
    channels = list(channels)
    shifts = jnp.asarray(channels, jnp.uint8).reshape((1,) * codes.ndim + (len(channels),))
    return (codes[..., None] >> shifts) & jnp.uint8(1)


def apply_q(network: QNetwork, params, obs: Observation) -> jax.Array:
    """Q-values (..., A) for an ``Observation`` with any leading axes."""
    return network.apply(params, obs)
