"""The benchmark suite runs end to end in --quick mode and writes its JSON, Markdown and plot."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench import numpy_peer

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.peers
def test_numpy_peer_follows_the_same_rules_as_jaxgen():
    assert numpy_peer.check_against_jaxgen(num_episodes=6, num_steps=25) == 0


@pytest.mark.slow
@pytest.mark.peers
def test_suite_quick_end_to_end(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "bench.suite", "--quick", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=1800, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    (doc_path,) = tmp_path.glob("*-quick.json")
    doc = json.loads(doc_path.read_text())
    assert doc["mode"] == "quick" and doc["numpy_peer_mismatching_steps"] == 0
    assert set(doc["parts"]) == {
        "env_throughput",
        "ga_throughput",
        "train_throughput",
        "device_scaling",
        "grid_peers",
        "rejax_peer",
    }
    for name in doc["parts"]:
        assert "error" not in doc["results"][name], doc["results"][name]
    assert [r["devices"] for r in doc["results"]["device_scaling"]["rows"]] == [1, 2]
    numpy_checks = [c for c in doc["checks"] if "NumPy peer" in c["comparison"]]
    assert numpy_checks and all(c["ratio"] > 0 for c in numpy_checks)
    assert doc_path.with_suffix(".md").read_text().startswith("# jaxgen benchmark suite")
    assert doc_path.with_suffix(".png").stat().st_size > 0


def test_bench_documents_record_the_commit_they_started_from(monkeypatch):
    from bench import _common

    states = iter([{"git_commit": "a" * 40, "git_dirty": False}])
    monkeypatch.setattr(_common, "git_provenance", lambda: next(states))
    run = _common.BenchRun("probe", quick=True)
    # The checkout changes while the run goes on (an edit, a commit): the start state is the
    # run's provenance, the end state is recorded beside it.
    end = {"git_commit": "b" * 40, "git_dirty": True}
    monkeypatch.setattr(_common, "git_provenance", lambda: end)
    meta = run.document({})["metadata"]
    assert meta["git_commit"] == "a" * 40 and meta["git_dirty"] is False
    assert meta["git_at_end"] == end
    # Unchanged: no extra field.
    monkeypatch.setattr(_common, "git_provenance", lambda: {"git_commit": "a" * 40,
                                                            "git_dirty": False})  # fmt: skip
    assert "git_at_end" not in run.document({})["metadata"]


def test_train_ab_names_a_revision_that_is_not_a_commit(tmp_path, capsys):
    from bench import train_ab

    code = train_ab.main(["--base", "no-such-revision", "--out", str(tmp_path / "ab.json")])
    assert code == 2 and not (tmp_path / "ab.json").exists()
    assert capsys.readouterr().err.strip() == (
        "--base: 'no-such-revision' is not a commit of this repository"
    )
