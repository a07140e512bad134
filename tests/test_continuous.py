"""Tests of ``sapientino-continuous`` (brax env), ``BraxBoltWrapper`` and the brax PPO smoke run:
dynamics step by step, fluents cross-checked with the grid game, the brax bolt against the grid
``BoltWrapper`` on the same fluent sequences, auto-reset of ``state.info`` under brax's training
wrappers, jit/vmap, rendering."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State
from brax.envs.wrappers import training as brax_training
from flax import struct
from hypothesis import given, settings
from hypothesis import strategies as st

from rbil_jax.automata.dfa import random_dfa
from rbil_jax.bolt import BoltWrapper, BraxBoltWrapper, RestrainingBolt
from rbil_jax.envs.base import Box, Discrete, Environment, make
from rbil_jax.envs.continuous import ContinuousSapientino
from rbil_jax.envs.sapientino import BEEP, TASKS, SapientinoEnv, parse_map

KEY = jax.random.PRNGKey(0)
ENV = ContinuousSapientino()
STEP = jax.jit(ENV.step)
RGB = TASKS["rgb"].dfa()


def act(accel=0.0, turn=0.0, beep=0.0):
    return jnp.array([accel, turn, beep], jnp.float32)


def at(env, x, y, theta=0.0, speed=0.0, armed=True, time=0):
    """A state with the robot placed at ``(x, y)``."""
    s = env.reset(KEY)
    r = s.pipeline_state
    pos = jnp.array([x, y], jnp.float32)
    r = r.replace(pos=pos, theta=jnp.float32(theta), speed=jnp.float32(speed),
                  cell=env.cell_of(pos), armed=jnp.bool_(armed), time=jnp.int32(time))
    return s.replace(pipeline_state=r, obs=env.get_obs(r))


# ------------------------------------------------------------------------------ dynamics


def test_reset_observation_and_spaces():
    s = ENV.reset(KEY)
    chex.assert_shape(s.obs, (5,))
    chex.assert_type(s.obs, jnp.float32)
    np.testing.assert_allclose(s.obs, [3.5 / 7, 2.5 / 5, 0.0, -1.0, 0.0], atol=1e-6)
    assert ENV.observation_size == 5 and ENV.action_size == 3
    assert ENV.fluent_names == ("red", "green", "blue", "bad_beep")
    assert int(s.pipeline_state.cell) == 2 * 7 + 3 and bool(s.pipeline_state.armed)


def test_speed_is_bounded_and_accel_limited():
    s = ENV.reset(KEY)
    p = ENV.params
    speeds = []
    for _ in range(4):
        s = STEP(s, act(accel=5.0))  # clipped to 1
        speeds.append(float(s.pipeline_state.speed))
    np.testing.assert_allclose(speeds, [0.25, 0.5, 0.5, 0.5])
    assert float(s.obs[4]) == pytest.approx(1.0)
    s = STEP(s, act(accel=-1.0))
    assert float(s.pipeline_state.speed) == pytest.approx(p.max_speed - p.max_accel)
    for _ in range(3):
        s = STEP(s, act(accel=-1.0))
    assert float(s.pipeline_state.speed) == 0.0  # no reversing


def test_unicycle_motion_and_turn_rate():
    s = at(ENV, 3.5, 2.5, theta=0.0)
    s = STEP(s, act(accel=1.0, turn=1.0))  # turn first, then move along the new heading
    r = s.pipeline_state
    th = math.pi / 4
    assert float(r.theta) == pytest.approx(th)
    np.testing.assert_allclose(r.pos, [3.5 + 0.25 * math.cos(th), 2.5 + 0.25 * math.sin(th)],
                               atol=1e-6)
    np.testing.assert_allclose(s.obs[2:4], [math.cos(th), math.sin(th)], atol=1e-6)
    # turn rate saturates; the heading wraps to (-pi, pi]
    s = at(ENV, 3.5, 2.5, theta=math.pi - 0.1)
    s = STEP(s, act(turn=3.0))
    assert float(s.pipeline_state.theta) == pytest.approx(math.pi - 0.1 + math.pi / 4 - 2 * math.pi)
    assert float(s.reward) == pytest.approx(-0.01)


def test_border_stops_robot_with_bump_penalty():
    s = ENV.reset(KEY)  # facing north from y = 2.5
    ys, rewards = [], []
    for _ in range(8):
        s = STEP(s, act(accel=1.0))
        ys.append(float(s.pipeline_state.pos[1]))
        rewards.append(float(s.reward))
    np.testing.assert_allclose(ys[:6], [2.25, 1.75, 1.25, 0.75, 0.25, 0.0], atol=1e-6)
    assert min(ys) >= 0.0
    np.testing.assert_allclose(rewards[:5], -0.01)
    assert rewards[5] == pytest.approx(-1.01) and bool(s.pipeline_state.bumped)
    assert float(s.pipeline_state.speed) == 0.0 or rewards[-1] == pytest.approx(-1.01)
    # a corner bumps both axes: -2 - 0.01
    s = at(ENV, 0.1, 0.1, theta=-3 * math.pi / 4, speed=0.5)
    s = STEP(s, act())
    np.testing.assert_allclose(s.pipeline_state.pos, [0.0, 0.0])
    assert float(s.reward) == pytest.approx(-2.01) and float(s.pipeline_state.speed) == 0.0


def test_beep_rearms_only_on_leaving_the_cell():
    grid = parse_map(ENV.params.grid_map)
    # red cell (col 1, row 3), blank (col 0, row 3) to its left
    assert grid[3, 1] == 1 and grid[3, 0] == 0
    s = at(ENV, 1.5, 3.5, theta=math.pi)
    s = STEP(s, act(beep=1.0))
    assert list(np.asarray(s.pipeline_state.last_fluents)) == [True, False, False, False]
    assert not bool(s.pipeline_state.armed)
    s = STEP(s, act(beep=1.0))  # same visit: no second beep, no penalty
    assert not np.asarray(s.pipeline_state.last_fluents).any()
    assert float(s.reward) == pytest.approx(-0.01)
    s = STEP(s, act(beep=0.4))  # under the threshold
    assert not np.asarray(s.pipeline_state.last_fluents).any()
    # leave to the blank cell (re-armed there), come back: armed again, duplicate penalty
    s = STEP(s, act(accel=1.0))  # x 1.25
    s = STEP(s, act(accel=1.0))  # x 0.75: blank cell, armed
    assert int(s.pipeline_state.cell) == 3 * 7 and bool(s.pipeline_state.armed)
    s = STEP(STEP(s, act(accel=-1.0)), act(accel=-1.0))  # stop at x 0.5
    assert float(s.pipeline_state.speed) == 0.0
    for _ in range(4):
        s = STEP(s, act(turn=1.0))  # turn on the spot: pi + 4 * pi/4 wraps to 0 (east)
    assert float(s.pipeline_state.theta) == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(s.pipeline_state.pos, [0.5, 3.5], atol=1e-6)
    s = STEP(STEP(s, act(accel=1.0)), act(accel=1.0))  # x 1.25: red again
    assert int(s.pipeline_state.cell) == 3 * 7 + 1 and bool(s.pipeline_state.armed)
    s = STEP(s, act(accel=-1.0, beep=1.0))
    assert list(np.asarray(s.pipeline_state.last_fluents)) == [True, False, False, False]
    assert float(s.reward) == pytest.approx(-1.01)  # duplicate beep on a beeped cell


def test_fluents_by_cell_colour_match_the_grid_game():
    """Beep at every cell's centre; the fluents equal the grid game's BEEP on that cell."""
    grid_env = SapientinoEnv("omni")
    gp = grid_env.default_params
    rows, cols = parse_map(gp.grid_map).shape
    for r in range(rows):
        for c in range(cols):
            s = STEP(at(ENV, c + 0.5, r + 0.5), act(beep=1.0))
            _, gs = grid_env.reset_env(KEY, gp)
            _, gs, _, _, _ = grid_env.step_env(KEY, gs.replace(x=jnp.int32(c), y=jnp.int32(r)),
                                               jnp.int32(BEEP), gp)
            np.testing.assert_array_equal(ENV.fluents(s), grid_env.fluents(gs), err_msg=(r, c))


def test_custom_map_and_colours_from_grid_params():
    grid_map = "rg |\n bB|"
    genv, gp = make("sapientino-omni", grid_map=grid_map, n_colors=3,
                    task_colors=("blue", "red", "brown"), start_x=0, start_y=0,
                    start_heading=1)
    env = ContinuousSapientino(gp)
    s0 = env.reset(KEY)
    np.testing.assert_allclose(s0.pipeline_state.pos, [0.5, 0.5])
    assert float(s0.pipeline_state.theta) == 0.0  # grid heading 1 (east)
    assert env.fluent_names == ("blue", "red", "brown", "bad_beep")
    assert (env.rows, env.cols) == (2, 3)
    s = jax.jit(env.step)(env.reset(KEY), act(beep=1.0))  # on red
    assert list(np.asarray(env.fluents(s))) == [False, True, False, False]
    s = jax.jit(env.step)(at(env, 2.5, 0.5), act(beep=1.0))  # blank
    assert list(np.asarray(env.fluents(s))) == [False, False, False, True]


def test_bad_params_raise():
    with pytest.raises(ValueError, match="unknown parameter"):
        ContinuousSapientino(speed=1.0)
    with pytest.raises(ValueError, match="outside the plane"):
        ContinuousSapientino(start_x=8.0)
    with pytest.raises(ValueError, match="max_speed"):
        ContinuousSapientino(max_speed=0.0)
    with pytest.raises(ValueError, match="task colour"):
        ContinuousSapientino(task_colors=("red", "green", "cyan"))


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 7), st.floats(0, 5))
def test_cell_mapping(x, y):
    cell = int(ENV.cell_of(jnp.array([x, y], jnp.float32)))
    xf, yf = float(np.float32(x)), float(np.float32(y))
    assert cell == min(int(math.floor(yf)), 4) * 7 + min(int(math.floor(xf)), 6)


def test_horizon_and_jit_vmap_agree():
    env = ContinuousSapientino(horizon=6)
    STEP6 = jax.jit(env.step)  # noqa: N806
    keys = jax.random.split(KEY, 4)
    actions = jax.random.uniform(jax.random.PRNGKey(3), (6, 4, 3), minval=-1.0, maxval=1.0)

    batched = jax.jit(jax.vmap(env.step))
    s = jax.vmap(env.reset)(keys)
    singles = [env.reset(k) for k in keys]
    dones = []
    for t, a in enumerate(actions):
        s = batched(s, a)
        for i in range(4):
            singles[i] = (env.step if t < 2 and i == 0 else STEP6)(singles[i], a[i])
            np.testing.assert_allclose(s.obs[i], singles[i].obs, atol=1e-5)
            np.testing.assert_allclose(s.reward[i], singles[i].reward, atol=1e-6)
            assert float(s.done[i]) == float(singles[i].done)
        dones.append(bool(s.done.any()))
    assert dones == [False] * 5 + [True]
    chex.assert_shape(s.obs, (4, 5))


def test_render_draws_map_and_robot():
    s = at(ENV, 1.5, 3.5, theta=0.0)
    img = ENV.render(s, scale=20)
    assert img.shape == (100, 140, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[72, 28], (20, 20, 20))  # robot disc at (1.5, 3.5)
    assert tuple(img[70, 37]) == (255, 255, 255)  # heading line to the east
    assert tuple(img[62, 22]) == (220, 40, 40)  # red cell elsewhere in the cell


# ------------------------------------------------------------------------------ brax bolt


@struct.dataclass
class _Fl:
    fluents: jax.Array
    time: jax.Array


class _ScriptedBrax(Env):
    """brax env whose action IS the fluent valuation (``action > 0.5``); done at ``horizon``."""

    fluent_names = ("x", "y", "z")

    def __init__(self, horizon):
        self.horizon = horizon

    def reset(self, rng):
        ps = _Fl(jnp.zeros(3, bool), jnp.int32(0))
        return State(ps, jnp.zeros(2), jnp.float32(0), jnp.float32(0), {}, {})

    def step(self, state, action):
        ps = _Fl(action > 0.5, state.pipeline_state.time + 1)
        done = (ps.time >= self.horizon).astype(jnp.float32)
        return state.replace(pipeline_state=ps, reward=jnp.float32(-0.01), done=done)

    def fluents(self, state):
        return state.pipeline_state.fluents

    observation_size = 2
    action_size = 3
    backend = "jnp"


class _ScriptedGrid(Environment):
    """The same for the grid ``BoltWrapper`` (action = int symbol)."""

    fluent_names = ("x", "y", "z")

    def __init__(self, horizon):
        self.horizon = horizon

    @property
    def default_params(self):
        from rbil_jax.envs.base import EnvParams

        return EnvParams(max_steps_in_episode=self.horizon)

    def reset_env(self, key, params):
        return jnp.zeros(2), _Fl(jnp.zeros(3, bool), jnp.int32(0))

    def step_env(self, key, state, action, params):
        fl = ((jnp.asarray(action, jnp.int32) >> jnp.arange(3)) & 1).astype(bool)
        return jnp.zeros(2), _Fl(fl, state.time + 1), jnp.float32(-0.01), jnp.bool_(False), {}

    def fluents(self, state):
        return state.fluents

    def action_space(self, params=None):
        return Discrete(8)

    def observation_space(self, params=None):
        return Box(0.0, 1.0, (2,), jnp.float32)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["accept_or_fail", "accept", "fail", "never"]),
       st.booleans())
def test_brax_bolt_agrees_with_grid_bolt(seed, terminate_on, shaping):
    rng = np.random.default_rng(seed)
    fl = ("x", "y", "z")
    dfa = random_dfa(rng, int(rng.integers(2, 6)), fl)
    bolt = RestrainingBolt([(dfa, 1.0)], shaping=shaping, terminate_on=terminate_on)
    horizon = 6
    grid = BoltWrapper(_ScriptedGrid(horizon), bolt)
    brax_env = BraxBoltWrapper(_ScriptedBrax(horizon), bolt)
    syms = rng.integers(0, 8, size=horizon)
    gp = grid.default_params
    _, gs = grid.reset_env(KEY, gp)
    bs = brax_env.reset(KEY)
    np.testing.assert_array_equal(bs.obs[2:], grid._obs(jnp.zeros(2), gs.bolt.q)[2:])
    for s in syms:
        _, gs, r, term, info = grid.step_env(KEY, gs, jnp.int32(s), gp)
        bs = brax_env.step(bs, ((int(s) >> np.arange(3)) & 1).astype(np.float32))
        assert float(bs.reward) == pytest.approx(float(r), abs=1e-6)
        np.testing.assert_array_equal(bs.info["dfa_state"], info["dfa_state"])
        np.testing.assert_array_equal(bs.info["goal_reached"], info["goal_reached"])
        assert bool(bs.info["bolt_failed"]) == bool(info["failed"])
        done = bool(term) or bool(info["truncated"])
        assert bool(bs.done) == done
        assert float(bs.metrics["goal_reward"]) == pytest.approx(float(info["goal_reward"]))
        if done:
            break


def test_fail_reward_is_paid_once_on_entering_the_sink():
    bolt = RestrainingBolt([(RGB, 1.0)], shaping=False, terminate_on="accept", fail_reward=-3.0)
    env = BraxBoltWrapper(ContinuousSapientino(), bolt)
    s = env.reset(KEY)
    s = jax.jit(env.step)(s, act(beep=1.0))  # bad beep on the blank start cell
    assert bool(s.info["bolt_failed"]) and not bool(s.done)  # "accept" mode: no termination
    assert float(s.reward) == pytest.approx(-3.01)
    assert float(s.metrics["bolt_failed"]) == 1.0
    s = jax.jit(env.step)(s, act())
    assert float(s.reward) == pytest.approx(-0.01)
    with pytest.raises(ValueError, match="fail_reward"):
        RestrainingBolt([(RGB, 1.0)], fail_reward=float("nan"))
    with pytest.raises(ValueError, match="differ from the env"):
        BraxBoltWrapper(ContinuousSapientino(), bolt, fluent_names=("a",))
    with pytest.raises(ValueError, match="not fluents of the environment"):
        BraxBoltWrapper(_ScriptedBrax(3), bolt)


def test_info_resets_under_brax_training_wrappers():
    """AutoResetWrapper keeps ``state.info`` at an episode end; the bolt must restart its DFA."""
    horizon = 5
    env = BraxBoltWrapper(ContinuousSapientino(horizon=horizon),
                          RestrainingBolt([(RGB, 1.0)], shaping=True))
    w = brax_training.wrap(env, episode_length=horizon)
    s = jax.jit(w.reset)(jax.random.split(KEY, 2))
    step = jax.jit(w.step)
    q0 = int(RGB.initial)
    n_q = RGB.n_states
    # env 0 bad-beeps at once (failure: done at step 1); env 1 never beeps (horizon at step 5)
    beep = jnp.array([[0, 0, 1.0], [0, 0, 0.0]])
    idle = jnp.zeros((2, 3))
    s = step(s, beep)
    assert list(np.asarray(s.done)) == [1.0, 0.0]
    q_fail = int(s.info["dfa_state"][0, 0])
    assert q_fail != q0 and bool(s.info["bolt_failed"][0])
    # after auto-reset: obs tail shows q0 at once, pipeline restored, info restarts on next step
    np.testing.assert_array_equal(s.obs[0, -n_q:], np.eye(n_q)[q0])
    assert bool(s.pipeline_state.first[0])
    for t in range(2, horizon + 2):
        s = step(s, idle)
        assert int(s.info["dfa_state"][0, 0]) == q0
        np.testing.assert_array_equal(s.obs[0, -n_q:], np.eye(n_q)[q0])
        assert not bool(s.info["bolt_failed"][0])
        if t == horizon:
            assert float(s.done[1]) == 1.0 and float(s.info["truncation"][1]) == 0.0
    assert int(s.info["steps"][1]) == 1  # env 1 restarted after its horizon


def test_bolted_continuous_env_under_jit_and_vmap():
    env = BraxBoltWrapper(ContinuousSapientino(), RestrainingBolt([(RGB, 1.0)]))
    assert env.observation_size == 5 + RGB.n_states
    keys = jax.random.split(KEY, 3)
    s1 = jax.jit(jax.vmap(env.reset))(keys)
    a = jnp.tile(act(accel=1.0), (3, 1))
    s2 = jax.jit(jax.vmap(env.step))(s1, a)
    s3 = jax.vmap(env.step)(s1, a)
    chex.assert_trees_all_close(s2.obs, s3.obs)
    chex.assert_shape(s2.obs, (3, 5 + RGB.n_states))
    img = env.render(jax.tree.map(lambda x: x[0], s2))
    assert img.ndim == 3


# ------------------------------------------------------------------------------ brax PPO


def evaluate_continuous(policy, dfa, env=None, n_episodes=64, seed=0, deterministic=True):
    """The pipeline's evaluation of a brax policy (a ContinuousResult or ``policy(obs, key)``
    on ``env``), also judged by the bolt's own DFA (``success_rate_bolt``)."""
    from rbil_jax.learners.brax_ppo import BraxAsEnv, ContinuousResult, brax_actor
    from rbil_jax.pipeline.rollout import evaluate

    env = policy.eval_env if env is None and isinstance(policy, ContinuousResult) else env
    view = BraxAsEnv(env)
    return evaluate(view, view.default_params, brax_actor(policy, deterministic),
                    jax.random.PRNGKey(seed), n_episodes, dfa,
                    {"bolt": env.bolt.goals[0][0]})


