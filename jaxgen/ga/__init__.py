"""Stage 1 of DeepGen: a genetic algorithm that places k waypoints for the coverage team.

An individual is a waypoint plan ``int32[k, 2]``; the GA maximises
``f = alpha * coverage - beta * overlap`` (evosax minimises; jaxgen does not). Typical use::

    config = GAConfig(num_waypoints=env.num_waypoints, fitness="rollout")
    fitness_fn = make_fitness(config, env=env)
    result = evolve(key, fitness_fn, config)  # result.best: W*, result.history: Figure 5 data
"""

from jaxgen.ga.config import FITNESS_KINDS, GAConfig
from jaxgen.ga.evolve import (
    EvolveCarry,
    GAHistory,
    GAResult,
    GAState,
    ask,
    diversity,
    evolve,
    init,
    next_generation,
    resolve_free_mask,
    tell,
)
from jaxgen.ga.fitness import (
    FitnessFn,
    default_policy_factory,
    disc_counts,
    geometric_terms,
    make_fitness,
    make_geometric_fitness,
    make_rollout_fitness,
    sharded_fitness,
)
from jaxgen.ga.operators import crossover, init_individual, mutate, repair, tournament_select

__all__ = [
    "FITNESS_KINDS",
    "EvolveCarry",
    "FitnessFn",
    "GAConfig",
    "GAHistory",
    "GAResult",
    "GAState",
    "ask",
    "crossover",
    "default_policy_factory",
    "disc_counts",
    "diversity",
    "evolve",
    "geometric_terms",
    "init",
    "init_individual",
    "make_fitness",
    "sharded_fitness",
    "make_geometric_fitness",
    "make_rollout_fitness",
    "mutate",
    "next_generation",
    "repair",
    "resolve_free_mask",
    "tell",
    "tournament_select",
]
