"""The generalisation report (learned-hybrid issue) runs end to end in its quick form."""

import json

import pytest


@pytest.mark.slow  # trains two tiny configs, then evaluates on six map families (~2 min)
def test_generalisation_bench_quick_covers_every_family(tmp_path):
    from bench import generalisation

    out = tmp_path / "gen.json"
    assert generalisation.main(["--quick", "--maps", "4", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    families = set(generalisation.FAMILIES)
    assert {r["family"] for r in rows} == families
    assert len(rows) == len(families) * (1 + len(generalisation.CONFIGS))  # n = 1
    for r in rows:
        assert 0.0 < r["coverage_T"] <= 100.0 and 0.0 < r["coverage_tight"] <= 100.0
        assert r["steps"] == generalisation.family_steps(generalisation.FAMILIES[r["family"]])
        if r["method"] == "greedy":
            assert "minus_greedy_T" not in r
        else:
            d = r["minus_greedy_T"]
            assert d["ci"][0] <= d["mean"] <= d["ci"][1]
    assert {r["steps"] for r in rows} == {100, 121, 196, 256}
