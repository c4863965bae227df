"""Writes the three notebooks' sources (run `python notebooks/make_notebooks.py`, then execute them:
`python notebooks/run_notebooks.py`, which stores their outputs in place).

Kept as code so the notebooks' cells are reviewable in diffs; the committed .ipynb files carry the
outputs of a real run.
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SIZE_CELL = """# Parameter cell: "tiny" (the test suite), "quick" (a few minutes) or "full" (the protocol).
import os

SIZE = os.environ.get("JAXGEN_NOTEBOOK_SIZE", "quick")
assert SIZE in ("tiny", "quick", "full"), SIZE
print("size:", SIZE)"""

QUICKSTART = [
    new_markdown_cell(
        "# jaxgen quickstart\n\nMake an environment, roll it out, render it, run the GA (Stage 1),"
        " train a tiny Double DQN (Stage 2) and evaluate it on held-out maps. Every call below is"
        " jitted library code; re-running a cell with the same seed gives the same numbers."
    ),
    new_code_cell(SIZE_CELL),
    new_code_cell(
        """import jax
import numpy as np
from IPython.display import Image, display

import jaxgen
from jaxgen.env import GridCoverage, render

env = GridCoverage(height=10, width=10, num_agents=3)  # paper family, private knowledge
params = env.default_params
obs, state = env.reset(jax.random.key(0), params)
print(jaxgen.__version__, env)
print("observation:", obs.grid.shape, obs.features.shape, obs.action_mask.shape)"""
    ),
    new_markdown_cell("## Roll out a baseline and render the episode"),
    new_code_cell(
        """from jaxgen.baselines import greedy_frontier, make_rollout

rollout = jax.jit(make_rollout(env, greedy_frontier(env), num_steps=60, record_states=True))
grid_map = env.map_generator(jax.random.key(1), params)
initial, final, trace = rollout(jax.random.key(2), grid_map, params, None)
print(f"greedy frontier: coverage {100 * float(trace.coverage[-1]):.1f}% after 60 steps,"
      f" {int(trace.collisions.sum())} blocked moves")
render.save_png(final, "quickstart_greedy.png")
display(Image("quickstart_greedy.png"))"""
    ),
    new_markdown_cell(
        "## Stage 1: the GA places waypoints\n\nFitness: rollouts of the waypoint follower on a"
        " few fixed training maps (the map is unknown when the plan is made)."
    ),
    new_code_cell(
        """from jaxgen.evaluate import family_generator, make_map_set, train_key
from jaxgen.experiments import run_ga_stage
from jaxgen.ga import GAConfig, make_fitness

k = 12
env_wp = GridCoverage(10, 10, 3, num_waypoints=k)
P, G = {"tiny": (4, 1), "quick": (16, 8), "full": (32, 20)}[SIZE]
ga_config = GAConfig(population_size=P, generations=G, num_maps=4, num_waypoints=k, rollout_steps=44)
train_maps = make_map_set(train_key(0), family_generator("random", 10, 10), params, 4)
fitness = make_fitness(ga_config, env=env_wp, maps=train_maps, params=params)
stage = run_ga_stage(fitness, ga_config, seeds=(0,), num_agents=3)
print("W* =", stage.best[0].tolist())
print("best fitness per generation:", np.round(stage.history.best[0], 3).tolist())"""
    ),
    new_markdown_cell("## Stage 2: train the Double DQN with W* (the hybrid), then evaluate"),
    new_code_cell(
        """import dataclasses

from jaxgen.dqn import DQNConfig, q_network, q_policy
from jaxgen.experiments import run_hybrid

