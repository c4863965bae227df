"""The Table 1 protocol (issue "A Table 1 that can be trusted"): three disjoint map streams, the
paper's grid state, Student-t intervals and paired differences, map-blind random waypoints,
per-seed GA maps, the coordinated ``greedy_split`` baseline and the plain-DQN ablation."""

import dataclasses
import functools
import hashlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_dqn import tiny_config, tiny_env

from jaxgen.baselines import greedy_frontier, greedy_split, random_walk, split_regions
from jaxgen.dqn import DQNConfig, make_train
from jaxgen.dqn.losses import double_q_target
from jaxgen.env import (
    AutoReset,
    GridCoverage,
    Observation,
    canonical_observation,
    constants,
    from_ascii,
)
from jaxgen.env.batch import batch_first
from jaxgen.evaluate import (
    combine_seeds,
    evaluate_policy,
    paired_comparison,
    student_t_ci,
    t_quantile,
)
from jaxgen.experiments import MapFamily, follower, rollout_fitness, run_ga_stage
from jaxgen.experiments.methods import uniform_waypoints
from jaxgen.ga import GAConfig
from jaxgen.keys import heldout_key, train_key, validation_key
from jaxgen.testing import check_policy

# ------------------------------------------------------------------------------ map streams


def _hashes(obstacles) -> set[str]:
    return {hashlib.sha256(np.asarray(m, bool).tobytes()).hexdigest() for m in obstacles}


def test_validation_heldout_and_training_maps_are_disjoint(tmp_path):
    """Every map of a validation set and of the held-out set, hashed against each other and
    against the training maps a run draws (GA fitness maps of 5 seeds, the trainer's pool)."""
    family = MapFamily()
    valid, valid_meta, _ = family.validation(200, tmp_path)
    held, held_meta, _ = family.heldout(1000, tmp_path)
    assert valid_meta["stream"] == "validation" and held_meta["stream"] == "eval"
    # The env repairs maps at reset (unreachable cells become obstacles); compare repaired maps,
    # which is what the trainer's pool holds.
    env = GridCoverage(10, 10, 1)
    repair = jax.jit(jax.vmap(lambda k, m: env.reset_to(k, m, family.params)[1].obstacles))
    concat = functools.partial(jax.tree.map, lambda *x: jnp.concatenate(x))
    parts = {"validation": valid, "heldout": held,
             "ga": concat(*[family.training_maps(s, 8) for s in range(5)])}  # fmt: skip
    # One compiled repair over every map at once (one batch size, one compile).
    sizes = [m.obstacles.shape[0] for m in parts.values()]
    every = concat(*parts.values())
    repaired = np.asarray(repair(jax.random.split(jax.random.key(0), sum(sizes)), every))
    chunks = np.split(repaired, np.cumsum(sizes)[:-1])
    sets = {name: _hashes(chunk) for name, chunk in zip(parts, chunks, strict=True)}
    trainer = make_train(env, tiny_config(pool_size=64), family.params)
    pool = jax.jit(trainer.init)(train_key(0)).pool
    sets["pool"] = _hashes(batch_first(pool.states, env.width).obstacles)  # v2 batch layout
    assert len(sets["validation"]) > 190 and len(sets["heldout"]) > 950  # a few repeats by chance
    for a in sets:
        for b in sets:
            if a < b and {a, b} != {"ga", "pool"}:  # training maps of one run may coincide
                assert not sets[a] & sets[b], f"{a} and {b} share a map"
    keys = [jax.random.key_data(k).tolist() for k in (heldout_key(0), validation_key(0),
                                                      train_key(0))]  # fmt: skip
    assert len({str(k) for k in keys}) == 3


# ------------------------------------------------------------------------------ statistics


