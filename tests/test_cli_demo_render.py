"""Rendering (PNG, GIF, orientation on non-square grids) and the ``jaxgen demo`` command line."""

import json

import jax
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from jaxgen.baselines import make_rollout, masked_uniform, random_walk
from jaxgen.cli import main
from jaxgen.env import FixedMaps, GridCoverage, coverage, from_ascii, make_generator, render

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# 5 x 7; the only obstacle in the top row is the top-right corner (row 0, column 6).
NON_SQUARE = """
......#
...#...
.#.....
.....#.
SS.....
"""

SQUARE = """
.....
.#...
...#.
.....
SS...
"""

TINY = ["--height", "5", "--width", "7", "--agents", "2", "--steps", "4"]


def _episode(text: str, num_steps: int = 6, num_waypoints: int = 2):
    """(initial state, states stacked over num_steps) of a random-walk rollout on a map."""
    grid_map = from_ascii(text)
    h, w = grid_map.obstacles.shape
    env = GridCoverage(h, w, 2, num_waypoints=num_waypoints, map_generator=FixedMaps(grid_map))
    params = env.default_params

    rollout = jax.jit(make_rollout(env, random_walk(), num_steps, record_states=True))
    state, _, trace = rollout(jax.random.key(0), grid_map, params)
    return state, trace.states


@pytest.fixture(scope="module")
def non_square():
    return _episode(NON_SQUARE)


@pytest.fixture(scope="module")
def square():
    return _episode(SQUARE, num_steps=3)


def _last(states):
    return jax.tree.map(lambda x: x[-1], states)


# ------------------------------------------------------------------------------------ policy


def test_masked_random_policy_respects_mask():
    n = 64
    mask = np.zeros((n, 4), bool)
    mask[:, 2] = True  # only "left" allowed
    mask[0] = False  # no move allowed: uniform over all four
    actions = np.asarray(jax.jit(masked_uniform)(jax.random.key(0), mask))
    assert actions.shape == (n,) and actions.dtype == np.int32
    assert np.all(actions[1:] == 2)
    assert 0 <= actions[0] < 4


# ------------------------------------------------------------------------------------ render


