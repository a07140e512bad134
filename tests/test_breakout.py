"""Tests of the grid Breakout envs: API smoke (jit/vmap), exact dynamics, scripted plays,
properties (hypothesis), auto-reset fluents, validation, rendering and the task formula."""

from __future__ import annotations

import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rbil_jax
from rbil_jax.envs import breakout as B
from rbil_jax.envs.base import random_policy, rollout

NOP, LEFT, RIGHT, FIRE = B.NOP, B.LEFT, B.RIGHT, B.FIRE
NAMES = ("breakout-bullets", "breakout-ball")
STEP = -0.01


def i32(v):
    return jnp.asarray(v, jnp.int32)


def ball_state(env, paddle, x, y, dx, dy, bricks=None):
    bricks = np.ones((env.rows, env.cols), bool) if bricks is None else np.asarray(bricks)
    return B.BallState(
        paddle=i32(paddle), ball_x=i32(x), ball_y=i32(y), ball_dx=i32(dx), ball_dy=i32(dy),
        bricks=jnp.asarray(bricks), events=jnp.zeros((env.cols,), bool), time=i32(0),
    )


def bullet_state(env, paddle, bricks=None, active=False, bx=0, by=0):
    bricks = np.ones((env.rows, env.cols), bool) if bricks is None else np.asarray(bricks)
    return B.BulletState(
        paddle=i32(paddle), bullet_x=i32(bx), bullet_y=i32(by),
        bullet_active=jnp.asarray(active), bricks=jnp.asarray(bricks),
        events=jnp.zeros((env.cols,), bool), time=i32(0),
    )


def ball_tuple(s):
    return tuple(int(v) for v in (s.paddle, s.ball_x, s.ball_y, s.ball_dx, s.ball_dy))


# ------------------------------------------------------------------------------ API smoke


@pytest.mark.parametrize("name", NAMES)
def test_check_env_jit_vmap(name):
    """Jumanji-style check_env: reset/step jitted and vmapped over 64 envs, spaces, dtypes."""
    env, params = rbil_jax.make(name)
    n = 64
    keys = jax.random.split(jax.random.key(0), n)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    space = env.observation_space(params)
    chex.assert_shape(obs, (n, *space.shape))
    chex.assert_type(obs, jnp.float32)
    assert bool(jnp.all(jax.vmap(space.contains)(obs)))
    chex.assert_shape(state.bricks, (n, env.rows, env.cols))
    chex.assert_type(state.time, jnp.int32)
    assert env.fluent_names == ("c0", "c1", "c2")
    nact = env.action_space(params).n
    assert nact == (4 if name == "breakout-bullets" else 3)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    for t in range(20):
        k = jax.random.split(jax.random.key(t + 1), n)
        acts = jax.vmap(env.action_space(params).sample)(k)
        obs, state, rew, term, trunc, info = step(k, state, acts, params)
        chex.assert_shape([rew, term, trunc], (n,))
        chex.assert_type([rew, term, trunc], [jnp.float32, jnp.bool_, jnp.bool_])
        chex.assert_shape([obs, info["final_observation"]], (n, *space.shape))
        chex.assert_shape(info["fluents"], (n, env.cols))
        chex.assert_type(info["fluents"], jnp.bool_)
        chex.assert_tree_all_finite(obs)
        assert bool(jnp.all(jax.vmap(space.contains)(obs)))
    # the generic rollout stacks transitions
    (_, _), tr = jax.jit(
        lambda k: rollout(env, params, random_policy(env, params), k, 8, 30)
    )(jax.random.key(3))
    chex.assert_shape([tr["reward"], tr["action"]], (30, 8))
    chex.assert_shape(tr["fluents"], (30, 8, env.cols))
    chex.assert_shape(tr["obs"], (30, 8, *space.shape))


@pytest.mark.parametrize("name", NAMES)
def test_step_env_with_and_without_jit(name):
    env, params = rbil_jax.make(name)
    _, s0 = env.reset(jax.random.key(1), params)
    results = []
    for fn in (env.step_env, jax.jit(env.step_env)):
        s = s0
        for a in (LEFT, LEFT, RIGHT, NOP):
            obs, s, r, term, _ = fn(jax.random.key(0), s, i32(a), params)
        results.append((obs, s, r, term))
    chex.assert_trees_all_close(results[0], results[1])


