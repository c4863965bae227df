"""Encoders of the paper's state (``jaxgen.dqn.network``), the seeds'-range interval, and the
README's Table 1 generated from the committed full study."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgen.env import constants

ROOT = Path(__file__).resolve().parents[1]


def _map_with_agent(h: int, w: int, row: int, col: int) -> np.ndarray:
    """bool[H, W, 7]: every cell known free, the agent at (row, col)."""
    m = np.zeros((h, w, len(constants.MAP_CHANNELS)), bool)
    m[..., constants.MAP_FREE] = True
    m[row, col, constants.MAP_SELF] = True
    return m


def test_multiscale_maps_pool_the_centred_planes_by_hand():
    from jaxgen.dqn.network import MULTISCALE_PLANES, multiscale_maps

    m = _map_with_agent(5, 7, 0, 0)  # agent in the top-left corner: off-grid above and left
    m[0, 1, constants.MAP_FREE], m[0, 1, constants.MAP_COVERED] = False, True
    m[1, 1, constants.MAP_FREE], m[1, 1, constants.MAP_OBSTACLE] = False, True
    m[0, 2, constants.MAP_AGENT] = True
    got = np.asarray(multiscale_maps(jnp.asarray(m), 3, 2))  # (2, 3, 3, 5), frame 9 x 9
    assert got.shape == (2, 3, 3, len(MULTISCALE_PLANES)) and got.dtype == np.float32
    plane = {c: i for i, c in enumerate(MULTISCALE_PLANES)}
    fine = got[0]  # 3 x 3 around the agent, at full resolution
    np.testing.assert_array_equal(fine[0, :, plane[constants.MAP_OBSTACLE]], [1, 1, 1])  # row -1
    np.testing.assert_array_equal(fine[:, 0, plane[constants.MAP_OBSTACLE]], [1, 1, 1])  # col -1
    assert fine[1, 2, plane[constants.MAP_COVERED]] == 1.0  # (0, 1) is covered
    assert fine[2, 2, plane[constants.MAP_OBSTACLE]] == 1.0  # (1, 1) is an obstacle
    assert fine[1, 1].sum() == 0.0  # the agent's own cell: known free
    coarse = got[1]  # 3 x 3 blocks of 3 x 3 cells: the 9 x 9 frame
    centre = coarse[1, 1]  # rows -1..1, cols -1..1: 5 off-grid cells, (1, 1) an obstacle
    np.testing.assert_allclose(centre[plane[constants.MAP_OBSTACLE]], 6 / 9)
    np.testing.assert_allclose(centre[plane[constants.MAP_COVERED]], 1 / 9)
    right = coarse[1, 2]  # rows -1..1, cols 2..4: row -1 off-grid, (0, 2) has an agent
    np.testing.assert_allclose(right[plane[constants.MAP_OBSTACLE]], 3 / 9)
    np.testing.assert_allclose(right[plane[constants.MAP_AGENT]], 1 / 9)
    np.testing.assert_array_equal(coarse[0, :, plane[constants.MAP_OBSTACLE]], [1, 1, 1])


def test_multiscale_fine_scale_is_the_centred_map_crop():
    from jaxgen.dqn.network import MULTISCALE_PLANES, centre_on_agent, multiscale_maps

    rng = np.random.default_rng(1)
    m = rng.random((6, 9, len(constants.MAP_CHANNELS))) < 0.4
    m[..., constants.MAP_SELF] = False
    m[4, 2, constants.MAP_SELF] = True
    centred = np.asarray(centre_on_agent(jnp.asarray(m)))  # (11, 17, 7), agent at (5, 8)
    fine = np.asarray(multiscale_maps(jnp.asarray(m), 5, 1))[0]
    np.testing.assert_array_equal(fine, centred[3:8, 6:11][..., list(MULTISCALE_PLANES)])


def _multiscale_reference(m: np.ndarray, size: int, scales: int) -> np.ndarray:
    """numpy, one cell at a time: the agent-centred frame (off-grid cells obstacles) pooled."""
    from jaxgen.dqn.network import MULTISCALE_PLANES, SCALE_FACTOR

    h, w, _ = m.shape
    (r0,), (c0,) = np.nonzero(m[..., constants.MAP_SELF])
    frame = size * SCALE_FACTOR ** (scales - 1)
    pad = (frame - 1) // 2
    planes = np.zeros((frame, frame, len(MULTISCALE_PLANES)))
    for i in range(frame):
        for j in range(frame):
            r, c = r0 + i - pad, c0 + j - pad
            if 0 <= r < h and 0 <= c < w:
                planes[i, j] = m[r, c, list(MULTISCALE_PLANES)]
            else:
                planes[i, j, MULTISCALE_PLANES.index(constants.MAP_OBSTACLE)] = 1
    out = []
    for level in range(scales):
        block = SCALE_FACTOR**level
        start = (frame - size * block) // 2
        crop = planes[start : start + size * block, start : start + size * block]
        out.append(crop.reshape(size, block, size, block, -1).mean(axis=(1, 3)))
    return np.stack(out)


@pytest.mark.parametrize("size, scales", [(3, 3), (5, 2), (1, 1)])
def test_multiscale_batch_matches_a_cell_by_cell_reference(size, scales):
    # (3, 3) reaches 9 x 9 blocks, whose counts do not fit a 4-bit field: the unpacked path.
    from jaxgen.dqn.network import multiscale_batch, multiscale_maps

    rng = np.random.default_rng(size + scales)
    maps = rng.random((4, 6, 9, len(constants.MAP_CHANNELS))) < 0.4
    maps[..., constants.MAP_SELF] = False
    for k, (r, c) in enumerate([(0, 0), (5, 8), (2, 4), (5, 0)]):
        maps[k, r, c, constants.MAP_SELF] = True
    got = np.asarray(jax.jit(multiscale_batch, static_argnums=(1, 2))(maps, size, scales))
    want = np.stack([_multiscale_reference(m, size, scales) for m in maps])
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-6)
    one = np.asarray(multiscale_maps(jnp.asarray(maps[1]), size, scales))
    np.testing.assert_array_equal(one, got[1])


def test_multiscale_network_runs_on_grid_sizes_it_was_not_built_on():
    from jaxgen.dqn import DQNConfig, q_network
    from jaxgen.env import GridCoverage

    config = DQNConfig(observation="grid", encoder="multiscale", hidden=(16,))
    net = q_network(config)
    env_a, env_b = GridCoverage(10, 10, 2), GridCoverage(7, 13, 2)
    obs_a, _ = env_a.reset(jax.random.key(0), env_a.default_params)
    obs_b, _ = env_b.reset(jax.random.key(1), env_b.default_params)
    params = jax.jit(net.init)(jax.random.key(2), obs_a)  # compiled, not op by op
    kernel = params["params"]["Dense_0"]["kernel"]
    assert kernel.shape == (2 * 7 * 7 * 5, 16)
    apply = jax.jit(net.apply)
    q_a, q_b = apply(params, obs_a), apply(params, obs_b)  # the same parameters
    assert q_a.shape == q_b.shape == (2, constants.NUM_ACTIONS)
    assert np.isfinite(np.asarray(q_b)).all()
    dense = q_network(DQNConfig(observation="grid", hidden=(16,)))  # its width is the grid's
    widths = [jax.eval_shape(dense.init, jax.random.key(2), o)["params"]["Dense_0"]["kernel"]
              .shape[0] for o in (obs_a, obs_b)]  # fmt: skip
    assert widths == [19 * 19 * 7, 13 * 25 * 7]


@pytest.mark.parametrize(
    "fields, match",
    [
        (dict(encoder="conv"), r"encoder must be one of \('dense', 'multiscale'\), got 'conv'"),
        (dict(encoder="multiscale", scale_size=6), "scale_size must be odd"),
        (dict(encoder="multiscale", num_scales=0), "num_scales must be an integer >= 1"),
        (dict(encoder="multiscale", centre_grid=False), "needs centre_grid=True"),
    ],
)
def test_encoder_config_rejects_bad_values(fields, match):
    from jaxgen.dqn import DQNConfig

    with pytest.raises(ValueError, match=match):
        DQNConfig(**fields)


def test_policy_files_without_an_encoder_field_load_as_dense():
    from jaxgen.dqn import DQNConfig

    old = DQNConfig().to_dict()
    for name in ("encoder", "scale_size", "num_scales"):
        old.pop(name)
    assert DQNConfig.from_dict(old).encoder == "dense"


def test_seed_intervals_past_100_percent_become_the_seeds_range():
    from jaxgen.evaluate.harness import _summary_over_seeds
    from jaxgen.evaluate.metrics import BudgetSummary

    def summary(coverage: float) -> BudgetSummary:
        ci = {m: (0.0, 0.0) for m in ("coverage", "steps_to_90", "steps_to_100", "reached_90",
                                      "reached_100", "overlap", "collisions")}  # fmt: skip
        return BudgetSummary("T100", 100.0, 10, coverage, (0.0, 0.0), 50.0, 90.0, 1.0, 0.5,
                             0.1, 0.0, float("nan"), ci)  # fmt: skip

    wide = _summary_over_seeds("T100", [summary(99.0), summary(92.0)], None, 10)
    assert wide.coverage_ci_kind == "seed_range" and wide.coverage_ci == (92.0, 99.0)
    narrow = _summary_over_seeds("T100", [summary(60.0), summary(61.0), summary(60.5)], None, 10)
    assert narrow.coverage_ci_kind == "student_t"
    assert narrow.coverage_ci[0] < 60.0 and narrow.coverage_ci[1] > 61.0  # t = 4.30, sd 0.5


def test_readme_table1_is_generated_from_the_committed_full_study():
    from jaxgen.experiments.outputs import README_TABLE_END, README_TABLE_SOURCES, readme_table1

    path, *others = README_TABLE_SOURCES
    doc, *extra = (json.loads((ROOT / p).read_text()) for p in README_TABLE_SOURCES)
    for one in (doc, *extra):
        assert re.fullmatch(r"[0-9a-f]{40}", one["meta"]["git_commit"])
        assert one["meta"]["git_dirty"] is False
    readme = (ROOT / "README.md").read_text()
    found = re.search(r"<!-- table1: .*?" + re.escape(README_TABLE_END), readme, flags=re.S)
    assert found, "README.md has no generated Table 1 (scripts/readme_table1.py)"
    expected = readme_table1(doc, path, list(zip(extra, others, strict=True)))
    assert found.group(0) == expected, "run scripts/readme_table1.py"
    assert f"commit `{doc['meta']['git_commit'][:7]}`" in found.group(0)


def test_study_time_sums_every_piece_once():
    from bench.study_time import breakdown

    doc = {
        "meta": {
            "piece_wall_time_s": {
                "baselines-n1": 3.0,
                "train_ddqn-n1": 10.0,
                "ddqn-n1": 2.0,
                "ga_search-n1": 4.0,
                "ga-n1": 1.0,
            },  # fmt: skip
            "training": {"ddqn-n1": {"compile_s": 6.0}},
            "wall_time_s": 25.0,
            "git_commit": "x",
        }
    }
    found = breakdown(doc)
    assert found["study_time_s"] == 20.0 and found["process_rest_s"] == 5.0
    assert found["by_kind_s"] == {
        "train ddqn: compile/trace": 6.0, "train ddqn: run": 4.0, "ga search": 4.0,
        "baselines": 3.0, "evaluate ddqn": 2.0, "evaluate ga": 1.0,
    }  # fmt: skip
    assert sum(found["by_n_s"]["1"].values()) == 20.0
    with pytest.raises(ValueError, match="not named KIND-nN"):
        breakdown({"meta": {**doc["meta"], "piece_wall_time_s": {"oops": 1.0}}})
