"""bench.ablation_table: the chain of paired differences it derives from dqn_variants files."""

import json

import numpy as np
import pytest

from bench import ablation_table


def _variants(path, rows, sha="abc", seeds=(0, 1, 2)):
    doc = {
        "benchmark": "dqn_variants", "validation_sha256": sha, "seeds": list(seeds),
        "greedy_T100": {"1": 98.0},
        "rows": [{"num_agents": 1, "variant": name, "changes": changes,
                  "coverage_T100": float(np.mean(per_seed)), "ci": [0.0, 100.0],
                  "train_s": 1.0, "per_seed": per_seed,
                  "vs_greedy": {"mean": 0.0, "ci": [-1.0, 1.0], "excludes_zero": False}}
                 for name, changes, per_seed in rows],
    }  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


def test_the_chain_pairs_each_step_with_the_previous_and_the_first(tmp_path):
    a = _variants(tmp_path / "a.json", [("base", {}, [90.0, 91.0, 92.0]),
                                        ("bias", {"planner_bias": 1}, [95.0, 95.5, 96.5])])  # fmt: skip
    b = _variants(tmp_path / "b.json", [("base", {}, [90.0, 91.0, 92.0]),
                                        ("upd", {"planner_bias": 1, "train_every": 1},
                                         [95.0, 96.0, 97.0])])  # fmt: skip
    out = tmp_path / "chain.json"
    ablation_table.main([str(a), str(b), "--chain", "base", "bias", "upd", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["variant"] for r in rows] == ["base", "bias", "upd"]
    assert rows[0]["vs_previous"] is None and rows[0]["adds"] == {}
    assert rows[1]["vs_previous"]["mean"] == pytest.approx(np.mean([5.0, 4.5, 4.5]))
    assert rows[1]["vs_previous"]["excludes_zero"]
    # Each step names only what it adds to the step before.
    assert rows[2]["adds"] == {"train_every": 1}
    assert rows[2]["vs_previous"]["mean"] == pytest.approx(np.mean([0.0, 0.5, 0.5]))
    assert not rows[2]["vs_previous"]["excludes_zero"]  # the interval includes 0
    assert rows[2]["vs_first"]["mean"] == pytest.approx(5.0)
    assert "| 1 | upd | train_every=1 |" in out.with_suffix(".md").read_text()


def test_files_of_other_maps_or_a_missing_variant_exit_2(tmp_path, capsys):
    a = _variants(tmp_path / "a.json", [("base", {}, [90.0, 91.0, 92.0])])
    b = _variants(tmp_path / "b.json", [("x", {}, [90.0, 91.0, 92.0])], sha="other")
    out = str(tmp_path / "o.json")
    for args in ([str(a), str(b), "--chain", "base", "x"], [str(a), "--chain", "base", "y"]):
        with pytest.raises(SystemExit) as exit_:
            ablation_table.main([*args, "--out", out])
        assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "other maps or seeds" in err and "no n has every variant" in err