def test_structural_overrides_and_fluent_names():
    env, params = rbil_jax.make("breakout-ball", cols=4, rows=2, brick_width=2)
    assert env.fluent_names == ("c0", "c1", "c2", "c3")
    assert (env.width, env.height) == (8, 2 + 5 + 2)
    assert (params.cols, params.rows, params.brick_width) == (4, 2, 2)
    obs, s = env.reset(jax.random.key(0), params)
    chex.assert_shape(s.bricks, (2, 4))
    _, _, _, _, _, info = env.step(jax.random.key(1), s, i32(NOP), params)
    chex.assert_shape(info["fluents"], (4,))
    env, params = rbil_jax.make("breakout-bullets", rows=6, cols=8)
    assert len(env.fluent_names) == 8
    assert env.observation_space(params).shape == (8 * 3 - 3 + 1,)
    # non-structural overrides go to params
    _, params = rbil_jax.make("breakout-bullets", bullet_speed=2, max_steps_in_episode=50)
    assert (params.bullet_speed, params.max_steps_in_episode) == (2, 50)


@pytest.mark.parametrize(
    "name,overrides,match",
    [
        ("breakout-ball", {"rows": 0}, "rows must be in"),
        ("breakout-ball", {"rows": 9}, "rows must be in"),
        ("breakout-bullets", {"cols": 0}, "cols must be in"),
        ("breakout-bullets", {"cols": 11}, "cols must be in"),
        ("breakout-ball", {"brick_width": 0}, "brick_width"),
        ("breakout-ball", {"paddle_width": 10}, "paddle_width must be in"),
        ("breakout-ball", {"gap": 0}, "gap"),
        ("breakout-ball", {"rows": 2.5}, "rows must be an int"),
        ("breakout-ball", {"bullet_speed": 2}, "unknown parameter"),
        ("breakout-bullets", {"bullet_speed": 0}, "bullet_speed"),
        ("breakout-bullets", {"brick_width": 1}, "too wide"),
        ("breakout-bullets", {"max_steps_in_episode": 0}, "max_steps_in_episode"),
        ("breakout-bullets", {"colour": 1}, "unknown parameter"),
    ],
)
def test_bad_overrides_raise(name, overrides, match):
    with pytest.raises(ValueError, match=match):
        rbil_jax.make(name, **overrides)


def test_mismatched_params_raise():
    env, _ = rbil_jax.make("breakout-ball")
    _, other = rbil_jax.make("breakout-ball", cols=4)
    with pytest.raises(ValueError, match="cols"):
        env.reset(jax.random.key(0), other)


# ------------------------------------------------------------------------------ exact dynamics


def test_ball_free_flight_walls_and_top():
    env, p = rbil_jax.make("breakout-ball")  # 9 x 10 grid, bricks at y = 1..3, paddle row 9
    step = jax.jit(env.step_env)
    k = jax.random.key(0)
    # free flight up-right, paddle moves right
    _, s, r, term, _ = step(k, ball_state(env, 3, 4, 7, 1, -1), i32(RIGHT), p)
    assert ball_tuple(s) == (4, 5, 6, 1, -1)
    assert float(r) == pytest.approx(STEP) and not bool(term)
    # right wall: dx flips, the ball moves away from the wall
    _, s, _, _, _ = step(k, ball_state(env, 3, 8, 6, 1, -1), i32(LEFT), p)
    assert ball_tuple(s) == (2, 7, 5, -1, -1)
    # left wall
    _, s, _, _, _ = step(k, ball_state(env, 0, 0, 6, -1, 1), i32(LEFT), p)
    assert ball_tuple(s) == (0, 1, 7, 1, 1)
    # top wall through an empty column 0: dy flips, ball goes down
    bricks = np.ones((3, 3), bool)
    bricks[:, 0] = False
    _, s, _, _, _ = step(k, ball_state(env, 3, 1, 0, 1, -1, bricks), i32(NOP), p)
    assert ball_tuple(s) == (3, 2, 1, 1, 1)
    # top-left corner: both flip
    _, s, _, _, _ = step(k, ball_state(env, 3, 0, 0, -1, -1, bricks), i32(NOP), p)
    assert ball_tuple(s) == (3, 1, 1, 1, 1)


