"""A FIFO ring replay buffer that lives in the scan carry.

Written here rather than taken from flashbax because the trainer needs only add-a-batch and
uniform sampling of filled slots: a preallocated pytree, one scatter per add and one gather per
sample. (flashbax's item buffer does the same with more bookkeeping, and would be a dependency
for ~40 lines.)

Boolean leaves of more than 32 values (the knowledge map, the window) are stored bit-packed,
32 per ``uint32`` word, and unpacked by ``sample``: the same values, 8x less memory than a byte
per bool, and the add's scatter and the sample's gather move 32x fewer elements (XLA's CPU
backend emits both element by element). The paper-state rows' buffer of 100k transitions of a
10 x 10 x 7 map twice (observation and next observation) is 18 MB per seed instead of 140 MB.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxgen.env import grid


@struct.dataclass
class BufferState:
    """Storage pytree with leading axis ``capacity``; ``size`` filled slots; ``insert`` next slot.

    ``layout`` (static) has one entry per storage leaf, in leaf order: the item's shape for a
    boolean leaf stored bit-packed (``uint32[capacity, words]``), None for a leaf stored as is.
    """

    storage: object  # pytree, every leaf (capacity, ...)
    size: jax.Array  # () int32
    insert: jax.Array  # () int32
    layout: tuple = struct.field(pytree_node=False)

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.storage)[0].shape[0]


def _packed(shape: tuple[int, ...], dtype) -> bool:
    """Whether a leaf is stored packed: a boolean item of more than one word's bits (a smaller
    one, the action mask of a few agents, would save no memory for the pack and unpack)."""
    return jnp.dtype(dtype) == jnp.bool_ and math.prod(shape) > grid.WORD


def pack_bits(x: jax.Array) -> jax.Array:
    """bool[m, *shape] -> uint32[m, ceil(F / 32)], F = prod(shape): each flattened item as one
    packed row (``jaxgen.env.grid.pack_bits``: bit j of word w is element 32 w + j);
    ``unpack_bits`` inverts it."""
    return grid.pack_bits(x.reshape((x.shape[0], -1)))


def unpack_bits(words: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """uint32[m, words] -> bool[m, *shape]: ``pack_bits``' items back."""
    flat = grid.unpack_bits(words, math.prod(shape))
    return flat.reshape((*words.shape[:-1], *shape))


def init(example: object, capacity: int) -> BufferState:
    """An empty buffer for items shaped like ``example`` (one unbatched item)."""
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    leaves, treedef = jax.tree.flatten(example)
    layout, storage = [], []
    for x in leaves:
        shape, dtype = tuple(jnp.shape(x)), jnp.asarray(x).dtype
        if _packed(shape, dtype):
            layout.append(shape)
            storage.append(jnp.zeros((capacity, grid.num_words(math.prod(shape))), jnp.uint32))
        else:
            layout.append(None)
            storage.append(jnp.zeros((capacity, *shape), dtype))
    return BufferState(
        storage=jax.tree.unflatten(treedef, storage),
        size=jnp.int32(0),
        insert=jnp.int32(0),
        layout=tuple(layout),
    )


def add(state: BufferState, items: object) -> BufferState:
    """Adds a batch (leading axis m <= capacity), overwriting the oldest items when full."""
    m = jax.tree.leaves(items)[0].shape[0]
    capacity = state.capacity
    if m > capacity:
        raise ValueError(f"cannot add {m} items to a buffer of capacity {capacity}")
    index = (state.insert + jnp.arange(m)) % capacity
    leaves, treedef = jax.tree.flatten(state.storage)
    new = jax.tree.leaves(items)
    stored = [
        s.at[index].set(x if shape is None else pack_bits(x))
        for s, x, shape in zip(leaves, new, state.layout, strict=True)
    ]
    return state.replace(
        storage=jax.tree.unflatten(treedef, stored),
        size=jnp.minimum(state.size + m, capacity).astype(jnp.int32),
        insert=((state.insert + m) % capacity).astype(jnp.int32),
    )


def sample(state: BufferState, key: jax.Array, batch_size: int) -> object:
    """``batch_size`` items drawn uniformly, with replacement, from the filled slots."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    leaves, treedef = jax.tree.flatten(state.storage)
    drawn = [
        s[index] if shape is None else unpack_bits(s[index], shape)
        for s, shape in zip(leaves, state.layout, strict=True)
    ]
    return jax.tree.unflatten(treedef, drawn)
