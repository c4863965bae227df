"""JAX-native entry points: ``jaxgen.make`` and its registry, the JaxMARL and gymnax adapters
(run under JaxMARL's own ``LogWrapper`` and gymnax's auto-reset), a tiny IPPO written like
JaxMARL's baselines, and the README's and docs/adapters.md's JAX snippets."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgen
from jaxgen.env import EnvParams, GridCoverage, registered_environments, spec

NAMES = registered_environments()
# The moving-obstacle names compile their own step each; two in the fast pass (a random
# walk and a patrol family), the rest under the slow marker.
_FAST_MOVING = ("Coverage-Moving-10x10-k2-v0", "Coverage-Moving-Patrol-Rooms-14x14-k4-Shared-v0")
_ROUND_TRIP = [
    pytest.param(n, marks=pytest.mark.slow) if spec(n).movers and n not in _FAST_MOVING else n
    for n in NAMES
]


@pytest.mark.parametrize("name", _ROUND_TRIP)
def test_make_round_trips_every_registered_name(name):
    env, params = jaxgen.make(name, num_agents=2)
    s = spec(name)
    assert (env.height, env.width, env.knowledge) == (s.height, s.width, s.knowledge)
    assert (env.num_movers, env.mover_rule) == (s.movers, s.mover_rule)
    assert env.num_agents == 2 and params.max_steps == env.max_steps == s.max_steps
    assert float(params.obstacle_density) == s.density

    @jax.jit
    def episode_start(keys):
        obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        actions = jnp.tile(jnp.array([0, 3], jnp.int32), (keys.shape[0], 1))
        step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
        return step(keys, states, actions, params)

    obs, states, reward, terminated, truncated, _ = episode_start(
        jax.random.split(jax.random.key(0), 2)
    )
    assert obs.action_mask.shape == (2, 2, 4) and reward.shape == (2, 2)
    assert np.all(np.asarray(states.time) == 1) and not np.any(np.asarray(terminated))
    assert np.all(np.asarray(states.num_coverable) >= 2)
    assert states.mover_positions.shape == (2, s.movers, 2)


def test_make_is_the_paper_env_by_default():
    env, params = jaxgen.make("Coverage-Paper-v0")
    reference = GridCoverage(10, 10, 3)
    key = jax.random.key(7)
    _, a = env.reset(key, params)
    _, b = reference.reset(key, EnvParams(obstacle_density=0.2, max_steps=100))
    assert np.array_equal(a.obstacles, b.obstacles) and np.array_equal(a.positions, b.positions)
    shared, _ = jaxgen.make("Coverage-Paper-Shared-v0", knowledge="private")
    assert shared.knowledge == "private"  # an override wins over the name's default


@pytest.mark.parametrize(
    "name, overrides, match",
    [
        ("Coverage-paper-v0", {}, "did you mean 'Coverage-Paper-v0'"),
        ("Coverage-Maze-12x12-v0", {}, "did you mean 'Coverage-Maze-11x11-v0'"),
        ("Nothing-like-it", {}, "registered: Coverage-Paper-v0"),
        ("Coverage-Paper-v0", {"height": 12}, "unknown override.*height.*allowed: num_agents"),
        ("Coverage-Paper-v0", {"num_agents": 0}, "num_agents must be an integer >= 1, got 0"),
        ("Coverage-Paper-v0", {"obstacle_density": 1.5}, r"obstacle_density must be in \[0, 1\)"),
        ("Coverage-Paper-v0", {"step_cost": "x"}, "step_cost must be a number, got 'x'"),
        ("Coverage-Paper-v0", {"knowledge": "team"}, "knowledge must be one of"),
        (
            "Coverage-Moving-10x10-k4-v0",
            {"moving_obstacles": -1},
            "moving_obstacles must be an integer >= 0, got -1",
        ),
        ("Coverage-Moving-10x10-k4-v0", {"mover_rule": "x"}, "mover_rule must be one of"),
    ],
)
def test_make_rejects_bad_names_and_overrides(name, overrides, match):
    with pytest.raises(ValueError, match=match):
        jaxgen.make(name, **overrides)


# ------------------------------------------------------------------------------ JaxMARL


@pytest.fixture(scope="module")
def marl():
    from jaxgen.adapters.jaxmarl_env import JaxMARLCoverage

    return JaxMARLCoverage("Coverage-Paper-v0", num_agents=3, observation="window+hints",
                           pool_size=16, max_steps=12)  # fmt: skip


def test_jaxmarl_adapter_spaces_obs_and_avail_actions(marl):
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv

    assert isinstance(marl, MultiAgentEnv)
    assert marl.agents == ["agent_0", "agent_1", "agent_2"] and marl.num_agents == 3
    obs, state = marl.reset(jax.random.key(0))
    size = 9 * 9 * 5 + 13
    for a in marl.agents:
        assert marl.observation_space(a).shape == (size,) and marl.action_space(a).n == 4
        assert obs[a].shape == (size,) and obs[a].dtype == jnp.float32
    # The reset is a pool draw: the state is one of the pool's start states.
    pool_obstacles = np.asarray(marl.pool.states.obstacles)
    assert any(np.array_equal(o, state.env_state.obstacles) for o in pool_obstacles)
    avail = marl.get_avail_actions(state)
    core_obs = marl.core.observe(state.env_state, marl.params)  # compiled, not op by op
    mask = core_obs.action_mask
    for i, a in enumerate(marl.agents):
        assert np.array_equal(avail[a], mask[i])
    # Each agent's vector is its own observation (window, then hints), as the core builds it.
    expected = np.concatenate([np.asarray(core_obs.grid[1], np.float32).ravel(),
                               np.asarray(core_obs.features[1])])  # fmt: skip
    assert np.array_equal(obs["agent_1"], expected)


def test_jaxmarl_log_wrapper_runs_over_it_with_auto_reset(marl):
    from jaxmarl.wrappers.baselines import LogWrapper

    env = LogWrapper(marl)
    obs, state = env.reset(jax.random.key(1))

    def body(state, key):
        avail = marl.get_avail_actions(state.env_state)
        keys = jax.random.split(key, 4)
        actions = {a: jax.random.categorical(keys[i], jnp.where(avail[a], 0.0, -1e9))
                   for i, a in enumerate(marl.agents)}  # fmt: skip
        obs, state, reward, done, info = env.step(keys[3], state, actions)
        return state, (done["__all__"], done["agent_0"], info["returned_episode_lengths"],
                       state.env_state.step, reward["agent_2"])  # fmt: skip

    _, (all_done, done0, lengths, step, reward) = jax.jit(
        lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.key(2), 30))
    )(state)
    all_done = np.asarray(all_done)
    assert np.array_equal(all_done, np.asarray(done0))  # the team finishes together
    assert all_done.sum() >= 2  # T = 12: at least two episodes ended in 30 steps
    assert np.all(np.asarray(step)[all_done] == 0)  # auto-reset to a fresh start state
    assert np.all(np.asarray(lengths)[all_done] <= 12) and np.all(np.isfinite(reward))


def test_jaxmarl_adapter_takes_an_env_and_rejects_overrides_then():
    from jaxgen.adapters.jaxmarl_env import JaxMARLCoverage

    env = JaxMARLCoverage(GridCoverage(6, 6, 2), observation="grid", pool_size=4)
    assert env.observation_space("agent_0").shape == (6 * 6 * 7,) and env.name == "JaxMARLCoverage"
    with pytest.raises(ValueError, match="apply to a registered name only"):
        JaxMARLCoverage(GridCoverage(6, 6, 2), num_agents=3)
    with pytest.raises(ValueError, match="observation must be one of"):
        JaxMARLCoverage("Coverage-Paper-v0", observation="pixels", pool_size=4)


# ------------------------------------------------------------------------------ gymnax


def test_gymnax_adapter_steps_and_auto_resets():
    from gymnax.environments import environment

    from jaxgen.adapters.gymnax_env import GymnaxCoverage

    env = GymnaxCoverage("Coverage-Paper-v0", observation="hints", pool_size=8, max_steps=5)
    assert isinstance(env, environment.Environment) and env.num_actions == 4
    params = env.default_params
    obs, state = env.reset(jax.random.key(0), params)
    assert obs.shape == env.observation_space(params).shape == (13,)
    assert env.observation_space(params).contains(obs)

    def body(state, key):
        obs, state, reward, terminated, truncated, info = env.step(key, state, 3, params)
        return state, (truncated, state.time, info["coverage"])

    _, (truncated, time, coverage) = jax.jit(
        lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.key(1), 11))
    )(state)
    assert np.asarray(truncated).tolist() == [False] * 4 + [True] + [False] * 4 + [True, False]
    assert np.asarray(time).tolist() == [1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1]
    assert np.all((np.asarray(coverage) > 0) & (np.asarray(coverage) <= 1))
    with pytest.raises(ValueError, match="single-agent: num_agents must be 1, got 3"):
        GymnaxCoverage("Coverage-Paper-v0", num_agents=3, pool_size=4)


# ------------------------------------------------------------------------------ IPPO


def test_tiny_ippo_trains_reproducibly_and_evaluates_as_a_policy():
    from jaxgen.evaluate import build_map_set, evaluate_policy
    from studies import ippo_jaxmarl as ippo

    settings = dataclasses.replace(
        ippo.QUICK, total_timesteps=8 * 16 * 2, num_envs=8, num_steps=16, num_minibatches=2,
        update_epochs=1,
    )  # fmt: skip
    env = ippo.make_env(settings)
    train = jax.jit(ippo.make_train(settings, env))
    out = train(jax.random.key(0))
    again = train(jax.random.key(0))
    metrics = out["metrics"]
    assert metrics["loss"].shape == (2,) and np.all(np.isfinite(metrics["loss"]))
    assert np.array_equal(metrics["loss"], again["metrics"]["loss"])  # same key, same bits
    params = out["runner_state"][0].params
    maps, _ = build_map_set("random", 10, 10, 0.2, 0, 4)
    for greedy in (False, True):
        policy = ippo.ippo_policy(params, settings, greedy=greedy)
        result = evaluate_policy(env.core, policy, maps, env.params, jax.random.key(0),
                                 budgets=("T100",))  # fmt: skip
        assert 0.0 < result.summary["T100"].coverage_mean <= 100.0


# ------------------------------------------------------------------------------ README


def test_the_readme_and_adapter_doc_snippets_run(tmp_path, monkeypatch):
    """README's "Use from JAX" example and docs/adapters.md's JAX-native ones run as written."""
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    section = readme.split("## Use from JAX", 1)[1].split("\n## ", 1)[0]
    readme_blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(readme_blocks) == 1, "one make / reset / vmap-step example"
    adapters = (root / "docs" / "adapters.md").read_text()
    section = adapters.split("## JAX-native adapters", 1)[1]
    doc_blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(doc_blocks) == 2, "JaxMARL and gymnax snippets"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(readme_blocks[0], "README.md (Use from JAX)", "exec"), namespace)
    # What the example claims: a batch of 1024 envs of 3 agents, one step, coverage in [0, 1].
    assert namespace["actions"].shape == (1024, 3)
    coverage = np.asarray(namespace["info"]["coverage"])
    assert coverage.shape == (1024,) and ((coverage > 0) & (coverage <= 1)).all()
    for block in doc_blocks:
        exec(compile(block, "docs/adapters.md (JAX-native adapters)", "exec"), {})


def test_jaxmarl_adapter_runs_a_moving_name_and_its_state_holds_the_movers():
    """The adapters wrap the same env: a moving name's movers move under JaxMARL's API and
    show in the agents' observations where they are in view."""
    from jaxgen.adapters.jaxmarl_env import JaxMARLCoverage

    env = JaxMARLCoverage("Coverage-Moving-10x10-k4-v0", num_agents=2, observation="window",
                          pool_size=8, max_steps=30, view_radius=4)  # fmt: skip
    obs, state = env.reset(jax.random.key(3))
    start = np.asarray(state.env_state.mover_positions)
    assert start.shape == (4, 2)
    assert env.core.view_radius == 4
    step = jax.jit(env.step)
    observe = jax.jit(env.core.observe)
    moved, sensed = False, 0
    r = env.core.obs_radius
    for t in range(30):
        actions = {a: jnp.int32((t // 3) % 4) for a in env.agents}
        obs, state, *_ = step(jax.random.key(t), state, actions)
        moved |= not np.array_equal(np.asarray(state.env_state.mover_positions), start)
        window = np.asarray(observe(state.env_state, env.params).grid)  # (n, S, S, C)
        sees = np.asarray(env.core.agent_knowledge(state.env_state).sees_mover)
        movers = np.asarray(state.env_state.mover_positions)
        agents = np.asarray(state.env_state.positions)
        for i, j in zip(*np.nonzero(sees), strict=True):  # a mover in view is in the window
            dr, dc = movers[j] - agents[i]
            assert window[i, r + dr, r + dc, 3]  # constants.CH_AGENT
            sensed += 1
    assert moved and sensed > 0
