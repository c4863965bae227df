"""Compares two ``jaxgen reproduce`` results.json files: same numbers, or exit status 1.

    python scripts/compare_results.py BEFORE/results.json AFTER/results.json

Every section (rows, comparisons, per-seed numbers, the makespan table, the policy list) must be
equal; in ``meta`` only wall times, the commit, the command and the resume record may differ.
Used to show that a speed change leaves ``jaxgen reproduce --quick`` bit-identical.
"""

import json
import sys

a, b = (json.load(open(p)) for p in sys.argv[1:3])
TIMEY = {
    "piece_wall_time_s",
    "study_time_s",
    "wall_time_s",
    "git_commit",
    "git_dirty",
    "command",
    "argv",
    "training",
    "pieces_reused",
    "resumed",
}


def drop_times(value):
    if isinstance(value, dict):
        return {k: drop_times(v) for k, v in value.items() if not k.endswith("wall_time_s")}
    return value


def strip_training(t):  # keep env_steps and final coverage, drop timings
    return {
        k: {kk: vv for kk, vv in v.items() if kk in ("env_steps", "final_train_coverage")}
        for k, v in t.items()
    }


bad = 0
for key in a:
    if key == "meta":
        for mk in sorted(set(a["meta"]) | set(b["meta"])):
            va, vb = a["meta"].get(mk), b["meta"].get(mk)
            if mk == "training":
                va, vb = strip_training(va), strip_training(vb)
            elif mk in TIMEY:
                continue
            if drop_times(va) != drop_times(vb):
                bad += 1
                print("meta differs:", mk, str(va)[:200], "|", str(vb)[:200])
    elif a[key] != b.get(key):
        bad += 1
        print("differs:", key)
print("compared sections:", list(a), "differences:", bad)
sys.exit(1 if bad else 0)