def test_brax_ppo_smoke_run_and_true_dfa_evaluation():
    from rbil_jax.learners.brax_ppo import PRESETS_BRAX, train_continuous

    res = train_continuous(RGB, "smoke", seed=0)
    assert res.steps >= PRESETS_BRAX["smoke"]["num_timesteps"]
    assert res.history and all(np.isfinite(v) for _, m in res.history for v in m.values())
    assert "eval/episode_reward" in res.metrics
    obs = res.env.reset(KEY).obs
    a = res.policy(obs, KEY)
    chex.assert_shape(a, (3,))
    assert bool(jnp.all(jnp.abs(a) <= 1.0))
    ev = evaluate_continuous(res, RGB, n_episodes=64, seed=1)
    assert 0.0 <= ev["success_rate"] <= 1.0 and 1.0 <= ev["mean_length"] <= 200.0
    assert ev["episodes"] == 64
    with pytest.raises(ValueError, match="unknown preset"):
        train_continuous(RGB, "nope")
    with pytest.raises(ValueError, match="unknown brax PPO option"):
        train_continuous(RGB, "smoke", num_timestep=3)


def test_evaluation_judges_by_the_true_dfa():
    """A scripted policy that beeps red, green, blue succeeds; one that beeps blank fails."""
    from rbil_jax.learners.brax_ppo import make_bolted_env

    env = make_bolted_env(RGB, {"horizon": 40})

    fl = env.fluent_names
    delta = np.asarray(RGB.transitions)
    q_red = delta[int(RGB.initial), 1 << fl.index("red")]
    q_green = delta[q_red, 1 << fl.index("green")]
    targets = np.zeros((RGB.n_states, 2), np.float32)
    targets[:] = (1.5, 3.5)  # red (col 1, row 3), then green (4, 4), then blue (6, 4)
    targets[q_red], targets[q_green] = (4.5, 4.5), (6.5, 4.5)
    targets = jnp.asarray(targets)

    def waypoints(obs, key):
        pos = obs[:2] * jnp.array([7.0, 5.0])
        theta = jnp.arctan2(obs[3], obs[2])
        target = targets[jnp.argmax(obs[5:])]
        d = target - pos
        err = jnp.arctan2(d[1], d[0]) - theta
        err = jnp.arctan2(jnp.sin(err), jnp.cos(err))
        near = jnp.linalg.norm(d) < 0.4
        accel = jnp.where(near | (jnp.abs(err) > 0.4), -1.0, 1.0)
        in_cell = jnp.all(jnp.floor(pos) == jnp.floor(target))
        return jnp.stack([accel, jnp.clip(err / (math.pi / 4), -1, 1), 2.0 * in_cell - 1.0])

    ev = evaluate_continuous(waypoints, RGB, env=env, n_episodes=3)
    assert ev["success_rate"] == 1.0 and ev["success_rate_bolt"] == 1.0
    assert 5 < ev["mean_length"] < 40

    def beep_always(obs, key):
        return act(beep=1.0)

    ev = evaluate_continuous(beep_always, RGB, env=env, n_episodes=4)
    assert ev["success_rate"] == 0.0 and ev["mean_length"] == 1.0  # bad beep at the start


