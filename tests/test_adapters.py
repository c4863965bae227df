"""The Gymnasium and PettingZoo adapters pass their libraries' own API checkers."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

from jaxgen.adapters.gymnasium_env import CoverageEnv, CoverageVectorEnv  # noqa: E402
from jaxgen.adapters.pettingzoo_env import CoverageParallelEnv  # noqa: E402


@pytest.mark.parametrize("kwargs", [{}, {"num_agents": 3}, {"flatten": True}])
def test_gymnasium_env_passes_check_env(kwargs):
    env = CoverageEnv(6, 7, max_steps=20, **kwargs)
    check_env(env, skip_render_check=True)


def test_gymnasium_env_same_seed_same_episode_and_bad_action():
    env = CoverageEnv(6, 7, num_agents=2, max_steps=10)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        rewards = [env.step([t % 4, (t + 1) % 4])[1] for t in range(10)]
        runs.append((obs["features"].copy(), rewards))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    with pytest.raises(ValueError, match="2 move"):
        env.step([0, 7])
    *_, truncated, info = env.step([0, 0])
    assert 0.0 < info["coverage"] <= 1.0


def test_gymnasium_env_step_and_info_are_the_core_env_s():
    """The adapter's one jitted call per step gives the core env's own step, reward and info
    (coverage from the boolean views, collisions summed over agents)."""
    import jax

    env = CoverageEnv(6, 7, num_agents=2, max_steps=12)
    env.reset(seed=5)
    state, key = env._state, env._key
    for t in range(12):
        actions = np.array([t % 4, (t * 3 + 1) % 4], np.int32)
        _, reward, terminated, truncated, info = env.step(actions)
        key, key_step = jax.random.split(key)
        _, state, r, term, trunc, _ = env.core.step(key_step, state, actions, env.params)
        covered = int(np.sum(np.asarray(state.covered & ~state.obstacles)))
        assert info == {
            "coverage": covered / int(state.num_coverable),
            "collisions": int(np.sum(np.asarray(state.collisions))),
        }
        assert reward == float(np.sum(np.asarray(r), dtype=np.float32))
        assert (terminated, truncated) == (bool(term), bool(trunc))
    np.testing.assert_array_equal(
        np.asarray(env._state.covered_bits), np.asarray(state.covered_bits)
    )


def test_vector_env_autoresets_in_the_same_step():
    env = CoverageVectorEnv(num_envs=4, height=6, width=7, num_agents=2, max_steps=5, pool_size=8)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, reward, term, trunc, infos = env.step(env.action_space.sample())
    assert reward.shape == (4,) and (term | trunc).all()  # every episode ends at T = 5
    assert infos["_final_obs"].all() and infos["final_obs"][0]["grid"].shape == obs["grid"][0].shape
    assert env.observation_space.contains(obs)


def test_pettingzoo_parallel_env_passes_parallel_api_test():
    env = CoverageParallelEnv(6, 7, 3, max_steps=30)
    parallel_api_test(env, num_cycles=100)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"agent_0", "agent_1", "agent_2"}
    with pytest.raises(ValueError, match="missing"):
        env.step({"agent_0": 0})


def test_jumanji_wrapper_is_jittable_vmappable_and_matches_its_specs():
    pytest.importorskip("jumanji")
    import jax
    import jax.numpy as jnp

    from jaxgen.adapters.jumanji_env import JumanjiCoverage
    from jaxgen.env import GridCoverage

    env = JumanjiCoverage(GridCoverage(6, 7, 2, max_steps=5))
    state, ts = jax.jit(env.reset)(jax.random.key(0))
    env.observation_spec.validate(ts.observation)
    step = jax.jit(env.step)
    types = []
    for _ in range(5):
        state, ts = step(state, env.action_spec.generate_value())
        types.append(int(ts.step_type))
    assert types == [1, 1, 1, 1, 2]  # MID x 4, then LAST at T = 5
    # Compiled: an un-jitted vmap runs the batched step op by op (about 10 minutes on 2 cores).
    states, tss = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(1), 8))
    states, tss = jax.jit(jax.vmap(env.step))(states, jnp.zeros((8, 2), jnp.int32))
    assert tss.reward.shape == (8,) and tss.observation.features.shape == (8, 2, 13)


def test_render_returns_an_rgb_picture_and_bad_render_mode_is_refused():
    env = CoverageEnv(6, 7, num_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    picture = env.render()
    assert picture.ndim == 3 and picture.shape[-1] == 3 and picture.dtype == np.uint8
    with pytest.raises(ValueError, match="render_mode"):
        CoverageParallelEnv(6, 7, 2, render_mode="human")


def test_every_adapter_accepts_a_registered_name():
    pytest.importorskip("jumanji")
    import jax

    from jaxgen.adapters.jumanji_env import JumanjiCoverage

    env = CoverageEnv.from_name("Coverage-Maze-11x11-v0", flatten=True, max_steps=15)
    assert (env.core.height, env.core.num_agents, env.core.max_steps) == (11, 1, 15)
    check_env(env, skip_render_check=True)
    venv = CoverageVectorEnv.from_name("Coverage-Random-7x13-v0", num_envs=2, pool_size=4)
    obs, _ = venv.reset(seed=0)
    assert venv.observation_space.contains(obs) and venv.core.width == 13
    par = CoverageParallelEnv.from_name("Coverage-Rooms-14x14-v0", num_agents=2, max_steps=20)
    parallel_api_test(par, num_cycles=30)
    jenv = JumanjiCoverage("Coverage-Paper-Shared-v0", num_agents=2)
    assert jenv.env.knowledge == "shared" and jenv.env.num_agents == 2
    _, ts = jax.jit(jenv.reset)(jax.random.key(0))
    jenv.observation_spec.validate(ts.observation)
    with pytest.raises(ValueError, match="did you mean 'Coverage-Paper-v0'"):
        CoverageEnv.from_name("Coverage-Papr-v0")
