"""GA throughput: individuals scored per second and wall time per generation, rollout fitness.

One generation = ``jaxgen.ga.next_generation``: tournaments, crossover, mutation and repair of the
population, then rollout fitness of every individual on M maps drawn from the env's generator
(the paper family, 10x10, density 0.2), T steps each, with the waypoint follower (printed, and recorded as
``policy``). Compile time is measured separately. Generations are run by a jitted ``fori_loop``
whose trip count is traced, calibrated (``bench._common.time_steps``) so that each timed call
lasts at least ``min_time`` seconds; the median of ``repeats`` calls is reported.

The last column compares growth: how much longer a generation takes than at the smallest
population (same n), against how much larger the population is. On an accelerator the first
grows far slower than the second while the population does not yet fill the device; on a CPU
with few cores it grows about as fast (every individual's rollouts are real work).

Usage (from the repository root): ``python -m bench.ga_throughput [--quick] [--out FILE.json]``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    compile_timed,
    print_table,
    settings_from,
    si,
    time_steps,
)
from jaxgen.baselines import waypoint_follower
from jaxgen.env import GridCoverage
from jaxgen.ga import (
    EvolveCarry,
    FitnessFn,
    GAConfig,
    GAState,
    init_individual,
    make_rollout_fitness,
    next_generation,
)

POLICY = "waypoint_follower"  # the controller the rollout fitness scores waypoints with


@dataclass(frozen=True)
class Settings:
    side: int  # square grid side
    populations: tuple[int, ...]
    agents: tuple[int, ...]
    num_maps: int  # M
    num_steps: int  # T
    num_waypoints: int  # k
    repeats: int
    min_time: float  # seconds per timed call
    long_call_s: float  # a config whose timed call lasts longer is timed once


FULL = Settings(
    side=10,
    populations=(64, 256, 1024),
    agents=(1, 3, 5),
    num_maps=16,
    num_steps=100,
    num_waypoints=8,
    repeats=3,
    min_time=1.0,
    long_call_s=10.0,
)
QUICK = dataclasses.replace(
    FULL,
    populations=(8, 32),
    agents=(1,),
    num_maps=4,
    num_steps=20,
    repeats=2,
    min_time=0.2,
    long_call_s=5.0,
)


def initial_carry(key: jax.Array, config: GAConfig, side: int) -> EvolveCarry:
    """A random, unscored population (scores come with the first timed generation)."""
    key_pop, key_carry = jax.random.split(key)
    keys = jax.random.split(key_pop, config.population_size)
    free = jnp.ones((side, side), bool)
    population = jax.vmap(init_individual, in_axes=(0, None, None))(
        keys, free, config.num_waypoints
    )
    state = GAState(
        population=population,
        fitness=jnp.zeros((config.population_size,), jnp.float32),
        best=population[0],
        best_fitness=jnp.float32(-jnp.inf),
        generation=jnp.int32(0),
    )
    return EvolveCarry(key=key_carry, state=state)


def make_loop(fitness: FitnessFn, config: GAConfig, side: int):
    """``(carry, num_generations) -> carry``: generations in a ``fori_loop`` (traced trip count)."""
    free = jnp.ones((side, side), bool)

    def loop(carry: EvolveCarry, num_generations: jax.Array) -> EvolveCarry:
        def body(_: jax.Array, carry: EvolveCarry) -> EvolveCarry:
            key, key_gen = jax.random.split(carry.key)
            state = next_generation(key_gen, carry.state, fitness, config, free)
            return EvolveCarry(key=key, state=state)

        return jax.lax.fori_loop(0, num_generations, body, carry)

    return loop


def measure(settings: Settings, population: int, num_agents: int) -> dict[str, Any]:
    s = settings
    env = GridCoverage(
        s.side, s.side, num_agents, num_waypoints=s.num_waypoints, max_steps=s.num_steps
    )
    config = GAConfig(
        population_size=population,
        num_waypoints=s.num_waypoints,
        num_maps=s.num_maps,
        rollout_steps=s.num_steps,
    )
    fitness = make_rollout_fitness(
        env, waypoint_follower, None, s.num_maps, s.num_steps, config.alpha, config.beta
    )
    carry = initial_carry(jax.random.key(population * 10 + num_agents), config, s.side)
    compiled, compile_s = compile_timed(make_loop(fitness, config, s.side), carry, jnp.int32(1))
    timing, carry = time_steps(
        compiled, carry, repeats=s.repeats, min_time=s.min_time, long_call_s=s.long_call_s
    )
    generation_s = timing.median_s / timing.steps_per_call
    best = float(carry.state.best_fitness)  # consume the result
    episodes = population * s.num_maps
    return {
        "population": population,
        "num_agents": num_agents,
        "num_maps": s.num_maps,
        "num_steps": s.num_steps,
        "num_waypoints": s.num_waypoints,
        "generations_per_call": timing.steps_per_call,
        "repeats": len(timing.times),
        "repeat_s": list(timing.times),
        "compile_s": compile_s,
        "generation_s": generation_s,
        "individuals_per_s": population / generation_s,
        "episodes_per_s": episodes / generation_s,
        "agent_steps_per_s": episodes * s.num_steps * num_agents / generation_s,
        "best_fitness": best if math.isfinite(best) else None,
    }


def add_growth(rows: list[dict[str, Any]]) -> None:
    """Per n: time per generation and population, relative to the smallest population."""
    for n in {r["num_agents"] for r in rows}:
        same = sorted((r for r in rows if r["num_agents"] == n), key=lambda r: r["population"])
        base = same[0]
        for r in same:
            r["population_growth"] = r["population"] / base["population"]
            r["time_growth"] = r["generation_s"] / base["generation_s"]


def print_rows(run: BenchRun, rows: list[dict[str, Any]]) -> None:
    print_table(
        run.console,
        "GA generation time (median; growth vs the smallest P)",
        ("n", "P", "s/gen", "indiv/s", "agent-steps/s", "compile s", "time x / P x"),
        (
            (
                r["num_agents"],
                r["population"],
                f"{r['generation_s']:.4g}",
                si(r["individuals_per_s"]),
                si(r["agent_steps_per_s"]),
                f"{r['compile_s']:.1f}",
                f"{r['time_growth']:.2f} / {r['population_growth']:.0f}",
            )
            for r in rows
        ),
        numeric=("n", "P", "s/gen", "indiv/s", "agent-steps/s", "compile s"),
    )


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "ga_throughput", quick="populations 8/32, n=1, M=4, T=20")
    parser.add_argument(
        "--agents", type=at_least(1), nargs="+", help="agent counts (default: mode's)"
    )
    parser.add_argument(
        "--populations", type=at_least(2), nargs="+", help="populations (default: mode's)"
    )
    args = parser.parse_args(argv)
    settings = settings_from(args, QUICK, FULL, ("agents", "populations"))
    run = BenchRun("ga_throughput", args.quick)
    run.console.print(
        f"GA throughput ({run.mode}): rollout fitness with"
        f" [bold]{POLICY}[/bold], {settings.side}x{settings.side}, M={settings.num_maps},"
        f" T={settings.num_steps}, k={settings.num_waypoints}, backend {jax.default_backend()}"
    )
    configs = [(n, p) for n in settings.agents for p in settings.populations]
    rows = [measure(settings, p, n) for n, p in run.track(configs, lambda c: f"n={c[0]} P={c[1]}")]
    add_growth(rows)
    print_rows(run, rows)
    run.finish(args.out, {"policy": POLICY, "rows": rows}, settings=settings)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
