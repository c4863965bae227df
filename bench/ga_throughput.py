"""GA throughput: individuals scored per second and wall time per generation, rollout fitness.

One generation = ``jaxgen.ga.next_generation``: tournaments, crossover, mutation and repair of the
population, then rollout fitness of every individual on M maps drawn from the env's generator
(the paper family, 10x10, density 0.2), T steps each, with the waypoint follower (the random walk
if the follower is missing; the policy used is printed and recorded). Compile time is measured
separately. Generations are run by a jitted ``fori_loop`` whose trip count is traced, calibrated
(``bench._common.time_steps``) so that each timed call lasts at least ``--min-time`` seconds;
the median of ``--repeats`` calls is reported.

The last column compares growth: how much longer a generation takes than at the smallest
population (same n), against how much larger the population is. On an accelerator the first
grows far slower than the second while the population does not yet fill the device; on a CPU
with few cores it grows about as fast (every individual's rollouts are real work).

Usage: ``python bench/ga_throughput.py [--quick] [--out bench/results/ga_throughput.json]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from rich.console import Console

if __package__ in (None, ""):  # run as a script: make `bench` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import (  # noqa: E402
    RESULTS_DIR,
    compile_timed,
    machine_metadata,
    make_progress,
    print_table,
    si,
    time_steps,
    write_json_atomic,
)
from jaxgen.baselines import Policy, random_walk  # noqa: E402
from jaxgen.env import GridCoverage  # noqa: E402
from jaxgen.ga import (  # noqa: E402
    EvolveCarry,
    FitnessFn,
    GAConfig,
    GAState,
    init_individual,
    make_rollout_fitness,
    next_generation,
)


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
QUICK = Settings(
    side=10,
    populations=(8, 32),
    agents=(1,),
    num_maps=4,
    num_steps=20,
    num_waypoints=8,
    repeats=2,
    min_time=0.2,
    long_call_s=5.0,
)


def policy_factory() -> tuple[str, Any]:
    """The waypoint follower if it exists, else the random walk: (name, ``env -> Policy``)."""
    try:
        from jaxgen.baselines import waypoint_follower
    except ImportError:

        def walk(env: GridCoverage) -> Policy:
            del env
            return random_walk()

        return "random_walk", walk
    return "waypoint_follower", waypoint_follower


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


def measure(settings: Settings, population: int, num_agents: int, factory: Any) -> dict[str, Any]:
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
        env, factory, None, s.num_maps, s.num_steps, config.alpha, config.beta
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="populations 8/32, n=1, M=4, T=20")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "ga_throughput.json")
    parser.add_argument("--agents", type=int, nargs="+", help="agent counts (default: mode's)")
    parser.add_argument("--populations", type=int, nargs="+", help="populations (default: mode's)")
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    for field in ("agents", "populations"):
        values = getattr(args, field)
        if values is not None:
            if any(v < (2 if field == "populations" else 1) for v in values):
                print(f"ga_throughput: --{field} values out of range: {values}", file=sys.stderr)
                return 2
            settings = dataclasses.replace(settings, **{field: tuple(values)})
    console = Console()
    policy_name, factory = policy_factory()
    console.print(
        f"GA throughput ({'quick' if args.quick else 'full'}): rollout fitness with"
        f" [bold]{policy_name}[/bold], {settings.side}x{settings.side}, M={settings.num_maps},"
        f" T={settings.num_steps}, k={settings.num_waypoints}, backend {jax.default_backend()}"
    )
    configs = [(n, p) for n in settings.agents for p in settings.populations]
    rows = []
    with make_progress(console) as progress:
        task = progress.add_task("starting", total=len(configs))
        for n, p in configs:
            progress.update(task, description=f"n={n} P={p}")
            rows.append(measure(settings, p, n, factory))
            progress.advance(task)
        progress.update(task, description="done")
    add_growth(rows)
    print_table(
        console,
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
    result = {
        "benchmark": "ga_throughput",
        "mode": "quick" if args.quick else "full",
        "policy": policy_name,
        "settings": asdict(settings),
        "metadata": machine_metadata(),
        "rows": rows,
    }
    path = write_json_atomic(args.out, result)
    console.print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
