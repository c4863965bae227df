"""Where a Table 1 study's time goes, piece by piece, from its ``results.json``.

Reads ``meta.piece_wall_time_s`` (every piece's wall time when it was computed) and
``meta.training`` (each training piece's compile-and-trace seconds and its run seconds) and
sums them by kind: baselines, GA search, GA evaluation, each Q-learning row's training (its
compile / trace / cache-load part and its run) and evaluation, and the rest of the process
(set-up, outputs and figures: the wall time minus the pieces, for a run that reused none).

    python -m bench.study_time --study bench/results/reproduce_full/results.json
    python -m bench.study_time --quick   # the committed quick study (bench/results/reproduce_quick/)

(from the repository root; ``--out FILE``: the JSON document).
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

from bench._common import RESULTS_DIR, BenchRun, bench_parser, print_table


def breakdown(doc: dict[str, Any]) -> dict[str, Any]:
    """{kind: seconds} and per-n tables of one study document (``results.json``)."""
    meta = doc["meta"]
    pieces: dict[str, float] = meta["piece_wall_time_s"]
    training: dict[str, dict] = meta.get("training", {})
    kinds: dict[str, float] = defaultdict(float)
    per_n: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for name, seconds in pieces.items():
        match = re.fullmatch(r"(.+)-n(\d+)", name)
        if match is None:
            raise ValueError(f"piece {name!r} is not named KIND-nN")
        kind, n = match.group(1), match.group(2)
        if kind.startswith("train_"):
            row = kind.removeprefix("train_")
            compile_s = float(training.get(f"{row}-n{n}", {}).get("compile_s", 0.0))
            parts = {
                f"train {row}: compile/trace": compile_s,
                f"train {row}: run": seconds - compile_s,
            }
        elif kind == "baselines" or kind.startswith("ga_search"):  # ga_search(_waypoints_only)
            parts = {kind.replace("_", " "): seconds}
        else:
            parts = {f"evaluate {kind}": seconds}
        for part, value in parts.items():
            kinds[part] += value
            per_n[n][part] += value
    study = sum(pieces.values())
    reused = bool(meta.get("pieces_reused"))
    rest = None if reused else float(meta["wall_time_s"]) - study
    return {
        "study_commit": meta.get("git_commit"),
        "wall_time_s": meta.get("wall_time_s"),
        "study_time_s": study,
        "process_rest_s": rest,
        "pieces_reused": reused,
        "by_kind_s": dict(sorted(kinds.items(), key=lambda kv: -kv[1])),
        "by_n_s": {n: dict(v) for n, v in sorted(per_n.items(), key=lambda kv: int(kv[0]))},
    }


def main(argv=None) -> int:
    parser = bench_parser(
        __doc__, "study_time", quick="the committed quick study",
        out=RESULTS_DIR / "study_time.json", out_help="the JSON document",
    )  # fmt: skip
    parser.add_argument("--study", type=Path, default=None, help="a study's results.json")
    args = parser.parse_args(argv)
    path = (
        args.study
        or RESULTS_DIR / ("reproduce_quick" if args.quick else "reproduce_full") / "results.json"
    )
    if not path.is_file():
        parser.error(f"--study {path}: no such file")
    run = BenchRun("study_time", args.quick)
    found = breakdown(json.loads(path.read_text()))
    total = found["study_time_s"]
    rows = [[k, f"{v:.1f}", f"{100 * v / total:.1f}%"] for k, v in found["by_kind_s"].items()]
    if found["process_rest_s"] is not None:
        rows.append(["rest of the process (set-up, outputs, figures)",
                     f"{found['process_rest_s']:.1f}", ""])  # fmt: skip
    print_table(
        run.console,
        f"{path}: {total:.0f} s of pieces (wall {found['wall_time_s']:.0f} s)",
        ["piece", "seconds", "share of pieces"],
        rows,
        numeric=["seconds", "share of pieces"],
    )
    run.finish(args.out, {"study_results": str(path), **found})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
