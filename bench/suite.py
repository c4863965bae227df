"""The whole benchmark suite in one run: ``bench/results/<date>.json``, ``<date>.md`` and plots.

Runs, each as its own process (``python -m bench.NAME``, so every part starts with a fresh JAX),
writing into one folder:

  * env throughput vs jumanji's Cleaner (``bench.env_throughput``): grid 10..64, agents 1..16,
    B up to 4096;
  * GA throughput vs population (``bench.ga_throughput``);
  * training throughput vs Stable-Baselines3 DQN on jaxgen's Gymnasium adapter
    (``bench.train_throughput``, which runs ``bench.sb3_peer``; the peer is skipped with a note
    where SB3/torch are not installed), and where a chunk's time goes (``bench.train_profile``;
    not in ``--quick``);
  * device scaling 1/2/4/8 forced host devices (``bench.device_scaling``);
  * the full step (observation included) vs XLand-MiniGrid and Navix (``bench.grid_peers``);
  * training at equal work vs rejax's DQN on jaxgen's gymnax adapter (``bench.rejax_peer``);
  * the plain NumPy implementation of the same rules (``bench.numpy_peer``), compared with
    jaxgen's core step at B = 4096 in this run.

Each peer comparison prints its ratio and the target. ``--quick`` runs every part small (CI).
From the repository root:

    python -m bench.suite [--quick] [--out bench/results]      (``--out-dir``: the same)
"""

from __future__ import annotations

import argparse
import datetime as dt
import io
import json
import math
import subprocess
import sys
import time
from pathlib import Path

from bench import numpy_peer
from bench._common import RESULTS_DIR, BenchRun, bench_parser, md_table, write_json_atomic
from jaxgen._io import atomic_write_bytes, atomic_write_text

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"train_vs_sb3": 100.0, "core_vs_cleaner": 4.0, "core_vs_numpy": 1000.0}


def parts(quick: bool) -> dict[str, list[str]]:
    if quick:
        return {
            "env_throughput": [
                "--quick",
                "--grids",
                "10",
                "16",
                "--agents",
                "1",
                "3",
                "--batches",
                "1",
                "64",
            ],
            "ga_throughput": ["--quick"],
            "train_throughput": ["--quick"],
            "device_scaling": ["--quick"],
            "grid_peers": ["--quick"],
            "rejax_peer": ["--quick"],
        }
    return {
        "env_throughput": [
            "--grids", "10", "16", "32", "64", "--agents", "1", "3", "8", "16",
            "--batches", "1", "64", "1024", "4096", "--repeats", "2",
        ],
        "ga_throughput": [],
        "train_throughput": [],
        "train_profile": [],
        "device_scaling": [],
        "grid_peers": [],
        "rejax_peer": [],
    }  # fmt: skip


def run_part(name: str, args: list[str], folder: Path) -> dict:
    out = folder / f"{name}.json"
    cmd = [sys.executable, "-m", f"bench.{name}", *args, "--out", str(out)]
    print(f"$ python {' '.join(cmd[1:])}", flush=True)
    start = time.perf_counter()
    code = subprocess.call(cmd, cwd=ROOT)
    if code != 0:
        return {"error": f"{name} exited with {code}", "wall_s": time.perf_counter() - start}
    return json.loads(out.read_text())


def core_rate(env: dict, batch: int, agents: int, side: int = 10) -> float | None:
    for row in env.get("rows", []):
        if (row.get("env"), row.get("path"), row.get("batch"), row.get("num_agents"),
                row.get("height")) == ("jaxgen", "core", batch, agents, side):  # fmt: skip
            return row["env_steps_per_s"]
    return None


