"""Sample efficiency of the paper-state DDQN-only row: validation coverage vs env steps.

Trains Table 1's ``ddqn`` row exactly as the full study does (``ReproduceConfig().dqn_config``:
the paper's ``grid`` state, ``train_env_steps / n ** 0.35`` env steps per seed, the study's map
family and knowledge), keeping a copy of the parameters at evenly spaced chunks, and evaluates
every copy's greedy policy on VALIDATION maps (a tuning study never reads the held-out set)
on the study's budgets (T = 100 and the tight budget). The question it answers: where is the
learning curve flat, i.e. could the study train this row for fewer env steps at equal quality
(the speed issue's "training sample efficiency" item)? Each snapshot is compared with the last
one of the same seed on the same maps (per-map paired differences; per seed and over all
seed-map pairs).

    python -m studies.paper_learning                  # n = 1, 3, 5; seeds 0, 1; 300 maps
    python -m studies.paper_learning --quick          # n = 1, 1 seed, 150k env steps, 50 maps

(from the repository root; ``--out DIR``: ``results.json`` and ``curve.png`` in that folder).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxgen._io import atomic_path
from jaxgen.dqn import run_training
from jaxgen.evaluate import evaluate_seeds, paired_difference
from jaxgen.experiments import ReproduceConfig, controllers, eval_key, methods
from studies._common import RESULTS_DIR, BenchRun, at_least, print_table, study_parser

BUDGETS = ("T100", "tight")


def _paired(snapshot: np.ndarray, last: np.ndarray, key: jax.Array) -> dict:
    """``paired_difference`` (snapshot - last, 95% bootstrap over the pairs) as JSON."""
    d = paired_difference(snapshot, last, key)
    return {"mean": d.mean, "ci95": list(d.ci)}


def snapshots_with_last(result) -> list[tuple]:
    """A run's parameter snapshots (chunks, env steps, seconds, params), ending with the trained
    parameters (the last point of every learning curve)."""
    snaps = list(result.snapshots)
    if not snaps or snaps[-1][0] != result.chunks_done:
        snaps.append((result.chunks_done, result.env_steps, result.run_s, result.params))
    return snaps


def add_curve_arguments(parser) -> None:
    """The options of a learning-curve study: agent counts, seeds, maps, snapshots."""
    parser.add_argument("--agents", type=at_least(1), nargs="+", default=None)
    parser.add_argument("--seeds", type=int, nargs="+", default=None)
    parser.add_argument("--maps", type=at_least(2), default=None, help="validation maps")
    parser.add_argument("--snapshots", type=at_least(2), default=None, help="copies per run")


def run_one(study: ReproduceConfig, num_agents: int, seeds, snapshots: int, maps, sha, console):
    config = study.dqn_config(num_agents, "ddqn")
    env, _, _ = controllers(study.env.height, study.env.width, num_agents, study.env.knowledge)
    env_params = study.map_family.params
    console.print(
        f"[bold]n = {num_agents}[/]: {config.env_steps:,} env steps per seed, seeds {list(seeds)}, "
        f"observation {config.observation}"
    )
    result = run_training(
        env, config, seeds=tuple(seeds), env_params=env_params,
        snapshot_every=max(1, config.num_chunks // snapshots), progress=True,
    )  # fmt: skip
    # The study's evaluation of a learned row: its policy factory (one compile for every
    # snapshot) and its key, all seeds in one vmapped call.
    factory = methods.q_factory(methods.network(env, config), config.mask_actions,
                                config.unstick_prob)  # fmt: skip
    key = eval_key(study.eval_seed, num_agents)
    snaps = snapshots_with_last(result)
    points = []
    for chunks, env_steps, trained_s, snap_params in snaps:
        results = evaluate_seeds(env, factory, snap_params, maps, env_params, key, budgets=BUDGETS,
                                 method="ddqn", seeds=seeds, map_set_sha256=sha)  # fmt: skip
        per_seed = {
            seed: {b: np.asarray(res.per_map[b].coverage, np.float64) for b in BUDGETS}
            for seed, res in zip(seeds, results, strict=True)
        }
        points.append((int(chunks), int(env_steps), float(trained_s), per_seed))
    final = points[-1][3]
    curve = []
    for chunks, env_steps, trained_s, per_seed in points:
        entry = {"chunks": chunks, "env_steps": env_steps, "train_seconds": round(trained_s, 2)}
        for b in BUDGETS:
            entry[f"coverage_{b}_per_seed"] = {
                str(s): float(v[b].mean()) for s, v in per_seed.items()
            }
            entry[f"coverage_{b}"] = float(np.mean([v[b].mean() for v in per_seed.values()]))
            entry[f"minus_final_{b}_per_seed"] = {
                str(s): _paired(per_seed[s][b], final[s][b], key) for s in seeds
            }
            entry[f"minus_final_{b}"] = _paired(
                np.concatenate([per_seed[s][b] for s in seeds]),
                np.concatenate([final[s][b] for s in seeds]),
                key,
            )
        curve.append(entry)
        console.print(
            f"  {env_steps:>10,} env steps ({trained_s:6.1f} s): "
            + ", ".join(
                f"{b} {entry[f'coverage_{b}']:.1f}% (last {entry[f'minus_final_{b}']['mean']:+.2f})"
                for b in BUDGETS
            )
        )
    return {
        "num_agents": num_agents,
        "seeds": list(seeds),
        "config": config.to_dict(),
        "compile_seconds": round(result.compile_s, 2),
        "train_seconds": round(result.run_s, 2),
        "env_steps_per_seed": int(result.env_steps),
        "env_steps_per_second_per_seed": result.env_steps / max(result.run_s, 1e-9),
        "curve": curve,
    }


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(BUDGETS), figsize=(5 * len(BUDGETS), 4))
    for ax, b in zip(axes, BUDGETS, strict=True):
        for row in rows:
            xs = [c["env_steps"] for c in row["curve"]]
            ax.plot(xs, [c[f"coverage_{b}"] for c in row["curve"]], marker="o",
                    label=f"n = {row['num_agents']}")  # fmt: skip
        ax.set_xlabel("env steps per seed")
        ax.set_ylabel(f"validation coverage@{b} (%, mean over seeds)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("Table 1's ddqn row (paper grid state), the full study's config")
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110)


def print_rows(run: BenchRun, rows: list[dict]) -> None:
    table = []
    for r in rows:
        for c in r["curve"]:
            table.append([
                r["num_agents"], f"{c['env_steps']:,}", f"{c['train_seconds']:.0f}",
                *(f"{c[f'coverage_{b}']:.1f}%" for b in BUDGETS),
                *(
                    "{:+.1f} [{:+.1f},{:+.1f}]".format(
                        c[f"minus_final_{b}"]["mean"], *c[f"minus_final_{b}"]["ci95"]
                    )
                    for b in BUDGETS
                ),
            ])  # fmt: skip
    print_table(
        run.console,
        "ddqn (paper state), validation coverage (mean over seeds) and minus the last "
        "snapshot (95% bootstrap, paired over maps x seeds)",
        ["n", "env steps", "train s", *BUDGETS, *(f"{b} - last" for b in BUDGETS)],
        table,
        numeric=["env steps", "train s"],
    )  # fmt: skip


def main(argv=None) -> int:
    parser = study_parser(
        __doc__, "paper_learning", quick="n = 1, 1 seed, 150k env steps, 50 maps",
        out=RESULTS_DIR / "paper_learning", out_help="output folder (results.json, curve.png)",
    )  # fmt: skip
    add_curve_arguments(parser)
    args = parser.parse_args(argv)
    agents = args.agents or ([1] if args.quick else [1, 3, 5])
    seeds = args.seeds or ([0] if args.quick else [0, 1])
    num_maps = args.maps or (50 if args.quick else 300)
    study = ReproduceConfig()
    if args.quick:
        study = dataclasses.replace(study, train_env_steps=150_000)
        study = dataclasses.replace(
            study,
            dqn=dataclasses.replace(
                study.dqn, learning_starts=2_000, buffer_size=20_000, chunk_iterations=50
            ),
        )
    run = BenchRun("paper_learning", args.quick)
    maps, _, sha = study.map_family.maps("validation", num_maps)
    run.console.print(f"validation set: {num_maps} maps, sha256 {sha}")
    rows = [
        run_one(study, n, seeds, args.snapshots or (3 if args.quick else 6), maps, sha, run.console)
        for n in agents
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    fields = {
        "question": "where is the paper-state ddqn row's learning curve flat (validation maps)",
        "map_stream": "validation",
        "map_set_sha256": sha,
        "num_maps": num_maps,
        "knowledge": study.env.knowledge,
        "study_train_env_steps": study.train_env_steps,
        "interval": "paired differences to the same seed's last snapshot on the same maps, 95% "
        "bootstrap (jaxgen.evaluate.paired_difference), per seed and over all seed-map pairs",
        "rows": rows,
    }
    run.finish(args.out / "results.json", fields, packages=["flax", "optax"])
    plot(rows, args.out / "curve.png")
    print_rows(run, rows)
    run.console.print(f"curve in {args.out / 'curve.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
