"""The hybrid pipeline (Algorithm 1), per-seed waypoints, and evaluation over seeds."""

import dataclasses

import jax
import numpy as np
import pytest
from test_dqn import tiny_config

from jaxgen.dqn import q_network, q_policy, run_training
from jaxgen.env import GridCoverage
from jaxgen.evaluate import (
    combine_seeds,
    evaluate_policy,
    evaluate_seeds,
    family_generator,
    make_map_set,
    train_key,
)
from jaxgen.experiments import (
    EnvConfig,
    ReproduceConfig,
    hybrid_keys,
    make_hybrid,
    run_ga_stage,
    run_hybrid,
)
from jaxgen.ga import GAConfig, make_fitness

SEEDS = (0, 1)


@pytest.fixture(scope="module")
def setup():
    env = GridCoverage(6, 6, 2, num_waypoints=3)
    params = env.default_params
    maps = make_map_set(train_key(99), family_generator("random", 6, 6), params, 2)
    ga = GAConfig(population_size=4, num_waypoints=3, generations=2, num_maps=2, rollout_steps=20)
    fitness = make_fitness(ga, env=env, maps=maps, params=params)
    return env, params, ga, fitness, tiny_config()


@pytest.fixture(scope="module")
def hybrid_run(setup):
    env, params, ga, fitness, config = setup
    return run_hybrid(env, ga, config, fitness, SEEDS, progress=False)