def test_render_square_and_png(square, tmp_path):
    state0, states = square
    fig = render.render(_last(states))
    assert isinstance(fig, Figure)
    path = render.save_png(state0, tmp_path / "sq.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert [p.name for p in tmp_path.iterdir()] == ["sq.png"]  # no temp files left


def test_render_non_square_orientation(non_square, tmp_path):
    state0, _ = non_square
    fig = render.render(state0, title="custom")
    ax = fig.axes[0]
    assert ax.get_title() == "custom"
    image = np.asarray(ax.images[0].get_array())
    assert image.shape == (5, 7, 3)  # (H, W, RGB): rows are rows
    np.testing.assert_allclose(image[0, 6], render.OBSTACLE_RGB)  # top-right obstacle
    np.testing.assert_allclose(image[0, 0], render.FREE_RGB)  # top-left free, uncovered
    assert not np.allclose(image[4, 0], render.FREE_RGB)  # bottom-left start cell is covered

    # In the drawn pixels too: the cell at (row 0, col 6) is black, at (row 0, col 0) white.
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[..., :3]

    def pixel(row, col):
        x, y = ax.transData.transform((col + 0.25, row + 0.25))  # off-centre: avoid markers
        return pixels[int(round(pixels.shape[0] - y)), int(round(x))]

    assert np.all(pixel(0, 6) < 30)
    assert np.all(pixel(0, 0) > 225)
    assert render.save_png(state0, tmp_path / "ns.png").read_bytes()[:8] == PNG_MAGIC


def test_render_into_given_axes(non_square):
    fig = Figure()
    ax = fig.add_subplot()
    assert render.render(_last(non_square[1]), ax=ax) is fig
    assert ax.get_title().startswith("t=6 ")


def test_render_rejects_batched_state(non_square):
    with pytest.raises(ValueError, match="single state"):
        render.render(non_square[1])


def test_animate_writes_gif(non_square, tmp_path):
    _, states = non_square
    path = render.animate(states, tmp_path / "ep.gif", fps=5)
    assert path.read_bytes()[:4] == b"GIF8"
    with Image.open(path) as gif:
        assert gif.n_frames == 6
    assert [p.name for p in tmp_path.iterdir()] == ["ep.gif"]


def test_animate_rejects_unstacked_state(non_square, tmp_path):
    with pytest.raises(ValueError, match="time axis"):
        render.animate(non_square[0], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="fps"):
        render.animate(non_square[1], tmp_path / "x.gif", fps=0)


# ------------------------------------------------------------------------------------ CLI


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "x"
    assert main(["demo", *TINY, "--seed", "7", "--out", str(out)]) == 0
    return out


def test_demo_writes_files(demo_out):
    assert sorted(p.name for p in demo_out.iterdir()) == [
        "episode.gif",
        "episode.png",
        "summary.json",
    ]
    assert (demo_out / "episode.png").read_bytes()[:8] == PNG_MAGIC
    assert (demo_out / "episode.gif").read_bytes()[:4] == b"GIF8"
    summary = json.loads((demo_out / "summary.json").read_text())
    assert summary["seed"] == 7
    assert summary["policy"] == "random_walk"
    # The numbers are the documented episode, recomputed with the library: (map key, rollout
    # key) = split(key(seed)), the random family with room for the agents, a random walk.
    key_map, key_rollout = jax.random.split(jax.random.key(7))
    generator = make_generator("random", 5, 7, min_reachable_cells=2)
    env = GridCoverage(5, 7, 2, max_steps=4, map_generator=generator)
    params = env.default_params.replace(obstacle_density=0.2)
    grid_map = generator(key_map, params)
    _, final, trace = jax.jit(make_rollout(env, random_walk(), 4))(key_rollout, grid_map, params)
    assert summary["coverage_percent"] == round(100 * float(coverage(final)), 4)
    assert summary["coverable_cells"] == int(final.num_coverable)
    assert summary["collisions"] == int(final.collisions.sum()) == int(trace.collisions.sum())
    assert summary["overlap"] == int(final.overlap.sum())
    assert summary["team_return"] == pytest.approx(float(trace.reward.sum()), rel=1e-6)
    assert summary["steps"] == 4
    assert summary["config"]["height"] == 5 and summary["config"]["width"] == 7
    assert summary["map_family"] == "random" and summary["knowledge"] == "private"
    for field in ("jaxgen_version", "jax_version", "collisions", "overlap", "wall_time_s"):
        assert field in summary
    with Image.open(demo_out / "episode.gif") as gif:
        assert gif.n_frames == 5  # the initial state and 4 steps


def test_demo_refuses_non_empty_out_without_force(demo_out, capsys):
    before = (demo_out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(["demo", *TINY, "--out", str(demo_out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "--out" in err and "--force" in err
    assert (demo_out / "summary.json").read_bytes() == before


def test_demo_force_other_map_and_knowledge(tmp_path, capsys):
    out = tmp_path / "y"
    out.mkdir()
    (out / "old.txt").write_text("x")
    args = ["demo", *TINY, "--map", "rooms", "--knowledge", "shared", "--out", str(out)]
    assert main([*args, "--force"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["map_family"] == "rooms" and summary["knowledge"] == "shared"
    assert "coverage" in capsys.readouterr().out  # the summary table


@pytest.mark.parametrize(
    "args, name",
    [
        (["--agents", "0"], "--agents"),
        (["--agents", "36"], "--agents"),  # more agents than the 35 cells
        (["--density", "1.5"], "--density"),
        (["--density", "-0.1"], "--density"),
        (["--density", "nan"], "--density"),
        (["--map", "nope"], "--map"),
        (["--knowledge", "psychic"], "--knowledge"),
        (["--height", "1"], "--height"),
        (["--width", "abc"], "--width"),
        (["--steps", "0"], "--steps"),
        (["--seed", "-1"], "--seed"),
        (["--bogus"], "--bogus"),
    ],
)
def test_demo_bad_args(args, name, tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["demo", *TINY, *args, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("jaxgen: error:")
    assert name in lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists()


def test_demo_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["demo", *TINY, "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--out" in err
    assert main(["demo", *TINY, "--out", str(blocker)]) == 2
    assert "--out" in capsys.readouterr().err


def test_demo_too_many_agents_for_map(tmp_path, capsys):
    # A 3x3 maze has 7 free cells (4 maze cells, 3 carved walls).
    args = ["demo", "--height", "3", "--width", "3", "--agents", "8", "--map", "maze"]
    assert main([*args, "--steps", "2", "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--agents" in err and "Traceback" not in err


def test_main_without_command_and_help(capsys):
    assert main([]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["demo", "--help"]) == 0
    assert "--density" in capsys.readouterr().out