def test_student_t_interval_by_hand():
    # Table values of t_{0.975, df} (any statistics textbook).
    for df, t in ((1, 12.7062), (4, 2.7764), (10, 2.2281), (30, 2.0423)):
        assert t_quantile(0.975, df) == pytest.approx(t, abs=1e-4)
    values = np.array([92.3, 93.1, 92.8, 93.6, 92.9])
    mean, low, high = student_t_ci(values)
    half = 2.776445105 * values.std(ddof=1) / np.sqrt(5)
    assert (mean, low, high) == pytest.approx((values.mean(), values.mean() - half,
                                               values.mean() + half), rel=1e-9)  # fmt: skip
    assert np.isnan(student_t_ci([3.0])[1])
    with pytest.raises(ValueError, match="df"):
        t_quantile(0.975, 0)


@pytest.fixture(scope="module")
def two_methods():
    """Two 'learned' methods of 5 seeds and one single run, on 12 maps of a 6 x 6 family."""
    family = MapFamily("random", 6, 6, 0.2)
    maps = jax.tree.map(lambda x: x[:12], family.training_maps(99, 12))
    env = GridCoverage(6, 6, 2)
    walk, greedy = random_walk(), greedy_frontier(env)

    def seeds(policy, name):
        runs = [
            dataclasses.replace(
                evaluate_policy(
                    env,
                    policy,
                    maps,
                    family.params,
                    jax.random.key(s),
                    method=name,
                    seed=s,
                    budgets=("T100", "T25"),
                ),  # fmt: skip
                method=name,
            )
            for s in range(5)
        ]
        for r in runs:  # combine_seeds needs one map-set identity
            r.meta["map_set_sha256"] = "x"
        return combine_seeds(runs)

    single = evaluate_policy(env, greedy, maps, family.params, jax.random.key(7), method="plan",
                             budgets=("T100", "T25"))  # fmt: skip
    single.meta["map_set_sha256"] = "x"
    return seeds(walk, "walk"), seeds(greedy, "greedy"), single


def test_paired_comparison_matches_a_numpy_reference(two_methods):
    walk, greedy, single = two_methods
    c = paired_comparison(greedy, walk, jax.random.key(0), budget="T25")
    a = np.asarray(greedy.seed_per_map["T25"].coverage, np.float64)  # (5, N)
    b = np.asarray(walk.seed_per_map["T25"].coverage, np.float64)
    per_seed = (a - b).mean(axis=1)  # paired by seed, then over maps
    half = 2.776445105 * per_seed.std(ddof=1) / np.sqrt(5)
    assert c.mean == pytest.approx(per_seed.mean(), rel=1e-9)
    assert c.ci == pytest.approx((per_seed.mean() - half, per_seed.mean() + half), rel=1e-9)
    assert c.interval == "student_t_over_seeds" and c.num_seeds == 5 and c.num_maps == 12
    assert c.excludes_zero == (c.ci[0] > 0 or c.ci[1] < 0)
    # A learned method against a single run: every seed against the same per-map values.
    d = paired_comparison(walk, single, jax.random.key(0), budget="T25")
    ref = (b - np.asarray(single.per_map["T25"].coverage, np.float64)[None]).mean(axis=1)
    assert d.mean == pytest.approx(ref.mean(), rel=1e-9)
    # Two single runs: the bootstrap over maps of the per-map differences.
    e = paired_comparison(single, single, jax.random.key(0))
    assert e.interval == "bootstrap_over_maps" and e.mean == 0.0
    with pytest.raises(ValueError, match="seeds"):
        other = dataclasses.replace(walk, meta={**walk.meta, "seeds": [9, 8, 7, 6, 5]})
        paired_comparison(greedy, other, jax.random.key(0))


# ------------------------------------------------------------------------------ the methods


def test_random_waypoints_are_uniform_over_all_cells_and_blind_to_the_map():
    key = jax.random.key(3)
    plans = uniform_waypoints(key, 4000, 5, 4, 5)  # (N, k, 2)
    assert plans.shape == (4000, 5, 2) and plans.dtype == np.int32
    flat = plans[..., 0] * 5 + plans[..., 1]
    assert all(len(set(p)) == 5 for p in flat)  # distinct cells per map
    counts = np.bincount(flat.ravel(), minlength=20) / flat.size
    np.testing.assert_allclose(counts, 1 / 20, atol=0.01)  # every cell, obstacle or not
    # The draw takes no map: the same key gives the same plans whatever the maps are.
    np.testing.assert_array_equal(uniform_waypoints(key, 4000, 5, 4, 5), plans)


