"""The study commands end to end on a tiny config: reproduce (--force / --resume), train,
evaluate, ga, render, bench, and their argument errors."""

import csv
import json
import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgen
from jaxgen.baselines import greedy_frontier
from jaxgen.cli import main
from jaxgen.env import EnvParams, GridCoverage
from jaxgen.evaluate import BUDGETS as REPRODUCE_BUDGETS
from jaxgen.evaluate import build_map_set, evaluate_policy
from jaxgen.experiments import LEARNED, METHODS, ReproduceConfig

# One agent count, 8 held-out maps, a 4 x 1 GA on 2 maps, B = 8 envs, ~18k env steps per seed.
TINY = ["--preset", "tiny", "--no-progress"]  # tests/test_config.py: the same as the flags
# --agents 1 --maps 8 --seeds 0 1 --train-steps 18000 --ga-population 4 --ga-generations 1
# --ga-maps 2 --num-envs 8


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "run"
    assert main(["reproduce", *TINY, "--out", str(out)]) == 0
    return out


def _rows(out):
    return json.loads((out / "results.json").read_text())["rows"]


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_reproduce_writes_every_output(reproduced):
    for name in (
        "table1.md", "table1.csv", "results.json", "fig3_random_waypoints.png",
        "fig4_ga_waypoints.png", "fig5_ga_fitness.png", "fig6_coverage_vs_agents.png",
        "coverage_vs_steps.png", "hybrid_episode.gif",
    ):  # fmt: skip
        assert (reproduced / name).stat().st_size > 0, name
    doc = json.loads((reproduced / "results.json").read_text())
    assert doc["schema"] == "jaxgen-reproduce-v2"
    rows = doc["rows"]
    assert {(r["method"], r["budget"]) for r in rows} == {
        (m, b) for m in METHODS for b in REPRODUCE_BUDGETS
    }
    assert {r["num_agents"] for r in rows} == {1}
    for row in rows:
        assert set(row) >= {
            "coverage_mean", "coverage_ci", "steps_to_90", "steps_to_100", "overlap",
            "collisions", "makespan_over_lb",
        }  # fmt: skip
        learned = row["method"] in LEARNED
        if row["method"] == "lower_bound":
            assert row["coverage_mean"] is None
        elif learned:  # Student t over 2 seeds, or the seeds' range where it would pass a bound
            low, high = row["coverage_ci"]
            assert low <= row["coverage_mean"] <= high
            seeds = [s[row["budget"]]["coverage_mean"]
                     for s in doc["per_seed"][f"{row['method']}-n1"]]  # fmt: skip
            if row["ci_method"] == "seed_range":
                assert [low, high] == pytest.approx([min(seeds), max(seeds)])
            else:
                assert row["ci_method"] == "student_t"
        else:
            low, high = row["coverage_ci"]
            assert 0.0 <= low <= row["coverage_mean"] <= high <= 100.0
            assert row["ci_method"] == "bootstrap"
        if learned and row["method"] != "lower_bound":
            assert 0.0 <= row["coverage_ci"][0] and row["coverage_ci"][1] <= 100.0
        assert row["ci_over"] == ("seeds" if learned else "maps")
        paper_state = row["method"] in ("ddqn", "ga_ddqn")
        assert (row["observation"] == "grid") == paper_state
        if row["method"] in ("ddqn+", "ga_ddqn+"):
            assert row["observation"] == ReproduceConfig().variant_observation
    meta = doc["meta"]
    assert len(meta["git_commit"]) == 40 and isinstance(meta["git_dirty"], bool)
    assert meta["map_stream"] == "heldout" and set(meta["observation_doc"]) >= {"grid", "hints"}
    pairs = {(c["a"], c["b"], c["budget"]) for c in doc["comparisons"]}
    assert ("ga_ddqn", "ddqn", "T100") in pairs and ("ga_ddqn+", "greedy_split", "tight") in pairs
    for c in doc["comparisons"]:
        assert c["ci"][0] <= c["mean"] <= c["ci"][1] and c["num_agents"] == 1
    common = doc["makespan_common"]["n=1"]["T100"]["all"]
    assert 0 <= common["num_maps"] <= common["of"] == 8 and "random_walk" not in common["methods"]
    ours = doc["makespan_common"]["n=1"]["T100"]["ours_vs_planners"]
    assert ours["methods"] == ["ga_ddqn+", "ga", "greedy", "greedy_split"]
    assert common["num_maps"] <= ours["num_maps"] <= 8
    assert meta["seeds"] == [0, 1] and len(meta["map_set_sha256"]) == 64
    assert meta["jaxgen_version"] and meta["jax_version"] and "waypoint_protocol" in meta
    assert len(doc["per_seed"]["ga_ddqn-n1"]) == 2
    with open(reproduced / "table1.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    text = (reproduced / "table1.md").read_text()
    assert "ga_ddqn" in text and "(paper)" in text and meta["map_set_sha256"] in text
    assert "Paired differences" in text and "common maps" in text and "Student-t" in text


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_existing_folder_is_not_overwritten_without_force(reproduced, capsys):
    before = (reproduced / "results.json").read_bytes()
    assert main(["reproduce", *TINY, "--out", str(reproduced)]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1
    assert (reproduced / "results.json").read_bytes() == before


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_resume_reuses_finished_pieces_and_retrains_lost_ones(reproduced, capsys):
    rows = _rows(reproduced)
    # As if killed after Stage 1: the trained hybrid and its evaluation are gone.
    for name in ("train_ga_ddqn-n1.npz", "ga_ddqn-n1.npz"):
        (reproduced / "parts" / name).unlink()
    assert main(["reproduce", *TINY, "--out", str(reproduced), "--resume", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "reused" in out
    assert _rows(reproduced) == rows  # same seeds, same numbers


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_resumable_pieces_are_npz_never_pickle(reproduced):
    from jaxgen._io import load_tree
    from jaxgen.experiments.reproduce import PART_CLASSES

    parts = reproduced / "parts"
    assert not list(parts.glob("*.pkl")) and len(list(parts.glob("*.npz"))) >= 7
    for path in parts.glob("*.npz"):
        with np.load(path, allow_pickle=False) as data:  # no object arrays anywhere
            assert all(data[k].dtype != object for k in data.files)
    # A stored dataclass is rebuilt only from the reader's own list of classes.
    with pytest.raises(ValueError, match="names a type 'EvalResult' this reader does not build"):
        load_tree(parts / "ga-n1.npz", {k: v for k, v in PART_CLASSES.items() if k != "EvalResult"})
    assert load_tree(parts / "ga-n1.npz", PART_CLASSES).method == "ga"


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_reproduce_policy_files_evaluate_to_their_rows(reproduced, tmp_path):
    doc = json.loads((reproduced / "results.json").read_text())
    listed = {(p["method"], p["seed"]): p for p in doc["policies"]}
    q_rows = {r["method"] for r in doc["rows"] if r["observation"] is not None}
    assert set(listed) == {(m, s) for m in q_rows for s in (0, 1)}
    for method, seed in (("ddqn", 0), ("ga_ddqn", 1)):
        entry = listed[method, seed]
        assert entry["num_agents"] == 1 and entry["waypoints"] == method.startswith("ga_")
        out = tmp_path / f"{method}-{seed}"
        args = ["evaluate", "--policy", str(reproduced / entry["file"]), "--agents", "1",
                "--maps", "8", "--seed", str(doc["meta"]["eval_seed"]), "--out", str(out)]  # fmt: skip
        assert main(args) == 0
        rows = json.loads((out / "results.json").read_text())["rows"]
        got = {r["budget"]: r["coverage_mean"] for r in rows}
        expected = doc["per_seed"][f"{method}-n1"][seed]
        for budget in ("T100", "tight"):  # float32 means in another order: 1e-4 is < one map
            assert got[budget] == pytest.approx(expected[budget]["coverage_mean"], abs=1e-4)
    render_out = tmp_path / "render"
    policy = str(reproduced / listed["ga_ddqn", 0]["file"])
    assert main(["render", "--policy", policy, "--steps", "10", "--out", str(render_out)]) == 0
    summary = json.loads((render_out / "summary.json").read_text())
    assert summary["policy"] == policy and summary["config"]["agents"] == 1


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_resume_with_other_options_is_refused(reproduced, capsys):
    args = [*TINY, "--maps", "9", "--out", str(reproduced), "--resume"]  # the run had 8
    assert main(["reproduce", *args]) == 2
    assert "another config" in capsys.readouterr().err


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_force_reruns_from_scratch_with_the_same_numbers(reproduced, tmp_path):
    rows = _rows(reproduced)
    out = tmp_path / "again"
    out.mkdir()
    (out / "user-notes.txt").write_text("keep me")
    assert main(["reproduce", *TINY, "--out", str(out), "--force", "--no-figures"]) == 0
    assert _rows(out) == rows
    assert (out / "user-notes.txt").read_text() == "keep me"


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_a_results_file_reruns_its_own_config_to_the_same_rows(reproduced, tmp_path):
    results = reproduced / "results.json"
    recorded = json.loads(results.read_text())["meta"]["config"]
    assert ReproduceConfig.from_dict(recorded).to_dict() == recorded  # the whole tree is there
    out = tmp_path / "rerun"
    assert main(["reproduce", "--config", str(results), "--out", str(out), "--no-progress",
                 "--no-figures"]) == 0  # fmt: skip
    assert _rows(out) == _rows(reproduced)


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_waypoints_only_rows_cover_less_than_the_rows_that_go_on_as_greedy(reproduced):
    # n = 1: the same plan, key and moves until the last waypoint, then ga / random_waypoints
    # go on covering while ga_waypoints / random_waypoints_only stop, on every map and budget.
    rows = {(r["method"], r["budget"]): r for r in _rows(reproduced) if r["num_agents"] == 1}
    for stops, goes_on in (("ga_waypoints", "ga"), ("random_waypoints_only", "random_waypoints")):
        for budget in REPRODUCE_BUDGETS:
            assert rows[stops, budget]["coverage_mean"] <= rows[goes_on, budget]["coverage_mean"]
        assert rows[stops, "T100"]["coverage_mean"] < rows[goes_on, "T100"]["coverage_mean"] - 5
    doc = json.loads((reproduced / "results.json").read_text())
    pairs = {(c["a"], c["b"]) for c in doc["comparisons"]}
    assert {("ga_waypoints", "random_waypoints_only"), ("ga", "ga_waypoints")} <= pairs


@pytest.mark.slow  # shares the tiny reproduce run (~3 min)
def test_only_some_rows_gives_the_full_run_s_numbers_for_them(reproduced, tmp_path):
    out = tmp_path / "some"
    assert main(["reproduce", *TINY, "--out", str(out), "--only", "ga_ddqn+", "greedy"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert {r["method"] for r in doc["rows"]} == {"ga_ddqn+", "greedy", "lower_bound"}
    full = json.loads((reproduced / "results.json").read_text())
    kept = [r for r in full["rows"] if r["method"] in ("ga_ddqn+", "greedy", "lower_bound")]
    assert doc["rows"] == kept
    pairs = {(c["a"], c["b"]) for c in doc["comparisons"]}
    assert pairs == {("ga_ddqn+", "greedy")}
    assert [c for c in full["comparisons"] if (c["a"], c["b"]) in pairs] == doc["comparisons"]
    assert doc["meta"]["config"]["only"] == ["ga_ddqn+", "greedy"]
    # No GA-only or paper-state row here: fig4 and fig5 are drawn (the + row has W*), the
    # paper hybrid's GIF is not.
    assert (out / "fig4_ga_waypoints.png").is_file() and (out / "fig5_ga_fitness.png").is_file()
    assert not (out / "hybrid_episode.gif").exists()
    assert main(["reproduce", *TINY, "--out", str(tmp_path / "g"), "--only", "greedy",
                 "--no-figures"]) == 0  # fmt: skip
    assert {r["method"] for r in _rows(tmp_path / "g")} == {"greedy", "lower_bound"}


@pytest.mark.parametrize(
    "args, name",
    [
        (["reproduce", "--agents", "0"], "--agents"),
        (["reproduce", "--agents", "60"], "--agents"),
        (["reproduce", "--agents", "1", "1"], "--agents"),
        (["reproduce", "--maps", "0"], "--maps"),
        (["reproduce", "--density", "1.5"], "--density"),
        (["reproduce", "--seeds", "-1"], "--seeds"),
        (["reproduce", "--ga-population", "0"], "--ga-population"),
        (["reproduce", "--resume"], "--resume"),
        (["reproduce", "--knowledge", "psychic"], "--knowledge"),
        (["reproduce", "--variant-observation", "pixels"], "observation"),
        (["reproduce", "--map-stream", "test"], "--map-stream"),
        (["reproduce", "--set", "variant_dqn.planner_bias"], "an override is PATH=VALUE"),
        (["reproduce", "--set", "variant_dqn.bias=1"], "'bias' is not a DQNConfig field"),
        (["reproduce", "--set", "variant_dqn.train_every=0"], "train_every"),
        (["reproduce", "--set", "paper_dqn.encoder=conv"], "encoder must be one of"),
        (["reproduce", "--set", "dqn.lrr=1"], "'lrr' is not a setting of DQNConfig"),
        (["reproduce", "--set", "ga=3"], "'ga' is a group of settings"),
        (["reproduce", "--set", "env.knowledge=psychic"], "knowledge must be"),
        (["reproduce", "--set", "dqn.mask_actions=yes"], "takes true or false, got 'yes'"),
        (["reproduce", "--preset", "huge"], "--preset must be one of"),
        (["reproduce", "--quick", "--preset", "tiny"], "--quick is --preset quick"),
        (["reproduce", "--config", "missing.json"], "--config missing.json: cannot read it"),
        (["reproduce", "--only", "pixels"], "only must name rows among"),
        (["reproduce", "--moving", "-1"], "moving_obstacles must be an int >= 0, got -1"),
        (["reproduce", "--moving", "100"], "moving_obstacles=100 does not fit"),
        (["reproduce", "--moving", "2", "--mover-rule", "teleport"], "--mover-rule"),
        (["train", "--observation", "grid+grid"], "observation"),
        (["train", "--planner-bias", "-1"], "planner_bias must be a finite number >= 0"),
        (["train", "--observation", "grid", "--planner-bias", "1"], "has none of them"),
        (["train", "--train-every", "0"], "train_every"),
        (["train", "--unstick-prob", "2"], "unstick_prob must be in [0, 1], got 2.0"),
        (["evaluate", "--method", "oracle"], "--method"),
        (["evaluate", "--agents", "0"], "--agents"),
        (["evaluate", "--policy", "/nonexistent/p.msgpack"], "--policy"),
        (["render", "--policy", "/nonexistent/p.msgpack"], "--policy must be one of"),
        (["train", "--train-steps", "0"], "--train-steps"),
        (["train", "--checkpoint-every", "0"], "--checkpoint-every"),
        (["train", "--resume"], "--resume"),  # nothing to resume in the (missing) folder
        (["train", "--maps", "5"], "--maps"),  # train evaluates on no held-out maps
        (["ga", "--population", "1"], "--population"),
        (["reproduce", "--devices", "99"], "--devices"),
        (["bench", "nosuchbench"], "nosuchbench"),
        (["nosuchcommand"], "nosuchcommand"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, name, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "o")] if args[0] != "bench" else args) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxgen: error:") and name in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_unwritable_output_folder_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["reproduce", *TINY, "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.slow  # ga, train, evaluate and render end to end: minutes
def test_ga_train_evaluate_render_commands(tmp_path, capsys):
    ga_out = tmp_path / "ga"
    args = ["--agents", "2", "--population", "4", "--generations", "1", "--ga-maps", "2"]
    assert main(["ga", *args, "--seeds", "0", "1", "--out", str(ga_out)]) == 0
    doc = json.loads((ga_out / "ga.json").read_text())
    assert len(doc["best"]) == 2 and len(doc["best"][0]) == 8  # k(2) = 8 waypoints per seed
    assert (ga_out / "fitness.png").stat().st_size > 0
    # ga.json records the whole config tree; --config reruns it to the same W*, --set on top
    assert doc["config"]["ga"]["population_size"] == 4 and doc["config"]["seeds"] == [0, 1]
    again = tmp_path / "ga-again"
    assert main(["ga", "--config", str(ga_out / "ga.json"), "--out", str(again)]) == 0
    assert json.loads((again / "ga.json").read_text())["best"] == doc["best"]
    assert main(["ga", "--config", str(ga_out / "ga.json"), "--set", "ga.elite=9"]) == 2
    assert "elite" in capsys.readouterr().err

    train_out = tmp_path / "train"
    train = ["--agents", "1", "--train-steps", "18000", "--num-envs", "8", "--no-progress"]
    assert main(["train", *train, "--out", str(train_out)]) == 0
    summary = json.loads((train_out / "training.json").read_text())
    assert summary["method"] == "ddqn" and summary["policies"] == ["policy-seed0.msgpack"]
    assert summary["jaxgen_version"] == jaxgen.__version__ and summary["seeds"] == [0]
    commit = summary["git_commit"]  # None only outside a git checkout
    assert commit is None or (len(commit) == 40 and int(commit, 16) >= 0)
    # 18000 = warm-up 10000 + one chunk of 500 x 2 x 8 = 8000: exact, so no rounding notice
    assert summary["env_steps_per_seed"] == summary["requested_env_steps_per_seed"] == 18000
    assert "rounded" not in capsys.readouterr().out
    assert not (train_out / "checkpoints").exists()  # deleted on completion by default
    assert main(["train", *train, "--out", str(train_out), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err

    eval_out = tmp_path / "eval"
    policy = str(train_out / "policy-seed0.msgpack")
    assert main(["evaluate", "--policy", policy, "--maps", "8", "--out", str(eval_out)]) == 0
    rows = json.loads((eval_out / "results.json").read_text())["rows"]
    assert {r["method"] for r in rows} == {"ddqn"} and len(rows) == 4
    capsys.readouterr()
    other = ["evaluate", "--policy", policy, "--agents", "3", "--out", str(tmp_path / "e3")]
    assert main(other) == 2
    err = capsys.readouterr().err.strip()
    assert "--agents 3" in err and "trained for 1 agent" in err and "\n" not in err
    assert not (tmp_path / "e3").exists()

    render_out = tmp_path / "render"
    render = ["render", "--policy", "greedy", "--agents", "2", "--steps", "20"]
    assert main([*render, "--out", str(render_out)]) == 0
    assert json.loads((render_out / "summary.json").read_text())["policy"] == "greedy"
    shown = capsys.readouterr().out
    assert "jaxgen render" in shown and "jaxgen demo" not in shown  # the summary's title
    assert (render_out / "episode.gif").stat().st_size > 0


MAPS_3 = """
S..#....
S..#..#.
...#..#.
......#.
.####...
........

S.......
S.####..
..#..#..
..#..#..
........
........

SS......
...##...
...##...
........
.#....#.
.#....#.
"""


def test_evaluate_and_render_on_a_map_file_of_hand_drawn_maps(tmp_path, capsys):
    from jaxgen.env import from_ascii

    path = tmp_path / "mine.txt"
    path.write_text(MAPS_3)
    out = tmp_path / "ev"
    assert main(["evaluate", "--method", "greedy", "--agents", "2", "--map-file", str(path),
                 "--out", str(out)]) == 0  # fmt: skip
    doc = json.loads((out / "results.json").read_text())
    rows = {r["budget"]: r for r in doc["rows"]}
    maps = [from_ascii(block) for block in MAPS_3.strip().split("\n\n")]
    grid = jax.tree.map(lambda *xs: jnp.stack(xs), *maps)
    env = GridCoverage(6, 8, 2)
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(0), zlib.crc32(b"eval")), 2)
    expected = evaluate_policy(env, greedy_frontier(env), grid, EnvParams(max_steps=100), key)
    assert rows["T100"]["coverage_mean"] == pytest.approx(expected.summary["T100"].coverage_mean)
    assert "3 maps" in capsys.readouterr().out
    for index in (0, 2):
        render_out = tmp_path / f"render{index}"
        assert main(["render", "--map-file", str(path), "--map-index", str(index), "--agents",
                     "2", "--steps", "15", "--out", str(render_out)]) == 0  # fmt: skip
        summary = json.loads((render_out / "summary.json").read_text())
        assert summary["config"]["map_index"] == index and summary["coverable_cells"] > 30
        assert (render_out / "episode.png").stat().st_size > 0


@pytest.mark.parametrize(
    "text, command, problem",
    [
        ("S...\n....\n\nS..\n.x.\n", "evaluate", "map 1 (line 4): ASCII map row 1 uses 'x'"),
        ("S...\n....\n\nS..\n...\n", "evaluate", "map 1 (line 4) is 2x3, map 0 is 2x4"),
        ("S..\n..\n", "render", "map 0 (line 1): ASCII map is ragged"),
        ("....\n....\n", "evaluate", "map 0 (line 1): ASCII map has no start cell 'S'"),
        ("\n\n", "evaluate", "holds no map"),
        ("S...\n....\n", "evaluate", "fewer candidate start cells"),  # 1 S for 2 agents
        ("SS..\n....\n", "render --map-index 3", "--map-index must be in [0, 0]"),
    ],
)
def test_a_malformed_map_file_exits_2_naming_the_map(text, command, problem, tmp_path, capsys):
    path = tmp_path / "maps.txt"
    path.write_text(text)
    args = [*command.split(), "--map-file", str(path), "--agents", "2", "--out",
            str(tmp_path / "o")]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxgen: error:") and problem in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_evaluate_command_equals_evaluate_policy(tmp_path):
    # A baseline's numbers from the command are evaluate_policy's on the same maps and key: the
    # first 8 held-out maps of seed 0 and the study's key fold_in(fold_in(key(0), crc32("eval")), n).
    out = tmp_path / "greedy"
    shape = ["--agents", "2", "--height", "6", "--width", "7", "--maps", "8"]
    assert main(["evaluate", "--method", "greedy", *shape, "--out", str(out)]) == 0
    assert (out / "coverage.png").stat().st_size > 0
    rows = {row["budget"]: row for row in json.loads((out / "results.json").read_text())["rows"]}
    maps, _ = build_map_set("random", 6, 7, 0.2, seed=0, num_maps=8)
    env = GridCoverage(6, 7, 2)
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(0), zlib.crc32(b"eval")), 2)
    params = EnvParams(obstacle_density=0.2, max_steps=100)
    expected = evaluate_policy(env, greedy_frontier(env), maps, params, key)
    assert set(rows) == set(expected.budgets)
    for name, summary in expected.summary.items():
        for field in ("coverage_mean", "steps_to_90", "collisions"):
            assert rows[name][field] == pytest.approx(getattr(summary, field), rel=1e-9), field
    assert rows["T100"]["steps_to_90"] > 1  # not a trivial episode
    # results.json records the config tree; --config reruns it to the same rows, --set on top
    doc = json.loads((out / "results.json").read_text())
    assert doc["meta"]["config"]["env"]["width"] == 7 and doc["meta"]["config"]["num_maps"] == 8
    again = tmp_path / "again"
    assert main(["evaluate", "--config", str(out / "results.json"), "--out", str(again)]) == 0
    assert json.loads((again / "results.json").read_text())["rows"] == doc["rows"]
    assert main(["evaluate", "--config", str(out / "results.json"), "--set", "seed=-1"]) == 2


def test_the_console_script_turns_on_the_compile_cache_unless_told_off(tmp_path, monkeypatch):
    import jax

    from jaxgen import cli

    before = jax.config.jax_compilation_cache_dir
    before_min = jax.config.jax_persistent_cache_min_compile_time_secs
    try:
        monkeypatch.setenv(cli.COMPILE_CACHE_VARIABLE, "off")
        assert cli.enable_compile_cache() is None
        assert jax.config.jax_compilation_cache_dir == before
        folder = tmp_path / "xla"
        monkeypatch.setenv(cli.COMPILE_CACHE_VARIABLE, str(folder))
        assert cli.enable_compile_cache() == str(folder) and folder.is_dir()
        assert jax.config.jax_compilation_cache_dir == str(folder)
        # every program is kept, also the many that compile in under JAX's default second
        assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before_min)


def test_train_defaults_to_the_plus_rows_configuration(tmp_path):
    from jaxgen.cli import build_parser
    from jaxgen.cli.train import _train_config
    from jaxgen.experiments import ReproduceConfig, TrainConfig

    def dqn(*argv):
        return _train_config(build_parser().parse_args(["train", *argv])).dqn

    plus = ReproduceConfig().dqn_config(1, "ga_ddqn+")
    for name, value in ReproduceConfig().variant_fields().items():
        assert getattr(dqn(), name) == getattr(plus, name) == value, name
    assert dqn().observation == plus.observation and dqn().num_envs == dqn().pool_size == 256
    # Another observation drops the + rows' planner bias (it reads their features) unless given.
    assert dqn("--observation", "grid").planner_bias == 0.0
    assert dqn("--observation", "grid").encoder == "multiscale"  # the paper rows' encoder
    assert dqn("--observation", "hints", "--planner-bias", "2").planner_bias == 2.0
    assert dqn("--train-every", "4").train_every == 4
    assert dqn().unstick_prob == 1.0 and dqn("--unstick-prob", "0").unstick_prob == 0.0
    assert dqn("--observation", "grid").unstick_prob == 1.0  # not tied to the observation
    assert (
        dqn("--num-envs", "8").pool_size == 8
        and dqn("--train-steps", "300000").total_env_steps == 300000
    )
    assert dqn("--set", "dqn.lr=3e-4", "--num-envs", "16").lr == 3e-4
    # --config training.json: the tree it records, the named options and --set on top
    run = TrainConfig(num_agents=2, seeds=(3, 4), waypoints="ga")
    path = tmp_path / "training.json"
    path.write_text(json.dumps({"config": run.to_dict()}))
    parse = build_parser().parse_args
    assert _train_config(parse(["train", "--config", str(path)])) == run
    again = _train_config(
        parse(["train", "--config", str(path), "--seeds", "5", "--set", "env.density=0.1"])
    )
    assert again.seeds == (5,) and again.env.density == 0.1 and again.num_agents == 2