def test_ball_brick_hit():
    env, p = rbil_jax.make("breakout-ball")
    step = jax.jit(env.step_env)
    # ball at (1, 4) moving up-right: target (2, 3) is brick (row 2, col 0)
    _, s, r, term, _ = step(jax.random.key(0), ball_state(env, 3, 1, 4, 1, -1), i32(NOP), p)
    assert ball_tuple(s) == (3, 1, 4, 1, 1)  # stays, dy flips
    expected = np.ones((3, 3), bool)
    expected[2, 0] = False
    np.testing.assert_array_equal(np.asarray(s.bricks), expected)
    assert float(r) == pytest.approx(5 + STEP)
    assert not bool(term)
    assert not np.any(np.asarray(env.fluents(s)))
    # next step moves down-right from where it was
    _, s, r, _, _ = step(jax.random.key(0), s, i32(NOP), p)
    assert ball_tuple(s) == (3, 2, 5, 1, 1)
    assert float(r) == pytest.approx(STEP)
    # straight up (dx = 0) into the brick above
    _, s, r, _, _ = step(jax.random.key(0), ball_state(env, 3, 7, 4, 0, -1), i32(NOP), p)
    assert ball_tuple(s) == (3, 7, 4, 0, 1)
    assert not bool(s.bricks[2, 2]) and int(s.bricks.sum()) == 8


@pytest.mark.parametrize("offset,dx", [(0, -1), (1, 0), (2, 1)])
def test_ball_paddle_bounce_depends_on_offset(offset, dx):
    env, p = rbil_jax.make("breakout-ball")
    # paddle covers x = 3, 4, 5; the ball falls straight onto x = 3 + offset
    s0 = ball_state(env, 3, 3 + offset, 8, 0, 1)
    _, s, r, term, _ = env.step_env(jax.random.key(0), s0, i32(NOP), p)
    assert ball_tuple(s) == (3, 3 + offset, 8, dx, -1)
    assert not bool(term) and float(r) == pytest.approx(STEP)
    # and it then leaves in that direction
    _, s, _, _, _ = env.step_env(jax.random.key(0), s, i32(NOP), p)
    assert ball_tuple(s) == (3, 3 + offset + dx, 7, dx, -1)


def test_ball_paddle_moves_before_the_ball():
    env, p = rbil_jax.make("breakout-ball")
    # the ball would land on x = 6, just off the paddle (3..5); moving right first makes
    # the paddle 4..6 and catches it on its right cell (offset 6 - 4 = 2)
    s0 = ball_state(env, 3, 5, 8, 1, 1)
    _, s, _, term, _ = env.step_env(jax.random.key(0), s0, i32(RIGHT), p)
    assert ball_tuple(s) == (4, 5, 8, 1, -1) and not bool(term)
    # without moving, it is lost
    _, s, _, term, _ = env.step_env(jax.random.key(0), s0, i32(NOP), p)
    assert bool(term) and ball_tuple(s) == (3, 6, 9, 1, 1)


def test_scripted_ball_play_aims_with_paddle_offset():
    """The ball falls straight (dx = 0) on x = 4; where the paddle catches it sets dx, and the
    ball then flies to the brick the geometry predicts."""
    env, p = rbil_jax.make("breakout-ball")
    step = jax.jit(env.step_env)

    def play(first_action, n_after):
        s = ball_state(env, 3, 4, 7, 0, 1)
        _, s, _, _, _ = step(jax.random.key(0), s, i32(first_action), p)  # ball -> (4, 8)
        _, s, _, _, _ = step(jax.random.key(0), s, i32(NOP), p)  # bounce, stays at (4, 8)
        bounce = ball_tuple(s)
        path = []
        for _ in range(n_after):
            _, s, r, term, _ = step(jax.random.key(0), s, i32(NOP), p)
            path.append((int(s.ball_x), int(s.ball_y), round(float(r), 4)))
            assert not bool(term)
        return bounce, path, np.asarray(s.bricks)

    # paddle 2..4: right cell -> dx = +1; up-right, off the right wall, into brick (2, 2)
    bounce, path, bricks = play(LEFT, 5)
    assert bounce == (2, 4, 8, 1, -1)
    assert path == [(5, 7, STEP), (6, 6, STEP), (7, 5, STEP), (8, 4, STEP), (8, 4, 5 + STEP)]
    assert not bricks[2, 2] and bricks.sum() == 8
    # paddle 3..5: centre cell -> dx = 0; straight up into brick (2, 1)
    bounce, path, bricks = play(NOP, 5)
    assert bounce == (3, 4, 8, 0, -1)
    assert path == [(4, 7, STEP), (4, 6, STEP), (4, 5, STEP), (4, 4, STEP), (4, 4, 5 + STEP)]
    assert not bricks[2, 1] and bricks.sum() == 8
    # paddle 4..6: left cell -> dx = -1; up-left into brick (2, 0)
    bounce, path, bricks = play(RIGHT, 4)
    assert bounce == (4, 4, 8, -1, -1)
    assert path == [(3, 7, STEP), (2, 6, STEP), (1, 5, STEP), (0, 4, STEP)]
    _, s, r, _, _ = step(jax.random.key(0), ball_state(env, 4, 0, 4, -1, -1), i32(NOP), p)
    # from (0, 4) up-left: the wall reflects the target to (1, 3) = brick (2, 0)
    assert ball_tuple(s) == (4, 0, 4, 1, 1) and not bool(s.bricks[2, 0])