def test_random_start_covers_the_plane():
    env = ContinuousSapientino(random_start=True)
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(KEY, 256))
    pos = np.asarray(s.pipeline_state.pos)
    assert (pos >= 0).all() and (pos[:, 0] < 7).all() and (pos[:, 1] < 5).all()
    assert len(set(np.asarray(s.pipeline_state.cell).tolist())) > 25
    assert np.asarray(s.pipeline_state.theta).std() > 1.0
    np.testing.assert_array_equal(env.reset(KEY).obs, env.reset(KEY).obs)  # same key, same


def _rgb_states():
    """The true rgb DFA's initial, after-red and after-green states (brax fluent order)."""
    fl = ContinuousSapientino().fluent_names
    delta = np.asarray(RGB.transitions)
    q0 = int(RGB.initial)
    q_red = int(delta[q0, 1 << fl.index("red")])
    return q0, q_red, int(delta[q_red, 1 << fl.index("green")])


def test_live_states_are_the_reachable_undecided_ones():
    from rbil_jax.bolt import live_states

    env = BraxBoltWrapper(ENV, RestrainingBolt([(RGB, 1.0)]))
    live = live_states(env.tables)
    assert live.shape == (1, RGB.n_states)
    assert set(np.flatnonzero(live[0]).tolist()) == set(_rgb_states())


