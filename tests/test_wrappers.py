"""Tests of ``rbil_jax.envs.wrappers.LogWrapper``: the statistics against a plain-Python loop
over the same steps and against gymnax's own LogWrapper, pass-through of everything else,
jit/vmap, gymnax envs, typed PRNG keys."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_corridor import Corridor, a_then_b

from rbil_jax import prng
from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.envs.base import make
from rbil_jax.envs.breakout import DEFAULT_TASK, TASKS
from rbil_jax.envs.wrappers import LogState, LogWrapper

STATS = ("returned_episode", "returned_episode_return", "returned_episode_length",
         "returned_episode_success", "returned_episode_failure")


def scan_steps(env, params, n_envs, n_steps, seed=0):
    """Random actions through ``env`` (vmapped, scanned, jitted); every per-step output."""
    n_act = env.action_space(params).n

    def run(key):
        k0, k1 = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, n_envs), params)
        step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

        def body(carry, k):
            obs, state = carry
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (n_envs,), 0, n_act)
            obs2, state2, r, te, tr, info = step(jax.random.split(ks, n_envs), state, a, params)
            return (obs2, state2), {"obs": obs2, "r": r, "te": te, "tr": tr, **info}

        return jax.lax.scan(body, (obs, state), jax.random.split(k1, n_steps))[1]

    return {k: np.asarray(v) for k, v in jax.jit(run)(jax.random.key(seed)).items()}


def plain_statistics(logged, done, success=None, failure=None):
    """The statistics by a plain loop: running float32 sums reset after each episode's end."""
    t_max, n = logged.shape
    ret = np.zeros((t_max, n), np.float32)
    length = np.zeros((t_max, n), np.int32)
    for e in range(n):
        acc, k = np.float32(0.0), 0
        for t in range(t_max):
            acc, k = np.float32(acc + np.float32(logged[t, e])), k + 1
            ret[t, e], length[t, e] = acc, k
            if done[t, e]:
                acc, k = np.float32(0.0), 0
    zero = np.zeros_like(done)
    return {"returned_episode": done, "returned_episode_return": ret,
            "returned_episode_length": length,
            "returned_episode_success": done & (zero if success is None else success),
            "returned_episode_failure": done & (zero if failure is None else failure)}


def breakout_bolted():
    env, params = make("breakout-ball")
    bolt = RestrainingBolt([(TASKS[DEFAULT_TASK].dfa(), 30.0)], shaping="progress",
                           terminate_on="accept_or_fail", fail_reward=-1.0)
    return BoltWrapper(env, bolt), params


def corridor_bolted():
    bolt = RestrainingBolt([(a_then_b(), 2.0)], shaping="progress", terminate_on="accept_or_fail",
                           fail_reward=-1.0)
    env = BoltWrapper(Corridor(), bolt)
    return env, env.default_params.replace(reward_scale=0.5)


@pytest.mark.parametrize("make_env", [corridor_bolted, breakout_bolted],
                         ids=["corridor", "breakout-ball"])
def test_statistics_over_a_bolt_equal_a_plain_loop(make_env):
    benv, params = make_env()
    out = scan_steps(LogWrapper(benv), params, n_envs=16, n_steps=300)
    done = out["te"] | out["tr"]
    assert done.sum() > 30
    if make_env is corridor_bolted:  # random play both succeeds and fails there
        assert (done & out["success"]).any() and (done & out["failure"]).any()
    want = plain_statistics(out["unshaped_reward"], done, out["success"], out["failure"])
    for k in STATS:
        assert out[k].dtype == want[k].dtype, k
        np.testing.assert_array_equal(out[k], want[k], err_msg=k)  # bit for bit
    # the return is unshaped: it differs from the sum of the (shaped) rewards
    assert not np.array_equal(out["unshaped_reward"], out["r"])
    # everything else is the bolted env's, draw for draw
    bare = scan_steps(benv, params, n_envs=16, n_steps=300)
    for k in bare:
        np.testing.assert_array_equal(out[k], bare[k], err_msg=k)