def test_ball_loss_terminates_and_resets():
    env, p = rbil_jax.make("breakout-ball")
    s0 = ball_state(env, 0, 6, 8, 1, 1)  # paddle 0..2, ball lands on 7
    obs, s, r, term, trunc, info = env.step(jax.random.key(0), s0, i32(NOP), p)
    assert bool(term) and not bool(trunc)
    assert float(r) == pytest.approx(STEP)
    # paddle 0, ball (7, 9) moving (+1, +1), all 9 bricks: one-hots then the bricks
    expected = np.concatenate([
        np.eye(7)[0], np.eye(9)[7], np.eye(10)[9], np.eye(3)[2], np.eye(2)[1], np.ones(9)
    ])
    np.testing.assert_array_equal(np.asarray(info["final_observation"]), expected)
    assert int(s.time) == 0 and bool(jnp.all(s.bricks))  # auto-reset
    assert int(s.ball_y) == env.rows + 1


@pytest.mark.parametrize("geometry", [{}, {"rows": 2, "cols": 4, "brick_width": 2, "gap": 3}])
def test_ball_observation_decodes_to_the_state(geometry):
    env, p = rbil_jax.make("breakout-ball", **geometry)
    rng = np.random.default_rng(0)
    n_pad, w, h = env.width - env.paddle_width + 1, env.width, env.height
    for _ in range(5):
        bricks = rng.random((env.rows, env.cols)) < 0.5
        s = ball_state(
            env, int(rng.integers(n_pad)), int(rng.integers(w)), int(rng.integers(h)),
            int(rng.integers(-1, 2)), int(rng.choice([-1, 1])), bricks,
        )
        obs = np.asarray(jax.jit(env.get_obs)(s))
        assert obs.shape == env.observation_space(p).shape
        parts = np.split(obs, np.cumsum([n_pad, w, h, 3, 2]))
        assert [float(q.sum()) for q in parts[:5]] == [1.0] * 5  # one-hots
        decoded = [int(np.argmax(q)) for q in parts[:5]]
        assert decoded == [
            int(s.paddle), int(s.ball_x), int(s.ball_y), int(s.ball_dx) + 1,
            (int(s.ball_dy) + 1) // 2,
        ]
        np.testing.assert_array_equal(parts[5], bricks.reshape(-1).astype(np.float32))


def test_ball_last_brick_terminates_with_fluent():
    env, p = rbil_jax.make("breakout-ball")
    bricks = np.zeros((3, 3), bool)
    bricks[0, 2] = True
    s0 = ball_state(env, 3, 7, 2, 0, -1, bricks)  # straight up into brick (0, 2) at y = 1
    obs, s, r, term, trunc, info = env.step(jax.random.key(0), s0, i32(NOP), p)
    assert bool(term) and float(r) == pytest.approx(5 + STEP)
    np.testing.assert_array_equal(np.asarray(info["fluents"]), [False, False, True])
    # auto-reset: the new state's own fluents are empty but info keeps the last step's
    assert not np.any(np.asarray(env.fluents(s))) and bool(jnp.all(s.bricks))


def test_bullet_exact_sequence():
    env, p = rbil_jax.make("breakout-bullets")  # H = 10: paddle row 9, bricks y = 1..3
    _, s = env.reset(jax.random.key(0), p)
    assert int(s.paddle) == 3 and not bool(s.bullet_active)
    step = jax.jit(env.step_env)
    log = []
    for a in [LEFT, LEFT, LEFT, LEFT, FIRE, FIRE, NOP, NOP, NOP, NOP, NOP, NOP]:
        obs, s, r, term, _ = step(jax.random.key(0), s, i32(a), p)
        log.append((int(s.paddle), bool(s.bullet_active), int(s.bullet_x), int(s.bullet_y),
                    round(float(r), 4), int(s.bricks.sum())))
    assert log[0][0] == 2 and log[2][0] == 0 and log[3][0] == 0  # clamped at 0
    # FIRE: bullet from the paddle centre x = 1, launched from row 9, flies to 8
    assert log[4] == (0, True, 1, 8, STEP, 9)
    # FIRE with a bullet in flight does nothing more; it keeps flying
    assert log[5] == (0, True, 1, 7, STEP, 9)
    assert [e[3] for e in log[6:9]] == [6, 5, 4]
    # reaches y = 3 (row 2) -> removes brick (2, 0)
    assert log[9] == (0, False, 1, 3, 5 + STEP, 8)
    assert not bool(s.bricks[2, 0]) and bool(s.bricks[1, 0])
    np.testing.assert_array_equal(np.asarray(obs), np.eye(7, dtype=np.float32)[0])