def test_each_ga_seed_scores_on_its_own_training_maps():
    family = MapFamily("random", 6, 6, 0.2)
    config = GAConfig(population_size=4, generations=1, num_maps=2, rollout_steps=12,
                      num_waypoints=3)  # fmt: skip
    env, _ = follower(6, 6, 2, 3, "private")
    seeds = (0, 1)
    seed_maps = jax.tree.map(lambda *xs: np.stack(xs),
                             *[family.training_maps(s, 2) for s in seeds])  # fmt: skip
    fitness0 = rollout_fitness(env, config, 0, family)
    joint = run_ga_stage(fitness0, config, seeds, 2, seed_maps=seed_maps)
    for i, seed in enumerate(seeds):
        alone = run_ga_stage(rollout_fitness(env, config, seed, family), config, (seed,), 2)
        # Seed 1 alone uses its own key list position 0, so compare by re-keying: run_ga_stage
        # keys each seed by its own value (hybrid_keys), whatever its position.
        np.testing.assert_array_equal(joint.best[i], alone.best[0])
        np.testing.assert_allclose(joint.best_fitness[i], alone.best_fitness[0], rtol=1e-6)
    assert not np.array_equal(np.asarray(seed_maps.obstacles[0]),
                              np.asarray(seed_maps.obstacles[1]))  # fmt: skip


def test_greedy_split_is_a_balanced_partition_and_a_valid_policy():
    positions = jnp.array([[9, 0], [9, 1], [8, 0]])
    regions = np.asarray(split_regions(positions, 10, 10))
    assert regions.shape == (3, 100)
    assert (regions.sum(axis=0) == 1).all()  # a partition of every cell
    assert sorted(regions.sum(axis=1).tolist()) == [33, 33, 34]  # balanced
    env = GridCoverage(6, 7, 2)
    check_policy(env, greedy_split(env))
    # One agent: its part is the whole grid, so it is the plain greedy planner.
    one = GridCoverage(6, 7, 1)
    m = one.map_generator(jax.random.key(1), one.default_params)
    a = evaluate_policy(one, greedy_split(one), jax.tree.map(lambda x: x[None], m),
                        one.default_params, jax.random.key(0), budgets=("T25",))  # fmt: skip
    b = evaluate_policy(one, greedy_frontier(one), jax.tree.map(lambda x: x[None], m),
                        one.default_params, jax.random.key(0), budgets=("T25",))  # fmt: skip
    np.testing.assert_array_equal(a.coverage_curve, b.coverage_curve)


# ------------------------------------------------------------------------------ observations

MAP = """
...#.
.#...
...#.
SS...
"""


def test_knowledge_map_is_the_agents_knowledge():
    env = GridCoverage(4, 5, 2, num_waypoints=1, max_steps=10)
    grid_map = from_ascii(MAP)
    obs, state = env.reset_to(jax.random.key(0), grid_map, env.default_params,
                              jnp.array([[3, 4]], jnp.int32))  # fmt: skip
    state = env.step(jax.random.key(1), state, jnp.array([1, 3]), env.default_params)[1]
    obs = env.observe(state, env.default_params)
    kmap = np.asarray(obs.map)  # (n, H, W, 7)
    assert kmap.shape == (2, 4, 5, len(constants.MAP_CHANNELS))
    assert (kmap[..., :4].sum(-1) == 1).all()  # unknown / free / covered / obstacle: one each
    seen = np.asarray(state.seen)
    np.testing.assert_array_equal(kmap[..., constants.MAP_UNKNOWN], ~seen)
    np.testing.assert_array_equal(kmap[..., constants.MAP_OBSTACLE],
                                  seen & np.asarray(state.obstacles)[None])  # fmt: skip
    covered = np.asarray(state.known_covered) & seen
    np.testing.assert_array_equal(kmap[..., constants.MAP_COVERED], covered)
    for i, (r, c) in enumerate(np.asarray(state.positions)):
        assert kmap[i, r, c, constants.MAP_SELF] and kmap[i, ..., constants.MAP_SELF].sum() == 1
    assert kmap[..., constants.MAP_WAYPOINT].sum(axis=(1, 2)).tolist() == [1, 1]