def summarise(results: dict, numpy_rows: list[dict], quick: bool) -> list[dict]:
    """The peer ratios and targets of this run."""
    checks = []
    env = results.get("env_throughput", {})
    batch = 64 if quick else 4096
    for row in numpy_rows:
        rate = core_rate(env, batch, row["num_agents"])
        if rate:
            checks.append({
                "comparison": f"jaxgen core step (B={batch}) vs NumPy peer, 10x10, n={row['num_agents']}",
                "ratio": rate / row["env_steps_per_s"], "target": TARGETS["core_vs_numpy"],
            })  # fmt: skip
    for t in env.get("targets", []):  # env_throughput's own target checks (vs Cleaner)
        note = None
        if t["value"] is None:
            note = env.get("cleaner_skipped_reason") or "config not in this run"
        checks.append({"comparison": f"env {t['ratio']}, {t['grid']}, n={t['num_agents']}, B={t['batch']}",
                       "ratio": t["value"], "target": t["minimum"], "note": note})  # fmt: skip
    if not env.get("cleaner_included", False):
        checks.append({"comparison": "env core vs jumanji Cleaner", "ratio": None,
                       "target": TARGETS["core_vs_cleaner"],
                       "note": env.get("cleaner_skipped_reason") or "Cleaner not run"})  # fmt: skip
    train = results.get("train_throughput", {})
    for t in train.get("targets", []):
        checks.append({"comparison": f"training vs SB3 DQN ({t['which']})", "ratio": t["value"],
                       "target": t["minimum"]})  # fmt: skip
    if not train.get("sb3_included", False):
        checks.append({"comparison": "training vs SB3 DQN", "ratio": None,
                       "target": TARGETS["train_vs_sb3"],
                       "note": train.get("sb3_skipped_reason") or "SB3 not run"})  # fmt: skip
    grid = results.get("grid_peers", {})
    for t in grid.get("targets", []):  # full step vs XLand-MiniGrid / Navix
        checks.append({"comparison": f"full step {t['comparison']}", "ratio": t["ratio"],
                       "target": t["target"], "note": None if t["ratio"] else "peer not run"})  # fmt: skip
    rejax = results.get("rejax_peer", {}).get("target")
    if rejax:  # training at equal work vs rejax DQN on jaxgen's gymnax adapter
        checks.append({"comparison": f"training {rejax['comparison']} (equal work)",
                       "ratio": rejax["ratio"], "target": rejax["target"],
                       "note": None if rejax["ratio"] else "rejax not run"})  # fmt: skip
    for c in checks:
        r, t = c.get("ratio"), c.get("target")
        measured = isinstance(r, (int, float)) and math.isfinite(r)
        c["met"] = bool(measured and isinstance(t, (int, float)) and r >= t)
        # Unmeasured is not failed: "not measured: <why>", never "NOT MET".
        why = (c.get("note") or "not run").removeprefix("not measured: ")
        c["status"] = ("met" if c["met"] else "NOT MET") if measured else f"not measured: {why}"
    return checks


def plots(results: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    env = results.get("env_throughput", {}).get("rows", [])
    ga = results.get("ga_throughput", {}).get("rows", [])
    scaling = results.get("device_scaling", {}).get("rows", [])
    fig = Figure(figsize=(18, 4.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 4, 1)
    for name, path_kind in (("jaxgen", "core"), ("jaxgen", "full"), ("cleaner", "cleaner-raw")):
        rows = sorted((r for r in env if r["env"] == name and r["path"] == path_kind
                       and r["height"] == 10 and r["num_agents"] == 3), key=lambda r: r["batch"])  # fmt: skip
        if rows:
            ax.loglog([r["batch"] for r in rows], [r["agent_steps_per_s"] for r in rows], "-o",
                      label=f"{name} {path_kind}")  # fmt: skip
    ax.set(xlabel="batch B", ylabel="agent-steps/s", title="10x10, n=3: vs batch")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 4, 2)
    top = max((r["batch"] for r in env), default=1)
    for n in sorted({r["num_agents"] for r in env}):
        rows = sorted((r for r in env if r["env"] == "jaxgen" and r["path"] == "core"
                       and r["batch"] == top and r["num_agents"] == n), key=lambda r: r["height"])  # fmt: skip
        if rows:
            ax.loglog(
                [r["height"] for r in rows],
                [r["env_steps_per_s"] for r in rows],
                "-o",
                label=f"n={n}",
            )
    ax.set(xlabel="grid side", ylabel="env-steps/s", title=f"core step vs grid size (B={top})")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 4, 3)
    for n in sorted({r["num_agents"] for r in ga}):
        rows = sorted((r for r in ga if r["num_agents"] == n), key=lambda r: r["population"])
        ax.loglog(
            [r["population"] for r in rows], [r["generation_s"] for r in rows], "-o", label=f"n={n}"
        )
    ax.set(xlabel="population P", ylabel="s / generation", title="GA time vs population")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 4, 4)
    if scaling:
        ax.plot(
            [r["devices"] for r in scaling], [r["env_speedup"] for r in scaling], "-o", label="env"
        )
        ax.plot(
            [r["devices"] for r in scaling], [r["ga_speedup"] for r in scaling], "-s", label="GA"
        )
    ax.set(xlabel="devices (forced host)", ylabel="speed-up vs 1", title="device scaling")
    ax.legend(fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


def fmt(x: float | None) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:,.1f}"


