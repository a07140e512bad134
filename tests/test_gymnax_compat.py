"""gymnax interoperability: gymnax's Breakout-MinAtar runs through our generic rollout, and our
envs run under gymnax's pure-RL wrappers."""

from __future__ import annotations

import chex
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper, StickyActionWrapper

import rbil_jax
from rbil_jax.envs.base import GymnaxSpaces, random_policy, rollout

NAMES = ("breakout-bullets", "breakout-ball")


def test_gymnax_minatar_through_our_rollout():
    env, params = gymnax.make("Breakout-MinAtar")
    run = jax.jit(lambda k: rollout(env, params, random_policy(env, params), k, 4, 40))
    (obs, _), tr = run(jax.random.key(0))
    assert "fluents" not in tr  # a gymnax env has no fluents
    chex.assert_shape(tr["obs"], (40, 4, 10, 10, 4))
    chex.assert_shape([tr["reward"], tr["terminated"], tr["truncated"], tr["action"]], (40, 4))
    chex.assert_shape(obs, (4, 10, 10, 4))
    assert tr["terminated"].any()  # random play loses the ball within 40 steps
    # the same rollout equals a hand-written loop over gymnax's own step (same key plan)
    key_reset, key_run = jax.random.split(jax.random.key(0))
    o, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key_reset, 4), params)
    policy = jax.jit(jax.vmap(random_policy(env, params)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    rewards = []
    for k in jax.random.split(key_run, 40):
        k_act, k_step = jax.random.split(k)
        a = policy(jax.random.split(k_act, 4), o)
        o, s, r, *_ = step(jax.random.split(k_step, 4), s, a, params)
        rewards.append(r)
    np.testing.assert_allclose(np.stack(rewards), tr["reward"])


def test_rollout_keep_and_bad_field():
    env, params = rbil_jax.make("breakout-ball")
    _, tr = rollout(env, params, random_policy(env, params), jax.random.key(0), 2, 5,
                    keep=("reward", "fluents"))
    assert set(tr) == {"reward", "fluents"}
    with pytest.raises(ValueError, match="unknown rollout field"):
        rollout(env, params, random_policy(env, params), jax.random.key(0), 2, 5, keep=("x",))


def test_gymnax_spaces_proxy():
    from gymnax.environments import spaces

    env, params = rbil_jax.make("breakout-ball")
    proxy = GymnaxSpaces(env)
    assert isinstance(proxy.action_space(params), spaces.Discrete)
    assert proxy.action_space(params).n == 3
    box = proxy.observation_space(params)
    assert isinstance(box, spaces.Box) and box.shape == (40,)
    assert proxy.fluent_names == env.fluent_names and proxy.width == env.width


@pytest.mark.parametrize("name", NAMES)
def test_our_envs_under_gymnax_wrappers(name):
    env, params = rbil_jax.make(name)
    wrapped = LogWrapper(FlattenObservationWrapper(GymnaxSpaces(env)))
    obs, state = wrapped.reset(jax.random.key(0), params)
    chex.assert_shape(obs, env.observation_space(params).shape)
    assert wrapped.observation_space(params).shape == env.observation_space(params).shape
    (obs, state), tr = jax.jit(
        lambda k: rollout(wrapped, params, random_policy(env, params), k, 8, 300)
    )(jax.random.key(1))
    assert tr["fluents"].shape == (300, 8, env.cols)  # fluents pass through the wrappers
    done = np.asarray(tr["terminated"] | tr["truncated"])
    assert done.any()
    # LogWrapper's bookkeeping agrees with the stacked rewards of the last finished episode
    env0 = 0
    ends = np.flatnonzero(done[:, env0])
    last, prev = ends[-1], (ends[-2] if len(ends) > 1 else -1)
    ret = float(np.asarray(tr["reward"])[prev + 1 : last + 1, env0].sum())
    # after ``last`` more steps may have run; the returned return stays until the next end
    np.testing.assert_allclose(float(state.returned_episode_returns[env0]), ret, rtol=1e-5)
    assert int(state.returned_episode_lengths[env0]) == last - prev


@pytest.mark.parametrize("name", NAMES)
def test_sticky_actions_wrapper(name):
    env, params = rbil_jax.make(name)
    sticky = StickyActionWrapper(GymnaxSpaces(env), sticky_action_prob=1.0)  # replays action 0
    obs, state = sticky.reset(jax.random.key(0), params)
    for t in range(5):
        obs, state, r, term, trunc, info = sticky.step(
            jax.random.key(t), state, jnp.int32(2), params  # RIGHT, never executed
        )
        assert "fluents" in info
    assert int(state.env_state.paddle) == (env.width - env.paddle_width) // 2
    plain = StickyActionWrapper(GymnaxSpaces(env), sticky_action_prob=0.0)
    obs, state = plain.reset(jax.random.key(0), params)
    for t in range(2):
        obs, state, *_ = plain.step(jax.random.key(t), state, jnp.int32(2), params)
    assert int(state.env_state.paddle) == (env.width - env.paddle_width) // 2 + 2


def test_throughput_benchmark_smoke():
    """The benchmark's measurement and report run end to end (tiny sizes, no files)."""
    from benchmarks import env_throughput as bench

    env, params = rbil_jax.make("breakout-ball")
    r = bench.measure(bench.obs_rollout(env, params, 8, 16), num_envs=8, num_steps=16,
                      repeats=1)
    assert r["steps_per_s_median"] > 0 and r["steps_per_s_min"] <= r["steps_per_s_max"]
    res = {"quick": True, "num_envs": 8, "num_steps": 16, "envs": {"breakout-ball": r},
           "ratio_step_env": None,
           "goal": "g", "ratio": None, "goal_met": None}
    md = bench.markdown(res, {"cpu": "x", "cores": 2})
    assert "| breakout-ball |" in md and "not measured" in md
