#!/usr/bin/env python3
"""Writes ``bench/results/README.md`` and ``studies/results/README.md``: every committed result of
the speed benchmarks (and the study runs) and of the research studies, what it measures, the
command that makes it today and the commit that produced it (read from the file; where a file does
not record one, the commit that added it, marked as such).

    .venv/bin/python scripts/results_index.py          # rewrite both indexes
    .venv/bin/python scripts/results_index.py --check  # exit 1 if an index is out of date

``tests/test_layout.py`` checks that every entry of both folders is described here and that the
committed indexes are what this script writes.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (entry, what it measures, command). An entry is a file or folder of its results folder; files
# that share a stem (x.json, x.md, x.png) are one entry, named by the stem.
BENCH_ENTRIES: tuple[tuple[str, str, str], ...] = (
    # -- the study
    (
        "reproduce_full",
        "Table 1, the full study: n = 1..5, 5 seeds, 1000 held-out maps (README's Table 1)",
        "jaxgen reproduce --out DIR",
    ),
    (
        "reproduce_quick",
        "the quick study (`scripts/reproduce`) on a fresh clone, cold and warm compile cache",
        "scripts/reproduce",
    ),
    (
        "reproduce_quick_compile",
        "where a warm quick study's compile time goes: tracing, lowering, loading cached"
        " programs, compiling (before and after the cache kept small programs)",
        "JAX_LOG_COMPILES=1 jaxgen reproduce --quick --no-progress > run.log 2>&1;"
        " python3 scripts/compile_log.py run.log",
    ),
    (
        "reproduce_plus",
        "a partial study re-run of the `ddqn+` row (hints)",
        "jaxgen reproduce --only ddqn+ --out DIR",
    ),
    (
        "reproduce_ablations",
        "the full-size ablation of the paper's Double DQN claim: plain DQN (`dqn`) beside Double"
        " DQN (`ddqn`) on the paper's state, n = 1..5, 5 seeds, 1000 held-out maps, paired by seed",
        "jaxgen reproduce --ablations --only ddqn dqn --out bench/results/reproduce_ablations",
    ),
    (
        "reproduce_ablations_obs",
        "the full-size ablation of the observation: DDQN-only on the hints (`ddqn+`) and on the"
        " egocentric window (`ddqn_window`), n = 1..5, 5 seeds, 1000 held-out maps, paired by seed;"
        " `paired_*.json`: each against the paper state's `ddqn` of `reproduce_ablations`"
        " (scripts/pair_runs.py)",
        "jaxgen reproduce --ablations --only ddqn+ ddqn_window"
        " --out bench/results/reproduce_ablations_obs; scripts/pair_runs.py A ddqn+ B ddqn",
    ),
    (
        "reproduce_ablations_ga",
        "the GA+ ablations at full size: plain DQN (`ga_dqn`) and the egocentric window"
        " (`ga_ddqn_window`) with the GA's waypoints, n = 1..5, 5 seeds, 1000 held-out maps;"
        " `paired_*.json`: the full study's `ga_ddqn` minus each, paired by seed"
        " (scripts/pair_runs.py)",
        "jaxgen reproduce --ablations --only ga_dqn --out DIR; jaxgen reproduce --ablations"
        " --only ga_ddqn_window --out DIR; scripts/pair_runs.py"
        " bench/results/reproduce_full/results.json ga_ddqn DIR/results.json ROW",
    ),
    (
        "reproduce_fig34",
        "the paper's Figures 3/4 with the DRL stage: `random_waypoints_ddqn` (each seed's k"
        " cells uniform over the grid in place of W*, trained and evaluated as `ga_ddqn`), n ="
        " 1..5, 5 seeds, 1000 held-out maps; `paired_ga_ddqn_random_waypoints_ddqn.json`: the"
        " full study's `ga_ddqn` minus it, paired by seed (scripts/pair_runs.py)",
        "jaxgen reproduce --ablations --only random_waypoints_ddqn --out"
        " bench/results/reproduce_fig34; scripts/pair_runs.py"
        " bench/results/reproduce_full/results.json ga_ddqn"
        " bench/results/reproduce_fig34/results.json random_waypoints_ddqn",
    ),
    (
        "study_time_full",
        "where the full study's time went, piece by piece",
        "python -m bench.study_time --study bench/results/reproduce_full/results.json",
    ),
    (
        "study_floor",
        "the full study's training FLOPs and its least training time at the best GEMM rate",
        "python -m bench.study_floor",
    ),
    ("study_floor_quick", "the same for the quick study", "python -m bench.study_floor --quick"),
    (
        "fresh_clone_6bb7d8b",
        "the README's two commands on a fresh clone: the fast tests, the quick study cold and warm",
        "git clone ...; scripts/test; scripts/reproduce; scripts/reproduce",
    ),
    (
        "fresh_clone_608feb6",
        "the README's test command on a fresh clone at the end of the day (665 s, target missed)",
        "git clone ...; scripts/test",
    ),
    (
        "fresh_clone_c1be04c",
        "the README's two commands on a fresh clone, a slow hour: tests 559 s, quick study 812 s / 409 s",
        "git clone ...; scripts/test --durations=15; scripts/reproduce; scripts/reproduce",
    ),
    (
        "fresh_clone_92de858",
        "the README's two commands on a fresh clone: tests 564 s (629 s with the install), the"
        " oracle extra's tests, the quick study cold (rows equal; not timed: other runs beside it)",
        "git clone ...; scripts/test; pip install -e .[oracle]; scripts/test -m oracle;"
        " scripts/reproduce",
    ),
    (
        "fresh_clone_ffbc315",
        "the README's two commands on a fresh clone: tests 628 s (728 s with the install), the"
        " oracle extra's tests, the quick study cold (635 s)",
        "git clone ...; scripts/test; pip install -e .[oracle]; scripts/test -m oracle;"
        " scripts/reproduce",
    ),
    (
        "fresh_clone_222a214",
        "the README's two commands on a fresh clone: tests 514 s (604 s with the install), the"
        " oracle extra's tests, the quick study cold",
        "git clone ...; scripts/test; pip install -e .[oracle]; scripts/test -m oracle;"
        " scripts/reproduce",
    ),
    (
        "fresh_clone_1962ba8",
        "the README's two commands on a fresh clone: tests 541 s (619 s with the install), the"
        " oracle extra's tests, the quick study cold",
        "git clone ...; scripts/test; pip install -e .[oracle]; scripts/test -m oracle;"
        " scripts/reproduce",
    ),
    (
        "fresh_clone_fd8d513",
        "CI's steps and the quick study on a fresh clone: tests 500 s (575 s with the install),"
        " CI 2185 s, quick study 778 s cold",
        "git clone ...; scripts/test; scripts/test -m slow; scripts/docs; scripts/reproduce",
    ),
    (
        "fresh_clone_a9a7317",
        "CI's steps on a fresh clone: the fast pass 476 s, the slow pass 1283 s, 1850 s in all",
        "git clone ...; .ci/run",
    ),
    (
        "fresh_clone_ab2d66f",
        "the README's test command on a fresh clone with the faster test compiler flags (516 s)",
        "git clone ...; scripts/test --durations=15",
    ),
    (
        "test_compile_flags",
        "XLA:CPU's default emitters against --xla_cpu_use_fusion_emitters=false on compile-heavy tests",
        "JAXGEN_TEST_XLA_FLAGS=<flags> JAXGEN_TEST_WORKERS=0 scripts/test TESTS (cold cache, A B A B)",
    ),
    (
        "fresh_clone_941aac6",
        "the README's test command and CI's steps on fresh clones (times, slowest tests)",
        "git clone ...; scripts/test; git clone ...; .ci/run",
    ),
    (
        "test_workers",
        "four fast test files in one pytest process and on two pytest-xdist workers (cold cache)",
        "pytest -m 'not slow' FILES; pytest -m 'not slow' -n 2 --dist loadfile FILES",
    ),
    # -- speed
    (
        "2026-12-12",
        "the whole benchmark suite (env vs Cleaner over sizes, GA, training vs SB3, devices, NumPy peer)",
        "python -m bench.suite --out bench/results",
    ),
    (
        "2026-12-12-parts",
        "the parts of that suite run, one file each",
        "python -m bench.suite --out bench/results",
    ),
    (
        "moving",
        "the study with moving obstacles: `jaxgen reproduce` runs with k = 0, 2, 4 random walkers"
        " and 4 patrols (greedy, greedy_split, ga_ddqn, ga_ddqn+; n = 1, 3, 5; 5 seeds; 1000"
        " held-out maps), one folder each",
        "jaxgen reproduce --moving K [--mover-rule patrol] --only greedy greedy_split ga_ddqn"
        " ga_ddqn+ --agents 1 3 5 --out bench/results/moving/<config>",
    ),
    (
        "movers_throughput",
        "the env step with k = 0 and k = 4 movers (random, patrol): env v2's core and auto-reset"
        " paths and the v1 core, 10x10, n = 3, B = 4096, interleaved rounds",
        "python -m bench.movers_throughput",
    ),
    (
        "core_ceiling_v2",
        "env v2 core step vs jumanji's Cleaner (10x10, n = 3, B = 4096), interleaved rounds",
        "python -m bench.core_ceiling",
    ),
    (
        "grid_peers_v2",
        "full step (window / hints / grid) vs Navix and XLand-MiniGrid, B = 4096, v2 and v1",
        "python -m bench.grid_peers",
    ),
    (
        "grid_peers_noise",
        "two back-to-back runs of the same grid-peers code (run-to-run spread)",
        "python -m bench.grid_peers (twice)",
    ),
    (
        "train_ab_ddqn_n1",
        "the full study's `ddqn` training chunk (n = 1, 5 seeds) at 0683e41 and 2724104, alternating processes",
        "python -m bench.train_ab --base 0683e41 --head 2724104 --method ddqn",
    ),
    (
        "train_ab_ddqnplus_n1",
        "the same for `ddqn+` (hints+split), whose program is the same at both commits: the bench's noise",
        "python -m bench.train_ab --base 0683e41 --head 2724104 --method ddqn+",
    ),
    (
        "train_v2",
        "training env-steps/s with env v2 vs v1 at the study's configs",
        "python -m bench.train_v2 --agents 1 3 --repeats 3 --min-time 1.0",
    ),
    (
        "env_throughput",
        "env steps/s vs Cleaner over grid sizes, agents and batch sizes (suite part)",
        "python -m bench.env_throughput",
    ),
    (
        "env_throughput_10x10_n3",
        "v1 env step vs Cleaner at 10x10, n = 3, B = 4096",
        "python -m bench.env_throughput --grids 10 --agents 3 --batches 4096 --repeats 5",
    ),
    (
        "env_memory_cliff",
        "per-env rate from B = 1024 to 4096 at 32x32 and 64x64, n = 16, v1 and v2 paths",
        "python -m bench.env_throughput --no-cleaner --grids 32 64 --agents 16 --batches 1024 4096 --repeats 5",
    ),
    (
        "ga_throughput",
        "GA individuals scored per second vs population",
        "python -m bench.ga_throughput",
    ),
    (
        "device_scaling",
        "env and GA throughput on 1, 2, 4, 8 forced host devices",
        "python -m bench.device_scaling",
    ),
    (
        "train_throughput",
        "DDQN training env-steps/s vs Stable-Baselines3 DQN on the Gymnasium adapter",
        "python -m bench.train_throughput",
    ),
    (
        "train_throughput_numpy_peer",
        "the same with SB3 on the plain NumPy env",
        "python -m bench.train_throughput --sb3-env numpy",
    ),
    (
        "rejax_peer",
        "DDQN training vs rejax's DQN on the gymnax adapter, equal work",
        "python -m bench.rejax_peer",
    ),
    (
        "observation_cost",
        "the auto-reset step reading each observation, B = 256",
        "python -m bench.observation_cost --repeats 5",
    ),
    (
        "observation_cost_noise",
        "back-to-back runs of the observation-cost bench (run-to-run spread)",
        "python -m bench.observation_cost --agents 5 (repeated)",
    ),
    (
        "train_default_split",
        "`jaxgen train` on its defaults (hints+split): training record",
        "jaxgen train --agents 3 --out DIR",
    ),
)

# The research studies' results (studies/*.py). They lived in bench/results/ until the studies
# moved out of bench/: a recorded command there reads `python -m bench.NAME`; today's is below.
STUDY_ENTRIES: tuple[tuple[str, str, str], ...] = (
    (
        "heldout_baselines",
        "baselines on 1000 held-out maps (an earlier protocol: waypoints drawn on coverable cells)",
        "python -m studies.heldout_baselines",
    ),
    (
        "oracle_heldout",
        "the map-knowing oracle beside greedy and greedy_split, held-out maps",
        "python -m studies.oracle --stream heldout",
    ),
    (
        "oracle_v2_validation",
        "oracle v2 (OR-Tools tours, 0.5 s per map) beside the oracle and the online planners, 100"
        " validation maps; its plans in oracle_v2_plans_validation100.npz",
        "python -m studies.oracle --v2 studies/results/oracle_v2_plans_validation100.npz"
        " --time-limit 0.5 --maps 100",
    ),
    (
        "oracle_v2_plans_validation100",
        "oracle v2's per-map plans (OR-Tools, 0.5 s per map) of oracle_v2_validation, reread by a"
        " rerun",
        "python -m studies.oracle --v2 studies/results/oracle_v2_plans_validation100.npz ...",
    ),
    (
        "oracle_v2_heldout",
        "oracle v2 (per map and budget the best of its budget plan, makespan plan and the first"
        " oracle's plan) beside the oracle and the online planners at T25/T50/T100/tight, the"
        " study's 1000 held-out maps, with paired differences; its plans in"
        " oracle_v2_plans_heldout1000.npz; two runs (n = 1-3, n = 4, 5, one core each) merged",
        "python -m studies.oracle --stream heldout --v2 A.npz --time-limit 0.5 --maps 1000"
        " --agents 1 2 3 --out A.json (and 4 5 -> B); python -m studies.oracle --merge A.json"
        " B.json --v2 studies/results/oracle_v2_plans_heldout1000.npz --out"
        " studies/results/oracle_v2_heldout.json",
    ),
    (
        "oracle_v2_plans_heldout1000",
        "oracle v2's per-map plans (OR-Tools, 0.5 s per map and plan: makespan and budget plans) of"
        " oracle_v2_heldout, reread by a rerun",
        "python -m studies.oracle --stream heldout --v2"
        " studies/results/oracle_v2_plans_heldout1000.npz --time-limit 0.5 --maps 1000",
    ),
    (
        "moving_obstacles",
        "which method degrades least as moving obstacles are added (the four runs of"
        " bench/results/moving/ paired with k = 0: planners by map, learned rows by seed)",
        "python -m studies.moving",
    ),
    (
        "gap_closed",
        "oracle v2 against every row of the full study on the same 1000 held-out maps (checked to"
        " be the same episodes), and the share of the greedy_split -> oracle gap ga_ddqn+ closes",
        "python -m studies.gap_closed",
    ),
    (
        "observation_choice",
        "which observation the `+` rows read (validation maps, paired)",
        "python -m studies.observation_choice",
    ),
    (
        "paper_encoders",
        "encoders of the paper state: validation coverage vs training seconds",
        "python -m studies.paper_encoders",
    ),
    (
        "paper_learning",
        "the paper-state `ddqn` row's validation curve at the study's budget",
        "python -m studies.paper_learning",
    ),
    (
        "dqn_learning_n1",
        "DDQN-only (hints), n = 1: coverage vs wall time (held-out maps, before the validation stream)",
        "python -m studies.dqn_learning --agents 1",
    ),
    ("dqn_learning_n35", "the same at n = 3 and 5", "python -m studies.dqn_learning --agents 3 5"),
    (
        "dqn_variants_n1",
        "DDQN variants at n = 1: longer training, more updates, gamma",
        "python -m studies.dqn_variants --agents 1 ...",
    ),
    ("dqn_variants_n3", "the same at n = 3", "python -m studies.dqn_variants --agents 3 ..."),
    (
        "dqn_variants_updates_n3",
        "more updates per env step vs more env steps, n = 3",
        "python -m studies.dqn_variants --agents 3 ...",
    ),
    (
        "dqn_variants_updates_n25",
        "the same at n = 2 and 5",
        "python -m studies.dqn_variants --agents 2 5 ...",
    ),
    (
        "dqn_variants_sweep_n1",
        "an n = 1 hyperparameter sweep",
        "python -m studies.dqn_variants --agents 1 ...",
    ),
    (
        "dqn_variants_prior_n1",
        "a greedy-planner prior inside Q, n = 1",
        "python -m studies.dqn_variants --agents 1 ...",
    ),
    (
        "dqn_variants_target",
        "greedy's target as input, prior or action bias, n = 1 and 3",
        "python -m studies.dqn_variants --agents 1 3 ...",
    ),
    (
        "dqn_variants_bias",
        "smaller biases, the window, 3x steps",
        "python -m studies.dqn_variants --agents 1 3 ...",
    ),
    (
        "dqn_variants_bias_gamma",
        "the bias with longer horizons, n = 1",
        "python -m studies.dqn_variants --agents 1 ...",
    ),
    (
        "dqn_variants_bias_gamma_n3",
        "the same at n = 3",
        "python -m studies.dqn_variants --agents 3 ...",
    ),
    (
        "dqn_variants_plus",
        "what each ingredient of the `+` rows buys, n = 1..5",
        "python -m studies.dqn_variants --agents 1 2 3 4 5 ...",
    ),
    (
        "dqn_variants_unstick",
        "the unstick rule for the trained policy, n = 1..5",
        "python -m studies.dqn_variants --agents 1 2 3 4 5 ...",
    ),
    (
        "dqn_variants_split",
        "greedy_split's target for the bias instead of greedy's, n = 2..5",
        "python -m studies.dqn_variants --agents 2 3 4 5 ...",
    ),
    (
        "ablation_plus",
        "the `+` rows' ablation table (from dqn_variants_plus)",
        "python -m studies.ablation_table studies/results/dqn_variants_plus.json --chain base tb1 tb1u",
    ),
    (
        "ablation_plus_n13",
        "the same with the `target` input alone as a middle step (n = 1, 3)",
        "python -m studies.ablation_table studies/results/dqn_variants_target.json ...",
    ),
    (
        "ablation_unstick",
        "the unstick rule's ablation table (from dqn_variants_unstick)",
        "python -m studies.ablation_table studies/results/dqn_variants_unstick.json --chain tb1 tb1s10",
    ),
    (
        "hint_followers",
        "what the hint features alone can express (no learning)",
        "python -m studies.hint_followers",
    ),
    (
        "generalisation",
        "policies trained on the paper family, evaluated on six families",
        "python -m studies.generalisation",
    ),
    (
        "generalisation_paper",
        "the paper-state policies (grid state, multiscale encoder) trained on the paper family,"
        " evaluated beside greedy on eight families (7x13, 16x16, 32x32, mazes, rooms, densities"
        " 0.1 / 0.3), n = 1 and 3, 5 seeds, 200 held-out maps each",
        "python -m studies.generalisation --configs ddqn --agents 1 3 --maps 200",
    ),
    (
        "ga_horizon",
        "the GA's rollout horizon per n (validation maps)",
        "python -m studies.ga_horizon",
    ),
    (
        "ga_fitness",
        "the GA's fitness for the paper's GA column: frontier or waypoints-only rollouts, or"
        " geometric (validation maps)",
        "python -m studies.ga_fitness",
    ),
    (
        "ga_fitness_hybrid",
        "the GA's fitness for GA+DDQN: the paper's geometric W_c / W_o vs the study's rollouts,"
        " each W* followed by the ga_ddqn network's training (n = 1, 3, 5; validation maps)",
        "python -m studies.ga_fitness_hybrid",
    ),
    ("ippo_jaxmarl", "IPPO on the JaxMARL adapter, n = 3", "python -m studies.ippo_jaxmarl"),
    ("ippo_jaxmarl_n1", "the same at n = 1", "python -m studies.ippo_jaxmarl --agents 1"),
    ("ippo_jaxmarl_n5", "the same at n = 5", "python -m studies.ippo_jaxmarl --agents 5"),
)

_COMMIT_KEYS = ("git_commit", "study_commit", "commit")


def _recorded_commit(doc: object, depth: int = 0) -> str | None:
    if isinstance(doc, dict):
        for key in _COMMIT_KEYS:
            value = doc.get(key)
            if isinstance(value, str) and re.fullmatch(r"[0-9a-f]{7,40}", value):
                return value[:7]
        if depth < 3:
            for value in doc.values():
                found = _recorded_commit(value, depth + 1)
                if found:
                    return found
    return None


# Each indexed folder (relative to the repository root): its entries, the index's heading, the
# sentences that end its preamble, and the folder its results lived in before (so that "added in"
# names the commit that added a result, not the one that moved it).
FOLDERS: dict[str, tuple[tuple[tuple[str, str, str], ...], str, str, str | None]] = {
    "bench/results": (
        BENCH_ENTRIES,
        "every committed benchmark result and study run",
        "Speed results are from this project's 2-core CPU. The research studies' results are in"
        " `studies/results/`.",
        None,
    ),
    "studies/results": (
        STUDY_ENTRIES,
        "every committed research-study result",
        "A research study (`python -m studies.NAME`) measures quality: coverage on validation or"
        " held-out maps. These results lived in `bench/results/` until the studies left `bench/`,"
        " so the command recorded inside a file may read `python -m bench.NAME`; **command** is"
        " today's. Benchmark (speed) results are in `bench/results/`.",
        "bench/results",
    ),
}


def _paths(folder: str, entry: str) -> list[Path]:
    results = ROOT / folder
    if (results / entry).is_dir():
        return sorted(p for p in (results / entry).rglob("*") if p.is_file())
    return sorted(p for p in results.glob(f"{entry}.*") if p.is_file())


def commit_of(folder: str, entry: str) -> str:
    """The commit an entry records ("abc1234"), else "added in abc1234" from git."""
    found = set()
    for path in _paths(folder, entry):
        if path.suffix == ".json":
            commit = _recorded_commit(json.loads(path.read_text()))
            if commit:
                found.add(commit)
    if found:
        return ", ".join(sorted(found))
    former = FOLDERS[folder][3]
    # With the former folder in the pathspec, git sees the move as a rename (not an addition).
    where = [f"{folder}/{entry}*"] + ([f"{former}/{entry}*"] if former else [])
    added = subprocess.run(
        ["git", "log", "-M", "--diff-filter=A", "--format=%h", "-1", "--", *where],
        cwd=ROOT, capture_output=True, text=True, check=False,
    ).stdout.strip()  # fmt: skip
    return f"not recorded; added in {added}" if added else "not recorded"


def entries_on_disk(folder: str) -> set[str]:
    """Every entry of ``folder`` (its subfolders, and file stems), the index itself excluded."""
    results = ROOT / folder
    return {p.name if p.is_dir() else p.name.split(".")[0] for p in results.iterdir()} - {"README"}


def render(folder: str) -> str:
    """The index ``folder/README.md`` of ``FOLDERS[folder]``."""
    entries, heading, note, _ = FOLDERS[folder]
    results = ROOT / folder
    lines = [
        f"# {folder}: {heading}",
        "",
        *textwrap.wrap(
            "Generated by `scripts/results_index.py` (do not edit by hand). Each entry is a file"
            " (its `.json`, and the `.md` / `.png` beside it) or a folder; **commit** is the commit"
            " recorded in the file (the code that produced it), or, where the file does not record"
            " one, the commit that added it. Superseded results are removed; git history keeps"
            f" them. {note}",
            width=100,
            break_on_hyphens=False,
        ),
        "",
        "| entry | what it measures | command | commit |",
        "|---|---|---|---|",
    ]
    for entry, what, command in entries:
        files = [
            p.relative_to(results / entry if (results / entry).is_dir() else results)
            for p in _paths(folder, entry)
        ]
        name = f"`{entry}/`" if (results / entry).is_dir() else ", ".join(f"`{f}`" for f in files)
        lines.append(f"| {name} | {what} | `{command}` | {commit_of(folder, entry)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    check = argv[1:] == ["--check"]
    texts = {}
    for folder, (entries, *_) in FOLDERS.items():
        listed = {entry for entry, _, _ in entries}
        unlisted, missing = entries_on_disk(folder) - listed, listed - entries_on_disk(folder)
        if unlisted or missing:
            print(f"results_index: {folder}: not described: {sorted(unlisted)}; described but"
                  f" absent: {sorted(missing)}", file=sys.stderr)  # fmt: skip
            return 1
        texts[folder] = render(folder)
    for folder, text in texts.items():
        target = ROOT / folder / "README.md"
        if check:
            if not target.is_file() or target.read_text() != text:
                print(f"results_index: {folder}/README.md is out of date; run"
                      " scripts/results_index.py", file=sys.stderr)  # fmt: skip
                return 1
            continue
        tmp = target.with_suffix(".md.tmp")
        tmp.write_text(text)
        tmp.replace(target)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