def test_dfa_start_share_draws_live_states_and_keeps_them_through_auto_reset():
    bolt = RestrainingBolt([(RGB, 1.0)], shaping=False)
    env = BraxBoltWrapper(ENV, bolt, dfa_start_share=1.0)
    keys = jax.random.split(KEY, 300)
    s = jax.jit(jax.vmap(env.reset))(keys)
    q = np.asarray(s.info["dfa_state"])[:, 0]
    assert set(q.tolist()) == set(_rgb_states())  # every live state, nothing else
    np.testing.assert_array_equal(np.asarray(s.pipeline_state.start_q)[:, 0], q)
    np.testing.assert_array_equal(np.argmax(np.asarray(s.obs)[:, -RGB.n_states:], 1), q)
    # an idle step keeps each episode in its drawn state; an auto-reset restores it
    wrapped = brax_training.AutoResetWrapper(brax_training.EpisodeWrapper(env, 3, 1))
    w = jax.jit(jax.vmap(wrapped.reset))(keys[:16])
    step = jax.jit(jax.vmap(wrapped.step))
    idle = jnp.zeros((16, 3), jnp.float32).at[:, 2].set(-1.0)
    start = np.asarray(w.info["dfa_state"])
    for _ in range(3):
        w = step(w, idle)
        np.testing.assert_array_equal(np.asarray(w.info["dfa_state"]), start)
    assert np.asarray(w.pipeline_state.first).all()  # the episode ended and auto-reset
    w = step(w, idle)
    np.testing.assert_array_equal(np.asarray(w.info["dfa_state"]), start)