def test_select_keeps_only_the_named_fields_and_autoreset_stores_them():
    env, grid_map = tiny_env()
    obs, _ = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    grid_only = obs.select("grid")
    assert grid_only.map.shape == obs.map.shape and grid_only.features.shape == (1, 0)
    assert grid_only.grid.shape[-1] == 0 and grid_only.action_mask.shape == (1, 4)
    assert canonical_observation("hints+grid") == "grid+hints"
    for bad in ("pixels", "grid+grid", "", 3):
        with pytest.raises(ValueError, match="observation must be one of"):
            obs.select(bad)
    auto = AutoReset(env, "hints")
    pool = auto.make_pool(jax.random.key(1), env.default_params, 4)
    assert pool.observations.map.shape[-1] == 0 and pool.observations.features.shape[-1] == 13
    obs2, _, _, _, _, info = auto.step(
        jax.random.key(2), auto.reset(jax.random.key(3), env.default_params, pool)[1],
        jnp.zeros((1,), jnp.int32), env.default_params, pool,
    )  # fmt: skip
    assert isinstance(obs2, Observation) and obs2.map.shape[-1] == 0
    assert info["final_observation"].map.shape[-1] == 0


def test_dqn_config_names_its_observation_and_reads_old_files():
    assert DQNConfig(observation="hints+grid").observation == "grid+hints"
    with pytest.raises(ValueError, match="observation"):
        DQNConfig(observation="window+window")
    old = {**DQNConfig().to_dict(), "use_grid": True}
    old.pop("observation")
    assert DQNConfig.from_dict(old).observation == "window+hints"


def test_plain_dqn_target_is_the_max_of_the_target_network():
    q_online = jnp.array([5.0, 0.0, 1.0, 2.0])
    q_target = jnp.array([1.0, 4.0, 3.0, 0.0])
    double = double_q_target(jnp.float32(0.0), jnp.float32(1.0), q_online, q_target)
    plain = double_q_target(jnp.float32(0.0), jnp.float32(1.0), q_target, q_target)
    assert float(double) == 1.0 and float(plain) == 4.0  # the trainer's double=False path
    trainer = make_train(tiny_env()[0], tiny_config(double=False))
    assert not trainer.config.double


