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
      use_grid: read the egocentric window at all (False: the feature vector only).
    """

    num_actions: int
    hidden: Sequence[int] = (128, 64)
    conv_channels: Sequence[int] = (16,)
    use_grid: bool = True

    @nn.compact
    def __call__(self, grid: jax.Array, features: jax.Array) -> jax.Array:
        lead = features.shape[:-1]
        x = features.reshape((-1, features.shape[-1]))
        if self.use_grid:
            g = grid.astype(jnp.float32).reshape((-1, *grid.shape[-3:]))  # (M, S, S, C)
            for channels in self.conv_channels:
                g = nn.relu(nn.Conv(channels, (3, 3), padding="SAME")(g))
            x = jnp.concatenate([g.reshape((g.shape[0], -1)), x], axis=-1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        q = nn.Dense(self.num_actions)(x)
        return q.reshape((*lead, self.num_actions))


def apply_q(network: QNetwork, params, obs: Observation) -> jax.Array:
    """Q-values (..., A) for an ``Observation`` with any leading axes."""
    return network.apply(params, obs.grid, obs.features)
