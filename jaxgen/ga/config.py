"""Hyper-parameters of the genetic algorithm (Stage 1 of DeepGen), validated at construction."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

FITNESS_KINDS = ("geometric", "rollout")


def _check_int(name: str, value: Any, low: int, high: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def _check_float(name: str, value: Any, low: float, high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < low or (high is not None and value > high):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class GAConfig:
    """Settings of one GA run. Frozen and hashable, so it can be a static argument of ``jax.jit``.

    Every field sets either a shape or a Python-level branch of the compiled program, so a new
    config means a new compilation; vmap over keys, not over configs.

    The GA maximises ``f = alpha * Wc - beta * Wo`` (Wc: coverage, Wo: overlap; see
    ``jaxgen.ga.fitness``). evosax minimises; jaxgen does not.

    Attributes:
      population_size: P >= 2. Default 64: enough diversity for k ~ 8 waypoints on 10x10 grids,
        and a power of two that fills vector lanes.
      num_waypoints: k >= 1 waypoints per individual. ``evolve`` also checks k <= H * W and
        k <= the free cells of a given free mask. Default 8: about one waypoint per 12 cells of
        the paper's 10x10 maps, i.e. one per 3x3 sensing footprint that does not overlap another.
      generations: G >= 1 generations bred after the initial population. Default 50: the
        fitness curves of the paper's Figure 5 flatten well before.
      mutation_rate: mu in [0, 1], probability that each waypoint of a child is mutated.
        Default 0.2: on average 1.6 of 8 waypoints move, exploration without losing the parent.
      crossover_rate: in [0, 1], probability that each waypoint of a child comes from the second
        parent (uniform crossover, as evosax's SimpleGA). Default 0.5: unbiased mixing.
      tournament_size: in [1, P], contestants per tournament (1 = uniform parent choice).
        Default 3: mild selection pressure.
      elite: in [0, P - 1], best individuals copied unchanged into the next generation. Default 2:
        keeps the best found without crowding the population.
      mutation_radius: >= 1, a local mutation moves a waypoint by at most this many cells along
        each axis (Chebyshev step). Default 2: beyond the 3x3 sensing footprint of the default view.
      resample_prob: in [0, 1], share of mutations that move the waypoint to a uniformly random
        free cell instead of a local step; lets a waypoint escape a crowded region. Default 0.1.
      alpha: >= 0, weight of coverage Wc in the fitness. Default 1.0.
      beta: >= 0, weight of overlap Wo in the fitness. Default 0.5: overlap matters less than
        coverage, but breaks ties between equally covering plans towards less wasted effort.
      fitness: ``"geometric"`` (discs around waypoints, needs no map) or ``"rollout"`` (roll the
        waypoint follower through the env on sampled maps; measures what the protocol measures).
        Default ``"rollout"``.
      coverage_radius: r >= 0, Chebyshev radius of each waypoint's disc in geometric fitness.
        Default 1: the env's default view radius (3x3 sensing).
      num_maps: M >= 1, maps per generation in rollout fitness. Default 16: the standard error of
        mean coverage is small enough to rank individuals, and M vmaps cheaply.
      rollout_steps: T >= 1, steps per rollout. Default 100: the paper protocol's budget.
    """

    population_size: int = 64
    num_waypoints: int = 8
    generations: int = 50
    mutation_rate: float = 0.2
    crossover_rate: float = 0.5
    tournament_size: int = 3
    elite: int = 2
    mutation_radius: int = 2
    resample_prob: float = 0.1
    alpha: float = 1.0
    beta: float = 0.5
    fitness: str = "rollout"
    coverage_radius: int = 1
    num_maps: int = 16
    rollout_steps: int = 100

    def __post_init__(self) -> None:
        _check_int("population_size", self.population_size, 2)
        _check_int("num_waypoints", self.num_waypoints, 1)
        _check_int("generations", self.generations, 1)
        _check_int("tournament_size", self.tournament_size, 1, self.population_size)
        _check_int("elite", self.elite, 0, self.population_size - 1)
        _check_int("mutation_radius", self.mutation_radius, 1)
        _check_int("coverage_radius", self.coverage_radius, 0)
        _check_int("num_maps", self.num_maps, 1)
        _check_int("rollout_steps", self.rollout_steps, 1)
        if self.fitness not in FITNESS_KINDS:
            raise ValueError(f"fitness must be one of {FITNESS_KINDS}, got {self.fitness!r}")
        # Store floats as Python floats so that equal configs hash equally (1 == 1.0 anyway).
        for name, high in (
            ("mutation_rate", 1.0),
            ("crossover_rate", 1.0),
            ("resample_prob", 1.0),
            ("alpha", None),
            ("beta", None),
        ):
            object.__setattr__(self, name, _check_float(name, getattr(self, name), 0.0, high))
        for name in ("population_size", "num_waypoints", "generations", "tournament_size", "elite"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("mutation_radius", "coverage_radius", "num_maps", "rollout_steps"):
            object.__setattr__(self, name, int(getattr(self, name)))

    def replace(self, **changes: Any) -> GAConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
