"""DDQN-only learning study: validation coverage vs wall time and vs env steps.

Trains the Double DQN (no waypoints, private knowledge, paper family) for a fixed wall-clock
budget, keeping a copy of the parameters every few chunks, then evaluates every snapshot's greedy
policy on VALIDATION maps (coverage@T=100, the paper protocol; a tuning study never reads
the held-out set). Training time excludes
compilation, snapshot copies and evaluation. Target (issue): n = 1 reaches >= 90% within 5
minutes of training on the 2-core CPU. Writes JSON and a PNG curve.

    python -m studies.dqn_learning                  # n = 1, 3, 5, 5 minutes each, 1000 maps
    python -m studies.dqn_learning --quick          # n = 1, 20 s, 100 maps

(from the repository root; ``--out DIR``: ``results.json`` and ``curve.png`` in that folder).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxgen._io import atomic_path
from jaxgen.dqn import DQNConfig, q_network, q_policy, run_training
from jaxgen.env import GridCoverage
from jaxgen.evaluate import evaluate_policy
from jaxgen.experiments import MapFamily
from studies._common import RESULTS_DIR, BenchRun, at_least, print_table, study_parser

TARGET = 90.0


def run_one(num_agents, minutes, num_maps, maps, sha, seed, config, console):
    env = GridCoverage(10, 10, num_agents)
    params = env.default_params
    console.print(f"[bold]n = {num_agents}[/]: training for {minutes} min (config {config})")
    result = run_training(
        env,
        config,
        seeds=(seed,),
        time_budget_s=60.0 * minutes,
        snapshot_every=max(1, config.num_chunks // 200),
        progress=True,
    )
    network = q_network(config, env.num_actions)
    # Evaluate about 8 snapshots spread over the run, plus the last.
    snaps = result.snapshots
    picks = sorted({int(i) for i in np.linspace(0, len(snaps) - 1, min(8, len(snaps)))})
    curve = []
    for i in picks:
        chunks, env_steps, trained_s, snap_params = snaps[i]
        policy = q_policy(network, jax.tree.map(lambda x: x[0], snap_params), config.mask_actions)
        res = evaluate_policy(
            env,
            policy,
            maps,
            params,
            jax.random.key(seed),
            budgets=("T100",),
            method="ddqn",
            map_set_sha256=sha,
            seed=seed,
        )
        s = res.summary["T100"]
        curve.append(
            {
                "chunks": chunks,
                "env_steps": int(env_steps),
                "train_seconds": round(float(trained_s), 2),
                "coverage_T100": float(s.coverage_mean),
                "coverage_ci": [float(x) for x in s.coverage_ci],
            }
        )
        console.print(
            f"  after {trained_s:6.1f} s / {env_steps:>9,} env steps: "
            f"coverage@100 = {s.coverage_mean:.1f}% [{s.coverage_ci[0]:.1f}, {s.coverage_ci[1]:.1f}]"
        )
    return {
        "num_agents": num_agents,
        "seed": seed,
        "compile_seconds": round(result.compile_s, 2),
        "train_seconds": round(result.run_s, 2),
        "env_steps": result.env_steps,
        "env_steps_per_second": result.env_steps / max(result.run_s, 1e-9),
        "curve": curve,
        "final_coverage_T100": curve[-1]["coverage_T100"],
        # The last evaluated snapshot inside 5 minutes of training (not the best one: no picking).
        "within_5_min": next(
            (c["coverage_T100"] for c in reversed(curve) if c["train_seconds"] <= 300.0 + 5.0),
            float("nan"),
        ),
    }


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for row in rows:
        xs_t = [c["train_seconds"] for c in row["curve"]]
        xs_s = [c["env_steps"] for c in row["curve"]]
        ys = [c["coverage_T100"] for c in row["curve"]]
        axes[0].plot(xs_t, ys, marker="o", label=f"n = {row['num_agents']}")
        axes[1].plot(xs_s, ys, marker="o", label=f"n = {row['num_agents']}")
    for ax, label in zip(axes, ("training wall time (s)", "env steps"), strict=True):
        ax.axhline(TARGET, color="grey", ls="--", lw=1)
        ax.set_xlabel(label)
        ax.set_ylabel("validation coverage@T=100 (%)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("DDQN-only, paper family 10x10, private knowledge")
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110)


def print_rows(run: BenchRun, rows: list[dict], agents: list[int]) -> None:
    print_table(
        run.console,
        "DDQN-only on validation maps (paper protocol, T = 100)",
        ["n", "train s", "env steps", "env-steps/s", "coverage@100 (final)", "at 5 min"],
        [
            [
                r["num_agents"],
                f"{r['train_seconds']:.0f}",
                f"{r['env_steps']:,}",
                f"{r['env_steps_per_second']:,.0f}",
                f"{r['final_coverage_T100']:.1f}%",
                f"{r['within_5_min']:.1f}%",
            ]
            for r in rows
        ],
        numeric=["train s", "env steps", "env-steps/s"],
    )
    if 1 in agents:
        r = next(r for r in rows if r["num_agents"] == 1)
        status = "MET" if r["within_5_min"] >= TARGET else "NOT MET"
        run.console.print(
            f"target n=1 >= {TARGET}% within 5 min: {status} ({r['within_5_min']:.1f}%)"
        )


def main(argv=None) -> int:
    parser = study_parser(
        __doc__, "dqn_learning", quick="n = 1, 20 s, 100 maps", out=RESULTS_DIR / "dqn_learning",
        out_help="output folder (results.json, curve.png)",
    )  # fmt: skip
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--minutes", type=float, default=None)
    parser.add_argument("--maps", type=at_least(1), default=None, help="validation maps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    agents = args.agents or ([1] if args.quick else [1, 3, 5])
    minutes = args.minutes or (0.33 if args.quick else 5.0)
    num_maps = args.maps or (100 if args.quick else 1000)
    config = DQNConfig(total_env_steps=20_000_000)  # the wall budget stops it
    if args.quick:
        config = dataclasses.replace(config, learning_starts=2_000, buffer_size=20_000)
    run = BenchRun("dqn_learning", args.quick)
    maps, meta, sha = MapFamily().validation(num_maps)
    run.console.print(f"validation set: {num_maps} maps, sha256 {sha}")
    rows = [
        run_one(n, minutes, num_maps, maps, sha, args.seed, config, run.console) for n in agents
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    fields = {
        "target": f"n=1 validation coverage@T100 >= {TARGET}% within 5 minutes of training",
        "map_stream": "validation",
        "map_set_sha256": sha,
        "num_maps": num_maps,
        "knowledge": "private",
        "config": config.to_dict(),
        "rows": rows,
    }
    run.finish(args.out / "results.json", fields, packages=["flax", "optax"])
    plot(rows, args.out / "curve.png")
    print_rows(run, rows, agents)
    run.console.print(f"curve in {args.out / 'curve.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
