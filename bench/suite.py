"""The whole benchmark suite in one run: ``bench/results/<date>.json``, ``<date>.md`` and plots.

Runs, each as its own process (so every part starts with a fresh JAX), writing into one folder:

  * env throughput vs jumanji's Cleaner (``env_throughput.py``): grid 10..64, agents 1..16,
    B up to 4096;
  * GA throughput vs population (``ga_throughput.py``);
  * training throughput vs Stable-Baselines3 DQN on jaxgen's Gymnasium adapter
    (``train_throughput.py``; skipped with a note where SB3/torch are not installed);
  * device scaling 1/2/4/8 forced host devices (``device_scaling.py``);
  * the plain NumPy implementation of the same rules (``numpy_peer.py``), compared with jaxgen's
    core step at B = 4096 in this run.

Each peer comparison prints its ratio and the target. ``--quick`` runs every part small (CI).

    python bench/suite.py [--quick] [--out-dir bench/results]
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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench import numpy_peer  # noqa: E402
from bench._common import machine_metadata, write_json_atomic  # noqa: E402
from jaxgen._files import atomic_write_bytes, atomic_write_text  # noqa: E402

TARGETS = {"train_vs_sb3": 100.0, "core_vs_cleaner": 10.0, "core_vs_numpy": 1000.0}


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
            "train_throughput": ["--quick", "--no-profile"],
            "device_scaling": ["--quick"],
        }
    return {
        "env_throughput": [
            "--grids", "10", "16", "32", "64", "--agents", "1", "3", "8", "16",
            "--batches", "1", "64", "1024", "4096", "--repeats", "2",
        ],
        "ga_throughput": [],
        "train_throughput": [],
        "device_scaling": [],
    }  # fmt: skip


def run_part(name: str, args: list[str], folder: Path) -> dict:
    out = folder / f"{name}.json"
    cmd = [sys.executable, str(ROOT / "bench" / f"{name}.py"), *args, "--out", str(out)]
    print(f"$ {' '.join(cmd[1:])}", flush=True)
    start = time.perf_counter()
    code = subprocess.call(cmd)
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
             "## Peer ratios", "", "| comparison | ratio | target | status |", "|---|---|---|---|"]  # fmt: skip
    for c in document["checks"]:
        ratio = "—" if c.get("ratio") is None else f"{fmt(c['ratio'])}x"
        lines.append(f"| {c['comparison']} | {ratio} | {fmt(c.get('target'))}x | {c['status']} |")
    lines += ["", "## NumPy peer (plain NumPy, same rules; Python loop over envs)", "",
              "| n | env-steps/s |", "|---|---|"]  # fmt: skip
    for row in document["numpy_peer"]:
        lines.append(f"| {row['num_agents']} | {row['env_steps_per_s']:,.0f} |")
    scaling = document["results"].get("device_scaling", {}).get("rows", [])
    if scaling:
        lines += ["", "## Device scaling (forced host devices on this CPU)", "",
                  "| devices | env-steps/s | speed-up | GA individuals/s | speed-up |", "|---|---|---|---|---|"]  # fmt: skip
        for r in scaling:
            lines.append(f"| {r['devices']} | {r['env_steps_per_s']:,.0f} | {r['env_speedup']:.2f} |"
                         f" {r['individuals_per_s']:.1f} | {r['ga_speedup']:.2f} |")  # fmt: skip
    lines += ["", f"![plots]({png})", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every part small (CI)")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "bench" / "results")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    date = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d")
    stem = f"{date}{'-quick' if args.quick else ''}"
    folder = args.out_dir / f"{stem}-parts"
    folder.mkdir(parents=True, exist_ok=True)
    results = {name: run_part(name, extra, folder) for name, extra in parts(args.quick).items()}

    print("$ numpy peer (check against jaxgen, then timing)", flush=True)
    mismatches = numpy_peer.check_against_jaxgen(num_episodes=5 if args.quick else 20)
    numpy_rows = []
    for n in (1, 3):
        envs, steps = (16, 20) if args.quick else (64, 50)
        rate = numpy_peer.steps_per_second(10, 10, n, envs, steps)
        numpy_rows.append({"num_agents": n, "env_steps_per_s": rate, "envs": envs, "steps": steps})
        print(f"numpy peer n={n}: {rate:,.0f} env-steps/s")
    checks = summarise(results, numpy_rows, args.quick)
    document = {
        "benchmark": "suite",
        "date": date,
        "mode": "quick" if args.quick else "full",
        "parts": list(results),
        "numpy_peer": numpy_rows,
        "numpy_peer_mismatching_steps": mismatches,
        "checks": checks,
        "results": results,
        "wall_s": time.perf_counter() - start,
        "metadata": machine_metadata(("jaxlib", "flax", "numpy", "jumanji")),
    }
    json_path = write_json_atomic(args.out_dir / f"{stem}.json", document)
    png = args.out_dir / f"{stem}.png"
    plots(results, png)
    atomic_write_text(args.out_dir / f"{stem}.md", markdown(document, png.name))
    print()
    for c in checks:
        ratio = "—" if c.get("ratio") is None else f"{fmt(c['ratio'])}x"
        print(f"{c['comparison']}: {ratio} (target {fmt(c.get('target'))}x) {c['status']}")
    print(f"written {json_path}, {stem}.md, {png.name} in {document['wall_s']:.0f} s")
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