def test_bullet_speed_and_empty_column():
    env, p = rbil_jax.make("breakout-bullets", bullet_speed=3)
    bricks = np.ones((3, 3), bool)
    bricks[:, 1] = False
    s = bullet_state(env, 3, bricks)  # centre x = 4: column 1, empty
    ys = []
    for a in [FIRE, NOP, NOP, NOP]:
        _, s, r, _, _ = env.step_env(jax.random.key(0), s, i32(a), p)
        ys.append((int(s.bullet_y), bool(s.bullet_active)))
    assert ys == [(6, True), (3, True), (0, True), (-3, False)]
    assert int(s.bricks.sum()) == 6
    # passing the lowest brick in one jump still hits it: from 6 to 3 (row 2 at y = 3)
    s = bullet_state(env, 0, None, active=True, bx=1, by=5)
    _, s, r, _, _ = env.step_env(jax.random.key(0), s, i32(NOP), p)
    assert not bool(s.bullet_active) and not bool(s.bricks[2, 0])
    assert float(r) == pytest.approx(5 + STEP)


def sweep_actions_bullets(env, p):
    """Scripted optimal play of variant A: columns left to right, bottom brick first."""
    step = jax.jit(env.step_env)
    _, s = env.reset(jax.random.key(0), p)
    trace, rewards, terms = [], [], []

    def act(a):
        nonlocal s
        _, s, r, term, _ = step(jax.random.key(0), s, i32(a), p)
        trace.append(np.asarray(env.fluents(s)))
        rewards.append(float(r))
        terms.append(bool(term))

    for c in range(env.cols):
        target = c * env.brick_width + env.brick_width // 2 - env.paddle_width // 2
        target = min(max(target, 0), env.width - env.paddle_width)
        while int(s.paddle) != target:
            act(RIGHT if int(s.paddle) < target else LEFT)
        for _ in range(env.rows):
            act(FIRE)
            while bool(s.bullet_active):
                act(NOP)
    return np.array(trace), np.array(rewards), np.array(terms), s


def events_of(trace, names):
    return [names[i] for t in trace for i in np.flatnonzero(t)]


def test_scripted_optimal_bullets_play_empties_columns_left_to_right():
    env, p = rbil_jax.make("breakout-bullets")
    trace, rewards, terms, s = sweep_actions_bullets(env, p)
    assert events_of(trace, env.fluent_names) == ["c0", "c1", "c2"]
    assert terms[-1] and not terms[:-1].any()
    assert trace[-1][2]  # the last step empties c2 and terminates
    assert not bool(jnp.any(s.bricks))
    np.testing.assert_allclose(rewards.sum(), 9 * 5 + STEP * len(rewards), atol=1e-4)
    assert len(rewards) < p.max_steps_in_episode  # the horizon leaves room for the task
    assert left_to_right_accepts(trace, env.cols)


@pytest.mark.parametrize("rows,cols,bw,pw", [(6, 8, 3, 3), (2, 4, 1, 1), (1, 2, 4, 7)])
def test_scripted_bullets_play_larger_walls(rows, cols, bw, pw):
    env, p = rbil_jax.make(
        "breakout-bullets", rows=rows, cols=cols, brick_width=bw, paddle_width=pw
    )
    trace, rewards, terms, _ = sweep_actions_bullets(env, p)
    assert events_of(trace, env.fluent_names) == list(env.fluent_names)
    assert terms[-1] and len(rewards) < p.max_steps_in_episode


def test_determinism():
    for name in NAMES:
        env, p = rbil_jax.make(name)
        f = jax.jit(lambda k, env=env, p=p: rollout(env, p, random_policy(env, p), k, 4, 50))
        _, a = f(jax.random.key(7))
        _, b = f(jax.random.key(7))
        _, c = f(jax.random.key(8))
        chex.assert_trees_all_equal(a, b)
        assert not all(np.array_equal(a[k], c[k]) for k in a)