def _pair_runs():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "scripts/pair_runs.py"
    spec = importlib.util.spec_from_file_location("pair_runs", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, Path(__file__).parents[1]


def test_pairing_across_runs_equals_the_in_run_paired_difference(tmp_path):
    """``scripts/pair_runs.py`` on two rows of ONE committed run gives that run's own paired
    differences (``ddqn`` - ``dqn``, the full-size ablation), so pairing rows of two runs of the
    same maps, seeds and evaluation seed is the study's statistic; runs that differ are refused."""
    import json

    pair_runs, root = _pair_runs()
    path = root / "bench/results/reproduce_ablations/results.json"
    doc = json.loads(path.read_text())
    rows = pair_runs.pair(doc, "ddqn", doc, "dqn")
    in_run = {(c["num_agents"], c["budget"]): c for c in doc["comparisons"]
              if (c["a"], c["b"], c["metric"]) == ("ddqn", "dqn", "coverage")}  # fmt: skip
    assert len(rows) == 10 and set(in_run) == {(r["num_agents"], r["budget"]) for r in rows}
    for r in rows:
        c = in_run[r["num_agents"], r["budget"]]
        assert r["mean"] == pytest.approx(c["mean"], abs=1e-9)
        assert r["ci"] == pytest.approx(c["ci"], abs=1e-9)
        assert r["excludes_zero"] == c["excludes_zero"]
    other = json.loads(json.dumps(doc))
    other["meta"]["eval_seed"] = 1
    with pytest.raises(ValueError, match="differ in meta.eval_seed"):
        pair_runs.pair(doc, "ddqn", other, "dqn")
    out = tmp_path / "pair.json"
    assert pair_runs.main([str(path), "ddqn", str(path), "dqn", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["rows"] == json.loads(json.dumps(rows))


def test_random_waypoints_ddqn_trains_on_seeded_random_waypoints_without_a_ga_stage():
    """The Figures 3/4 row: each seed's k cells uniform over the grid from its own GA key (the
    same draw twice, another per seed), and a run of that row alone runs no GA search."""
    from jaxgen.experiments import ReproduceConfig
    from jaxgen.experiments.config import Q_METHODS
    from jaxgen.experiments.methods import seed_random_waypoints

    spec = Q_METHODS["random_waypoints_ddqn"]
    assert spec.waypoints and not spec.needs_ga and Q_METHODS["ga_ddqn"].needs_ga
    config = ReproduceConfig(ablations=True, only=("random_waypoints_ddqn",))
    assert not config.needs_ga and config.q_methods == ("random_waypoints_ddqn",)
    with pytest.raises(ValueError, match="ablations=True"):
        ReproduceConfig(only=("random_waypoints_ddqn",))
    w = seed_random_waypoints((0, 1), 3, 12, 7, 9)
    assert w.shape == (2, 12, 2) and w.dtype == np.int32
    assert np.array_equal(w, seed_random_waypoints((0, 1), 3, 12, 7, 9))
    assert not np.array_equal(w[0], w[1])
    assert np.array_equal(seed_random_waypoints((1,), 3, 12, 7, 9)[0], w[1])
    for one in w:  # distinct cells on the grid
        assert len({tuple(c) for c in one.tolist()}) == 12
        assert (one[:, 0] >= 0).all() and (one[:, 0] < 7).all() and (one[:, 1] < 9).all()


def test_readme_table1_adds_rows_of_another_run_and_the_figures_pair():
    """Rows the full study lacks come from another run of the same maps and seeds, named with
    its file and commit; with a ``random_waypoints_ddqn`` row the table prints the paper's
    Figures 3/4 numbers and the paired ``ga_ddqn - random_waypoints_ddqn`` line, whose numbers
    are ``pair_runs``' (here the ablation run's ``dqn`` row, renamed, stands in for that row)."""
    import json
    from pathlib import Path

    from jaxgen.experiments.outputs import pair_runs, readme_table1

    root = Path(__file__).parents[1]
    full = json.loads((root / "bench/results/reproduce_full/results.json").read_text())
    other = json.loads((root / "bench/results/reproduce_ablations/results.json").read_text())
    table = readme_table1(full, "full.json", [(other, "abl.json")])
    assert "`dqn` from `abl.json`" in table and table.count("| DQN, plain target") == 1
    assert "Fig. 3" not in table
    text = json.dumps(other).replace('"dqn', '"random_waypoints_ddqn')
    fake = json.loads(text)
    table = readme_table1(full, "full.json", [(fake, "fig.json")])
    line = next(x for x in table.splitlines() if "− `random_waypoints_ddqn`" in x)
    assert line.endswith("| +30.0 (Figs. 4 − 3: 87.8 − 57.8) |")
    diffs = [r for r in pair_runs(full, "ga_ddqn", fake, "random_waypoints_ddqn")
             if r["budget"] == "T100"]  # fmt: skip
    assert len(diffs) == 5
    for r in diffs:
        assert f"{r['mean']:+.1f} [{r['ci'][0]:+.1f}, {r['ci'][1]:+.1f}]" in line
    assert "Fig. 3: 57.8 |" in table and "86.3–94.5; Fig. 4: 87.8 |" in table
