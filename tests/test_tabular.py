"""The tabular protocol (``tabular_size``, ``tabular_index(obs)``) of the games and of the bolt,
and the shared pieces of the value-based learners (rbil_jax.learners.tabular)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_corridor import a_then_b, eventually_a

from rbil_jax.bolt import BoltWrapper, RestrainingBolt, dfa_index, dfa_states
from rbil_jax.envs.base import make, one_hot_index
from rbil_jax.learners import tabular as T


def state_index(name: str, env, s) -> np.ndarray:
    """The index the protocol documents, computed from the env state (int arrays [N])."""
    if name.startswith(("sapientino", "minecraft")):
        rows, cols = env.grid_shape(env.default_params)
        idx = np.asarray(s.x) + cols * np.asarray(s.y)
        if env.variant == "diff":
            idx = idx + cols * rows * np.asarray(s.heading)
        return idx
    if name == "breakout-bullets":
        return np.asarray(s.paddle)
    p = env.width - env.paddle_width + 1
    return np.asarray(s.paddle) + p * (np.asarray(s.ball_x) + env.width * (
        np.asarray(s.ball_y) + env.height * (np.asarray(s.ball_dx) + 1 + 3 * (
            (np.asarray(s.ball_dy) + 1) // 2))))


SIZES = {"sapientino-omni": 35, "sapientino-diff": 140, "minecraft-teleport": 100,
         "minecraft-diff": 400, "breakout-bullets": 7, "breakout-ball": 7 * 9 * 10 * 6}


@pytest.mark.parametrize("name", sorted(SIZES))
def test_game_index_reads_the_features_of_the_state(name):
    env, params = make(name)
    assert env.tabular_size == SIZES[name]
    n, steps = 64, 60
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    index = jax.jit(env.tabular_index)
    obs, s = reset(jax.random.split(jax.random.PRNGKey(0), n), params)
    seen = set()
    rng = np.random.default_rng(0)
    for t in range(steps):
        got = np.asarray(index(obs))
        np.testing.assert_array_equal(got, state_index(name, env, s))
        assert got.dtype == np.int32 and got.min() >= 0 and got.max() < env.tabular_size
        seen |= set(got.tolist())
        a = jnp.asarray(rng.integers(0, env.num_actions, n), jnp.int32)
        obs, s, *_ = step(jax.random.split(jax.random.PRNGKey(t + 1), n), s, a, params)
    assert len(seen) >= 7  # teleport: the start and the six items; the others many more


def test_bolt_index_appends_the_joint_dfa_state():
    from tabular_helpers import TabCorridor

    bolt = RestrainingBolt([(eventually_a(), 1.0), (a_then_b(), 1.0)], terminate_on="never")
    benv = BoltWrapper(TabCorridor(4), bolt)
    assert benv.dfa_size == 2 * 4 and benv.tabular_size == 4 * 8
    q = jnp.asarray([[i, j] for j in range(4) for i in range(2)], jnp.int32)
    idx = dfa_index(benv.tables, q)
    np.testing.assert_array_equal(idx, np.arange(8))  # goal 0 the least significant digit
    np.testing.assert_array_equal(dfa_states(benv.tables, idx), q)
    obs, state = benv.reset(jax.random.PRNGKey(0))
    for a in (1, 1, 1, 2, 0, 2):  # right x3, beep (a), left, beep (nothing)
        obs, state, *_ = benv.step(jax.random.PRNGKey(a), state, a)
        pos, qs = int(state.env_state.pos), state.bolt.q
        want = pos * 8 + int(qs[0]) + 2 * int(qs[1])
        assert int(benv.tabular_index(obs)) == want
        assert int(benv.tabular_index(obs[None])[0]) == want  # batched


def test_one_hot_index_and_outcome_wrapper():
    obs = jnp.asarray([[0, 1, 0, 0, 0, 1, 1], [1, 0, 0, 1, 0, 0, 0]], jnp.float32)
    np.testing.assert_array_equal(one_hot_index(obs, (3, 3)), [1 + 3 * 2, 0 + 3 * 0])
    np.testing.assert_array_equal(one_hot_index(obs, (3,), offset=3), [2, 0])
    from tabular_helpers import TabCorridor

    benv = BoltWrapper(TabCorridor(4), RestrainingBolt([(a_then_b(), 1.0)]))
    out = T.bolted_outcome(T.logged(benv))
    params = out.default_params.replace(reward_scale=2.0, max_steps_in_episode=4)
    _, s = out.reset(jax.random.PRNGKey(0), params)
    infos = []
    for a in (1, 1, 1, 2):
        _, s, r, term, trunc, info = out.step(jax.random.PRNGKey(0), s, a, params)
        infos.append(info)
    assert [float(i["env_reward"]) for i in infos] == [0.0, 0.0, 0.0, 2.0]
    assert [bool(i["env_time_limit"]) for i in infos] == [False, False, False, True]
    assert not any(bool(i["env_terminated"]) for i in infos)
    with pytest.raises(ValueError, match="bolted env"):
        T.bolted_outcome(TabCorridor(4))


def test_batch_mean_merges_updates_on_one_entry():
    table = jnp.zeros((2, 2))
    got = T.batch_mean(table, jnp.asarray([0, 0, 3]), jnp.asarray([1.0, 3.0, 4.0]), 0.5)
    np.testing.assert_allclose(got, [[1.0, 0.0], [0.0, 2.0]])  # mean of 1 and 3, then lr
    got = T.batch_mean(table, jnp.asarray([1, 1]), jnp.asarray([2.0, 2.0]), 1.0,
                       jnp.asarray([0.5, 0.25]))  # traces below one add up
    np.testing.assert_allclose(got, [[0.0, 1.5], [0.0, 0.0]])


def test_epsilon_schedule_and_ties():
    class C:
        eps_start, eps_end, eps_steps = 1.0, 0.1, 10

    np.testing.assert_allclose(T.epsilon(C, jnp.asarray([0, 5, 10, 50])), [1.0, 0.55, 0.1, 0.1])
    q = jnp.asarray([[1.0, 3.0, 3.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(T.greedy(q, None), [1, 0])
    tie = jnp.asarray([[0.9, 0.1, 0.2], [0.1, 0.3, 0.2]])
    np.testing.assert_array_equal(T.greedy(q, tie), [2, 1])