def test_ball_reset_is_random_and_valid():
    env, p = rbil_jax.make("breakout-ball")
    _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 256), p)
    xs, dxs = np.asarray(s.ball_x), np.asarray(s.ball_dx)
    assert set(xs.tolist()) == set(range(env.width))
    assert set(dxs.tolist()) == {-1, 1}
    assert np.all(np.asarray(s.ball_y) == env.rows + 1) and np.all(np.asarray(s.ball_dy) == 1)


@pytest.mark.parametrize("cols", [3, 4])
def test_ball_fixed_start_is_the_originals(cols):
    """``random_start=False``: every key (and every auto-reset inside a jitted rollout) starts
    the ball at the centre moving down and right; the params field is traced, so one compiled
    reset serves both settings."""
    env, p = rbil_jax.make("breakout-ball", cols=cols, random_start=False)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    _, s = reset(jax.random.split(jax.random.key(3), 64), p)
    assert set(np.asarray(s.ball_x).tolist()) == {env.width // 2}
    assert set(np.asarray(s.ball_dx).tolist()) == {1}
    assert np.all(np.asarray(s.ball_y) == env.rows + 1) and np.all(np.asarray(s.ball_dy) == 1)
    _, s = reset(jax.random.split(jax.random.key(3), 64), p.replace(random_start=True))
    assert len(set(np.asarray(s.ball_x).tolist())) > 1
    # auto-reset: every episode of random play begins at the fixed start
    obs0 = env.reset(jax.random.key(0), p)[0]
    _, tr = rollout(env, p, random_policy(env, p), jax.random.key(1), 8, 300)
    done = np.asarray(tr["terminated"]) | np.asarray(tr["truncated"])
    assert done.any()
    nxt = np.asarray(tr["obs"])[1:][done[:-1]]
    np.testing.assert_array_equal(nxt, np.broadcast_to(obs0, nxt.shape))


def test_ball_random_start_must_be_a_bool():
    with pytest.raises(ValueError, match="random_start must be a bool"):
        rbil_jax.make("breakout-ball", random_start=0)


# ------------------------------------------------------------------------------ properties


def _scan_transitions(env, p, n_steps):
    """Jitted ``(key, actions, bricks0, follow) -> per-step (state before, pre-reset state,
    auto-reset state, reward, terminated, truncated, fluents)``; the first episode starts from
    the wall ``bricks0``; with ``follow`` the ball variant's paddle chases the ball."""

    def body(s, ka):
        k, a, follow = ka
        if isinstance(s, B.BallState):
            centre = s.paddle + env.paddle_width // 2
            chase = jnp.where(s.ball_x > centre, RIGHT, jnp.where(s.ball_x < centre, LEFT, NOP))
            a = jnp.where(follow, chase, a)
        # the exact pre-reset state step() computes internally (same key split)
        _, s_st, _, _, _ = env.step_env(jax.random.split(k)[0], s, a, p)
        _, s2, r, term, trunc, info = env.step(k, s, a, p)
        return s2, (s, s_st, s2, r, term, trunc, info["fluents"])

    @jax.jit
    def run(key, actions, bricks0, follow):
        _, s0 = env.reset(key, p)
        s0 = s0.replace(bricks=bricks0)
        keys = jax.random.split(jax.random.fold_in(key, 1), n_steps)
        follow = jnp.broadcast_to(follow, (n_steps,))
        return jax.lax.scan(body, s0, (keys, actions, follow))[1]

    return run


_RUNNERS: dict = {}


def _runner(name, n):
    if (name, n) not in _RUNNERS:
        env, p = rbil_jax.make(name, max_steps_in_episode=40)
        _RUNNERS[(name, n)] = (env, p, _scan_transitions(env, p, n))
    return _RUNNERS[(name, n)]


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(st.integers(0, 3), min_size=120, max_size=120),
    bricks0=st.lists(st.booleans(), min_size=9, max_size=9).filter(any),
    follow=st.booleans(),
)
def test_properties_bounds_fluents_monotone_bricks(name, seed, actions, bricks0, follow):
    env, p, run = _runner(name, 120)
    acts = np.array(actions, np.int32) % env.action_space(p).n
    wall = np.array(bricks0).reshape(3, 3)
    out = jax.device_get(run(jax.random.key(seed), acts, jnp.asarray(wall), follow))
    before, st_, after, r, term, trunc, fl = out
    W, H = env.width, env.height
    for s in (before, st_, after):
        assert np.all((s.paddle >= 0) & (s.paddle <= W - env.paddle_width))
        if name == "breakout-ball":
            assert np.all((s.ball_x >= 0) & (s.ball_x < W))
            assert np.all((s.ball_y >= 0) & (s.ball_y < H))
            assert np.all(np.isin(s.ball_dx, [-1, 0, 1])) and np.all(np.isin(s.ball_dy, [-1, 1]))
        else:
            act = s.bullet_active
            assert np.all((s.bullet_x[act] >= 0) & (s.bullet_x[act] < W))
            assert np.all((s.bullet_y[act] >= 0) & (s.bullet_y[act] < H))
    # fluent ci fires exactly when column i's last brick disappears
    nonempty_before = before.bricks.any(axis=1)
    nonempty_after = st_.bricks.any(axis=1)
    np.testing.assert_array_equal(fl, nonempty_before & ~nonempty_after)
    np.testing.assert_array_equal(st_.events, fl)
    assert np.all(fl.sum(axis=1) <= 1)
    # bricks never reappear within an episode; one brick at most per step, rewarded
    assert np.all(st_.bricks <= before.bricks)
    removed = before.bricks.sum(axis=(1, 2)) - st_.bricks.sum(axis=(1, 2))
    assert np.all((removed == 0) | (removed == 1))
    np.testing.assert_allclose(r, 5 * removed + STEP, atol=1e-5)
    # episodes: done -> fresh state; not done -> continuing state
    done = term | trunc
    assert np.all(after.time[done] == 0) and np.all(after.bricks[done])
    np.testing.assert_array_equal(after.time[~done], before.time[~done] + 1)
    lost = (st_.ball_y == H - 1) if name == "breakout-ball" else False
    np.testing.assert_array_equal(term, ~st_.bricks.any(axis=(1, 2)) | lost)
    np.testing.assert_array_equal(trunc, ~term & (st_.time >= p.max_steps_in_episode))


