"""Double DQN with parameter sharing over agents: ``make_train(env, config) -> Trainer``.

The whole run is pure: ``trainer.train(key)`` is ``init`` (set-up plus a warm-up scan of acting
only) followed by one ``lax.scan`` over chunks; a chunk is a scan over iterations, an iteration
is a scan of ``train_every`` env steps of all B envs followed by a scan of minibatch updates.
``jax.jit(jax.vmap(trainer.train))(keys)`` trains several seeds at once. The host-side runner
(``jaxgen.dqn.runner``) calls ``trainer.init`` and ``trainer.chunk`` itself, for progress bars and
checkpoints; both paths run the same compiled bodies in the same order.

Keys are stored raw (uint32) in the carry so that the state checkpoints as plain arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxgen.dqn import buffer
from jaxgen.dqn.config import DQNConfig
from jaxgen.dqn.losses import double_q_loss, masked_q
from jaxgen.dqn.network import QNetwork, action_scores, apply_q, q_network
from jaxgen.env import (
    AutoReset,
    BatchEnv,
    BatchPool,
    BatchState,
    EnvParams,
    GridCoverage,
    Observation,
    ResetPool,
    constants,
    observation_parts,
)
from jaxgen.policy import masked_uniform


@struct.dataclass
class Transition:
    """One agent's transition; the buffer stores these with a leading capacity axis."""

    obs: Observation
    action: jax.Array  # () int32
    reward: jax.Array  # () float32
    discount: jax.Array  # () float32, gamma * (1 - terminated)
    next_obs: Observation


@struct.dataclass
class RunnerState:
    """The scan carry of training (one seed)."""

    params: object
    target_params: object
    opt_state: object
    buffer: buffer.BufferState
    env_state: BatchState  # env v2's batch layout (batch axis last; v1: EnvState, leading B)
    obs: Observation  # (B, n, ...)
    pool: BatchPool  # (v1: ResetPool)
    episode_return: jax.Array  # (B,) team return of the running episodes
    key: jax.Array  # raw uint32 key
    env_steps: jax.Array  # () int32, env steps so far (of one env; B per iteration step)
    updates: jax.Array  # () int32, minibatch updates so far


@struct.dataclass
class StepStats:
    episodes: jax.Array  # () finished episodes this env step
    coverage_sum: jax.Array  # () sum of final coverage of finished episodes
    return_sum: jax.Array  # () sum of team returns of finished episodes


@struct.dataclass
class UpdateStats:
    loss: jax.Array
    q_mean: jax.Array
    grad_norm: jax.Array


@struct.dataclass
class ChunkMetrics:
    """Aggregates of one chunk (scalars; stacked over chunks by ``train``)."""

    env_steps: jax.Array  # env steps at the end of the chunk
    episodes: jax.Array  # episodes finished in the chunk
    episode_coverage: jax.Array  # mean final coverage of those episodes (nan if none)
    episode_return: jax.Array  # mean team return of those episodes (nan if none)
    loss: jax.Array  # mean minibatch loss
    q_mean: jax.Array  # mean Q(s, a) of sampled transitions
    grad_norm: jax.Array  # mean global gradient norm (before clipping)
    epsilon: jax.Array  # epsilon at the end of the chunk
    finite: jax.Array  # every loss and gradient in the chunk was finite


class Trainer(NamedTuple):
    """Pure functions of one training run; see the module docstring.

    ``init``, ``chunk`` and ``train`` are the whole run; the pieces they are made of are exposed
    too, for benchmarks that time them one by one and for tests.
    """

    network: QNetwork
    config: DQNConfig
    init: object  # (key) -> RunnerState
    chunk: object  # (RunnerState) -> (RunnerState, ChunkMetrics)
    train: object  # (key) -> (RunnerState, ChunkMetrics stacked over chunks)
    act: object  # (key, params, obs, env_steps) -> int32[B, n] epsilon-greedy actions
    env_step: object  # (RunnerState, _) -> (RunnerState, StepStats): one step of all B envs
    refresh_pool: object  # (RunnerState) -> RunnerState: redraws train_every reset-pool slots
    update: object  # (RunnerState, _) -> (RunnerState, UpdateStats): one minibatch update
    iteration: object  # (RunnerState, _) -> train_every env steps, then the updates


