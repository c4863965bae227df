"""IPPO on jaxgen's JaxMARL adapter, written the way JaxMARL's ``baselines/IPPO`` scripts are
(``ippo_ff_*.py``: one actor-critic with parameters shared by all agents, PPO with GAE, the whole
training one jitted ``lax.scan``, JaxMARL's ``LogWrapper``), then evaluated on the validation maps
beside random walk and the greedy frontier planner.

The env is ``JaxMARLCoverage("Coverage-Paper-v0", num_agents=3, observation="hints")``: 10x10,
density 0.2, private knowledge, T = 100, each agent's 13 shortest-path features. Invalid moves
are masked with ``get_avail_actions``. Coverage is measured with jaxgen's evaluation harness
(coverage@T = 100, greedy actions, the first N validation maps; the policy acts on each agent's own
observation only), so the three rows are comparable. No hyperparameter here was tuned on the
held-out set; the defaults are those of JaxMARL's MPE IPPO config except the budget.

    python -m studies.ippo_jaxmarl            # 3M agent-env steps, 200 validation maps
    python -m studies.ippo_jaxmarl --quick    # 300k steps, 50 maps

(from the repository root; needs ``pip install -e '.[jax]'``; writes ``--out`` JSON, default
studies/results/ippo_jaxmarl.json).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.linen.initializers import constant, orthogonal
from flax.training.train_state import TrainState
from jaxmarl.wrappers.baselines import LogWrapper

from jaxgen.adapters._core import flatten_observation
from jaxgen.adapters.jaxmarl_env import JaxMARLCoverage
from jaxgen.baselines import greedy_frontier, random_walk
from jaxgen.evaluate import evaluate_policy
from jaxgen.experiments import MapFamily
from jaxgen.keys import eval_key
from jaxgen.policy import Policy
from studies._common import BenchRun, at_least, print_table, settings_from, study_parser


@dataclasses.dataclass(frozen=True)
class Settings:
    num_agents: int = 3
    observation: str = "hints"
    total_timesteps: int = 1_000_000  # env steps (each moves all n agents)
    num_envs: int = 64
    num_steps: int = 128
    update_epochs: int = 4
    num_minibatches: int = 4
    lr: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    seeds: tuple[int, ...] = (0, 1, 2)
    num_maps: int = 200


QUICK = Settings(total_timesteps=100_000, seeds=(0,), num_maps=50)
FULL = Settings()


class ActorCritic(nn.Module):
    """JaxMARL's feed-forward IPPO actor-critic (two tanh layers of 64 for each head)."""

    action_dim: int

    @nn.compact
    def __call__(self, x, avail):
        a = nn.tanh(nn.Dense(64, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(x))
        a = nn.tanh(nn.Dense(64, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(a))
        logits = nn.Dense(self.action_dim, kernel_init=orthogonal(0.01), bias_init=constant(0.0))(a)
        logits = jnp.where(avail, logits, -1e9)  # moves known to be blocked are never taken
        c = nn.tanh(nn.Dense(64, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(x))
        c = nn.tanh(nn.Dense(64, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(c))
        value = nn.Dense(1, kernel_init=orthogonal(1.0), bias_init=constant(0.0))(c)
        return logits, jnp.squeeze(value, axis=-1)


class Transition(NamedTuple):
    done: jax.Array
    action: jax.Array
    value: jax.Array
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array
    avail: jax.Array
    info: Any


def batchify(x: dict, agents: list[str], num_actors: int) -> jax.Array:
    x = jnp.stack([x[a] for a in agents])
    return x.reshape((num_actors, -1))


def unbatchify(x: jax.Array, agents: list[str], num_envs: int) -> dict:
    x = x.reshape((len(agents), num_envs, -1))
    return {a: x[i] for i, a in enumerate(agents)}


def make_env(settings: Settings, pool_seed: int = 0) -> JaxMARLCoverage:
    return JaxMARLCoverage("Coverage-Paper-v0", num_agents=settings.num_agents,
                           observation=settings.observation, pool_seed=pool_seed)  # fmt: skip


def make_train(settings: Settings, env: JaxMARLCoverage):
    """JaxMARL's ``make_train``: returns ``train(rng) -> {"runner_state", "metrics"}``."""
    num_actors = env.num_agents * settings.num_envs
    num_updates = settings.total_timesteps // settings.num_steps // settings.num_envs
    minibatch_size = num_actors * settings.num_steps // settings.num_minibatches
    log_env = LogWrapper(env)
    network = ActorCritic(env.action_space(env.agents[0]).n)
    obs_dim = env.observation_space(env.agents[0]).shape[0]

    def linear_schedule(count):
        frac = 1.0 - (count // (settings.num_minibatches * settings.update_epochs)) / num_updates
        return settings.lr * frac

    def train(rng):
        rng, init_rng = jax.random.split(rng)
        params = network.init(init_rng, jnp.zeros((obs_dim,)), jnp.ones((4,), bool))
        lr = linear_schedule if settings.anneal_lr else settings.lr
        tx = optax.chain(optax.clip_by_global_norm(settings.max_grad_norm),
                         optax.adam(lr, eps=1e-5))  # fmt: skip
        train_state = TrainState.create(apply_fn=network.apply, params=params, tx=tx)
        rng, reset_rng = jax.random.split(rng)
        obsv, env_state = jax.vmap(log_env.reset)(jax.random.split(reset_rng, settings.num_envs))

        def _update_step(runner_state, unused):
            def _env_step(runner_state, unused):
                train_state, env_state, last_obs, rng = runner_state
                avail = jax.vmap(env.get_avail_actions)(env_state.env_state)
                avail_batch = batchify(avail, env.agents, num_actors)
                obs_batch = batchify(last_obs, env.agents, num_actors)
                logits, value = network.apply(train_state.params, obs_batch, avail_batch)
                rng, _rng = jax.random.split(rng)
                action = jax.random.categorical(_rng, logits)
                log_prob = jnp.take_along_axis(
                    jax.nn.log_softmax(logits), action[:, None], axis=-1
                )[:, 0]
                env_act = {k: v.squeeze(-1) for k, v in
                           unbatchify(action, env.agents, settings.num_envs).items()}  # fmt: skip
                rng, _rng = jax.random.split(rng)
                obsv, env_state, reward, done, info = jax.vmap(log_env.step)(
                    jax.random.split(_rng, settings.num_envs), env_state, env_act
                )
                info = jax.tree.map(lambda x: x.reshape((num_actors,)), info)
                transition = Transition(
                    batchify(done, env.agents, num_actors).squeeze(),
                    action, value, batchify(reward, env.agents, num_actors).squeeze(),
                    log_prob, obs_batch, avail_batch, info,
                )  # fmt: skip
                return (train_state, env_state, obsv, rng), transition

            runner_state, traj_batch = jax.lax.scan(
                _env_step, runner_state, None, settings.num_steps
            )
            train_state, env_state, last_obs, rng = runner_state
            last_obs_batch = batchify(last_obs, env.agents, num_actors)
            last_avail = batchify(jax.vmap(env.get_avail_actions)(env_state.env_state),
                                  env.agents, num_actors)  # fmt: skip
            _, last_val = network.apply(train_state.params, last_obs_batch, last_avail)

            def _calculate_gae(traj_batch, last_val):
                def _get_advantages(gae_and_next_value, transition):
                    gae, next_value = gae_and_next_value
                    done, value, reward = transition.done, transition.value, transition.reward
                    delta = reward + settings.gamma * next_value * (1 - done) - value
                    gae = delta + settings.gamma * settings.gae_lambda * (1 - done) * gae
                    return (gae, value), gae

                _, advantages = jax.lax.scan(
                    _get_advantages, (jnp.zeros_like(last_val), last_val), traj_batch,
                    reverse=True, unroll=16,
                )  # fmt: skip
                return advantages, advantages + traj_batch.value

            advantages, targets = _calculate_gae(traj_batch, last_val)

            def _update_epoch(update_state, unused):
                def _update_minibatch(train_state, batch_info):
                    traj_batch, advantages, targets = batch_info

                    def _loss_fn(params, traj_batch, gae, targets):
                        logits, value = network.apply(params, traj_batch.obs, traj_batch.avail)
                        log_prob = jnp.take_along_axis(
                            jax.nn.log_softmax(logits), traj_batch.action[:, None], axis=-1
                        )[:, 0]
                        value_pred_clipped = traj_batch.value + (value - traj_batch.value).clip(
                            -settings.clip_eps, settings.clip_eps
                        )
                        value_losses = jnp.square(value - targets)
                        value_losses_clipped = jnp.square(value_pred_clipped - targets)
                        value_loss = 0.5 * jnp.maximum(value_losses, value_losses_clipped).mean()
                        ratio = jnp.exp(log_prob - traj_batch.log_prob)
                        gae = (gae - gae.mean()) / (gae.std() + 1e-8)
                        loss_actor1 = ratio * gae
                        loss_actor2 = jnp.clip(ratio, 1.0 - settings.clip_eps,
                                               1.0 + settings.clip_eps) * gae  # fmt: skip
                        loss_actor = -jnp.minimum(loss_actor1, loss_actor2).mean()
                        probs = jax.nn.softmax(logits)
                        entropy = -jnp.sum(probs * jax.nn.log_softmax(logits), axis=-1).mean()
                        total_loss = (loss_actor + settings.vf_coef * value_loss
                                      - settings.ent_coef * entropy)  # fmt: skip
                        return total_loss, (value_loss, loss_actor, entropy)

                    grad_fn = jax.value_and_grad(_loss_fn, has_aux=True)
                    total_loss, grads = grad_fn(train_state.params, traj_batch, advantages, targets)
                    train_state = train_state.apply_gradients(grads=grads)
                    return train_state, total_loss

                train_state, traj_batch, advantages, targets, rng = update_state
                rng, _rng = jax.random.split(rng)
                batch_size = minibatch_size * settings.num_minibatches
                permutation = jax.random.permutation(_rng, batch_size)
                batch = (traj_batch, advantages, targets)
                batch = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), batch)
                shuffled = jax.tree.map(lambda x: jnp.take(x, permutation, axis=0), batch)
                minibatches = jax.tree.map(
                    lambda x: jnp.reshape(x, [settings.num_minibatches, -1] + list(x.shape[1:])),
                    shuffled,
                )
                train_state, total_loss = jax.lax.scan(_update_minibatch, train_state, minibatches)
                return (train_state, traj_batch, advantages, targets, rng), total_loss

            update_state = (train_state, traj_batch, advantages, targets, rng)
            update_state, loss_info = jax.lax.scan(
                _update_epoch, update_state, None, settings.update_epochs
            )
            train_state, rng = update_state[0], update_state[-1]
            info = traj_batch.info
            done_eps = info["returned_episode"]
            metric = {
                # mean return and final coverage of the episodes that ended in this update
                "returned_episode_returns": jnp.sum(info["returned_episode_returns"] * done_eps)
                / jnp.maximum(jnp.sum(done_eps), 1),
                "loss": loss_info[0].mean(),
            }
            return (train_state, env_state, last_obs, rng), metric

        rng, _rng = jax.random.split(rng)
        runner_state = (train_state, env_state, obsv, _rng)
        runner_state, metric = jax.lax.scan(_update_step, runner_state, None, num_updates)
        return {"runner_state": runner_state, "metrics": metric}

    return train


def ippo_policy(params, settings: Settings, num_actions: int = 4, greedy: bool = False) -> Policy:
    """The trained actor as a jaxgen ``Policy``: a move sampled from its distribution over the
    allowed moves (as PPO acts in training), or the most likely one (``greedy``). Each agent reads
    its own observation only."""
    network = ActorCritic(num_actions)

    def init(key, knowledge):
        return ()

    def act(key, knowledge, obs, state):
        x = flatten_observation(obs, settings.observation)  # (n, d)
        logits, _ = network.apply(params, x, obs.action_mask)
        if greedy:
            return jnp.argmax(logits, axis=-1).astype(jnp.int32), state
        return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32), state

    return Policy("ippo_greedy" if greedy else "ippo", init, act)


def main(argv: list[str] | None = None) -> None:
    parser = study_parser(__doc__, "ippo_jaxmarl", quick="100k env steps, 1 seed, 50 maps")
    parser.add_argument(
        "--total-timesteps",
        dest="total_timesteps",
        type=int,
        default=None,
        help="env steps per seed (default: 1M; --quick: 100k)",
    )
    parser.add_argument("--lr", type=float, default=None, help="Adam learning rate")
    parser.add_argument(
        "--agents", dest="num_agents", type=at_least(1), default=None, help="n (default: 3)"
    )
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("total_timesteps", "lr", "num_agents"))
    run = BenchRun("ippo_jaxmarl", args.quick)
    env = make_env(settings)
    # One compiled run per seed, called once per seed. (Vmapping the 1M-step run over 3 seeds
    # hung in XLA:CPU on this machine with every thread in a futex wait, reproducibly; 3 seeds
    # x 32k steps and 1 seed x 1M ran. Seeds run one after another instead.)
    train = jax.jit(make_train(settings, env))
    run.console.print(f"IPPO on {env!r}: {len(settings.seeds)} seeds x"
                      f" {settings.total_timesteps:,} env steps, one after another")  # fmt: skip
    start = time.perf_counter()
    outs = []
    for seed in run.track(settings.seeds, lambda s: f"IPPO seed {s}"):
        outs.append(jax.block_until_ready(train(jax.random.key(seed))))
    train_s = time.perf_counter() - start
    out = jax.tree.map(lambda *xs: jnp.stack(xs), *outs)
    returns = np.asarray(out["metrics"]["returned_episode_returns"])  # (seeds, updates)
    all_params = out["runner_state"][0].params

    family = MapFamily()
    maps, meta, sha = family.validation(settings.num_maps)
    rows = []
    for i, seed in enumerate(settings.seeds):
        params = jax.tree.map(lambda x, i=i: x[i], all_params)
        for greedy in (False, True):
            policy = ippo_policy(params, settings, greedy=greedy)
            result = evaluate_policy(env.core, policy, maps, family.params,
                                     eval_key(0, settings.num_agents), budgets=("T100",),
                                     map_set_sha256=sha, seed=seed)  # fmt: skip
            rows.append({"method": policy.name, "seed": seed,
                         "coverage_T100": float(result.summary["T100"].coverage_mean)})  # fmt: skip
    for name, policy in (("random_walk", random_walk()), ("greedy", greedy_frontier(env.core))):
        result = evaluate_policy(env.core, policy, maps, family.params, eval_key(0, settings.num_agents),
                                 budgets=("T100",), map_set_sha256=sha)  # fmt: skip
        rows.append({"method": name, "seed": None,
                     "coverage_T100": float(result.summary["T100"].coverage_mean)})  # fmt: skip
    ippo = [r["coverage_T100"] for r in rows if r["method"] == "ippo"]
    table = [[r["method"], "-" if r["seed"] is None else r["seed"], f"{r['coverage_T100']:.1f}"]
             for r in rows]  # fmt: skip
    print_table(run.console, f"coverage@T=100 on {settings.num_maps} validation maps, n="
                f"{settings.num_agents} (IPPO trained {train_s:.0f} s incl. compile)",
                ["method", "seed", "coverage %"], table)  # fmt: skip
    run.finish(args.out, {
        "rows": rows, "ippo_mean": float(np.mean(ippo)), "train_s_incl_compile": train_s,
        "env_steps_per_s": len(settings.seeds) * settings.total_timesteps / train_s,
        "learning_curve_returns": returns.tolist(), "validation_set": meta,
        "validation_sha256": sha, "env": repr(env),
    }, settings=settings, packages=("jaxmarl", "jax"))  # fmt: skip


if __name__ == "__main__":
    main()