def test_property_runner_exercises_fluents():
    """The property test's runner does reach column-emptying events (guards its coverage)."""
    for name in NAMES:
        env, p, run = _runner(name, 120)
        wall = np.zeros((3, 3), bool)
        wall[2, :] = True  # one brick per column
        rng = np.random.default_rng(0)
        acts = rng.integers(0, env.action_space(p).n, 120).astype(np.int32)
        *_, fl = jax.device_get(run(jax.random.key(0), acts, jnp.asarray(wall), True))
        assert fl.any(), name


def test_truncation_at_horizon():
    env, p = rbil_jax.make("breakout-bullets", max_steps_in_episode=5)
    _, s = env.reset(jax.random.key(0), p)
    outs = []
    for t in range(6):
        _, s, _, term, trunc, _ = env.step(jax.random.key(t), s, i32(NOP), p)
        outs.append((bool(term), bool(trunc), int(s.time)))
    assert outs[4] == (False, True, 0) and outs[5] == (False, False, 1)


# ------------------------------------------------------------------------------ render


@pytest.mark.parametrize("name", NAMES)
def test_render(name):
    env, p = rbil_jax.make(name)
    _, s = env.reset(jax.random.key(0), p)
    if name == "breakout-bullets":
        s = s.replace(bullet_active=jnp.asarray(True), bullet_x=i32(4), bullet_y=i32(6))
    img = env.render(s, p)
    assert img.dtype == np.uint8 and img.shape == (env.height * 16, env.width * 16, 3)
    # bricks: rows coloured differently; empty row 0 is background
    c = lambda y, x: tuple(img[y * 16 + 8, x * 16 + 8])  # noqa: E731
    assert c(1, 1) != c(2, 1) != c(3, 1) and c(0, 0) == (0, 0, 0)
    assert c(env.height - 1, int(s.paddle)) == (130, 130, 130)
    mover = (4, 6) if name == "breakout-bullets" else (int(s.ball_x), int(s.ball_y))
    assert c(mover[1], mover[0]) == (255, 255, 255)


# ------------------------------------------------------------------------------ task


def left_to_right_accepts(trace, cols):
    """Independent check of the task on a fluent trace: the steps with a fluent are exactly
    c0, c1, ..., c{cols-1} in order, one fluent each (what the LDLf formula says)."""
    ev = [tuple(np.flatnonzero(t)) for t in trace if np.any(t)]
    return ev == [(i,) for i in range(cols)]


def test_task_formula_shape():
    task = B.TASKS[B.DEFAULT_TASK]
    assert task.logic == "ldlf" and task.fluents == ("c0", "c1", "c2")
    none = "(!c0 & !c1 & !c2)*"
    assert task.formula == (
        f"<{none}; (c0 & !c1 & !c2); {none}; (!c0 & c1 & !c2); {none}; (!c0 & !c1 & c2)>tt"
    )
    f5 = B.left_to_right_formula(5)
    assert f5.count("*") == 5 and len(re.findall(r"\(c\d", f5)) == 1
    assert B.left_to_right_task(5).fluents == tuple(f"c{i}" for i in range(5))
    assert B.left_to_right_formula(1) == "<!c0*; c0>tt"
    with pytest.raises(ValueError, match="cols"):
        B.left_to_right_formula(0)