def markdown(document: dict, png: str) -> str:
    lines = [f"# jaxgen benchmark suite, {document['date']} ({document['mode']})", "",
             f"jaxgen {document['metadata'].get('jaxgen', '?')}; wall time"
             f" {document['wall_s']:.0f} s. Parts: " + ", ".join(document["parts"]) + ".", "",
             "## Peer ratios", ""]  # fmt: skip
    checks = [
        (c["comparison"], "—" if c.get("ratio") is None else f"{fmt(c['ratio'])}x",
         f"{fmt(c.get('target'))}x", c["status"])
        for c in document["checks"]
    ]  # fmt: skip
    lines.append(md_table(("comparison", "ratio", "target", "status"), checks))
    lines += ["## NumPy peer (plain NumPy, same rules; Python loop over envs)", ""]
    numpy_rows = [(r["num_agents"], f"{r['env_steps_per_s']:,.0f}") for r in document["numpy_peer"]]
    lines.append(md_table(("n", "env-steps/s"), numpy_rows))
    scaling = document["results"].get("device_scaling", {}).get("rows", [])
    if scaling:
        lines += ["## Device scaling (forced host devices on this CPU)", ""]
        columns = ("devices", "env-steps/s", "speed-up", "GA individuals/s", "speed-up")
        rows = [(r["devices"], f"{r['env_steps_per_s']:,.0f}", f"{r['env_speedup']:.2f}",
                 f"{r['individuals_per_s']:.1f}", f"{r['ga_speedup']:.2f}") for r in scaling]  # fmt: skip
        lines.append(md_table(columns, rows))
    lines += [f"![plots]({png})", ""]
    return "\n".join(lines)


def numpy_peer_rows(quick: bool) -> list[dict]:
    """The NumPy peer's env-steps/s at n = 1 and 3 (10x10), in this process."""
    rows = []
    for n in (1, 3):
        envs, steps = (16, 20) if quick else (64, 50)
        rate = numpy_peer.steps_per_second(10, 10, n, envs, steps)
        rows.append({"num_agents": n, "env_steps_per_s": rate, "envs": envs, "steps": steps})
        print(f"numpy peer n={n}: {rate:,.0f} env-steps/s")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(
        __doc__, "suite", quick="every part small (CI)", out=RESULTS_DIR,
        out_help="output folder: <date>.json, .md, .png and <date>-parts/",
    )  # fmt: skip
    parser.add_argument("--out-dir", dest="out", type=Path, default=argparse.SUPPRESS,
                        help="the same as --out")  # fmt: skip
    args = parser.parse_args(argv)
    run = BenchRun("suite", args.quick)
    date = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d")
    stem = f"{date}{'-quick' if args.quick else ''}"
    folder = args.out / f"{stem}-parts"
    folder.mkdir(parents=True, exist_ok=True)
    results = {name: run_part(name, extra, folder) for name, extra in parts(args.quick).items()}

    print("$ numpy peer (check against jaxgen, then timing)", flush=True)
    mismatches = numpy_peer.check_against_jaxgen(num_episodes=5 if args.quick else 20)
    numpy_rows = numpy_peer_rows(args.quick)
    checks = summarise(results, numpy_rows, args.quick)
    fields = {
        "date": date,
        "parts": list(results),
        "numpy_peer": numpy_rows,
        "numpy_peer_mismatching_steps": mismatches,
        "checks": checks,
        "results": results,
    }
    document = run.document(fields, packages=("jaxlib", "flax", "numpy", "jumanji"))
    json_path = write_json_atomic(args.out / f"{stem}.json", document)
    png = args.out / f"{stem}.png"
    plots(results, png)
    atomic_write_text(args.out / f"{stem}.md", markdown(document, png.name))
    print()
    for c in checks:
        ratio = "—" if c.get("ratio") is None else f"{fmt(c['ratio'])}x"
        print(f"{c['comparison']}: {ratio} (target {fmt(c.get('target'))}x) {c['status']}")
    print(f"written {json_path}, {stem}.md, {png.name} in {document['wall_s']:.0f} s")
    return 1 if mismatches else 0


if __name__ == "__main__":
    raise SystemExit(main())
