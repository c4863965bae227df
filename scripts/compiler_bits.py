"""Do the tests' compiler flags change a discrete result? (`scripts/test` sets XLA flags of its own.)

Runs the planners (greedy frontier, greedy_split, random walk) on five env configurations (corner
and random starts, private and shared knowledge, waypoints, a grid two words wide), 16 maps each,
T = 100, once per compiler setting in a fresh process, and compares a digest of the reset states
and the planners' coverage curves. Prints one JSON object; exit code 1 when the digests differ.

    .venv/bin/python scripts/compiler_bits.py [--flags "--xla_cpu_use_fusion_emitters=false"]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CONFIGS = [
    # Corner starts stacked in column 0 (centre (3, 0)): where contracting the centre's mean into
    # the angle's subtraction changed greedy_split's parts (digests differed before
    # grid._mean_position).
    dict(height=5, width=7, num_agents=3),
    dict(height=10, width=10, num_agents=3, num_waypoints=4),
    dict(height=7, width=13, num_agents=5, start="random"),
    dict(height=16, width=16, num_agents=4, knowledge="shared", start="random"),
    dict(height=6, width=35, num_agents=2),
]


def digest() -> str:
    import hashlib

    import jax
    import numpy as np

    from jaxgen.baselines import greedy_frontier, greedy_split, random_walk
    from jaxgen.env import GridCoverage
    from jaxgen.evaluate import evaluate_policy

    h = hashlib.sha256()
    for config in CONFIGS:
        env = GridCoverage(**config)
        params = env.default_params
        keys = jax.random.split(jax.random.key(1), 16)
        maps = jax.vmap(env.map_generator, in_axes=(0, None))(keys, params)
        _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
        for leaf in jax.tree.leaves(states):  # every field of the reset states, regions included
            h.update(np.asarray(leaf).tobytes())
        for policy in (greedy_frontier(env), greedy_split(env), random_walk()):
            result = evaluate_policy(
                env, policy, maps, params, jax.random.key(0), budgets=("T100",)
            )
            h.update(np.asarray(result.coverage_curve).tobytes())
    return h.hexdigest()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flags", default="--xla_cpu_use_fusion_emitters=false")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(digest())
        return 0
    out = {}
    for name, flags in (("default", ""), ("flags", args.flags)):
        env = dict(os.environ, XLA_FLAGS=flags, JAX_DISABLE_MOST_OPTIMIZATIONS="1")
        env.pop("JAX_COMPILATION_CACHE_DIR", None)  # compile each setting itself
        run = subprocess.run(
            [sys.executable, __file__, "--child"], env=env, capture_output=True, text=True
        )
        if run.returncode != 0:
            print(run.stderr, file=sys.stderr)
            return 2
        out[name] = run.stdout.strip().splitlines()[-1]
    out["flags_tested"] = args.flags
    out["configs"] = CONFIGS
    out["same"] = out["default"] == out["flags"]
    print(json.dumps(out))
    return 0 if out["same"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
