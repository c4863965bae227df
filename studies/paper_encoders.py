"""Encoders of the paper's state: validation coverage per second of training, paired.

Trains Table 1's ``ddqn`` row (the paper's ``grid`` state, the full study's budget
``ReproduceConfig().dqn_config(n, "ddqn")``) once per encoder variant, the same seeds and the
same validation maps for every variant, keeping parameter snapshots along the way, and
evaluates each snapshot's greedy policy on VALIDATION maps at T = 100 (a tuning study
never reads the held-out set). For each variant it reports:

  * the coverage-vs-training-seconds curve (``curve.png``);
  * FLOPs per env step and per update (XLA's cost analysis of the compiled pieces, as
    ``bench.study_floor``) and the measured seconds per env step and per update;
  * the paired difference to the incumbent (``dense``) at the last snapshot: per seed the mean
    over maps of variant - incumbent, a Student-t 95% interval over seeds.

    python -m studies.paper_encoders                  # n = 1, 3, 5; 3 seeds; 200 maps
    python -m studies.paper_encoders --quick          # n = 1, 1 seed, 100k env steps, 30 maps

(from the repository root; ``--out DIR``: ``results.json`` and ``curve.png`` in that folder).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from bench.study_floor import row_flops
from jaxgen._io import atomic_path
from jaxgen.dqn import make_train, run_training
from jaxgen.evaluate import evaluate_seeds, paired_difference, student_t_ci
from jaxgen.experiments import ReproduceConfig, controllers, eval_key, methods
from studies._common import (
    RESULTS_DIR,
    BenchRun,
    at_least,
    print_table,
    study_parser,
    write_json_atomic,
)
from studies.paper_learning import add_curve_arguments, snapshots_with_last

# name -> DQNConfig fields on top of the study's (the incumbent first: the others pair with it).
VARIANTS: dict[str, dict[str, Any]] = {
    "dense": {},  # today's centred MLP: 19 x 19 x 7 = 2527 -> 128 -> 64
    "dense_narrow": {"hidden": (64, 64)},  # a narrower first layer
    "multiscale": {"encoder": "multiscale"},  # 2 x 7 x 7 x 5 = 490 -> 128 -> 64
    "multiscale_x2": {"encoder": "multiscale", "train_every": 1},  # twice the updates per step
    "multiscale_x4": {"encoder": "multiscale", "train_every": 1, "updates_per_train": 2},
}


def _study(fields: dict[str, Any], train_env_steps: int | None, quick: bool) -> ReproduceConfig:
    study = ReproduceConfig()
    dqn = dataclasses.replace(study.dqn, **fields)
    if quick:
        dqn = dataclasses.replace(
            dqn, learning_starts=2_000, buffer_size=20_000, chunk_iterations=50
        )
    study = dataclasses.replace(study, dqn=dqn, paper_dqn=())  # the variant's fields only
    if train_env_steps is not None:
        study = dataclasses.replace(study, train_env_steps=train_env_steps)
    return study


def piece_seconds(study: ReproduceConfig, n: int, steps: int = 200) -> dict[str, float]:
    """Measured seconds of one env step (all B envs, acting included) and of one update, one
    seed: each piece of the row's trainer in a ``lax.scan`` of ``steps`` on the state after a
    chunk of training (donated, as the training chunk does), the best of 5 interleaved calls."""
    env, _, _ = controllers(study.env.height, study.env.width, n, study.env.knowledge)
    trainer = make_train(env, study.dqn_config(n, "ddqn"), study.map_family.params)
    runner, _ = jax.jit(trainer.chunk)(jax.jit(trainer.init)(jax.random.key(0)))
    pieces = {}
    for name, piece in (("env_step", trainer.env_step), ("update", trainer.update)):

        def loop(runner, piece=piece):
            return jax.lax.scan(piece, runner, None, length=steps)[0]

        pieces[name] = jax.jit(loop, donate_argnums=0)
        runner = pieces[name](runner)
    best = dict.fromkeys(pieces, float("inf"))
    for _ in range(5):
        for name, program in pieces.items():
            start = time.perf_counter()
            runner = jax.block_until_ready(program(runner))
            best[name] = min(best[name], (time.perf_counter() - start) / steps)
    return {f"seconds_per_{name}": seconds for name, seconds in best.items()}


def remeasure(path: Path, console) -> None:
    """Re-times every row of a results file of this study (``piece_seconds``), in place."""
    doc = json.loads(path.read_text())
    for r in doc["rows"]:
        study = _study(VARIANTS[r["variant"]], None, False)
        r.update(piece_seconds(study, r["num_agents"]))
        console.print(f"{r['variant']} n = {r['num_agents']}: "
                      f"{r['seconds_per_update'] * 1e3:.2f} ms/update, "
                      f"{r['seconds_per_env_step'] * 1e3:.2f} ms/env step")  # fmt: skip
    doc["piece_timing"] = piece_seconds.__doc__.split("(")[0].strip()
    write_json_atomic(path, doc)


def run_variant(name, study, n, seeds, snapshots, maps, sha, console) -> dict[str, Any]:
    config = study.dqn_config(n, "ddqn")
    env, _, _ = controllers(study.env.height, study.env.width, n, study.env.knowledge)
    console.print(f"[bold]{name}[/], n = {n}: {config.env_steps:,} env steps per seed")
    result = run_training(
        env, config, seeds=tuple(seeds), env_params=study.map_family.params,
        snapshot_every=max(1, config.num_chunks // snapshots), progress=True,
    )  # fmt: skip
    factory = methods.q_factory(methods.network(env, config), config.mask_actions,
                                config.unstick_prob)  # fmt: skip
    key = eval_key(study.eval_seed, n)
    snaps = snapshots_with_last(result)
    curve, previous = [], None
    for chunks, env_steps, trained_s, params in snaps:
        results = evaluate_seeds(env, factory, params, maps, study.map_family.params, key,
                                 budgets=("T100",), method="ddqn", seeds=seeds,
                                 map_set_sha256=sha)  # fmt: skip
        per_map = [np.asarray(r.per_map["T100"].coverage, np.float64) for r in results]
        curve.append({
            "chunks": int(chunks), "env_steps": int(env_steps),
            "train_seconds": round(float(trained_s), 2),
            "coverage_T100_per_seed": [float(v.mean()) for v in per_map],
            "coverage_T100": float(np.mean([v.mean() for v in per_map])),
        })  # fmt: skip
        if previous is not None:
            curve[-1]["minus_previous_T100"] = _paired(per_map, previous, key)
        previous = per_map
        console.print(f"  {env_steps:>10,} env steps ({trained_s:6.1f} s): "
                      f"{curve[-1]['coverage_T100']:.1f}%")  # fmt: skip
    flops = row_flops(study, "ddqn", n)
    curve[-1]["coverage_T100_per_map"] = [v.tolist() for v in previous]  # for later pairings
    return {
        "variant": name,
        "num_agents": n,
        "seeds": list(seeds),
        "config": config.to_dict(),
        "compile_seconds": round(result.compile_s, 2),
        "train_seconds": round(result.run_s, 2),
        "env_steps_per_seed": int(result.env_steps),
        "flops_per_env_step": flops["flops_per_env_step"],
        "flops_per_update": flops["flops_per_update"],
        "first_layer": flops["first_layer"],
        **piece_seconds(study, n),
        "curve": curve,
    }


def _paired(a: list[np.ndarray], b: list[np.ndarray], key: jax.Array) -> dict[str, Any]:
    """a - b for per-seed per-map coverages of the same seeds on the same maps: per seed the
    mean over maps, a Student-t 95% interval over seeds, and a 95% bootstrap over all
    seed-map pairs (``jaxgen.evaluate.paired_difference``)."""
    per_seed = [float((x - y).mean()) for x, y in zip(a, b, strict=True)]
    mean, low, high = student_t_ci(per_seed)
    boot = paired_difference(np.concatenate(a), np.concatenate(b), key)
    return {"mean": mean, "ci95_t_over_seeds": [low, high], "per_seed": per_seed,
            "ci95_bootstrap_over_pairs": list(boot.ci)}  # fmt: skip


def pair_with_incumbent(rows: list[dict]) -> None:
    """Adds ``minus_incumbent_T100`` (the last snapshots, ``_paired``) to every row that has an
    incumbent (``dense``) row at its n."""
    incumbent = {r["num_agents"]: r for r in rows if r["variant"] == next(iter(VARIANTS))}
    for r in rows:
        base = incumbent.get(r["num_agents"])
        if base is not None and r is not base:
            a, b = (np.asarray(x["curve"][-1]["coverage_T100_per_map"]) for x in (r, base))
            key = eval_key(0, r["num_agents"])
            r["minus_incumbent_T100"] = _paired(list(a), list(b), key)


def plot(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = sorted({r["num_agents"] for r in rows})
    fig, axes = plt.subplots(1, len(agents), figsize=(5 * len(agents), 4), squeeze=False)
    for ax, n in zip(axes[0], agents, strict=True):
        for r in (r for r in rows if r["num_agents"] == n):
            colour = f"C{list(VARIANTS).index(r['variant'])}"  # one colour per variant
            ax.plot([c["train_seconds"] for c in r["curve"]],
                    [c["coverage_T100"] for c in r["curve"]], marker="o", color=colour,
                    label=r["variant"])  # fmt: skip
        ax.set_title(f"ddqn (paper state), n = {n}")
        ax.set_xlabel(f"training seconds ({len(rows[0]['seeds'])} seeds vmapped, 2-core CPU)")
        ax.set_ylabel("validation coverage@T100 (%, mean over seeds)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110)


def print_rows(run: BenchRun, rows: list[dict]) -> None:
    table = []
    for r in rows:
        d = r.get("minus_incumbent_T100")
        last = r["curve"][-1].get("minus_previous_T100")
        table.append([
            r["num_agents"], r["variant"], "x".join(map(str, r["first_layer"])),
            f"{r['flops_per_update'] / 1e6:.0f}", f"{r['flops_per_env_step'] / 1e3:.0f}",
            f"{r['seconds_per_update'] * 1e3:.2f}", f"{r['seconds_per_env_step'] * 1e3:.2f}",
            f"{r['train_seconds']:.0f}", f"{r['curve'][-1]['coverage_T100']:.1f}%",
            "" if last is None else "{:+.2f} [{:+.2f}, {:+.2f}]".format(
                last["mean"], *last["ci95_bootstrap_over_pairs"]),
            "" if d is None else "{:+.2f} [{:+.2f}, {:+.2f}]".format(
                d["mean"], *d["ci95_t_over_seeds"]),
        ])  # fmt: skip
    print_table(
        run.console,
        "paper-state encoders: validation coverage@T100 after the study's budget, paired to dense",
        ["n", "encoder", "first layer", "MFLOP/update", "kFLOP/env step", "ms/update",
         "ms/env step (B)", "train s", "T100", "last - previous (boot95)",
         "- dense (t95 over seeds)"],
        table,
        numeric=["MFLOP/update", "kFLOP/env step", "ms/update", "ms/env step (B)", "train s"],
    )  # fmt: skip


def main(argv=None) -> int:
    parser = study_parser(
        __doc__, "paper_encoders", quick="n = 1, 1 seed, 100k env steps, 30 maps",
        out=RESULTS_DIR / "paper_encoders", out_help="output folder (results.json, curve.png)",
    )  # fmt: skip
    add_curve_arguments(parser)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=None)
    parser.add_argument("--merge", type=Path, default=None,
                        help="an earlier results.json of this study (same maps and seeds): its rows"
                        " join this run's (e.g. the incumbent, for pairing)")  # fmt: skip
    parser.add_argument("--train-env-steps", type=at_least(1), default=None,
                        help="env steps per seed at n = 1 (default: the full study's)")  # fmt: skip
    parser.add_argument("--remeasure", type=Path, default=None,
                        help="only re-time the pieces of every row of this results.json")  # fmt: skip
    args = parser.parse_args(argv)
    if args.remeasure is not None:
        remeasure(args.remeasure, BenchRun("paper_encoders", args.quick).console)
        return 0
    agents = args.agents or ([1] if args.quick else [1, 3, 5])
    seeds = args.seeds or ([0] if args.quick else [0, 1, 2])
    num_maps = args.maps or (30 if args.quick else 200)
    names = args.variants or list(VARIANTS)
    steps = args.train_env_steps or (100_000 if args.quick else None)
    run = BenchRun("paper_encoders", args.quick)
    maps, _, sha = ReproduceConfig().map_family.maps("validation", num_maps)
    run.console.print(f"validation set: {num_maps} maps, sha256 {sha}")
    rows = [
        run_variant(
            name,
            _study(VARIANTS[name], steps, args.quick),
            n,
            seeds,
            args.snapshots or (3 if args.quick else 6),
            maps,
            sha,
            run.console,
        )  # fmt: skip
        for n in agents
        for name in names
    ]
    if args.merge is not None:
        earlier = json.loads(args.merge.read_text())
        if earlier["map_set_sha256"] != sha or any(
            r["seeds"] != list(seeds) for r in earlier["rows"]
        ):
            parser.error(f"--merge {args.merge}: other maps or seeds than this run's")
        done = {(r["variant"], r["num_agents"]) for r in rows}
        kept = [r for r in earlier["rows"] if (r["variant"], r["num_agents"]) not in done]
        merged_from = {
            "file": str(args.merge),
            "rows": sorted({f"{r['variant']} n={r['num_agents']}" for r in kept}),
            "metadata": earlier["metadata"],
        }
        rows = kept + rows
        rows.sort(key=lambda r: (r["num_agents"], list(VARIANTS).index(r["variant"])))
        names = [v for v in VARIANTS if any(r["variant"] == v for r in rows)]
    else:
        merged_from = None
    pair_with_incumbent(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    fields = {
        "question": "which encoder of the paper's grid state buys the most validation coverage "
        "per second of training on this CPU (Table 1's ddqn row, the study's budget)",
        "command": "python -m studies.paper_encoders" + (" --quick" if args.quick else ""),
        "map_stream": "validation",
        "map_set_sha256": sha,
        "num_maps": num_maps,
        "variants": {
            k: {f: list(v) if isinstance(v, tuple) else v for f, v in d.items()}
            for k, d in VARIANTS.items()
            if k in names
        },  # fmt: skip
        "interval": "minus_incumbent_T100 (last snapshots, variant - dense) and each snapshot's "
        "minus_previous_T100: per seed the mean over maps of the difference, Student-t 95% over"
        " seeds (df = S - 1), and a 95% bootstrap over all seed-map pairs",
        "merged_from": merged_from,
        "rows": rows,
    }
    run.finish(args.out / "results.json", fields, packages=["flax", "optax"])
    plot(rows, args.out / "curve.png")
    print_rows(run, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
