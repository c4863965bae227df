"""DeepGen's Algorithm 1: GA waypoints (Stage 1), then a Double DQN trained with them (Stage 2).

``make_hybrid`` returns the whole algorithm as one pure function of two keys; it is jittable and
vmappable over seeds (``jax.vmap(hybrid)(ga_keys, train_keys)`` trains S seeds in one compiled
call). ``run_hybrid`` is its host-side runner: the GA of all seeds in one vmapped call, then the
trainer in jitted chunks (progress bar, orbax checkpoints, exact resume) with each seed's own W*.
Both give the same W* and the same trained parameters for the same seeds (tested).

How the waypoints reach the agents (the same in training and evaluation, and recorded in every
results file as ``WAYPOINT_PROTOCOL``):

  * The plan W* (k cells) is handed to the team at t = 0: every agent knows all k positions from
    the start (they are the plan, not a sensing result) and learns that a waypoint was reached
    only by sensing it (within its view radius) or by reaching it; a waypoint that lies on an
    obstacle is dropped once an agent senses the obstacle.
  * The network sees them through what its observation reads (``DQNConfig.observation``):
    ``grid`` (the paper's state) marks every known unreached waypoint in channel ``waypoint``
    of the knowledge map; ``window`` does the same inside the 9x9 window; ``hints`` gives the
    moves on a shortest known path to the nearest one and its distance. DDQN-only agents run
    in an env with no waypoints, where these are empty / 0.
  * Reward: ``waypoint_reward`` (alpha) per waypoint newly reached plus ``coverage_reward`` (beta)
    per new cell covered, minus the env's documented penalties (step cost, blocked move,
    revisit).
  * Unseen maps: the map is unknown when the plan is made, so the plan is made for the map
    distribution. The GA scores plans by rollouts of the waypoint follower on M fixed training
    maps (never in the held-out set); the ONE W* of a seed is then placed on every training
    episode of that seed and on every held-out map, exactly as GA-only uses it. Nothing is
    re-planned per map.

Keys: seed s of agent count n uses ``jaxgen.keys.ga_key(s, n)`` for Stage 1 (the same key as
GA-only's search of that seed, so GA-only and GA+DDQN share Stage 1) and
``jaxgen.keys.train_key(s)`` for Stage 2 (the same key as DDQN-only of that seed);
``jaxgen.keys.hybrid_keys`` stacks both.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxgen.dqn import DQNConfig, make_train, run_training
from jaxgen.dqn.runner import TrainResult
from jaxgen.dqn.train import ChunkMetrics
from jaxgen.env import EnvParams, GridCoverage, GridMap
from jaxgen.ga import FitnessFn, GAConfig, GAHistory, evolve
from jaxgen.keys import hybrid_keys

WAYPOINT_PROTOCOL = (
    "W* (one plan per seed, from the GA on that seed's own fixed training maps) is placed on "
    "every training episode and every evaluation map; agents know all waypoint positions from "
    "t=0 and learn that one was reached by sensing it; the Q-network sees the known unreached "
    "waypoints through its observation (grid: a channel of the knowledge map; window: a channel "
    "of the 9x9 window; hints: shortest-path features to the nearest one); reward alpha per "
    "waypoint newly reached + beta per new cell, minus the env's penalties"
)


@struct.dataclass
class HybridOutput:
    """What the pure hybrid returns (leading seed axis S when vmapped).

    Attributes:
      waypoints: W*, int32[k, 2].
      ga_fitness: W*'s fitness on the GA's training maps.
      ga_history: per-generation GA statistics (Figure 5).
      params: the trained online Q-network parameters.
      metrics: per-chunk training metrics (``ChunkMetrics`` with a leading chunk axis).
    """

    waypoints: jax.Array
    ga_fitness: jax.Array
    ga_history: GAHistory
    params: Any
    metrics: ChunkMetrics


def check_hybrid(env: GridCoverage, ga_config: GAConfig, fitness_fn: FitnessFn) -> None:
    """Checks that the env, the GA config and the fitness agree on the grid and on k.

    Raises:
      ValueError: naming the mismatch.
    """
    if not isinstance(ga_config, GAConfig):
        raise ValueError(f"ga_config must be a GAConfig, got {type(ga_config).__name__}")
    if env.num_waypoints < 1:
        raise ValueError(
            "the hybrid's env needs num_waypoints >= 1 (it places W* in every episode)"
        )
    if ga_config.num_waypoints != env.num_waypoints:
        raise ValueError(
            f"ga_config.num_waypoints={ga_config.num_waypoints} differs from the env's"
            f" num_waypoints={env.num_waypoints}"
        )
    shape = (getattr(fitness_fn, "height", None), getattr(fitness_fn, "width", None))
    if shape != (env.height, env.width):
        raise ValueError(f"fitness_fn scores {shape} grids, the env is {env.height}x{env.width}")


def make_hybrid(
    env: GridCoverage,
    ga_config: GAConfig,
    dqn_config: DQNConfig,
    fitness_fn: FitnessFn,
    env_params: EnvParams | None = None,
) -> Callable[[jax.Array, jax.Array], HybridOutput]:
    """Algorithm 1 as one pure function ``hybrid(ga_key, train_key) -> HybridOutput``.

    Stage 1: ``evolve(ga_key, fitness_fn, ga_config)`` -> W*. Stage 2: the Double DQN trainer
    (``make_train(env, dqn_config, env_params, waypoints=W*)``) run for ``dqn_config.num_chunks``
    chunks from ``train_key``. W* stays a traced value, so ``jax.vmap(hybrid)`` trains each seed
    with its own plan in one compiled program.
    """
    check_hybrid(env, ga_config, fitness_fn)
    make_train(env, dqn_config, env_params)  # validates the config and the env params now

    def hybrid(key_ga: jax.Array, key_train: jax.Array) -> HybridOutput:
        ga = evolve(key_ga, fitness_fn, ga_config)
        trainer = make_train(env, dqn_config, env_params, waypoints=ga.best)
        runner, metrics = trainer.train(key_train)
        return HybridOutput(
            waypoints=ga.best,
            ga_fitness=ga.best_fitness,
            ga_history=ga.history,
            params=runner.params,
            metrics=metrics,
        )

    return hybrid


@dataclasses.dataclass(frozen=True)
class GAStage:
    """Stage 1 of S seeds (host arrays with a leading seed axis).

    Attributes:
      seeds: the seeds.
      best: W* per seed, int32[S, k, 2].
      best_fitness: float[S].
      history: GAHistory with (S, G + 1) fields.
      wall_time_s: seconds of the vmapped search, compilation included.
    """

    seeds: tuple[int, ...]
    best: np.ndarray
    best_fitness: np.ndarray
    history: GAHistory
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "seeds": list(self.seeds),
            "best": self.best.tolist(),
            "best_fitness": self.best_fitness.tolist(),
            "history_best": np.asarray(self.history.best).tolist(),
            "history_mean": np.asarray(self.history.mean).tolist(),
            "history_diversity": np.asarray(self.history.diversity).tolist(),
            "wall_time_s": self.wall_time_s,
        }


def run_ga_stage(
    fitness_fn: FitnessFn,
    ga_config: GAConfig,
    seeds: Sequence[int],
    num_agents: int,
    seed_maps: GridMap | None = None,
) -> GAStage:
    """Stage 1 for every seed in one vmapped, jitted ``evolve``.

    ``seed_maps`` (a ``GridMap`` with leading axes (S, M)): each seed scores its plans on its
    own training maps (``fitness_fn.on_maps``, a rollout fitness on fixed maps); None: every
    seed uses ``fitness_fn`` as it is.
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    keys, _ = hybrid_keys(seeds, num_agents)
    start = time.perf_counter()
    if seed_maps is None:
        search = jax.jit(jax.vmap(lambda k: evolve(k, fitness_fn, ga_config)))
        result = jax.device_get(jax.block_until_ready(search(keys)))
    else:
        if fitness_fn.on_maps is None:
            raise ValueError("seed_maps needs a rollout fitness on fixed maps (on_maps)")
        if np.shape(seed_maps.obstacles)[0] != len(seeds):
            raise ValueError(
                f"seed_maps has {np.shape(seed_maps.obstacles)[0]} seeds, expected {len(seeds)}"
            )
        search = jax.jit(jax.vmap(lambda k, m: evolve(k, fitness_fn.on_maps(m), ga_config)))
        maps = jax.tree.map(jnp.asarray, seed_maps)
        result = jax.device_get(jax.block_until_ready(search(keys, maps)))
    return GAStage(
        seeds=seeds,
        best=np.asarray(result.best, np.int32),
        best_fitness=np.asarray(result.best_fitness, np.float64),
        history=jax.tree.map(np.asarray, result.history),
        wall_time_s=time.perf_counter() - start,
    )