def test_dfa_start_share_zero_is_the_initial_start_and_half_mixes():
    plain = BraxBoltWrapper(ENV, RestrainingBolt([(RGB, 1.0)]))
    zero = BraxBoltWrapper(ENV, RestrainingBolt([(RGB, 1.0)]), dfa_start_share=0.0)
    a, b = plain.reset(KEY), zero.reset(KEY)
    np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
    assert b.pipeline_state.start_q is None
    half = BraxBoltWrapper(ENV, RestrainingBolt([(RGB, 1.0)]), dfa_start_share=0.5)
    q = np.asarray(jax.vmap(half.reset)(jax.random.split(KEY, 400)).info["dfa_state"])[:, 0]
    at_initial = (q == int(RGB.initial)).mean()  # 1/2 + 1/2 * 1/3 in expectation
    assert 0.55 < at_initial < 0.78
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="dfa_start_share"):
            BraxBoltWrapper(ENV, RestrainingBolt([(RGB, 1.0)]), dfa_start_share=bad)


def test_the_training_env_starts_in_live_states_and_the_eval_env_does_not():
    from rbil_jax.learners.brax_ppo import PRESETS_BRAX, train_continuous

    assert PRESETS_BRAX["rgb"]["dfa_start_share"] > 0
    res = train_continuous(RGB, "smoke", seed=0, dfa_start_share=0.5)
    assert res.env.dfa_start_share == 0.5 and res.eval_env.dfa_start_share == 0.0
    assert res.config["dfa_start_share"] == 0.5


