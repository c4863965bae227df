"""The shared Q-network: a small conv torso over the egocentric window plus an MLP head."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxgen.env import Observation


class QNetwork(nn.Module):
    """Q(s, .) for one agent's observation; batch over leading axes.

    Attributes:
      num_actions: output width (4).
      hidden: MLP widths after the torso.
      conv_channels: 3x3 'SAME' conv layers over ``obs.grid`` (empty: flatten the window).
    """

    num_actions: int
    hidden: Sequence[int] = (128, 64)
    conv_channels: Sequence[int] = (16,)

    @nn.compact
    def __call__(self, grid: jax.Array, features: jax.Array) -> jax.Array:
        x = grid.astype(jnp.float32)  # (..., S, S, C)
        lead = x.shape[:-3]
        x = x.reshape((-1, *x.shape[-3:]))
        for channels in self.conv_channels:
            x = nn.relu(nn.Conv(channels, (3, 3), padding="SAME")(x))
        x = x.reshape((x.shape[0], -1))
        x = jnp.concatenate([x, features.reshape((-1, features.shape[-1]))], axis=-1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        q = nn.Dense(self.num_actions)(x)
        return q.reshape((*lead, self.num_actions))


def apply_q(network: QNetwork, params, obs: Observation) -> jax.Array:
    """Q-values (..., A) for an ``Observation`` with any leading axes."""
    return network.apply(params, obs.grid, obs.features)