def test_ball_reset_spreads_raw_seeds():
    env, p = rbil_jax.make("breakout-ball")
    starts = {
        (int(s.ball_x), int(s.ball_dx))
        for s in (env.reset(jax.random.key(i), p)[1] for i in range(40))
    }
    assert len(starts) >= 12  # 18 possible starts


@pytest.mark.parametrize("name", ["breakout-bullets", "breakout-ball"])
def test_every_episode_is_a_feasible_word(name):
    """Random play (with the scripted sweep for bullets, which empties every column): each
    episode's fluent word is one that ``feasible_words`` accepts, and it rejects a column
    emptied twice or two columns on one step."""
    from rbil_jax.automata.dfa import accepts_symbols
    from rbil_jax.bolt import feasible_words

    env, p = rbil_jax.make(name)
    f = feasible_words(env, env.fluent_names)
    _, tr = rollout(env, p, random_policy(env, p), jax.random.PRNGKey(0), 64, 400,
                    keep=("terminated", "truncated", "fluents"))
    fl, done = np.asarray(tr["fluents"]), np.asarray(tr["terminated"] | tr["truncated"])
    words, events = [], 0
    for e in range(fl.shape[1]):
        word = []
        for t in range(fl.shape[0]):
            word.append(int(sum(1 << i for i in np.flatnonzero(fl[t, e]))))
            if done[t, e]:
                words.append(tuple(word))
                word = []
        words.append(tuple(word))
        events += int(fl[:, e].sum())
    if name == "breakout-bullets":
        trace, *_ = sweep_actions_bullets(env, p)
        words.append(tuple(int(sum(1 << i for i in np.flatnonzero(x))) for x in trace))
        events += 3
    assert events > 0 and accepts_symbols(f, words).all()
    assert not accepts_symbols(f, [(2, 0, 2), (1, 2, 1), (3,)]).any()
    assert accepts_symbols(f, [(), (4, 0, 1, 2), (1, 2, 4)]).all()


def test_the_game_learns_its_bolt_with_sinks_and_ends_failed_training_episodes():
    """On the words the expert env gives (each column emptied once) plain RPNI sends "c1
    first" back to the start (the DFA is the task's only on feasible words); the game's
    learner, RPNI with ``sinks`` (which the noise-tolerant form, maxsat, takes too), learns the
    task up to its first acceptance, "c1 first" a failure. The game's training episodes end
    at a failure (``terminate_on``), the other games' run on."""
    from itertools import permutations

    from rbil_jax.automata.dfa import equivalent, stop_at_accept
    from rbil_jax.automata.learn import learn_dfa
    from rbil_jax.automata.traces import TraceSet
    from rbil_jax.pipeline.config import ImitationConfig
    from rbil_jax.pipeline.stages import learner_options

    sunk = ImitationConfig(game="breakout")
    assert learner_options(sunk) == {"algorithm": "rpni", "sinks": True}
    assert sunk.terminate_on == "accept_or_fail"
    assert ImitationConfig(game="breakout", terminate_on="accept").terminate_on == "accept"
    assert ImitationConfig(game="minecraft").terminate_on == "accept"
    unsunk = ImitationConfig(game="breakout", dfa_options={"sinks": False})
    assert learner_options(unsunk) == {"algorithm": "rpni", "sinks": False}
    cols = [{"c0"}, {"c1"}, {"c2"}]
    words = [list(w[:k]) for w in permutations(cols) for k in range(4)]
    ts = TraceSet(("c0", "c1", "c2"), [w for w in words if w == cols] * 40,  # MDL: enough
                  [w for w in words if w != cols] * 40, drop_empty=True)          # evidence
    true = stop_at_accept(B.TASKS[B.DEFAULT_TASK].dfa())
    twice = [{"c1"}, {"c0"}, {"c1"}, {"c2"}]
    plain = learn_dfa(ts, **learner_options(unsunk))
    assert plain.accepts(twice) and not equivalent(stop_at_accept(plain), true)[0]
    for cfg in (sunk, ImitationConfig(game="breakout", algorithm="maxsat", label_noise=0.1)):
        dfa = learn_dfa(ts, **learner_options(cfg))
        assert equivalent(stop_at_accept(dfa), true)[0] and not dfa.accepts(twice)