def test_gymnax_breakout_statistics_equal_gymnax_log_wrapper_and_a_plain_loop():
    import gymnax
    from gymnax.wrappers.purerl import LogWrapper as GymnaxLogWrapper

    genv, gparams = gymnax.make("Breakout-MinAtar")
    ours = scan_steps(LogWrapper(genv), gparams, n_envs=8, n_steps=400)
    theirs = scan_steps(GymnaxLogWrapper(genv), gparams, n_envs=8, n_steps=400)
    done = ours["te"] | ours["tr"]
    assert done.sum() >= 8
    want = plain_statistics(ours["r"], done)  # no unshaped_reward: the reward itself
    for k in STATS:
        np.testing.assert_array_equal(ours[k], want[k], err_msg=k)
    np.testing.assert_array_equal(ours["returned_episode"], theirs["returned_episode"])
    np.testing.assert_array_equal(ours["returned_episode_return"][done],
                                  theirs["returned_episode_returns"][done])
    np.testing.assert_array_equal(ours["returned_episode_length"][done],
                                  theirs["returned_episode_lengths"][done])
    np.testing.assert_array_equal(ours["obs"], theirs["obs"])


def test_reset_state_and_shapes_under_vmap():
    env = LogWrapper(BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)])))
    keys = jax.random.split(jax.random.key(0), 4)
    obs, state = jax.vmap(env.reset)(keys)
    assert isinstance(state, LogState)
    chex.assert_shape(obs, (4, 3 + 4))
    chex.assert_trees_all_equal(state.episode_return, jnp.zeros(4, jnp.float32))
    chex.assert_trees_all_equal(state.episode_length, jnp.zeros(4, jnp.int32))
    obs, state, r, te, tr, info = jax.vmap(env.step, in_axes=(0, 0, None))(keys, state, 2)
    chex.assert_type([info["returned_episode_return"], info["returned_episode_length"]],
                     [jnp.float32, jnp.int32])
    chex.assert_type([info[k] for k in STATS if k.endswith(("episode", "success", "failure"))],
                     jnp.bool_)
    assert info["returned_episode_length"].shape == (4,)


def test_everything_else_passes_through():
    inner = BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)]))
    env = LogWrapper(inner)
    params = env.default_params
    assert params == inner.default_params
    assert env.fluent_names == inner.fluent_names == ("a", "b")
    assert env.dfa_one_hot_size == inner.dfa_one_hot_size == 4
    assert env.action_space(params).n == 3
    assert env.observation_space(params).shape == inner.observation_space(params).shape
    assert env.num_actions == 3 and env.name == "Log(Bolt(Corridor))"
    # reset_env / step_env are the inner env's: its state, no statistics
    obs, s = env.reset_env(jax.random.key(0), params)
    obs2, s2, r, te, info = env.step_env(jax.random.key(1), s, 2, params)
    assert type(s2).__name__ == "BoltEnvState" and "returned_episode" not in info
    np.testing.assert_array_equal(env.fluents(s2), inner.fluents(s2))
    assert not bool(env.is_truncated(s2, params))
    assert env.render(s2, params).shape == inner.render(s2, params).shape
    with pytest.raises(AttributeError):
        _ = env.no_such_attribute


def test_takes_typed_keys_as_the_trainer_hands_them():
    """``step`` traces with a key of :data:`rbil_jax.prng.UNROLLED_THREEFRY` and returns a
    state of the same structure and dtypes as ``reset``'s (what the trainer's probe checks)."""
    for env, params in (make("breakout-ball"), breakout_bolted()):
        env = LogWrapper(env)

        def probe(raw, env=env, params=params):
            _, state = env.reset(raw, params)
            return state, env.step(prng.wrap(raw), state, jnp.int32(0), params)[1]

        before, after = jax.eval_shape(probe, jax.ShapeDtypeStruct((2,), jnp.uint32))
        assert jax.tree.structure(before) == jax.tree.structure(after)
        for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(after), strict=True):
            assert (a.shape, a.dtype) == (b.shape, b.dtype)