def test_pure_hybrid_equals_host_runner_and_seeds_differ(setup, hybrid_run):
    env, params, ga, fitness, config = setup
    hybrid = make_hybrid(env, ga, config, fitness)
    ga_keys, train_keys = hybrid_keys(SEEDS, env.num_agents)
    pure = jax.jit(jax.vmap(hybrid))(ga_keys, train_keys)
    np.testing.assert_array_equal(np.asarray(pure.waypoints), hybrid_run.waypoints)
    # Same math, chunked vs one scan: equal up to float reassociation.
    for a, b in zip(jax.tree.leaves(pure.params), jax.tree.leaves(hybrid_run.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-5)
    assert not np.array_equal(hybrid_run.waypoints[0], hybrid_run.waypoints[1])
    first = jax.tree.leaves(hybrid_run.params)[0]
    assert not np.allclose(first[0], first[1])
    assert pure.metrics.loss.shape == (len(SEEDS), config.num_chunks)


def test_hybrid_reuses_a_given_ga_stage_and_is_deterministic(setup, hybrid_run):
    env, params, ga, fitness, config = setup
    stage = run_ga_stage(fitness, ga, SEEDS, env.num_agents)
    np.testing.assert_array_equal(stage.best, hybrid_run.waypoints)
    again = run_hybrid(env, ga, config, fitness, SEEDS, ga_stage=stage, progress=False)
    for a, b in zip(jax.tree.leaves(again.params), jax.tree.leaves(hybrid_run.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="ga_stage is for seeds"):
        run_hybrid(env, ga, config, fitness, (0, 1, 2), ga_stage=stage, progress=False)


def test_hybrid_rejects_mismatched_parts(setup):
    env, params, ga, fitness, config = setup
    with pytest.raises(ValueError, match="num_waypoints"):
        make_hybrid(env, ga.replace(num_waypoints=4), config, fitness)
    with pytest.raises(ValueError, match="num_waypoints >= 1"):
        make_hybrid(GridCoverage(6, 6, 2), ga, config, fitness)


def test_per_seed_waypoints_shape_is_checked(setup):
    env, params, ga, fitness, config = setup
    with pytest.raises(ValueError, match=r"per-seed waypoints must have shape \(2, 3, 2\)"):
        run_training(env, config, SEEDS, waypoints=np.zeros((3, 3, 2), np.int32), progress=False)


def test_evaluate_seeds_matches_one_seed_at_a_time_and_combines_over_seeds(setup, hybrid_run):
    env, params, ga, fitness, config = setup
    network = q_network(config, env.num_actions)

    def factory(p):
        return q_policy(network, p)

    maps = make_map_set(jax.random.key(5), family_generator("random", 6, 6), params, 6)
    key = jax.random.key(1)
    results = evaluate_seeds(
        env, factory, hybrid_run.params, maps, params, key, hybrid_run.waypoints,
        method="ga_ddqn", seeds=SEEDS, chunk_size=4,
    )  # fmt: skip
    assert [r.meta["seed"] for r in results] == list(SEEDS)
    for i, result in enumerate(results):
        one = jax.tree.map(lambda x, i=i: x[i], hybrid_run.params)
        single = evaluate_policy(
            env, q_policy(network, one), maps, params, key, hybrid_run.waypoints[i]
        )
        for budget in result.budgets:
            np.testing.assert_allclose(
                result.per_map[budget].coverage, single.per_map[budget].coverage, atol=1e-3
            )
        np.testing.assert_array_equal(result.lower_bound, single.lower_bound)
    combined = combine_seeds(results, jax.random.key(2))
    seed_means = [r.summary["T100"].coverage_mean for r in results]
    s = combined.summary["T100"]
    assert s.coverage_mean == pytest.approx(np.mean(seed_means))
    # Student t over the 2 seeds (df = 1, t = 12.706): mean +- t * sd / sqrt(2), by hand; where
    # that would pass 0 or 100%, the protocol's seeds' range instead.
    half = 12.706204736 * np.std(seed_means, ddof=1) / np.sqrt(2)
    t_ci = (np.mean(seed_means) - half, np.mean(seed_means) + half)
    if t_ci[0] < 0 or t_ci[1] > 100:
        assert s.coverage_ci_kind == "seed_range"
        np.testing.assert_array_equal(s.coverage_ci, (min(seed_means), max(seed_means)))
    else:
        assert s.coverage_ci_kind == "student_t"
        np.testing.assert_allclose(s.coverage_ci, t_ci, rtol=1e-9)
    # The other metrics keep the Student-t interval.
    steps = [r.summary["T100"].steps_to_90 for r in results]
    half = 12.706204736 * np.std(steps, ddof=1) / np.sqrt(2)
    np.testing.assert_allclose(s.ci["steps_to_90"], (np.mean(steps) - half, np.mean(steps) + half),
                               rtol=1e-9)  # fmt: skip
    assert combined.meta["ci_over"] == "seeds" and combined.meta["ci_method"] == "student_t"
    assert len(combined.meta["per_seed"]) == 2
    np.testing.assert_array_equal(
        combined.seed_per_map["T100"].coverage,
        np.stack([r.per_map["T100"].coverage for r in results]),
    )
    boot = combine_seeds(results, jax.random.key(2), interval="bootstrap")
    assert boot.meta["ci_method"] == "bootstrap"
    lo, hi = boot.summary["T100"].coverage_ci
    assert min(seed_means) - 1e-9 <= lo <= hi <= max(seed_means) + 1e-9
    with pytest.raises(ValueError, match="leading seed axis"):
        evaluate_seeds(env, factory, hybrid_run.params, maps, params, key, method="x", seeds=(0,))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_agents": (0,)}, "num_agents"),
        ({"num_agents": (1, 1)}, "distinct"),
        ({"num_agents": (60,)}, "too many"),
        ({"seeds": ()}, "seeds"),
        ({"num_maps": 0}, "num_maps"),
        ({"env": lambda: EnvConfig(knowledge="psychic")}, "knowledge"),
        ({"env": lambda: EnvConfig(height=1)}, "height"),
        ({"env": lambda: EnvConfig(density=1.0)}, "density must be in"),
        ({"env": (10, 10)}, "env must be an EnvConfig"),
        ({"budgets": ("T25",)}, "T100"),
        ({"train_env_steps": 0}, "train_env_steps"),
        ({"observation": "pixels"}, "observation must be one of"),
        ({"variant_observation": "grid+grid"}, "distinct"),
        ({"stream": "test"}, "stream must be one of"),
        ({"variant_dqn": {"lrr": 1e-3}}, "'lrr' is not a DQNConfig field"),
        ({"variant_dqn": {"observation": "grid"}}, "'observation' is not a DQNConfig field"),
        ({"variant_dqn": {"train_every": 0}}, "train_every"),
        ({"variant_dqn": 3}, "variant_dqn must be a mapping"),
        ({"only": ("ga", "pixels")}, "only must name rows among"),
        ({"only": ("dqn",)}, "ablation rows need ablations=True"),
        ({"only": ()}, "only must name rows"),
    ],
)
def test_reproduce_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReproduceConfig(**{k: v() if callable(v) else v for k, v in kwargs.items()})


