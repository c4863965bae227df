"""The research studies (``python -m studies.NAME``): ablation_table's chain of paired differences
from dqn_variants files, dqn_variants' variant parser, and the quick paper_learning and
generalisation runs. (The oracle, hint_followers, heldout_baselines and ippo_jaxmarl studies are
exercised beside what they measure: tests/test_oracle.py, test_experiments_baselines.py,
test_jax_native.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studies import ablation_table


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


def test_dqn_variants_parse_names_fields_and_reject_unknown_ones():
    import argparse

    from studies.dqn_variants import parse_variant

    assert parse_variant("base=") == ("base", {})
    name, changes = parse_variant("big=hidden:256-128,train_every:1,gamma:0.97,steps_x:3")
    assert name == "big"
    assert changes == {"hidden": (256, 128), "train_every": 1, "gamma": 0.97, "steps_x": 3.0}
    assert parse_variant("o=observation:grid+hints,double:false")[1] == {
        "observation": "grid+hints",
        "double": False,
    }
    for bad in ("nameless", "=gamma:0.9", "x=gamma", "x=no_such_field:1"):
        with pytest.raises(argparse.ArgumentTypeError, match="variant|NAME=FIELD"):
            parse_variant(bad)


@pytest.mark.slow
def test_quick_paper_learning_curve_ends_at_zero_and_pairs_every_snapshot(tmp_path: Path) -> None:
    from studies import paper_learning

    out = tmp_path / "pl"
    assert paper_learning.main(["--quick", "--maps", "8", "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["map_stream"] == "validation" and doc["num_maps"] == 8
    (row,) = doc["rows"]
    assert row["num_agents"] == 1 and row["seeds"] == [0]
    assert row["config"]["observation"] == "grid"  # the paper's state, as in Table 1's ddqn row
    curve = row["curve"]
    assert len(curve) >= 2
    steps = [c["env_steps"] for c in curve]
    assert steps == sorted(steps) and steps[-1] == row["env_steps_per_seed"]
    for c in curve:
        for b in paper_learning.BUDGETS:
            assert 0.0 <= c[f"coverage_{b}"] <= 100.0
            lo, hi = c[f"minus_final_{b}"]["ci95"]
            assert lo <= c[f"minus_final_{b}"]["mean"] <= hi
            # The paired difference is that of the per-seed means (one seed here).
            assert c[f"minus_final_{b}"]["mean"] == pytest.approx(
                c[f"coverage_{b}"] - curve[-1][f"coverage_{b}"], abs=1e-9
            )
    assert curve[-1]["minus_final_T100"]["mean"] == 0.0
    assert (out / "curve.png").stat().st_size > 0


@pytest.mark.slow  # trains two tiny configs, then evaluates on eight map families (~3 min)
def test_generalisation_study_quick_covers_every_family(tmp_path):
    """The paper-state config (multiscale encoder) and a hint config, trained on 10x10, run on
    every family, 7x13 and 32x32 included."""
    from studies import generalisation

    out = tmp_path / "gen.json"
    args = ["--quick", "--maps", "4", "--configs", "ddqn", "ddqn+", "--out", str(out)]
    assert generalisation.main(args) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    families = set(generalisation.FAMILIES)
    assert {r["family"] for r in rows} == families
    assert len(rows) == len(families) * 3  # n = 1: greedy, ddqn, ddqn+
    assert {r["method"] for r in rows} == {"greedy", "ddqn", "ddqn+"}
    for r in rows:
        assert 0.0 < r["coverage_T"] <= 100.0 and 0.0 < r["coverage_tight"] <= 100.0
        assert r["steps"] == generalisation.family_steps(generalisation.FAMILIES[r["family"]])
        if r["method"] == "greedy":
            assert "minus_greedy_T" not in r
        else:
            d = r["minus_greedy_T"]
            assert d["ci"][0] <= d["mean"] <= d["ci"][1]
    assert {r["steps"] for r in rows} == {100, 121, 196, 256, 1024}


@pytest.mark.slow  # two GA searches and two tiny trainings at n = 1 (~2 min)
def test_ga_fitness_hybrid_study_quick_pairs_geometric_with_frontier_for_ga_ddqn(tmp_path):
    from studies import ga_fitness_hybrid as study

    out = tmp_path / "gfh.json"
    study.main(["--quick", "--out", str(out)])
    doc = json.loads(out.read_text())
    rows = {(r["num_agents"], r["fitness"]): r for r in doc["rows"]}
    assert set(rows) == {(n, f) for n in study.QUICK.agents for f in study.FITNESSES}
    for r in rows.values():
        assert r["row"] == "ga_ddqn" and all(0.0 <= r[b] <= 100.0 for b in study.BUDGETS)
        assert len(r["best_fitness"]) == len(study.QUICK.seeds)
    assert len(doc["paired_vs_frontier"]) == len(study.QUICK.agents) * len(study.BUDGETS)
    for d in doc["paired_vs_frontier"]:
        assert d["ci"][0] <= d["mean"] <= d["ci"][1]
        base, other = (rows[d["num_agents"], f][d["budget"]] for f in study.FITNESSES)
        assert d["mean"] == pytest.approx(other - base, abs=1e-4)
    assert doc["choice"]["ga_ddqn"] in study.FITNESSES


@pytest.mark.slow  # three GA searches per n, each W* scored twice on 50 maps (~2 min)
def test_ga_fitness_study_quick_pairs_every_fitness_with_the_frontier_one(tmp_path):
    from studies import ga_fitness

    out = tmp_path / "gaf.json"
    ga_fitness.main(["--quick", "--out", str(out)])
    doc = json.loads(out.read_text())
    rows = {(r["num_agents"], r["fitness"], r["row"]): r for r in doc["rows"]}
    agents = ga_fitness.QUICK.agents
    assert set(rows) == {(n, f, r) for n in agents for f in ga_fitness.FITNESSES
                         for r in ga_fitness.ROWS}  # fmt: skip
    for r in rows.values():
        assert all(0.0 <= r[b] <= 100.0 for b in ga_fitness.BUDGETS)
        assert len(r["best_fitness"]) == len(ga_fitness.QUICK.seeds)
    # n = 1, the same W*: the follower that stops covers no more than the one that goes on.
    for f in ga_fitness.FITNESSES:
        assert rows[1, f, "ga_waypoints"]["T100"] <= rows[1, f, "ga"]["T100"]
    diffs = doc["paired_vs_frontier"]
    assert len(diffs) == len(agents) * 2 * len(ga_fitness.ROWS) * len(ga_fitness.BUDGETS)
    for d in diffs:
        assert d["ci"][0] <= d["mean"] <= d["ci"][1]
        base = rows[d["num_agents"], "frontier", d["row"]][d["budget"]]
        other = rows[d["num_agents"], d["fitness"], d["row"]][d["budget"]]
        assert d["mean"] == pytest.approx(other - base, abs=1e-4)
    assert set(doc["choice"]) == set(ga_fitness.ROWS)


@pytest.mark.slow  # four tiny study runs at n = 1 (~2 min each), then the comparison
def test_moving_study_pairs_every_run_with_k0(tmp_path):
    """``studies.moving`` over four tiny ``jaxgen reproduce --moving`` runs: every config,
    method and budget has a row, the planners re-evaluated here are the runs' own episodes (it
    checks their means), every change from k0 is paired (planners by map, the learned row by
    seed), and greedy's own change relative to greedy's is absent."""
    from jaxgen.cli import main
    from studies import moving

    for name, extra in (("k0", []), ("k2", ["--moving", "2"]), ("k4", ["--moving", "4"]),
                        ("patrol4", ["--moving", "4", "--mover-rule", "patrol"])):  # fmt: skip
        args = ["reproduce", "--preset", "tiny", "--no-progress", "--no-figures",
                "--only", "greedy", "greedy_split", "ga_ddqn+", *extra,
                "--out", str(tmp_path / name)]  # fmt: skip
        assert main(args) == 0
        env = json.loads((tmp_path / name / "results.json").read_text())["meta"]["config"]["env"]
        assert env["moving_obstacles"] == (int(extra[1]) if extra else 0)
    out = tmp_path / "moving.json"
    assert moving.main(["--runs", str(tmp_path), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    keys = {(r["config"], r["method"], r["budget"]) for r in doc["rows"]}
    assert keys == {(c, m, b) for c in moving.CONFIGS for m in ("greedy", "greedy_split",
                    "ga_ddqn+") for b in moving.BUDGETS}  # fmt: skip
    for r in doc["rows"]:
        assert ("minus_k0" in r) == (r["config"] != "k0")
        if r["config"] == "k0":
            continue
        kind = "student_t_over_seeds" if r["method"] == "ga_ddqn+" else "bootstrap_over_maps"
        assert r["minus_k0"]["interval"] == kind
        low, high = r["minus_k0"]["ci"]
        assert low <= r["minus_k0"]["mean"] <= high
        assert (r["change_minus_greedys"] is None) == (r["method"] == "greedy")
    assert {(d["config"], d["budget"]) for d in doc["least_degraded"]} == {
        (c, b) for c in moving.CONFIGS[1:] for b in moving.BUDGETS
    }
    assert out.with_suffix(".md").read_text().startswith("# Coverage with moving obstacles")
    # Runs of other maps are refused (exit 2, one line).
    doc_k2 = json.loads((tmp_path / "k2" / "results.json").read_text())
    doc_k2["meta"]["seeds"] = [7]
    (tmp_path / "k2" / "results.json").write_text(json.dumps(doc_k2))
    with pytest.raises(SystemExit) as exit_info:
        moving.main(["--runs", str(tmp_path), "--out", str(tmp_path / "x.json")])
    assert exit_info.value.code == 2
