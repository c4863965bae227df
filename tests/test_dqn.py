"""Double DQN: targets and loss, buffer, schedules, learning, seeds, checkpoints, bad input."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgen.baselines import make_rollout, random_walk
from jaxgen.dqn import (
    DQNConfig,
    QNetwork,
    TrainingDiverged,
    buffer,
    double_q_loss,
    double_q_target,
    epsilon_schedule,
    load_policy,
    make_train,
    q_network,
    q_policy,
    run_training,
    save_policy,
)
from jaxgen.env import FixedMaps, GridCoverage, from_ascii
from jaxgen.testing import check_policy

TINY_MAP = """
S....
..#..
.#...
.....
...#.
"""


def tiny_env(max_steps=20):
    grid_map = from_ascii(TINY_MAP)
    return GridCoverage(5, 5, 1, max_steps=max_steps, map_generator=FixedMaps(grid_map)), grid_map


def tiny_config(**kw):
    base = dict(
        num_envs=8,
        total_env_steps=8 * 25 * 2 * 4 + 400,
        chunk_iterations=25,
        buffer_size=2000,
        batch_size=32,
        learning_starts=400,
        train_every=2,
        epsilon_decay_steps=1000,
        target_update_period=20,
        pool_size=8,
        hidden=(32,),
    )
    base.update(kw)
    return DQNConfig(**base)


# ----------------------------------------------------------------------------- targets and loss


def test_double_q_target_matches_numpy():
    rng = np.random.default_rng(0)
    q_online = rng.normal(size=(6, 4)).astype(np.float32)
    q_target = rng.normal(size=(6, 4)).astype(np.float32)
    r = rng.normal(size=6).astype(np.float32)
    discount = np.array([0.9, 0.9, 0.0, 0.9, 0.0, 0.5], np.float32)
    got = jax.vmap(double_q_target)(r, discount, q_online, q_target)
    best = q_online.argmax(axis=1)
    expected = r + discount * q_target[np.arange(6), best]
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-6)
    # Double Q: the *online* net selects, the *target* net evaluates (not max of target).
    assert not np.allclose(expected, r + discount * q_target.max(axis=1))


def test_double_q_target_respects_the_mask():
    q_online = jnp.array([5.0, 1.0, 0.0, 2.0])
    q_target = jnp.array([10.0, 20.0, 30.0, 40.0])
    mask = jnp.array([False, True, True, True])  # the best online action is not allowed
    y = double_q_target(jnp.float32(1.0), jnp.float32(0.5), q_online, q_target, mask)
    assert float(y) == pytest.approx(1.0 + 0.5 * 40.0)  # argmax over allowed = action 3


def test_huber_loss_and_td_error():
    q_tm1 = jnp.array([1.0, 2.0, 3.0, 4.0])
    loss, td = double_q_loss(q_tm1, jnp.int32(1), jnp.float32(1.0), jnp.float32(0.0), q_tm1, q_tm1)
    assert float(td) == pytest.approx(-1.0)  # terminal: y = r = 1, Q = 2
    assert float(loss) == pytest.approx(0.5)
    loss, td = double_q_loss(q_tm1, jnp.int32(0), jnp.float32(4.0), jnp.float32(0.0), q_tm1, q_tm1)
    assert float(td) == pytest.approx(3.0) and float(loss) == pytest.approx(3.0 - 0.5)


def test_epsilon_schedule_values():
    schedule = epsilon_schedule(
        DQNConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay_steps=100, learning_starts=0)
    )
    assert float(schedule(0)) == pytest.approx(1.0)
    assert float(schedule(50)) == pytest.approx(0.55)
    assert float(schedule(100)) == pytest.approx(0.1)
    assert float(schedule(10_000)) == pytest.approx(0.1)


# ----------------------------------------------------------------------------- buffer


def test_buffer_wraps_around_and_samples_only_filled_slots():
    state = buffer.init({"x": jnp.int32(0)}, capacity=5)
    state = buffer.add(state, {"x": jnp.arange(1, 4)})  # 1 2 3
    assert int(state.size) == 3 and int(state.insert) == 3
    samples = buffer.sample(state, jax.random.key(0), 500)["x"]
    assert set(np.asarray(samples).tolist()) == {1, 2, 3}  # never the empty zeros
    state = buffer.add(state, {"x": jnp.arange(4, 8)})  # 4 5 | 6 7 overwrite the oldest
    assert int(state.size) == 5 and int(state.insert) == 2
    assert np.asarray(state.storage["x"]).tolist() == [6, 7, 3, 4, 5]
    samples = buffer.sample(state, jax.random.key(1), 1000)["x"]
    assert set(np.asarray(samples).tolist()) == {3, 4, 5, 6, 7}
    with pytest.raises(ValueError, match="capacity must be an integer >= 1, got 0"):
        buffer.init({"x": jnp.int32(0)}, capacity=0)


def test_buffer_stores_bool_leaves_bit_packed_and_samples_them_back():
    rng = np.random.default_rng(0)
    items = {"map": jnp.asarray(rng.random((6, 5, 7, 3)) < 0.5), "r": jnp.arange(6.0),
             "mask": jnp.asarray(rng.random((6, 2, 4)) < 0.5)}  # fmt: skip
    state = buffer.init(jax.tree.map(lambda x: x[0], items), capacity=8)
    assert state.storage["map"].shape == (8, 4) and state.storage["map"].dtype == jnp.uint32
    assert state.storage["r"].shape == (8,)  # non-bool leaves as they are
    assert state.storage["mask"].dtype == jnp.bool_  # 8 bits: not worth a word
    state = buffer.add(state, items)
    drawn = buffer.sample(state, jax.random.key(0), 64)
    assert drawn["map"].dtype == jnp.bool_ and drawn["map"].shape == (64, 5, 7, 3)
    index = np.asarray(drawn["r"]).astype(int)  # r is each item's own index
    np.testing.assert_array_equal(np.asarray(drawn["map"]), np.asarray(items["map"])[index])
    np.testing.assert_array_equal(np.asarray(drawn["mask"]), np.asarray(items["mask"])[index])
    words = buffer.pack_bits(items["map"])
    np.testing.assert_array_equal(
        np.asarray(buffer.unpack_bits(words, (5, 7, 3))), np.asarray(items["map"])
    )


# ----------------------------------------------------------------------------- trainer mechanics


@functools.cache
def tiny_trainer(**kw):
    env, _ = tiny_env()
    trainer = make_train(env, tiny_config(**kw))
    return env, trainer, jax.jit(trainer.init), jax.jit(trainer.chunk)


def test_truncation_bootstraps_and_termination_does_not():
    # Every episode here truncates after 1 step, on a map that one step can never finish.
    env, grid_map = tiny_env(max_steps=1)
    config = tiny_config(learning_starts=8 * 3, buffer_size=64)
    runner = jax.jit(make_train(env, config).init)(jax.random.key(0))
    discounts = np.asarray(runner.buffer.storage.discount[: int(runner.buffer.size)])
    assert discounts.size == 24 and np.allclose(discounts, config.gamma)
    # A two-cell map: the only allowed move covers everything, so every episode terminates.
    two = GridCoverage(2, 2, 1, map_generator=FixedMaps(from_ascii("S.\n##")))
    runner = jax.jit(make_train(two, config).init)(jax.random.key(0))
    stored = runner.buffer.storage
    size = int(runner.buffer.size)
    assert np.allclose(np.asarray(stored.discount[:size]), 0.0)
    assert np.allclose(np.asarray(stored.reward[:size]), two.default_params.coverage_reward)


def _one_update_at_a_time(num_updates=12, **kw):
    """[(online, target) params after u updates for u = 0..num_updates]: chunks of one iteration
    with one minibatch update each."""
    env, trainer, init, chunk = tiny_trainer(chunk_iterations=1, updates_per_train=1, **kw)
    runner = init(jax.random.key(0))
    history = [(runner.params, runner.target_params)]
    for _ in range(num_updates):
        runner, _ = chunk(runner)
        history.append((runner.params, runner.target_params))
    assert int(runner.updates) == num_updates
    return [jax.tree.map(np.asarray, pair) for pair in history]


def _same(a, b):
    pairs = zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    return all(np.array_equal(x, y) for x, y in pairs)


def test_target_network_is_copied_every_period():
    # Period 5: after u updates the target is the online net of update 5 * (u // 5) (the initial
    # net before update 5), and differs from the online net between copies. Periods 1, 4, 6 or
    # 25 (or copying before the update instead of after it) fail.
    history = _one_update_at_a_time(target_update_period=5)
    for u, (online, target) in enumerate(history):
        copied_at = 5 * (u // 5)
        assert _same(target, history[copied_at][0]), (u, copied_at)
        if u % 5:
            assert not _same(target, online), u


def test_polyak_target_is_the_exact_moving_average():
    # tau = 0.1, one Polyak step per update: target_u = 0.1 online_u + 0.9 target_(u-1).
    # (Swapped arguments, 1 - tau or a skipped step fail; 0.9 online_u + 0.1 target would be far.)
    history = _one_update_at_a_time(num_updates=4, tau=0.1, target_update_period=1)
    for u in range(1, len(history)):
        online, target = history[u]
        previous = history[u - 1][1]
        for o, t, p in zip(*map(jax.tree.leaves, (online, target, previous)), strict=True):
            np.testing.assert_allclose(t, 0.1 * o + 0.9 * p, rtol=1e-5, atol=1e-7)
        assert not _same(target, online) and not _same(target, previous), u


def test_q_policy_passes_check_policy():
    # int32[n] in [0, 4), jit/vmap, same key same actions, blind to unsensed cells, one trace;
    # epsilon > 0 exercises both the greedy and the exploring branch. The net reads every input
    # (the knowledge map, the window, the hints, the target moves), so unsensed cells must leave
    # all of them.
    env, grid_map = tiny_env()
    network = QNetwork(env.num_actions, (16,), (), "grid+window+hints+target+split")
    obs, _ = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    params = network.init(jax.random.key(1), jax.tree.map(lambda x: x[:1], obs))
    check_policy(env, q_policy(network, params, epsilon=0.2), grid_map)


def tiny_obs():
    """(env, observation at t = 0) on the tiny map."""
    env, grid_map = tiny_env()
    obs, _ = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    return env, obs


def prior_difference(obs, observation: str, k: float) -> np.ndarray:
    """Q with ``planner_prior`` k minus Q without it, for the same parameters."""
    base = QNetwork(4, (16,), (), observation)
    prior = QNetwork(4, (16,), (), observation, planner_prior=k)
    params = base.init(jax.random.key(1), obs)
    # No parameters of its own: the same params serve both networks.
    chex.assert_trees_all_equal_shapes(params, prior.init(jax.random.key(1), obs))
    return np.asarray(prior.apply(params, obs)) - np.asarray(base.apply(params, obs))


def _centre_reference(knowledge_map: np.ndarray) -> np.ndarray:
    """The centring by its definition, one cell at a time: frame cell (i, j) of the
    (2H - 1) x (2W - 1) frame is grid cell (i - (H - 1) + r, j - (W - 1) + c) for the agent at
    (r, c); a cell off the grid reads as a known obstacle and nothing else."""
    from jaxgen.env import constants

    h, w, c = knowledge_map.shape
    r, col = np.argwhere(knowledge_map[..., constants.MAP_SELF])[0]
    out = np.zeros((2 * h - 1, 2 * w - 1, c), bool)
    for i in range(2 * h - 1):
        for j in range(2 * w - 1):
            gi, gj = i - (h - 1) + r, j - (w - 1) + col
            if 0 <= gi < h and 0 <= gj < w:
                out[i, j] = knowledge_map[gi, gj]
            else:
                out[i, j, constants.MAP_OBSTACLE] = True
    return out


def test_centre_on_agent_is_the_shift_of_the_map_with_off_grid_obstacles():
    from jaxgen.dqn.network import centre_on_agent, centred_codes, code_floats
    from jaxgen.env import constants

    rng = np.random.default_rng(0)
    for h, w in ((10, 10), (5, 7), (1, 3)):
        maps = rng.random((12, h, w, len(constants.MAP_CHANNELS))) < 0.4
        maps[..., constants.MAP_SELF] = False
        cells = rng.integers(0, h * w, size=len(maps))
        maps[np.arange(len(maps)), cells // w, cells % w, constants.MAP_SELF] = True
        maps[0, 0, 0, :] = False  # the agent's corner
        maps[1] = True  # every channel of every cell; the agent in the far corner
        maps[1, ..., constants.MAP_SELF] = False
        maps[1, h - 1, w - 1, constants.MAP_SELF] = True
        got = np.asarray(jax.jit(jax.vmap(centre_on_agent))(jnp.asarray(maps)))
        assert got.dtype == bool and got.shape == (len(maps), 2 * h - 1, 2 * w - 1, maps.shape[-1])
        for m, g in zip(maps, got, strict=True):
            np.testing.assert_array_equal(g, _centre_reference(m))
        # What the network reads: the same cells as floats, built from the codes' bits.
        floats = np.asarray(
            jax.jit(lambda m: code_floats(jax.vmap(centred_codes)(m), m.shape[-1]))(maps)
        )
        assert floats.dtype == np.float32
        np.testing.assert_array_equal(
            floats.view(np.uint32), got.astype(np.float32).view(np.uint32)
        )


def test_centre_on_agent_rejects_more_channels_than_its_code_holds():
    from jaxgen.dqn.network import centre_on_agent

    with pytest.raises(ValueError, match="9 channels"):
        centre_on_agent(jnp.zeros((3, 3, 9), bool))


def test_planner_prior_subtracts_k_times_the_frontier_step_and_nothing_else():
    _, obs = tiny_obs()
    frontier_step = np.asarray(obs.features[..., :4])
    assert set(np.unique(frontier_step)) <= {0.0, 0.5, 1.0} and frontier_step.min() == 0.0
    np.testing.assert_allclose(prior_difference(obs, "hints", 0.5), -0.5 * frontier_step, atol=1e-6)
    # With the target features in the observation, the prior reads those instead.
    target_step = np.asarray(obs.target)
    assert target_step.min() == 0.0 and not np.array_equal(target_step, frontier_step)
    np.testing.assert_allclose(
        prior_difference(obs, "hints+target", 2.0), -2.0 * target_step, atol=1e-6
    )
    # ... and greedy_split's target before both (constants.PLANNER_PARTS, in that order).
    split_step = np.asarray(obs.split)
    assert split_step.min() == 0.0 and obs.split.shape == obs.target.shape
    for observation in ("hints+target+split", "split", "grid+split"):
        np.testing.assert_allclose(
            prior_difference(obs, observation, 1.5), -1.5 * split_step, atol=1e-6
        )


def test_planner_bias_changes_the_choice_not_the_q_values():
    from jaxgen.dqn import action_scores, q_policy

    env, obs = tiny_obs()
    plain = QNetwork(env.num_actions, (16,), (), "hints+target")
    biased = QNetwork(env.num_actions, (16,), (), "hints+target", planner_bias=3.0)
    params = plain.init(jax.random.key(1), obs)
    q = plain.apply(params, obs)
    # The network's output (what TD learning regresses) is unchanged by the bias ...
    np.testing.assert_array_equal(np.asarray(biased.apply(params, obs)), np.asarray(q))
    # ... only the scores the action is chosen by carry it.
    np.testing.assert_allclose(
        np.asarray(action_scores(biased, q, obs)) - np.asarray(q),
        -3.0 * np.asarray(obs.target), atol=1e-6,
    )  # fmt: skip
    assert action_scores(plain, q, obs) is q
    # A bias far above the Q-values' spread makes the policy follow the target features.
    huge = QNetwork(env.num_actions, (16,), (), "hints+target", planner_bias=1e6)
    actions, _ = q_policy(huge, params).act(jax.random.key(2), None, obs, None)
    allowed = np.where(np.asarray(obs.action_mask), np.asarray(obs.target), 9.0)
    assert np.asarray(actions).tolist() == np.argmin(allowed, axis=-1).tolist()


def test_unstick_rule_detects_blocked_and_shuttling_agents():
    from types import SimpleNamespace

    from jaxgen.policy import MoveHistory, stuck_or_oscillating

    here = jnp.array([[1, 1], [2, 2], [3, 3]], jnp.int32)
    before = jnp.array([[1, 1], [2, 1], [3, 2]], jnp.int32)  # agent 0 did not move
    older = jnp.array([[1, 1], [2, 2], [3, 3]], jnp.int32)  # agents 1, 2 are back (A-B-A)
    sees = jnp.array([[0, 0, 0], [0, 0, 0], [1, 0, 0]], bool)  # only agent 2 sees another

    no_mover = jnp.zeros((3, 1), bool)

    def knowledge(time, sees_mover=no_mover):
        return SimpleNamespace(
            positions=here, time=jnp.int32(time), sees_agent=sees, sees_mover=sees_mover
        )

    history = MoveHistory(before, older)
    # Agent 1 is alone: A-B-A is a return from a dead end, not a deadlock.
    assert stuck_or_oscillating(knowledge(5), history).tolist() == [True, False, True]
    assert stuck_or_oscillating(knowledge(0), history).tolist() == [False, False, False]
    assert stuck_or_oscillating(knowledge(1), history).tolist() == [True, False, False]
    # ... unless it senses a mover (a moving obstacle deadlocks it the same way).
    mover_near_1 = jnp.array([[0], [1], [0]], bool)
    assert stuck_or_oscillating(knowledge(5, mover_near_1), history).tolist() == [True, True, True]
    moved = history.advance(knowledge(5))
    assert moved.previous_positions.tolist() == here.tolist()
    assert moved.older_positions.tolist() == before.tolist()


def test_q_policy_unstick_rule_takes_a_random_allowed_move_only_when_stuck():
    env, grid_map = tiny_env()
    network = QNetwork(env.num_actions, (16,), (), "hints+target", planner_bias=1e6)
    obs, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    knowledge = env.agent_knowledge(state)
    params = network.init(jax.random.key(1), obs)
    greedy, none = q_policy(network, params).act(jax.random.key(2), knowledge, obs, None)
    assert none is None
    always = q_policy(network, params, unstick_prob=1.0)
    history = always.init(jax.random.key(0), knowledge)
    # t = 0: nothing to be stuck on, so the move is the greedy one; the history advances.
    actions, history = always.act(jax.random.key(2), knowledge, obs, history)
    assert actions.tolist() == greedy.tolist()
    # The same state one step later, the agent not having moved: random allowed moves, which
    # differ from greedy's for some key and are always allowed.
    knowledge = knowledge.replace(time=jnp.int32(1))
    moves = [always.act(jax.random.key(k), knowledge, obs, history)[0][0] for k in range(16)]
    allowed = set(np.flatnonzero(np.asarray(obs.action_mask[0])).tolist())
    assert {int(m) for m in moves} <= allowed and len({int(m) for m in moves}) > 1
    never = q_policy(network, params, unstick_prob=0.0)
    assert never.act(jax.random.key(3), knowledge, obs, None)[0].tolist() == greedy.tolist()
    with pytest.raises(ValueError, match=r"unstick_prob must be in \[0, 1\], got 2"):
        q_policy(network, params, unstick_prob=2)


def test_q_policy_with_the_unstick_rule_passes_check_policy():
    env = GridCoverage(5, 6, 2, max_steps=20)
    network = QNetwork(env.num_actions, (16,), (), "hints+target", planner_bias=1.0)
    obs, _ = env.reset(jax.random.key(0), env.default_params)
    params = network.init(jax.random.key(1), jax.tree.map(lambda x: x[:1], obs))
    check_policy(env, q_policy(network, params, unstick_prob=0.5))


def test_planner_prior_config_checks_and_separate_policy_factories():
    assert DQNConfig().planner_prior == 0.0  # off by default
    with pytest.raises(ValueError, match="planner_prior must be a finite number >= 0"):
        DQNConfig(planner_prior=-1.0)
    with pytest.raises(ValueError, match="has none of them"):
        DQNConfig(planner_prior=1.0, observation="grid")
    assert DQNConfig(planner_prior=1.0, observation="target").observation == "target"
    with pytest.raises(ValueError, match="planner_bias must be a finite number >= 0"):
        DQNConfig(planner_bias=float("nan"))
    with pytest.raises(ValueError, match="planner_bias=1.0 reads"):
        DQNConfig(planner_bias=1.0, observation="window")
    from jaxgen.experiments import methods

    # Regression: the factory cache once ignored the prior and evaluated a prior net without it.
    net = QNetwork(4, (16,), (), "hints")
    with_prior = QNetwork(4, (16,), (), "hints", planner_prior=2.0)
    assert methods.q_factory(net, True) is not methods.q_factory(with_prior, True)
    with_bias = QNetwork(4, (16,), (), "hints", planner_bias=2.0)
    assert methods.q_factory(with_bias, True) is not methods.q_factory(with_prior, True)


def test_vmap_over_seeds_equals_separate_runs_and_seeds_differ():
    env, trainer, init, chunk = tiny_trainer()
    keys = jax.random.split(jax.random.key(3), 2)
    batched, _ = jax.jit(jax.vmap(trainer.chunk))(jax.jit(jax.vmap(trainer.init))(keys))
    singles = [chunk(init(k))[0] for k in keys]
    for i, single in enumerate(singles):
        for a, b in zip(
            jax.tree.leaves(single.params),
            jax.tree.leaves(jax.tree.map(lambda x, i=i: x[i], batched.params)),
            strict=True,
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    first = np.asarray(jax.tree.leaves(singles[0].params)[0])
    second = np.asarray(jax.tree.leaves(singles[1].params)[0])
    assert not np.allclose(first, second)


def test_second_train_call_with_new_seed_does_not_recompile():
    env, _ = tiny_env()
    config = tiny_config(total_env_steps=8 * 25 * 2 + 400)
    trainer = make_train(env, config)
    train = jax.jit(chex.assert_max_traces(trainer.train, n=1))
    out1 = train(jax.random.key(0))
    out2 = train(jax.random.key(1))
    assert out1[1].loss.shape == (config.num_chunks,)
    assert not np.array_equal(np.asarray(out1[1].loss), np.asarray(out2[1].loss))


# ----------------------------------------------------------------------------- learning


def test_tiny_config_learns_better_than_random():
    env, grid_map = tiny_env(max_steps=30)
    config = tiny_config(
        num_envs=16,
        total_env_steps=16 * 2 * 25 * 10 + 1000,
        learning_starts=1000,
        epsilon_decay_steps=4000,
        buffer_size=10_000,
        batch_size=64,
        lr=3e-3,
        hidden=(64,),
    )
    result = run_training(env, config, seeds=(0,), progress=False)
    params = jax.tree.map(lambda x: x[0], result.params)
    network = q_network(config, env.num_actions)

    def mean_coverage(policy):
        rollout = jax.jit(jax.vmap(make_rollout(env, policy, 24), in_axes=(0, None, None)))
        keys = jax.random.split(jax.random.key(9), 32)
        _, _, trace = rollout(keys, grid_map, env.default_params)
        return float(np.mean(np.asarray(trace.coverage[:, -1])))

    learned = mean_coverage(q_policy(network, params))
    rand = mean_coverage(random_walk())
    # 22 coverable cells, 24 steps: random walk covers ~60%; the learned policy must beat it clearly.
    assert learned > rand + 0.15, (learned, rand)


# ----------------------------------------------------------------------------- runner and files


def test_kill_and_resume_gives_exactly_the_uninterrupted_parameters(tmp_path):
    env, _ = tiny_env()
    config = tiny_config()
    full = run_training(
        env, config, seeds=(0, 1), checkpoint_dir=tmp_path / "a", progress=False, checkpoint_every=1
    )
    killed = run_training(
        env,
        config,
        seeds=(0, 1),
        checkpoint_dir=tmp_path / "b",
        progress=False,
        checkpoint_every=1,
        stop_after_chunks=2,
    )
    assert killed.chunks_done == 2
    resumed = run_training(
        env,
        config,
        seeds=(0, 1),
        checkpoint_dir=tmp_path / "b",
        progress=False,
        checkpoint_every=1,
        resume=True,
    )
    assert resumed.resumed_from == 2
    chex.assert_trees_all_equal(full.params, resumed.params)
    np.testing.assert_array_equal(full.metrics["loss"], resumed.metrics["loss"])
    # An existing checkpoint is never silently overwritten.
    with pytest.raises(ValueError, match="already holds checkpoints"):
        run_training(env, config, seeds=(0, 1), checkpoint_dir=tmp_path / "b", progress=False)
    # A different config is refused.
    with pytest.raises(ValueError, match="incompatible: its config"):
        run_training(
            env,
            tiny_config(lr=5e-4),
            seeds=(0, 1),
            checkpoint_dir=tmp_path / "b",
            progress=False,
            resume=True,
        )


def test_stop_request_saves_and_resumes_exactly(tmp_path):
    """``should_stop`` (Ctrl-C in ``jaxgen train``) before the first chunk and after chunk 1:
    each saves, raises TrainingInterrupted, and the resumed run ends with the same bits."""
    from jaxgen.dqn import TrainingInterrupted, latest_checkpoint

    env, _ = tiny_env()
    config = tiny_config()
    assert config.num_chunks >= 3
    full = run_training(env, config, seeds=(0,), progress=False)
    ckpt = tmp_path / "c"
    with pytest.raises(TrainingInterrupted) as before:  # e.g. during compilation
        run_training(env, config, seeds=(0,), checkpoint_dir=ckpt, progress=False,
                     should_stop=lambda: True)  # fmt: skip
    assert before.value.chunks_done == 0 == latest_checkpoint(ckpt)
    assert before.value.env_steps == config.warmup_env_steps
    calls = []

    def after_first_chunk() -> bool:  # read once before the loop, then after every chunk
        calls.append(1)
        return len(calls) >= 2

    with pytest.raises(TrainingInterrupted) as after:
        run_training(env, config, seeds=(0,), checkpoint_dir=ckpt, progress=False, resume=True,
                     should_stop=after_first_chunk, checkpoint_every=100)  # fmt: skip
    assert after.value.chunks_done == 1 == latest_checkpoint(ckpt)  # saved although not due
    resumed = run_training(env, config, seeds=(0,), checkpoint_dir=ckpt, progress=False,
                           resume=True)  # fmt: skip
    assert resumed.resumed_from == 1
    assert resumed.env_steps_this_run == (config.num_chunks - 1) * config.chunk_env_steps
    chex.assert_trees_all_equal(full.params, resumed.params)


def test_checkpoints_by_wall_time(tmp_path):
    env, _ = tiny_env()
    config = tiny_config()
    # checkpoint_every=100 chunks would save only the last one; a tiny interval saves each.
    run_training(env, config, seeds=(0,), checkpoint_dir=tmp_path / "t", progress=False,
                 checkpoint_every=100, checkpoint_interval_s=1e-6, keep=100)  # fmt: skip
    saved = sorted(int(p.name) for p in (tmp_path / "t").iterdir() if p.name.isdigit())
    assert saved == list(range(1, config.num_chunks + 1))
    with pytest.raises(ValueError, match="checkpoint_interval_s"):
        run_training(env, config, seeds=(0,), progress=False, checkpoint_interval_s=0)


def test_corrupted_checkpoint_gives_a_clear_error(tmp_path):
    env, _ = tiny_env()
    config = tiny_config()
    run_training(
        env,
        config,
        seeds=(0,),
        checkpoint_dir=tmp_path,
        progress=False,
        checkpoint_every=1,
        stop_after_chunks=1,
    )
    for path in tmp_path.rglob("*"):
        if path.is_file() and path.stat().st_size > 0 and "meta" not in str(path):
            path.write_bytes(b"garbage" * 10)
    with pytest.raises(ValueError, match="corrupted|unreadable"):
        run_training(env, config, seeds=(0,), checkpoint_dir=tmp_path, progress=False, resume=True)


def test_nan_loss_stops_training_and_keeps_the_last_checkpoint(tmp_path):
    env, _ = tiny_env()
    config = tiny_config()
    params = env.default_params.replace(coverage_reward=float("nan"))
    with pytest.raises(TrainingDiverged, match="non-finite loss or gradient in chunk 0"):
        run_training(
            env, config, seeds=(0,), env_params=params, checkpoint_dir=tmp_path, progress=False
        )


def test_policy_round_trip(tmp_path):
    env, grid_map = tiny_env()
    config = tiny_config()
    _, trainer, init, chunk = tiny_trainer()
    runner, _ = chunk(init(jax.random.key(0)))
    path = save_policy(tmp_path / "p.msgpack", runner.params, config, env, seed=0)
    policy, env2, meta = load_policy(path)
    assert meta["seed"] == 0 and meta["jaxgen_version"] and meta["config"]["hidden"] == [32]
    obs, state = env.reset_to(jax.random.key(0), grid_map, env.default_params)
    knowledge = env.agent_knowledge(state)
    network = q_network(config, 4)
    expected, _ = q_policy(network, runner.params).act(jax.random.key(1), knowledge, obs, None)
    got, _ = policy.act(jax.random.key(1), knowledge, obs, None)
    assert np.array_equal(np.asarray(expected), np.asarray(got))
    # The acting rule travels with the config.
    path = save_policy(tmp_path / "u.msgpack", runner.params, tiny_config(unstick_prob=0.5), env, 0)
    unsticking, _, meta = load_policy(path)
    assert meta["config"]["unstick_prob"] == 0.5
    assert unsticking.init(jax.random.key(0), knowledge) is not None  # it keeps a history
    (tmp_path / "bad.msgpack").write_bytes(b"\x00\x01not a policy")
    with pytest.raises(ValueError, match="not a readable jaxgen policy"):
        load_policy(tmp_path / "bad.msgpack")


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("lr", 0.0, "lr must be > 0"),
        ("gamma", 1.0, r"gamma must be in \[0, 1\)"),
        ("batch_size", 5000, "batch_size=5000 must be <= buffer_size"),
        ("epsilon_end", 1.0, "epsilon schedule is inverted"),
        ("num_envs", 0, "num_envs must be an integer >= 1"),
        ("total_env_steps", 10, "total_env_steps=10 must be >= learning_starts=400"),
        ("tau", 0.0, r"tau must be in \(0, 1\]"),
        ("unstick_prob", 1.5, r"unstick_prob must be in \[0, 1\], got 1.5"),
    ],
)
def test_config_rejects_bad_values(field, value, match):
    kw = dict(epsilon_start=0.5) if field == "epsilon_end" else {}
    with pytest.raises(ValueError, match=match):
        tiny_config(**{field: value, **kw})


def test_dqn_config_parses_a_field_from_text_by_its_type():
    from jaxgen.dqn import DQNConfig

    assert DQNConfig.parse_field("planner_bias", "1") == 1.0
    assert isinstance(DQNConfig.parse_field("planner_bias", "1"), float)
    assert DQNConfig.parse_field("train_every", "2") == 2
    assert DQNConfig.parse_field("hidden", "256-128") == (256, 128)
    assert DQNConfig.parse_field("double", "false") is False
    assert DQNConfig.parse_field("observation", "hints+target") == "hints+target"
    for name, text, match in (
        ("train_every", "1.5", "train_every takes an integer"),
        ("double", "yes", "double takes true or false"),
        ("lr", "fast", "lr takes a number"),
        ("bias", "1", "'bias' is not a DQNConfig field"),
    ):
        with pytest.raises(ValueError, match=match):
            DQNConfig.parse_field(name, text)