@dataclasses.dataclass(frozen=True)
class HybridResult:
    """What ``run_hybrid`` returns: Stage 1 of every seed and the Stage 2 training run."""

    ga: GAStage
    training: TrainResult

    @property
    def waypoints(self) -> np.ndarray:
        """W* per seed, int32[S, k, 2]."""
        return self.ga.best

    @property
    def params(self) -> Any:
        """Trained Q-network parameters, leading seed axis S."""
        return self.training.params


def run_hybrid(
    env: GridCoverage,
    ga_config: GAConfig,
    dqn_config: DQNConfig,
    fitness_fn: FitnessFn,
    seeds: Sequence[int] = (0,),
    *,
    env_params: EnvParams | None = None,
    ga_stage: GAStage | None = None,
    checkpoint_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after_chunks: int | None = None,
    mesh: Any = None,
    checkpoint_interval_s: float | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> HybridResult:
    """Algorithm 1 for S seeds on the host: one vmapped GA, then chunked vmapped training.

    Args:
      env: env with ``num_waypoints = k`` (shapes, knowledge mode).
      ga_config, dqn_config, fitness_fn, env_params: as for ``make_hybrid``.
      seeds: training seeds (see the module docstring for their keys).
      ga_stage: a Stage 1 already run for these seeds (e.g. the GA-only search, which is the same
        computation); None runs it.
      checkpoint_dir: as for ``jaxgen.dqn.run_training``, and so are ``resume``, ``progress``,
        ``stop_after_chunks``, ``mesh`` (it splits the seeds across devices),
        ``checkpoint_interval_s`` and ``should_stop`` (read first after the GA stage).

    Raises:
      ValueError: mismatched env/GA/fitness, a ``ga_stage`` of other seeds or k, bad training
        arguments.
    """
    check_hybrid(env, ga_config, fitness_fn)
    seeds = tuple(int(s) for s in seeds)
    if ga_stage is None:
        ga_stage = run_ga_stage(fitness_fn, ga_config, seeds, env.num_agents)
    elif ga_stage.seeds != seeds or ga_stage.best.shape[1:] != (env.num_waypoints, 2):
        raise ValueError(
            f"ga_stage is for seeds {ga_stage.seeds} and k={ga_stage.best.shape[1]}; this run has"
            f" seeds {seeds} and k={env.num_waypoints}"
        )
    training = run_training(
        env,
        dqn_config,
        seeds,
        env_params=env_params,
        waypoints=ga_stage.best,
        checkpoint_dir=checkpoint_dir,
        resume=resume,
        progress=progress,
        stop_after_chunks=stop_after_chunks,
        mesh=mesh,
        tag={"method": "ga_ddqn", "waypoint_protocol": WAYPOINT_PROTOCOL},
        checkpoint_interval_s=checkpoint_interval_s,
        should_stop=should_stop,
    )
    return HybridResult(ga=ga_stage, training=training)