def epsilon_schedule(config: DQNConfig) -> optax.Schedule:
    """Epsilon as a function of env steps taken by the whole batch (B per env step)."""
    return optax.linear_schedule(
        config.epsilon_start, config.epsilon_end, config.epsilon_decay_steps
    )


def _raw(key: jax.Array) -> jax.Array:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


class _VmappedEnv:
    """v1's path behind ``BatchEnv``'s interface: the vmapped ``AutoReset`` step on a batch of
    ``EnvState`` (leading B). Kept for ``make_train(batch_env=False)`` (the same-bits test and
    ``bench/train_v2.py``) until the old core is deleted."""

    def __init__(self, env: GridCoverage, observation: str):
        self.auto = AutoReset(env, observation)
        self.observation = self.auto.observation

    def make_pool(self, key, params, size, waypoints=None):
        return self.auto.make_pool(key, params, size, waypoints=waypoints)

    def reset(self, keys, params, pool, batch):
        return jax.vmap(self.auto.reset, in_axes=(0, None, None))(keys, params, pool)

    def step(self, keys, state, actions, params, pool):
        return jax.vmap(self.auto.step, in_axes=(0, 0, 0, None, None))(
            keys, state, actions, params, pool
        )

    def to_batch(self, states):
        return states

    def pool_set(self, pool, slots, states, observations):
        return ResetPool(
            states=jax.tree.map(lambda p, x: p.at[slots].set(x), pool.states, states),
            observations=jax.tree.map(
                lambda p, x: p.at[slots].set(x), pool.observations, observations
            ),
        )


def _pool_set(pool: BatchPool, slots, states, observations) -> BatchPool:
    """``pool`` with entries ``slots`` replaced (states batch-last, observations batch-first)."""
    return BatchPool(
        states=jax.tree.map(lambda p, x: p.at[..., slots].set(x), pool.states, states),
        observations=jax.tree.map(lambda p, x: p.at[slots].set(x), pool.observations, observations),
    )


