"""A study row's training chunk at two commits, timed in alternating processes on one machine.

This machine's speed drifts by up to 2x from hour to hour, so a speed-up measured against a
number from another hour says little. This script checks out ``--base`` and ``--head`` (default
HEAD) as detached git worktrees in a temporary folder and, in each of ``--rounds`` rounds, runs
one process per commit (the order alternating from round to round) that builds the study's
training program for ``--method`` at n = ``--agents`` (``ReproduceConfig().dqn_config``, the
full study's config; all ``--seeds`` vmapped, as the study trains them), compiles it, runs one
chunk and then times ``--chunks`` chunks. The ratio (base's time per iteration over head's: the
speed-up of head) is taken round by round, so both sides of a ratio ran minutes apart.

Rows without waypoints only (``ddqn``, ``ddqn+``, ``dqn``, ``ddqn_window``): a waypoint row's
program also needs its GA's W*. The timed code is each commit's own, through the public
``jaxgen.dqn.make_train`` and ``jaxgen.experiments`` config of that commit.

    python -m bench.train_ab --base 0683e41 [--head HEAD] [--method ddqn] [--agents 1]
        [--rounds 3] [--out FILE.json]

(from the repository root of a git checkout).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench._common import BenchRun, at_least, bench_parser, print_table

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("ddqn", "ddqn+", "dqn", "ddqn_window")

# What each process runs, at its own commit (argv: method, n, seeds, chunks). One JSON line out.
CHILD = """
import json, sys, time
import jax
from jaxgen.dqn import make_train
from jaxgen.experiments.config import ReproduceConfig
from jaxgen.experiments.family import controllers

method, n, seeds, chunks = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
study = ReproduceConfig()
env, _, _ = controllers(study.env.height, study.env.width, n, study.env.knowledge,
                        study.env.movers)
config = study.dqn_config(n, method)
trainer = make_train(env, config, study.map_family.params)
init = jax.jit(jax.vmap(trainer.init))
chunk = jax.jit(jax.vmap(trainer.chunk), donate_argnums=0)
runner = jax.block_until_ready(init(jax.random.split(jax.random.key(0), seeds)))
t0 = time.perf_counter()
runner = jax.block_until_ready(chunk(runner)[0])
first = time.perf_counter() - t0
times = []
for _ in range(chunks):
    t0 = time.perf_counter()
    runner = jax.block_until_ready(chunk(runner)[0])
    times.append(time.perf_counter() - t0)
print(json.dumps({"first_chunk_s": first, "chunk_s": times,
                  "iterations_per_chunk": config.chunk_iterations,
                  "env_steps_per_chunk": config.chunk_env_steps * seeds}))
"""


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()


def _run_child(tree: Path, args) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    argv = [args.method, str(args.agents), str(args.seeds), str(args.chunks)]
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *argv], cwd=tree, env=env, capture_output=True, text=True
    )
    if done.returncode != 0:
        raise RuntimeError(f"the timing process at {tree.name} failed:\n{done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["ms_per_iteration"] = (
        1000 * statistics.median(result["chunk_s"]) / result["iterations_per_chunk"]
    )
    return result


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "train_ab", quick="1 round, 1 timed chunk, 2 seeds")
    parser.add_argument("--base", required=True, help="the commit to compare against")
    parser.add_argument("--head", default="HEAD", help="the commit measured (default HEAD)")
    parser.add_argument("--method", choices=METHODS, default="ddqn")
    parser.add_argument("--agents", type=at_least(1), default=1)
    parser.add_argument("--seeds", type=at_least(1), default=5)
    parser.add_argument("--rounds", type=at_least(1), default=3)
    parser.add_argument("--chunks", type=at_least(1), default=2, help="timed chunks per process")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.chunks, args.seeds = 1, 1, 2
    commits = {}
    for side in ("base", "head"):
        rev = getattr(args, side)
        try:
            commits[side] = _git("rev-parse", "--verify", f"{rev}^{{commit}}")
        except subprocess.CalledProcessError:
            print(f"--{side}: {rev!r} is not a commit of this repository", file=sys.stderr)
            return 2
    run = BenchRun("train_ab", args.quick)
    rounds = []
    with tempfile.TemporaryDirectory(prefix="train_ab-") as tmp:
        trees = {side: Path(tmp) / side for side in commits}
        try:
            for side, sha in commits.items():
                _git("worktree", "add", "--detach", str(trees[side]), sha)
            order = ("base", "head")
            for i in run.track(range(args.rounds), lambda i: f"round {i + 1}/{args.rounds}"):
                sides = order if i % 2 == 0 else order[::-1]
                timed = {side: _run_child(trees[side], args) for side in sides}
                ratio = timed["base"]["ms_per_iteration"] / timed["head"]["ms_per_iteration"]
                rounds.append({"order": list(sides), **timed, "speedup": ratio})
        finally:
            for tree in trees.values():
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                               capture_output=True)  # fmt: skip
    ratios = [r["speedup"] for r in rounds]
    rows = [
        [i + 1, f"{r['base']['ms_per_iteration']:.2f}", f"{r['head']['ms_per_iteration']:.2f}",
         f"{r['speedup']:.2f}x"]
        for i, r in enumerate(rounds)
    ]  # fmt: skip
    print_table(
        run.console,
        f"{args.method}, n = {args.agents}, {args.seeds} seeds: ms per training iteration",
        ["round", f"base {commits['base'][:7]}", f"head {commits['head'][:7]}", "speed-up"],
        rows,
    )
    run.console.print(f"median speed-up {statistics.median(ratios):.2f}x "
                      f"(rounds {min(ratios):.2f}-{max(ratios):.2f}x)")  # fmt: skip
    fields = {
        "method": args.method, "num_agents": args.agents, "seeds": args.seeds,
        "base_commit": commits["base"], "head_commit": commits["head"],
        "rounds": rounds, "median_speedup": statistics.median(ratios),
        "speedup_range": [min(ratios), max(ratios)],
    }  # fmt: skip
    run.finish(args.out, fields)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
