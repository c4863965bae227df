"""Frozen dataclasses that are JAX pytrees: what ``flax.struct.dataclass`` gives the env's types.

``jax.tree_util.register_dataclass`` (JAX's own) registers every field as a child; ``replace`` is
``dataclasses.replace``. The env, its wrappers and the policy signature use this instead of flax's
so that ``import jaxgen`` does not import flax (and, through ``flax.linen``, rich): the learners
(``jaxgen.dqn``) still use flax for their networks.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def _replace(self: Any, **updates: Any) -> Any:
    """A copy with ``updates`` applied (``dataclasses.replace``)."""
    return dataclasses.replace(self, **updates)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """``cls`` as a frozen dataclass registered as a pytree, with a ``replace`` method."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    if "replace" not in cls.__dict__:
        cls.replace = _replace
    return jax.tree_util.register_dataclass(cls)