def test_reproduce_config_scales_training_with_agents():
    config = ReproduceConfig()
    steps = [config.dqn_config(n).env_steps for n in (1, 2, 5)]
    assert steps[0] > steps[1] > steps[2] > 0
    row = config.dqn_config(1)  # the paper rows' chunk (paper_dqn sets train_every)
    assert all((s - row.warmup_env_steps) % row.chunk_env_steps == 0 for s in steps)
    assert config.ga_config(5).num_waypoints == 12 and config.ga_config(1).num_waypoints == 4
    # The paper's rows read the paper's state, ours the variant, the ablation the plain target.
    assert config.dqn_config(3, "ga_ddqn").observation == "grid"
    assert config.dqn_config(3, "ddqn+").observation == config.variant_observation
    assert not config.dqn_config(3, "dqn").double and config.dqn_config(3, "ddqn").double
    assert (
        "dqn" not in config.methods and "dqn" in dataclasses.replace(config, ablations=True).methods
    )


def test_paper_dqn_sets_the_paper_rows_only():
    config = ReproduceConfig(paper_dqn={"encoder": "dense", "train_every": 2, "lr": 3e-4})
    assert config.paper_dqn == (("encoder", "dense"), ("lr", 3e-4), ("train_every", 2))
    assert config.to_dict()["paper_dqn"] == {"encoder": "dense", "lr": 3e-4, "train_every": 2}
    for method in ("ddqn", "ga_ddqn"):
        paper = config.dqn_config(2, method)
        assert (paper.encoder, paper.lr, paper.train_every) == ("dense", 3e-4, 2)
        assert config.encoder_of(method) == "dense"
    ours = config.dqn_config(2, "ga_ddqn+")
    assert (ours.lr, ours.train_every) == (config.dqn.lr, config.dqn.train_every)
    assert config.encoder_of("ga_ddqn+") is None  # hints+split: no grid to encode
    assert ReproduceConfig().encoder_of("ddqn") == "multiscale"
    with pytest.raises(ValueError, match="paper_dqn: 'observation' is not a DQNConfig field"):
        ReproduceConfig(paper_dqn={"observation": "hints"})


def test_variant_dqn_sets_our_rows_only_and_only_picks_rows():
    config = ReproduceConfig(variant_dqn={"planner_bias": 1, "train_every": 1},
                             variant_observation="hints+target")  # fmt: skip
    assert config.variant_dqn == (("planner_bias", 1.0), ("train_every", 1))
    assert config.to_dict()["variant_dqn"] == {"planner_bias": 1.0, "train_every": 1}
    for method in ("ga_ddqn+", "ddqn+"):
        ours = config.dqn_config(3, method)
        assert (ours.planner_bias, ours.train_every, ours.observation) == (1.0, 1, "hints+target")
    for method in ("ddqn", "ga_ddqn"):  # the paper's rows: the study's DQNConfig + paper_dqn
        paper = config.dqn_config(3, method)
        assert (paper.planner_bias, paper.train_every, paper.encoder) == (0.0, 1, "multiscale")
        assert paper == ReproduceConfig().dqn_config(3, method)
    # Same env-step budget per seed (whole chunks of the row's own chunk size).
    ours, paper = config.dqn_config(3, "ga_ddqn+"), config.dqn_config(3, "ga_ddqn")
    assert abs(ours.env_steps - paper.env_steps) <= paper.chunk_env_steps
    only = ReproduceConfig(only=("greedy", "ga_ddqn+"))
    assert only.methods == ("ga_ddqn+", "greedy", "lower_bound") and only.needs_ga
    assert only.q_methods == ("ga_ddqn+",)
    assert not ReproduceConfig(only=("greedy",)).needs_ga
    assert ReproduceConfig(only=("ga",)).needs_ga
