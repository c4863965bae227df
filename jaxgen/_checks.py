"""Argument checks shared by the library: one ValueError wording for every module.

Every check names the value and what is allowed (``"num_envs must be an integer >= 1, got
0"``) and returns the value normalised (numpy integers -> int). Imports nothing of jaxgen.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import jax
import numpy as np


def is_concrete(*xs: Any) -> bool:
    """True when no leaf of ``xs`` is being traced (a non-jitted entry point may check values)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(xs))


def _allowed(low: float | None, high: float | None) -> str:
    if high is None:
        return f">= {low}"
    if low is None:
        return f"<= {high}"
    return f"in [{low}, {high}]"


def is_int(value: Any) -> bool:
    """An integer that is not a bool (Python or numpy)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in [low, high] (either bound may be None).

    Raises:
      ValueError: "<name> must be an integer [>= low | in [low, high]], got <value>".
    """
    bounds = "" if low is None and high is None else " " + _allowed(low, high)
    if (
        not is_int(value)
        or (low is not None and value < low)
        or (high is not None and value > high)
    ):
        raise ValueError(f"{name} must be an integer{bounds}, got {value!r}")
    return int(value)


def check_float(
    name: str, value: Any, low: float | None = None, high: float | None = None
) -> float:
    """``value`` as a finite float in [low, high] (either bound may be None).

    Raises:
      ValueError: "<name> must be a finite number [...], got <value>" (also for NaN and bools).
    """
    bounds = "" if low is None and high is None else " " + _allowed(low, high)
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        value = float(value)
        ok = (
            math.isfinite(value)
            and (low is None or value >= low)
            and (high is None or value <= high)
        )
    if not ok:
        raise ValueError(f"{name} must be a finite number{bounds}, got {value!r}")
    return value


def check_choice(name: str, value: Any, allowed: Iterable[Any]) -> Any:
    """``value`` if it is one of ``allowed``.

    Raises:
      ValueError: "<name> must be one of a, b, c, got <value>".
    """
    allowed = tuple(allowed)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def check_distinct_ints(name: str, values: Any, low: int | None = None) -> tuple[int, ...]:
    """A non-empty sequence of distinct integers >= low, as a tuple of int.

    Raises:
      ValueError: "<name> must be distinct integers [>= low], got <values>".
    """
    items: Sequence[Any] = (values,) if is_int(values) else tuple(values)
    bounds = "" if low is None else f" >= {low}"
    if (
        not items
        or not all(is_int(v) for v in items)
        or (low is not None and min(items) < low)
        or len(set(items)) != len(items)
    ):
        raise ValueError(f"{name} must be distinct integers{bounds}, got {values!r}")
    return tuple(int(v) for v in items)
