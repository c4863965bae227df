"""Run in a subprocess with forced host devices: sharded results vs one-device results (JSON)."""

import json
import sys

import jax
import numpy as np

from jaxgen.distributed import make_mesh, shard_leading
from jaxgen.dqn import DQNConfig, run_training
from jaxgen.env import GridCoverage
from jaxgen.evaluate import family_generator, make_map_set, train_key
from jaxgen.ga import GAConfig, evolve, make_fitness, sharded_fitness

devices = jax.device_count()
mesh = make_mesh()
out = {"devices": devices}

# 1. env batch: 8 envs x 10 steps of random moves
env = GridCoverage(6, 7, 2)
params = env.default_params
keys = jax.random.split(jax.random.key(0), 8)


@jax.jit
def rollout(keys):
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

    def body(states, t):
        k = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
        actions = jax.vmap(lambda k: jax.random.randint(k, (2,), 0, 4))(k)
        obs, states, reward, *_ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            k, states, actions, params
        )
        return states, (reward, obs.features)

    return jax.lax.scan(body, states, np.arange(10))


single = jax.device_get(rollout(keys))
sharded_keys = shard_leading(keys, mesh)
sharded_out = rollout(sharded_keys)
out["env_sharded_devices"] = len(sharded_out[0].positions.sharding.device_set)
sharded = jax.device_get(sharded_out)
out["env_equal"] = all(
    np.array_equal(a, b)
    for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(sharded), strict=True)
)

# 1b. a sharded state batch (no waypoints: zero-size leaves) fed back into an AOT-compiled step
_, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
states = shard_leading(states, mesh)
actions = np.zeros((8, 2), np.int32)
step = jax.jit(
    lambda s: jax.vmap(env.step_core, in_axes=(0, 0, 0, None))(keys, s, actions, params)[0]
)
compiled = step.lower(states).compile()
again = compiled(compiled(states))  # raises if the output shardings differ from the inputs'
out["aot_roundtrip_devices"] = len(again.positions.sharding.device_set)

# 2. GA population scored across devices
ga_env = GridCoverage(6, 7, 2, num_waypoints=3)
maps = make_map_set(train_key(1), family_generator("random", 6, 7), params, 2)
config = GAConfig(population_size=8, num_waypoints=3, generations=2, num_maps=2, rollout_steps=15)
fitness = make_fitness(config, env=ga_env, maps=maps, params=params)
plain = jax.device_get(evolve(jax.random.key(2), fitness, config))
split = jax.device_get(evolve(jax.random.key(2), sharded_fitness(fitness, mesh), config))
out["ga_best_equal"] = bool(np.array_equal(plain.best, split.best))
out["ga_scores_equal"] = bool(np.array_equal(plain.state.fitness, split.state.fitness))
out["ga_mean_max_abs_diff"] = float(np.max(np.abs(plain.history.mean - split.history.mean)))

# 3. training: 4 seeds split across the devices
cfg = DQNConfig(
    num_envs=8, total_env_steps=8 * 25 * 2 * 2 + 400, chunk_iterations=25, buffer_size=2000,
    batch_size=32, learning_starts=400, epsilon_decay_steps=1000, target_update_period=20,
    pool_size=8, hidden=(32,),
)  # fmt: skip
seeds = tuple(range(4))
a = run_training(env, cfg, seeds, progress=False)
b = run_training(env, cfg, seeds, progress=False, mesh=make_mesh(min(devices, len(seeds))))
out["train_devices"] = len(jax.tree.leaves(b.params)[0].sharding.device_set)
diffs = [
    float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True)
]
out["train_max_abs_diff"] = max(diffs)
out["train_equal"] = max(diffs) == 0.0
json.dump(out, sys.stdout)
