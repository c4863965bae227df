"""A FIFO ring replay buffer that lives in the scan carry.

Written here rather than taken from flashbax because the trainer needs only add-a-batch and
uniform sampling of filled slots: a preallocated pytree, one scatter per add and one gather per
sample. (flashbax's item buffer does the same with more bookkeeping, and would be a dependency
for ~40 lines.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class BufferState:
    """Storage pytree with leading axis ``capacity``; ``size`` filled slots; ``insert`` next slot."""

    storage: object  # pytree, every leaf (capacity, ...)
    size: jax.Array  # () int32
    insert: jax.Array  # () int32

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.storage)[0].shape[0]


def init(example: object, capacity: int) -> BufferState:
    """An empty buffer for items shaped like ``example`` (one unbatched item)."""
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
        raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
    storage = jax.tree.map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example
    )
    return BufferState(storage=storage, size=jnp.int32(0), insert=jnp.int32(0))


def add(state: BufferState, items: object) -> BufferState:
    """Adds a batch (leading axis m <= capacity), overwriting the oldest items when full."""
    m = jax.tree.leaves(items)[0].shape[0]
    capacity = state.capacity
    if m > capacity:
        raise ValueError(f"cannot add {m} items to a buffer of capacity {capacity}")
    index = (state.insert + jnp.arange(m)) % capacity
    storage = jax.tree.map(lambda s, x: s.at[index].set(x), state.storage, items)
    return BufferState(
        storage=storage,
        size=jnp.minimum(state.size + m, capacity).astype(jnp.int32),
        insert=((state.insert + m) % capacity).astype(jnp.int32),
    )


def sample(state: BufferState, key: jax.Array, batch_size: int) -> object:
    """``batch_size`` items drawn uniformly, with replacement, from the filled slots."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda s: s[index], state.storage)