def test_sampled_evaluation_needs_a_result_and_plays_other_episodes():
    from rbil_jax.learners.brax_ppo import brax_actor, train_continuous

    res = train_continuous(RGB, "smoke", seed=0)
    with pytest.raises(ValueError, match="needs a ContinuousResult"):
        brax_actor(res.policy, deterministic=False)
    det = evaluate_continuous(res, RGB, n_episodes=32, seed=1)
    smp = evaluate_continuous(res, RGB, n_episodes=32, seed=1, deterministic=False)
    assert 0.0 <= smp["success_rate"] <= 1.0 and smp["episodes"] == 32
    assert det["episodes"] == 32
    # the result keeps the preset it ran (JSON-able: tuples as lists)
    assert res.config["hidden"] == [16, 16] and res.config["num_timesteps"] == 2_000


def test_the_rgb_preset_pays_the_pipeline_rewards():
    """The rgb preset's bolt: goal reward 30 and progress shaping (with goal reward 1 and the
    invariant shaping brax PPO learned never to beep: measured, RESULTS.md)."""
    from rbil_jax.learners.brax_ppo import PRESETS_BRAX, make_bolted_env

    cfg = PRESETS_BRAX["rgb"]
    assert cfg["goal_reward"] == 30.0 and cfg["shaping"] == "progress"
    env = make_bolted_env(RGB, {}, fail_reward=cfg["fail_reward"], goal_reward=cfg["goal_reward"],
                          shaping=cfg["shaping"])
    np.testing.assert_allclose(np.asarray(env.tables.rewards), [30.0])
    assert env.tables.shaping_mode == "progress"