def make_train(
    env: GridCoverage,
    config: DQNConfig,
    env_params: EnvParams | None = None,
    waypoints: jax.Array | None = None,
    *,
    batch_env: bool = True,
) -> Trainer:
    """Builds the trainer.

    One factory of nested pure functions closed over the static config, network, optimiser and
    env (the pattern of PureJaxRL's ``make_train``), hence longer than 60 lines: each piece is a
    short function of its own, and all of them are exposed on the returned ``Trainer``; moving
    them to module level would thread six static values through every call.

    Args:
      env: the environment (fixes shapes: grid, agents, waypoints).
      config: hyper-parameters.
      env_params: environment parameters (rewards, density, T); ``env.default_params`` if None.
      waypoints: int32[k, 2] placed in every training episode (the GA's W* in the hybrid), or
        None: random waypoints per episode when the env has any (DDQN-only has none).
      batch_env: step env v2's batch path (``jaxgen.env.BatchEnv``, the default); False: v1's
        vmapped ``AutoReset`` (the same bits, slower; kept for the comparison until the old core
        is deleted).
    """
    if not isinstance(config, DQNConfig):
        raise ValueError(f"config must be a DQNConfig, got {type(config).__name__}")
    params_env = env.default_params if env_params is None else env_params
    env.validate_params(params_env)
    # The buffer and the reset pool store only what the network reads (and the hint features
    # when shaping reads the frontier distance from them).
    stored = set(observation_parts(config.observation)) | ({"hints"} if config.shaping else set())
    # Env v2's batch path: the batch-native step computes only these parts; per-env keys draw the
    # reset entries as v1's vmapped AutoReset did, so training is the same bits as before.
    observation = "+".join(sorted(stored))
    benv = BatchEnv(env, observation) if batch_env else _VmappedEnv(env, observation)
    pool_set = _pool_set if batch_env else benv.pool_set
    network = q_network(config, env.num_actions)
    b, n = config.num_envs, env.num_agents
    epsilon = epsilon_schedule(config)
    optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.lr))

    def act(key, params, obs: Observation, env_steps):
        key_explore, key_random = jax.random.split(key)
        q = action_scores(network, apply_q(network, params, obs), obs)  # (B, n, A)
        if config.mask_actions:
            q = masked_q(q, obs.action_mask)
        greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
        random = masked_uniform(key_random, obs.action_mask)  # (B, n)
        explore = jax.random.bernoulli(key_explore, epsilon(env_steps * b), (b, n))
        return jnp.where(explore, random, greedy)

    def env_step(runner: RunnerState, _) -> tuple[RunnerState, StepStats]:
        key, key_act, key_env = jax.random.split(runner.key, 3)
        actions = act(key_act, runner.params, runner.obs, runner.env_steps)
        obs, env_state, reward, terminated, truncated, info = benv.step(
            jax.random.split(key_env, b), runner.env_state, actions, params_env, runner.pool
        )
        discount = config.gamma * (1.0 - terminated.astype(jnp.float32))  # (B,)
        final_obs = info["final_observation"]  # the true next state, also where it ended
        shaped = reward
        if config.shaping > 0:  # potential-based: gamma * Phi(s') - Phi(s), Phi = -c * distance
            phi = (
                -config.shaping
                * runner.obs.features[..., constants.FRONTIER_DISTANCE]
                * (env.height + env.width)
            )
            phi_next = (
                -config.shaping
                * final_obs.features[..., constants.FRONTIER_DISTANCE]
                * (env.height + env.width)
            )
            shaped = reward + discount[:, None] * phi_next - phi
        transitions = Transition(
            obs=runner.obs,
            action=actions,
            reward=shaped,
            discount=jnp.broadcast_to(discount[:, None], (b, n)),
            next_obs=final_obs,
        )
        flat = jax.tree.map(lambda x: x.reshape((b * n, *x.shape[2:])), transitions)
        done = terminated | truncated
        episode_return = runner.episode_return + jnp.sum(reward, axis=1)
        stats = StepStats(
            episodes=jnp.sum(done),
            coverage_sum=jnp.sum(jnp.where(done, info["coverage"], 0.0)),
            return_sum=jnp.sum(jnp.where(done, episode_return, 0.0)),
        )
        runner = runner.replace(
            buffer=buffer.add(runner.buffer, flat),
            env_state=env_state,
            obs=obs,
            episode_return=jnp.where(done, 0.0, episode_return),
            key=key,
            env_steps=runner.env_steps + 1,
        )
        return runner, stats

    def refresh_pool(runner: RunnerState) -> RunnerState:
        # ``train_every`` slots get fresh maps once per iteration, so training keeps seeing new
        # maps. Done outside the env-step scan: reading and writing the pool in one scan body made
        # XLA copy the whole pool on every env step.
        key, key_pool = jax.random.split(runner.key)
        m = config.train_every
        obs, state = jax.vmap(env.reset, in_axes=(0, None, None))(
            jax.random.split(key_pool, m), params_env, waypoints
        )
        obs = obs.select(benv.observation)
        slots = (runner.env_steps + jnp.arange(m)) % config.pool_size
        pool = pool_set(runner.pool, slots, benv.to_batch(state), obs)
        return runner.replace(pool=pool, key=key)

    def loss_fn(params, target_params, batch: Transition):
        q_tm1 = apply_q(network, params, batch.obs)  # (M, A)
        q_t_online = apply_q(network, params, batch.next_obs)
        q_t_target = apply_q(network, target_params, batch.next_obs)
        # Plain DQN (``double=False``): the target network also picks the action, i.e. max_a.
        q_t_select = q_t_online if config.double else q_t_target
        q_t_select = action_scores(network, q_t_select, batch.next_obs)  # the policy's choice
        mask_t = batch.next_obs.action_mask if config.mask_actions else None
        losses, _ = jax.vmap(
            double_q_loss, in_axes=(0, 0, 0, 0, 0, 0, 0 if mask_t is not None else None, None)
        )(
            q_tm1,
            batch.action,
            batch.reward,
            batch.discount,
            q_t_select,
            q_t_target,
            mask_t,
            config.huber_delta,
        )
        q_taken = jnp.take_along_axis(q_tm1, batch.action[:, None], axis=1)
        return jnp.mean(losses), jnp.mean(q_taken)

    def update(runner: RunnerState, _) -> tuple[RunnerState, UpdateStats]:
        key, key_sample = jax.random.split(runner.key)
        batch = buffer.sample(runner.buffer, key_sample, config.batch_size)
        (loss, q_mean), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            runner.params, runner.target_params, batch
        )
        updates, opt_state = optimizer.update(grads, runner.opt_state, runner.params)
        params = optax.apply_updates(runner.params, updates)
        count = runner.updates + 1
        if config.tau < 1.0:
            target = optax.incremental_update(params, runner.target_params, config.tau)
        else:
            target = optax.periodic_update(
                params, runner.target_params, count, config.target_update_period
            )
        stats = UpdateStats(loss=loss, q_mean=q_mean, grad_norm=optax.tree.norm(grads))
        runner = runner.replace(
            params=params, target_params=target, opt_state=opt_state, key=key, updates=count
        )
        return runner, stats

    def iteration(runner: RunnerState, _) -> tuple[RunnerState, tuple[StepStats, UpdateStats]]:
        runner, steps = jax.lax.scan(env_step, runner, None, length=config.train_every)
        runner = refresh_pool(runner)
        runner, updates = jax.lax.scan(update, runner, None, length=config.updates_per_train)
        return runner, (steps, updates)

    def chunk(runner: RunnerState) -> tuple[RunnerState, ChunkMetrics]:
        runner, (steps, updates) = jax.lax.scan(
            iteration, runner, None, length=config.chunk_iterations
        )
        episodes = jnp.sum(steps.episodes)
        per_episode = jnp.where(episodes > 0, 1.0 / jnp.maximum(episodes, 1), jnp.nan)
        finite = jnp.all(jnp.isfinite(updates.loss)) & jnp.all(jnp.isfinite(updates.grad_norm))
        metrics = ChunkMetrics(
            env_steps=runner.env_steps * b,
            episodes=episodes,
            episode_coverage=jnp.sum(steps.coverage_sum) * per_episode,
            episode_return=jnp.sum(steps.return_sum) * per_episode,
            loss=jnp.mean(updates.loss),
            q_mean=jnp.mean(updates.q_mean),
            grad_norm=jnp.mean(updates.grad_norm),
            epsilon=epsilon(runner.env_steps * b),
            finite=finite,
        )
        return runner, metrics

    def init(key: jax.Array) -> RunnerState:
        key = _raw(key)
        key, key_net, key_pool, key_env = jax.random.split(key, 4)
        pool = benv.make_pool(key_pool, params_env, config.pool_size, waypoints=waypoints)
        obs, env_state = benv.reset(jax.random.split(key_env, b), params_env, pool, b)
        one_obs = jax.tree.map(lambda x: x[0, 0], obs)
        params = network.init(key_net, jax.tree.map(lambda x: x[None], one_obs))
        example = Transition(
            obs=one_obs,
            action=jnp.int32(0),
            reward=jnp.float32(0),
            discount=jnp.float32(0),
            next_obs=one_obs,
        )
        runner = RunnerState(
            params=params,
            target_params=params,
            opt_state=optimizer.init(params),
            buffer=buffer.init(example, config.buffer_size),
            env_state=env_state,
            obs=obs,
            pool=pool,
            episode_return=jnp.zeros((b,), jnp.float32),
            key=key,
            env_steps=jnp.int32(0),
            updates=jnp.int32(0),
        )
        runner, _ = jax.lax.scan(env_step, runner, None, length=config.warmup_iterations)
        return runner

    def train(key: jax.Array) -> tuple[RunnerState, ChunkMetrics]:
        runner = init(key)
        return jax.lax.scan(lambda r, _: chunk(r), runner, None, length=config.num_chunks)

    return Trainer(
        network=network, config=config, init=init, chunk=chunk, train=train, act=act,
        env_step=env_step, refresh_pool=refresh_pool, update=update, iteration=iteration,
    )  # fmt: skip
