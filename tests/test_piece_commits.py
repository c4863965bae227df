"""The commit each piece of a resumed study was computed at (``meta.piece_commits``)."""

import json

from jaxgen.experiments.outputs import reused_commits
from jaxgen.experiments.reproduce import _saved_commits

OLD = {"git_commit": "a" * 40, "git_dirty": False}
NEW = {"git_commit": "b" * 40, "git_dirty": False}


def test_pieces_of_an_earlier_run_get_its_commit_and_kept_records_win(tmp_path):
    parts = tmp_path / "parts"
    parts.mkdir()
    # The earlier run computed baselines-n1 and ga-n1 and reused train_ddqn-n1 from a third.
    earlier = {"meta": {**OLD, "pieces_reused": ["train_ddqn-n1"],
                        "piece_wall_time_s": {"baselines-n1": 1.0, "ga-n1": 2.0,
                                              "train_ddqn-n1": 3.0}}}  # fmt: skip
    (tmp_path / "results.json").write_text(json.dumps(earlier))
    assert _saved_commits(tmp_path, parts / "commits.json") == {"baselines-n1": OLD, "ga-n1": OLD}
    kept = {"ga-n1": NEW, "train_ddqn-n1": NEW}
    (parts / "commits.json").write_text(json.dumps(kept))
    assert _saved_commits(tmp_path, parts / "commits.json") == {
        "baselines-n1": OLD, "ga-n1": NEW, "train_ddqn-n1": NEW,
    }  # fmt: skip
    assert _saved_commits(tmp_path / "nothing", tmp_path / "nothing" / "commits.json") == {}


def test_table_header_names_the_reused_commits_only():
    own = {**NEW, "piece_commits": {"a-n1": NEW, "b-n1": NEW}}
    assert reused_commits(own) == ""
    assert reused_commits({**NEW}) == ""  # files from before the record
    mixed = {**NEW, "piece_commits": {"a-n1": OLD, "b-n1": OLD, "c-n1": NEW,
                                      "d-n1": {"git_commit": None, "git_dirty": None}}}  # fmt: skip
    text = reused_commits(mixed)
    assert text == (" (reused: 2 pieces from `aaaaaaa`, 1 pieces from an unknown commit,"
                    " `meta.piece_commits`)")  # fmt: skip
