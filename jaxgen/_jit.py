"""``one_program_when_eager``: a small array function compiled once per shape when called eagerly."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax

from jaxgen._checks import is_concrete


def one_program_when_eager(
    fn: Callable[..., Any], static_argnums: tuple[int, ...] = ()
) -> Callable[..., Any]:
    """``fn``, run as one jitted program when no argument is being traced; inlined as it is under
    a trace (the programs that call it are unchanged).

    For the small helpers a user (or a test) calls on concrete arrays: ``EnvState``'s packed
    views, ``GridCoverage.agent_knowledge``, taking one item of a batch. Called eagerly, each of
    their ``jnp`` ops is dispatched and compiled as its own program, one compile per op and shape
    (the fast test pass compiled about 1400 of them); jitted, one compile per call signature.
    ``static_argnums`` are the hashable arguments (the width, the env); the others are arrays.
    """
    jitted = jax.jit(fn, static_argnums=static_argnums)

    @functools.wraps(fn)
    def wrapper(*args: Any) -> Any:
        arrays = [a for i, a in enumerate(args) if i not in static_argnums]
        return jitted(*args) if is_concrete(arrays) else fn(*args)

    return wrapper
