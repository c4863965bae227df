"""A jumanji ``Environment`` over jaxgen's env: ``reset(key) -> (state, timestep)``,
``step(state, action) -> (state, timestep)``, both jittable and vmappable.

jumanji's step takes no key, so the wrapper state carries one (split every step). The team acts
as one: the action is ``int32[n]`` (``MultiDiscreteArray`` of 4 moves per agent), the reward the
team reward, the observation jaxgen's ``Observation``. ``discount`` is 0 on termination (every
cell covered) and 1 otherwise, truncation at ``max_steps`` ends the episode with discount 1.
jumanji is in the ``bench`` extra.

gymnax-style code needs no wrapper: ``GridCoverage`` already has that API
(``reset(key, params)``, ``step(key, state, action, params)``, ``default_params``).
"""

from __future__ import annotations

from functools import cached_property

import chex
import jax
import jax.numpy as jnp
from flax import struct
from jumanji import specs
from jumanji.env import Environment
from jumanji.types import StepType, TimeStep

from jaxgen.adapters._core import resolve_env
from jaxgen.env import GridCoverage, constants
from jaxgen.env.types import EnvParams, EnvState, Observation


@struct.dataclass
class JumanjiState:
    env_state: EnvState
    key: chex.PRNGKey


class JumanjiCoverage(Environment):
    """jaxgen's ``GridCoverage`` (paper family by default) as a jumanji ``Environment``."""

    def __init__(
        self, env: GridCoverage | str | None = None, params: EnvParams | None = None, **overrides
    ):
        """``env``: a ``GridCoverage`` or a registered name (``jaxgen.make(env, **overrides)``);
        default the paper family with 3 agents."""
        env = GridCoverage(10, 10, 3) if env is None else env
        self.env, self.params = resolve_env(env, params, overrides)
        super().__init__()

    def __repr__(self) -> str:
        return f"JumanjiCoverage({self.env!r})"

    def reset(self, key: chex.PRNGKey) -> tuple[JumanjiState, TimeStep[Observation]]:
        key, key_reset = jax.random.split(key)
        obs, state = self.env._reset(key_reset, self.params, None)
        timestep = TimeStep(
            step_type=StepType.FIRST,
            reward=jnp.zeros((), jnp.float32),
            discount=jnp.ones((), jnp.float32),
            observation=obs,
            extras={"coverage": _coverage(state)},
        )
        return JumanjiState(state, key), timestep

    def step(
        self, state: JumanjiState, action: chex.Array
    ) -> tuple[JumanjiState, TimeStep[Observation]]:
        key, key_step = jax.random.split(state.key)
        obs, env_state, reward, terminated, truncated, _ = self.env._step(
            key_step, state.env_state, jnp.asarray(action, jnp.int32), self.params
        )
        done = terminated | truncated
        timestep = TimeStep(
            step_type=jnp.where(done, StepType.LAST, StepType.MID).astype(jnp.int8),
            reward=jnp.sum(reward).astype(jnp.float32),
            discount=jnp.where(terminated, 0.0, 1.0).astype(jnp.float32),
            observation=obs,
            extras={"coverage": _coverage(env_state)},
        )
        return JumanjiState(env_state, key), timestep

    @cached_property
    def observation_spec(self) -> specs.Spec[Observation]:
        n, side = self.env.num_agents, 2 * self.env.obs_radius + 1
        return specs.Spec(
            Observation,
            "ObservationSpec",
            grid=specs.BoundedArray(
                (n, side, side, len(constants.CHANNELS)), bool, False, True, "grid"
            ),
            features=specs.BoundedArray(
                (n, constants.NUM_FEATURES), jnp.float32, 0.0, 1.0, "features"
            ),
            action_mask=specs.BoundedArray((n, 4), bool, False, True, "action_mask"),
            map=specs.BoundedArray(
                (n, self.env.height, self.env.width, len(constants.MAP_CHANNELS)),
                bool,
                False,
                True,
                "map",
            ),  # fmt: skip
            target=specs.BoundedArray(
                (n, constants.NUM_TARGET_FEATURES), jnp.float32, 0.0, 1.0, "target"
            ),
            split=specs.BoundedArray(
                (n, constants.NUM_SPLIT_FEATURES), jnp.float32, 0.0, 1.0, "split"
            ),
        )

    @cached_property
    def action_spec(self) -> specs.MultiDiscreteArray:
        return specs.MultiDiscreteArray(
            jnp.full((self.env.num_agents,), 4, jnp.int32), name="action"
        )


def _coverage(state: EnvState) -> jax.Array:
    covered = jnp.sum(state.covered & ~state.obstacles)
    return covered / jnp.maximum(state.num_coverable, 1)
