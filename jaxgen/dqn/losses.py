"""Double-Q learning target and loss, one transition per function (batch with ``vmap``)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import optax

NEG_INF = -1e9  # "minus infinity" for masked Q-values that stays finite in arithmetic


def masked_q(q: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Q-values with disallowed actions pushed to ``NEG_INF``; all allowed if none is."""
    if mask is None:
        return q
    mask = jnp.where(jnp.any(mask, axis=-1, keepdims=True), mask, True)
    return jnp.where(mask, q, NEG_INF)


def double_q_target(
    r_t: jax.Array,
    discount_t: jax.Array,
    q_t_online: jax.Array,
    q_t_target: jax.Array,
    mask_t: jax.Array | None = None,
) -> jax.Array:
    """y = r_t + discount_t * Q_target(s_t, argmax_a Q_online(s_t, a)).

    ``discount_t`` is gamma * (1 - terminated): a truncated episode still bootstraps (truncation at
    the step budget is not a terminal state); a terminated one does not.

    Args:
      r_t: () reward of the transition into s_t.
      discount_t: () discount.
      q_t_online: (A,) online-network Q-values at s_t (selects the action).
      q_t_target: (A,) target-network Q-values at s_t (evaluates it).
      mask_t: optional (A,) bool, actions allowed at s_t.
    """
    chex.assert_rank([r_t, discount_t, q_t_online, q_t_target], [0, 0, 1, 1])
    best = jnp.argmax(masked_q(q_t_online, mask_t))
    return r_t + discount_t * q_t_target[best]


def double_q_loss(
    q_tm1: jax.Array,
    a_tm1: jax.Array,
    r_t: jax.Array,
    discount_t: jax.Array,
    q_t_online: jax.Array,
    q_t_target: jax.Array,
    mask_t: jax.Array | None = None,
    huber_delta: float = 1.0,
) -> tuple[jax.Array, jax.Array]:
    """(Huber loss, TD error) of one transition; the target is not differentiated."""
    chex.assert_rank([q_tm1, a_tm1], [1, 0])
    target = jax.lax.stop_gradient(double_q_target(r_t, discount_t, q_t_online, q_t_target, mask_t))
    td_error = target - q_tm1[a_tm1]
    return optax.losses.huber_loss(td_error, delta=huber_delta), td_error
