"""Helpers shared by the tests of the grid games (test_sapientino.py, test_minecraft.py):
scripted rollouts, the jit/vmap API check, a scanned determinism run, a jitted reference
rollout and the pure-Python differential-drive rule of the reference models."""

from __future__ import annotations

from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbil_jax

KEY = jax.random.PRNGKey(0)

#: sapientino-omni actions
LEFT, UP, RIGHT, DOWN, BEEP, NOP = range(6)
#: LEFT LEFT DOWN BEEP -> red at (1, 3); DOWN RIGHT RIGHT RIGHT BEEP -> green at (4, 4);
#: RIGHT RIGHT BEEP -> blue at (6, 4) (the default map, from the start cell (3, 2), blank)
RGB_SCRIPT = [LEFT, LEFT, DOWN, BEEP, DOWN, RIGHT, RIGHT, RIGHT, BEEP, RIGHT, RIGHT, BEEP]

#: ``(dx, dy)`` of one step forward by heading (0 N, 1 E, 2 S, 3 W), for the reference models
FORWARD = {0: (0, -1), 1: (1, 0), 2: (0, 1), 3: (-1, 0)}


def rollout(env, params, actions, key=KEY):
    """Apply ``actions`` with ``env.step`` (auto-reset); return per-step records
    ``(state, reward, fluents, terminated, truncated, info)``."""
    _, state = env.reset(key, params)
    out = []
    for i, a in enumerate(actions):
        obs, state, r, term, trunc, info = env.step(jax.random.fold_in(key, i), state, a, params)
        out.append((state, float(r), np.asarray(info["fluents"]), bool(term), bool(trunc), info))
    return out


def true_names(names, f):
    """The names whose fluent in ``f`` is true."""
    return tuple(n for n, v in zip(names, f, strict=True) if v)


def check_env_jit_vmap(name: str, use_jit: bool, n_parts: int, n: int = 64) -> None:
    """Reset and step ``n`` vmapped copies of ``make(name)`` (jitted or not) with random
    actions; check shapes, dtypes, spaces, fluents and that each observation is ``n_parts``
    concatenated one-hots."""
    env, params = rbil_jax.make(name)
    obs_space, act_space = env.observation_space(params), env.action_space(params)
    k = len(env.fluent_names)
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    if use_jit:
        reset, step = jax.jit(reset), jax.jit(step)
    obs, state = reset(jax.random.split(KEY, n), params)
    chex.assert_shape(obs, (n, *obs_space.shape))
    chex.assert_type(obs, jnp.float32)
    assert bool(jax.vmap(obs_space.contains)(obs).all())
    for t in range(3):
        ka, ks = jax.random.split(jax.random.fold_in(KEY, t))
        actions = jax.vmap(act_space.sample)(jax.random.split(ka, n))
        assert bool(jax.vmap(act_space.contains)(actions).all())
        obs, state, r, term, trunc, info = step(jax.random.split(ks, n), state, actions, params)
        chex.assert_shape([r, term, trunc], (n,))
        chex.assert_type([r, term, trunc], [jnp.float32, bool, bool])
        chex.assert_shape([obs, info["final_observation"]], (n, *obs_space.shape))
        chex.assert_shape([info["fluents"], jax.vmap(env.fluents)(state)], (n, k))
        chex.assert_type(info["fluents"], bool)
        chex.assert_type([state.x, state.y, state.heading, state.time], jnp.int32)
        assert bool(jax.vmap(obs_space.contains)(obs).all())
        # each observation is a concatenation of one-hots
        np.testing.assert_array_equal(np.asarray(obs).sum(-1), n_parts)


def assert_deterministic(env, params, n_actions: int, seed: int, steps: int = 40) -> None:
    """Two scanned random-action runs from the same seed give identical poses, rewards and
    fluents."""

    def run(key):
        _, s = env.reset(key, params)

        def body(s, k):
            a = jax.random.randint(k, (), 0, n_actions)
            _, s, r, _, _, info = env.step(k, s, a, params)
            return s, (s.x, s.y, s.heading, r, info["fluents"])

        return jax.lax.scan(body, s, jax.random.split(key, steps))[1]

    a, b = run(jax.random.PRNGKey(seed)), run(jax.random.PRNGKey(seed))
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)


def jit_rollout(env, params) -> Callable:
    """A jitted ``actions (int32[T]) -> (x, y, heading, reward, fluents, terminated)`` per step,
    with ``reset_env`` / ``step_env`` (no auto-reset)."""

    def run(actions):
        _, s = env.reset_env(KEY, params)

        def body(s, a):
            _, s, r, term, _ = env.step_env(KEY, s, a, params)
            return s, (s.x, s.y, s.heading, r, s.last_fluents, term)

        return jax.lax.scan(body, s, actions)[1]

    return jax.jit(run)


def ref_diff_drive(h: int, a: int, tl: int, fw: int, tr: int, bw: int) -> tuple[int, int, int]:
    """Reference differential drive: ``(heading', dx, dy)`` of action ``a`` at heading ``h``,
    with the indices of TURN_LEFT, FORWARD, TURN_RIGHT, BACKWARD (others: no change)."""
    fwd = FORWARD[h]
    dx = dy = 0
    if a == tl:
        h = (h + 3) % 4
    elif a == tr:
        h = (h + 1) % 4
    elif a == fw:
        dx, dy = fwd
    elif a == bw:
        dx, dy = -fwd[0], -fwd[1]
    return h, dx, dy


def bad_pose_and_horizon_cases(cols: int) -> list[tuple[dict, str]]:
    """``(overrides, error match)`` of start poses and horizons every grid game rejects
    (``cols``: the default map's width)."""
    return [
        ({"start_x": cols}, "outside"),
        ({"start_y": -1}, "outside"),
        ({"start_heading": 4}, "heading"),
        ({"start_heading": -1}, "heading"),
        ({"max_steps_in_episode": 0}, "max_steps"),
    ]


def assert_make_raises(name: str, overrides: dict, match: str) -> None:
    """``make(name, **overrides)`` raises a ``ValueError`` matching ``match``."""
    with pytest.raises(ValueError, match=match):
        rbil_jax.make(name, **overrides)