def _continuous_run(tmp_path, **kwargs):
    from rbil_jax.pipeline import imitate

    rep = imitate("sapientino", {"quick": True, "learner": "continuous"}, out_dir=tmp_path,
                  **kwargs)
    lr = rep["learner"]
    assert lr["env"] == "sapientino-continuous" and lr["judged_by"] == "true DFA"
    for k in ("success_rate", "success_rate_greedy", "success_rate_learned_dfa"):
        assert 0.0 <= lr[k] <= 1.0
    assert lr["evaluation"]["episodes"] == rep["config"]["eval_episodes"]
    assert lr["curve"]["env_steps"] and lr["env_steps"] >= lr["curve"]["env_steps"][0]
    names = {"red", "green", "blue", "bad_beep"}
    assert all(set(step.split("-")) <= names for step in lr["greedy_episode"])
    for name in ("report.json", "learner.gif", "curves.png", "learned_dfa.json"):
        assert (tmp_path / name).exists(), name


def test_pipeline_with_the_continuous_learner_behind_a_given_dfa(tmp_path):
    from rbil_jax.envs.sapientino import TASKS

    _continuous_run(tmp_path, learned_dfa=TASKS["rgb"].dfa())


@pytest.mark.slow
def test_pipeline_with_the_continuous_learner(tmp_path):
    _continuous_run(tmp_path)