steps = {"tiny": 20_000, "quick": 400_000, "full": 1_500_000}[SIZE]
dqn = DQNConfig(num_envs=64, chunk_iterations=100, learning_starts=5_000,
                epsilon_decay_steps=max(steps // 3, 1_000), pool_size=256)
dqn = dataclasses.replace(dqn, total_env_steps=max(steps, dqn.warmup_env_steps + dqn.chunk_env_steps))
hybrid = run_hybrid(env_wp, ga_config, dqn, fitness, seeds=(0,), ga_stage=stage, progress=False)
t = hybrid.training
print(f"{t.env_steps} env steps in {t.run_s:.1f} s ({t.env_steps / t.run_s:.0f} env-steps/s),"
      f" last-chunk training coverage {float(t.metrics['episode_coverage'][-1][0]):.3f}")"""
    ),
    new_code_cell(
        """from jaxgen.evaluate import cached_map_set, evaluate_policy
from jaxgen.evaluate.mapsets import DEFAULT_CACHE_DIR

num_maps = {"tiny": 16, "quick": 200, "full": 1000}[SIZE]
maps, meta, sha = cached_map_set(DEFAULT_CACHE_DIR / "mapsets", num_maps=num_maps)
network = q_network(dqn, env_wp.num_actions)
policy = q_policy(network, jax.tree.map(lambda x: x[0], hybrid.params))
result = evaluate_policy(env_wp, policy, maps, params, jax.random.key(3), stage.best[0],
                         method="ga_ddqn", map_set_sha256=sha)
greedy = evaluate_policy(env, greedy_frontier(env), maps, params, jax.random.key(3),
                         method="greedy", map_set_sha256=sha)
for r in (result, greedy):
    s = r.summary["T100"]
    print(f"{r.method:8s} coverage@T100 {s.coverage_mean:5.1f}% "
          f"[{s.coverage_ci[0]:.1f}, {s.coverage_ci[1]:.1f}] on {r.num_maps} maps (sha256 {sha[:12]}...)")"""
    ),
]

REPRODUCE = [
    new_markdown_cell(
        "# Table 1 and Figures 3-6 from the library API\n\nThe same study as `jaxgen reproduce`"
        " (see `jaxgen/experiments/` for the methods, seeds, keys and CIs). The parameter cell"
        " selects the size; the committed copy ran with the size printed below."
    ),
    new_code_cell(SIZE_CELL),
    new_code_cell(
        """import tempfile
from pathlib import Path

from IPython.display import Image, Markdown, display

from jaxgen.dqn import DQNConfig
from jaxgen.experiments import (
    ReproduceConfig,
    quick_config,
    run_reproduce,
    table1_markdown,
    write_outputs,
)
from jaxgen.ga import GAConfig

if SIZE == "full":
    config = ReproduceConfig()
elif SIZE == "quick":
    config = quick_config()
else:
    config = ReproduceConfig(
        num_agents=(2,), seeds=(0, 1), num_maps=16,
        ga=GAConfig(population_size=4, generations=1, num_maps=2, rollout_steps=100),
        dqn=DQNConfig(num_envs=8, chunk_iterations=25, buffer_size=2000, batch_size=32,
                      learning_starts=400, epsilon_decay_steps=1000, target_update_period=20,
                      pool_size=8, hidden=(32,)),
        train_env_steps=2000,
    )
out = Path(tempfile.mkdtemp(prefix="jaxgen-table1-"))
result = run_reproduce(config, out, progress=False, log=print)
write_outputs(result, out)
print("wall time:", round(result.meta["wall_time_s"]), "s; results in", out)"""
    ),
    new_code_cell("display(Markdown(table1_markdown(result)))"),
    new_code_cell(
        """for name in ("fig3_random_waypoints.png", "fig4_ga_waypoints.png", "fig5_ga_fitness.png",
             "fig6_coverage_vs_agents.png", "coverage_vs_steps.png"):
    print(name)
    display(Image(str(out / name)))"""
    ),
    new_code_cell(
        """# Paired differences on the same maps and seeds (results.json "comparisons"): with a
# learned method, per training seed the mean over maps of a - b, Student t over the seeds.
for c in result.comparisons():
    if c.budget == "T100" and (c.a, c.b) in (("ga_ddqn", "ddqn"), ("ga_ddqn+", "greedy")):
        verdict = "excludes 0" if c.excludes_zero else "includes 0: no ranking"
        print(f"n={c.num_agents}: {c.a} - {c.b} = {c.mean:+.2f} points"
              f" [{c.ci[0]:+.2f}, {c.ci[1]:+.2f}] ({c.interval}; {verdict})")"""
    ),
]

THROUGHPUT = [
    new_markdown_cell(
        "# Throughput\n\nPlots of the committed benchmark results (`bench/results/*.json`,"
        " made by the `bench/` scripts on a 2-core CPU), plus a small live measurement on this"
        " machine. Rerun `jaxgen bench` to refresh the files."
    ),
    new_code_cell(SIZE_CELL),
    new_code_cell(
        """import json
from pathlib import Path

import matplotlib.pyplot as plt

root = Path.cwd() if (Path.cwd() / "bench").is_dir() else Path.cwd().parent
results = root / "bench" / "results"
env_rows = json.loads((results / "env_throughput.json").read_text())["rows"]
ga_rows = json.loads((results / "ga_throughput.json").read_text())["rows"]

fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for (grid, n, path, name), style in [((g, 3, p, e), s) for g, p, e, s in (
        ("10x10", "core", "jaxgen", "-o"), ("10x10", "full", "jaxgen", "-s"),
        ("10x10", "core", "cleaner", "--^"), ("10x10", "autoreset", "jaxgen", "-d"))]:
    rows = sorted((r for r in env_rows if r["grid"] == grid and r["num_agents"] == n
                   and r["path"] == path and r["env"] == name), key=lambda r: r["batch"])
    if rows:
        axes[0].loglog([r["batch"] for r in rows], [r["agent_steps_per_s"] for r in rows], style,
                       label=f"{name} {path}")
axes[0].set(xlabel="batch size B", ylabel="agent-steps/s", title="env steps/s vs batch (10x10, n=3)")
axes[0].legend(fontsize=8)
for path in ("core", "full"):
    by_grid = {}
    for r in env_rows:
        if r["env"] == "jaxgen" and r["path"] == path and r["num_agents"] == 3:
            by_grid.setdefault(r["height"], []).append(r["agent_steps_per_s"])
    sizes = sorted(by_grid)
    axes[1].semilogy(sizes, [max(by_grid[s]) for s in sizes], "-o", label=f"jaxgen {path} (best B)")
axes[1].set(xlabel="grid side", ylabel="agent-steps/s", title="env steps/s vs grid size (n=3)")
axes[1].legend(fontsize=8)
for n in sorted({r["num_agents"] for r in ga_rows}):
    rows = sorted((r for r in ga_rows if r["num_agents"] == n), key=lambda r: r["population"])
    axes[2].loglog([r["population"] for r in rows], [r["generation_s"] for r in rows], "-o", label=f"n={n}")
axes[2].set(xlabel="population P", ylabel="seconds per generation", title="GA time vs population")
axes[2].legend(fontsize=8)
plt.tight_layout()
plt.show()"""
    ),
    new_code_cell(
        """# A live measurement on this machine: jaxgen's full step (with observation) vs batch size.
import time

import jax

from jaxgen.env import GridCoverage

env = GridCoverage(10, 10, 3)
params = env.default_params
batches = {"tiny": (16, 64), "quick": (64, 256, 1024), "full": (64, 256, 1024, 4096)}[SIZE]
steps = 20


@jax.jit
def run(keys):
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

    def body(states, key):
        actions = jax.random.randint(key, (keys.shape[0], env.num_agents), 0, 4)
        obs, states, *_ = jax.vmap(env.step, in_axes=(None, 0, 0, None))(key, states, actions, params)
        return states, obs.features.sum()

    return jax.lax.scan(body, states, jax.random.split(keys[0], steps))[1].sum()


for b in batches:
    keys = jax.random.split(jax.random.key(0), b)
    run(keys).block_until_ready()
    t0 = time.perf_counter()
    run(keys).block_until_ready()
    dt = time.perf_counter() - t0
    print(f"B={b:5d}: {b * steps / dt:10.0f} env-steps/s, {b * steps * env.num_agents / dt:10.0f} agent-steps/s")"""
    ),
]


def main() -> None:
    for name, cells in (
        ("01_quickstart.ipynb", QUICKSTART),
        ("02_reproduce_table1.ipynb", REPRODUCE),
        ("03_throughput.ipynb", THROUGHPUT),
    ):
        nb = new_notebook(cells=cells)
        nb.metadata["kernelspec"] = {
            "name": "python3",
            "display_name": "Python 3",
            "language": "python",
        }
        nbformat.write(nb, HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()
