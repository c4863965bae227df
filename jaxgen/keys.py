"""Every key stream of jaxgen, in one place. Everything derives from an integer seed.

Map streams, ``fold_in(key(seed), STREAM)``:

  * ``train_key(seed)`` (tag ``TRAIN_STREAM``): everything training draws maps from (GA fitness
    maps, DDQN environments, the trainer's own keys) derives from this key only.
  * ``validation_key(seed)`` (tag ``VALID_STREAM``): validation maps, where every default,
    budget rule, horizon and architecture is chosen. Drawn like the held-out set.
  * ``heldout_key(seed)`` (tag ``EVAL_STREAM``): evaluation maps, read only for final numbers.
    Map ``i`` of a held-out set is ``generator(fold_in(heldout_key(seed), i), params)``, so the
    first ``m`` maps of a set of ``N`` are the set of ``m`` (prefix-stable).

The tags are large ASCII constants rather than 0, 1, 2, so that a training loop that folds small
counters (step, epoch, generation) into ``jax.random.key(seed)`` cannot land on the evaluation
stream by accident. Different fold-in data give statistically independent keys, so the three
streams never share a map except by a 2**-64-scale coincidence; ``tests/test_streams.py`` hashes
every map of a validation and a held-out set against each other and against the training maps
a run draws.

Study streams, per agent count n:

  * ``eval_key(seed, n)`` = ``fold_in(fold_in(key(seed), crc32("eval")), n)``: ONE evaluation key
    shared by all methods, so per-map rollout keys are common random numbers across methods (the
    paired comparisons of ``jaxgen.evaluate``).
  * ``ga_key(seed, n)`` = ``fold_in(fold_in(key(seed), crc32("ga")), n)``: the GA search (GA-only
    and Stage 1 of GA+DDQN share it).
  * ``hybrid_keys(seeds, n)``: (``ga_key``, ``train_key``) of each seed, stacked.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp

from jaxgen._checks import check_int

TRAIN_STREAM = 0x5452_4149  # ASCII "TRAI": fold-in tag of the training key stream
EVAL_STREAM = 0x4556_414C  # ASCII "EVAL": fold-in tag of the held-out evaluation stream
VALID_STREAM = 0x5641_4C49  # ASCII "VALI": fold-in tag of the validation stream
STREAMS = ("heldout", "validation")  # the map-set streams (training maps are drawn by runs)
EVAL_TAG = zlib.crc32(b"eval")
GA_TAG = zlib.crc32(b"ga")


def _seed(seed: int) -> int:
    return check_int("seed", seed, low=0)


def train_key(seed: int) -> jax.Array:
    """The root key of the training map stream for ``seed``."""
    return jax.random.fold_in(jax.random.key(_seed(seed)), TRAIN_STREAM)


def heldout_key(seed: int) -> jax.Array:
    """The root key of the held-out evaluation map stream for ``seed`` (disjoint from training)."""
    return jax.random.fold_in(jax.random.key(_seed(seed)), EVAL_STREAM)


def validation_key(seed: int) -> jax.Array:
    """The root key of the validation map stream for ``seed`` (disjoint from the other two)."""
    return jax.random.fold_in(jax.random.key(_seed(seed)), VALID_STREAM)


def stream_key(stream: str, seed: int) -> jax.Array:
    """``heldout_key`` or ``validation_key`` by name (``STREAMS``)."""
    if stream == "heldout":
        return heldout_key(seed)
    if stream == "validation":
        return validation_key(seed)
    raise ValueError(f"stream must be one of {STREAMS}, got {stream!r}")


def eval_key(seed: int, num_agents: int) -> jax.Array:
    """The evaluation key of agent count n, shared by every method (common random numbers)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), EVAL_TAG), num_agents)


def ga_key(seed: int, num_agents: int) -> jax.Array:
    """The key of the GA search for agent count n."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), GA_TAG), num_agents)


def hybrid_keys(seeds: Sequence[int], num_agents: int) -> tuple[jax.Array, jax.Array]:
    """(GA keys, training keys) of ``seeds``, stacked (Stage 1 and Stage 2 of GA+DDQN)."""
    seeds = [int(s) for s in seeds]
    return (
        jnp.stack([ga_key(s, num_agents) for s in seeds]),
        jnp.stack([train_key(s) for s in seeds]),
    )