def test_dfa_head_networks_select_the_output_layer_by_the_trailing_one_hot():
    from rbil_jax.learners.brax_ppo import make_dfa_head_networks

    nets = make_dfa_head_networks((8,), 3, hidden=(16,), n_heads=3)
    p = nets.policy_network.init(KEY)
    v = nets.value_network.init(KEY)
    x = jax.random.normal(KEY, (4, 5))
    obs = [jnp.concatenate([x, jnp.tile(jnp.eye(3)[q], (4, 1))], -1) for q in range(3)]
    out = [nets.policy_network.apply(None, p, o) for o in obs]
    chex.assert_shape(out, (4, 6))  # tanh-normal: loc and scale per action
    chex.assert_shape(nets.value_network.apply(None, v, obs[0]), (4,))
    # zero head 1's output weights: only the DFA-state-1 outputs change
    last = sorted(k for k in p["params"] if k.startswith("Dense"))[-1]
    k = p["params"][last]["kernel"].reshape(16, 3, 6).at[:, 1].set(0.0).reshape(16, 18)
    p2 = {"params": {**p["params"], last: {**p["params"][last], "kernel": k}}}
    out2 = [nets.policy_network.apply(None, p2, o) for o in obs]
    np.testing.assert_array_equal(out2[0], out[0])
    np.testing.assert_array_equal(out2[2], out[2])
    assert not np.allclose(out2[1], out[1])


def test_deterministic_episode_lists_the_beeped_fluents_in_order():
    from rbil_jax.learners.brax_ppo import BraxAsEnv, brax_actor, make_bolted_env
    from rbil_jax.pipeline.rollout import episode_fluents

    env = BraxAsEnv(make_bolted_env(RGB, {"start_x": 6.5, "start_y": 1.5}))  # on red (6, 1)
    beep = jax.jit(lambda obs, key: jnp.array([0.0, 0.0, 1.0]))  # beep, do not move
    # one beep on red, then disarmed (no second beep on the same visit); ends at the horizon
    assert episode_fluents(env, env.default_params, brax_actor(beep), KEY) == ["red"]
