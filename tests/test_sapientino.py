"""Tests of the Sapientino game: API smoke test under jit/vmap, exact dynamics, the paper's
task played optimally, auto-reset, determinism, properties against a pure-Python reference
model, parameter validation and the picture."""

from __future__ import annotations

import chex
import grid_helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from grid_helpers import BEEP, DOWN, KEY, LEFT, NOP, RGB_SCRIPT, RIGHT, UP, rollout, true_names
from hypothesis import given, settings
from hypothesis import strategies as st

import rbil_jax
from rbil_jax.envs import sapientino as S

VARIANTS = ("sapientino-omni", "sapientino-diff")

# diff actions (the omni actions and RGB_SCRIPT come from grid_helpers)
TL, FW, TR, BW = 0, 1, 2, 3


# ------------------------------------------------------------------------------ smoke test
@pytest.mark.parametrize("name", VARIANTS)
@pytest.mark.parametrize("use_jit", [True, False])
def test_check_env_jit_vmap(name, use_jit):
    H.check_env_jit_vmap(name, use_jit, n_parts=2 if name.endswith("omni") else 3)


def test_scan_rollout_jit():
    """A whole vmapped lax.scan rollout traces once and keeps shapes."""
    env, params = rbil_jax.make("sapientino-diff")

    def run(key):
        _, s = env.reset(key, params)

        def body(s, k):
            a = env.action_space(params).sample(k)
            _, s, r, _, _, info = env.step(k, s, a, params)
            return s, (r, info["fluents"])

        return jax.lax.scan(body, s, jax.random.split(key, 60))

    s, (r, f) = jax.jit(jax.vmap(run))(jax.random.split(KEY, 8))
    chex.assert_shape(r, (8, 60))
    chex.assert_shape(f, (8, 60, 4))
    assert bool((s.time < params.max_steps_in_episode).all())


# ------------------------------------------------------------------------------ exact dynamics
def test_default_map_is_the_papers():
    grid = S.parse_map(S.DEFAULT_MAP)
    assert grid.shape == (5, 7)
    names = [S.COLORS[i] for i in grid.reshape(-1)]
    for c in ("red", "green", "blue", "pink", "brown", "gray", "purple"):
        assert names.count(c) == 3, c
    assert names.count("blank") == 35 - 21
    assert S.map_to_ascii(grid) == S.DEFAULT_MAP
    env, params = rbil_jax.make("sapientino-omni")
    assert params.max_steps_in_episode == 50
    _, s = env.reset(KEY, params)
    assert (int(s.x), int(s.y), int(s.heading)) == (3, 2, 0)
    assert S.COLORS[grid[2, 3]] == "blank"


def test_omni_scripted_positions_rewards_fluents():
    env, params = rbil_jax.make("sapientino-omni")
    assert env.fluent_names == ("red", "green", "blue", "bad_beep")
    acts = [UP, UP, UP, BEEP, BEEP, LEFT, BEEP, RIGHT, RIGHT, RIGHT, RIGHT, NOP, DOWN, BEEP]
    exp_pos = [(3, 1), (3, 0), (3, 0), (3, 0), (3, 0), (2, 0), (2, 0), (3, 0), (4, 0), (5, 0),
               (6, 0), (6, 0), (6, 1), (6, 1)]
    exp_r = [-0.01, -0.01, -1.01, -0.01, -1.01, -0.01, -0.01, -0.01, -0.01, -0.01, -0.01,
             -0.01, -0.01, -0.01]
    # (3,0) is brown: no fluent; (2,0) blue; (6,1) red
    exp_f = [()] * 6 + [("blue",)] + [()] * 6 + [("red",)]
    recs = rollout(env, params, acts)
    for t, (s, r, f, term, trunc, _) in enumerate(recs):
        assert (int(s.x), int(s.y)) == exp_pos[t], t
        assert r == pytest.approx(exp_r[t], abs=1e-6), t
        assert true_names(env.fluent_names, f) == exp_f[t], t
        assert not term and not trunc
        assert int(s.heading) == 0 and int(s.time) == t + 1


def test_bad_beep_and_duplicates_on_blank():
    env, params = rbil_jax.make("sapientino-omni")
    recs = rollout(env, params, [BEEP, BEEP, NOP])  # (3, 2) is blank
    assert recs[0][2].tolist() == [False, False, False, True]
    assert recs[0][1] == pytest.approx(-0.01)
    assert recs[1][2].tolist() == [False, False, False, True]
    assert recs[1][1] == pytest.approx(-1.01)  # duplicate beep
    assert recs[2][2].tolist() == [False] * 4
    assert bool(recs[1][5]["duplicate_beep"])


def test_corner_bump_counts_once_per_axis_and_left_border():
    env, params = rbil_jax.make("sapientino-omni", start_x=0, start_y=0)
    recs = rollout(env, params, [LEFT, UP, DOWN])
    assert [(int(s.x), int(s.y)) for s, *_ in recs] == [(0, 0), (0, 0), (0, 1)]
    assert [r for _, r, *_ in recs] == pytest.approx([-1.01, -1.01, -0.01])


def test_diff_scripted_headings_and_moves():
    env, params = rbil_jax.make("sapientino-diff")
    acts = [FW, TR, FW, FW, FW, FW, TL, TL, BW, TL, FW, FW, TR, BEEP]
    exp = [  # x, y, heading, reward
        (3, 1, 0, -0.01), (3, 1, 1, -0.01), (4, 1, 1, -0.01), (5, 1, 1, -0.01),
        (6, 1, 1, -0.01), (6, 1, 1, -1.01), (6, 1, 0, -0.01), (6, 1, 3, -0.01),
        (6, 1, 3, -1.01),  # backward while facing west = east: bump
        (6, 1, 2, -0.01), (6, 2, 2, -0.01), (6, 3, 2, -0.01), (6, 3, 3, -0.01),
        (6, 3, 3, -0.01),
    ]
    recs = rollout(env, params, acts)
    for t, (s, r, *_rest) in enumerate(recs):
        assert (int(s.x), int(s.y), int(s.heading)) == exp[t][:3], t
        assert r == pytest.approx(exp[t][3], abs=1e-6), t
    # (6, 3) is brown: beep gives no fluent
    assert not recs[-1][2].any()
    obs = env.get_obs(recs[-1][0], params)
    np.testing.assert_array_equal(np.nonzero(np.asarray(obs))[0], [6, 7 + 3, 12 + 3])


def test_scripted_optimal_play_rgb():
    env, params = rbil_jax.make("sapientino-omni")
    task = S.TASKS[S.DEFAULT_TASK]
    assert task.fluents == env.fluent_names
    recs = rollout(env, params, RGB_SCRIPT)
    names = env.fluent_names
    trace = [true_names(names, f) for _, _, f, *_ in recs]
    assert [t for t in trace if t] == [("red",), ("green",), ("blue",)]
    assert trace == [(), (), (), ("red",), (), (), (), (), ("green",), (), (), ("blue",)]
    assert sum(r for _, r, *_ in recs) == pytest.approx(-0.01 * len(RGB_SCRIPT))


def test_four_colours_fluents_and_task():
    env, params = rbil_jax.make("sapientino-omni", n_colors=4)
    assert env.fluent_names == ("red", "green", "blue", "pink", "bad_beep")
    assert env.default_params == params  # bound by make
    assert S.TASKS["seq4"].fluents == env.fluent_names
    # RGB script then UP UP LEFT BEEP: (4, 2) is pink
    recs = rollout(env, params, RGB_SCRIPT + [UP, UP, LEFT, LEFT, BEEP])
    seq = [true_names(env.fluent_names, f) for _, _, f, *_ in recs]
    assert [t for t in seq if t] == [("red",), ("green",), ("blue",), ("pink",)]
    env2, p2 = rbil_jax.make("sapientino-omni", n_colors=3, task_colors=("blue", "gray", "red"))
    assert env2.fluent_names == ("blue", "gray", "red", "bad_beep")
    recs = rollout(env2, p2, [LEFT, BEEP, DOWN, BEEP])  # (2,2) blank, (2,3) pink
    assert recs[1][2].tolist() == [False, False, False, True]
    assert not recs[3][2].any()
    recs = rollout(env2, p2, [UP, RIGHT, BEEP])  # (4, 1) is gray
    assert recs[2][2].tolist() == [False, True, False, False]
    # constructor binding is the same as make's
    assert S.SapientinoEnv("diff", n_colors=5).fluent_names == S.TASKS["seq5"].fluents


def test_tasks_formulas():
    rgb = S.TASKS["rgb"]
    assert rgb.logic == "ldlf"
    n = "(!bad_beep & !red & !green & !blue)*"
    assert rgb.formula == f"<{n}; red; {n}; green; {n}; blue>tt"
    for k in range(4, 8):
        t = S.TASKS[f"seq{k}"]
        assert t.fluents == S.TASK_COLOR_ORDER[:k] + ("bad_beep",)
        for c in S.TASK_COLOR_ORDER[:k]:
            assert f"; {c}" in t.formula or t.formula.startswith(f"<{c}")
    assert S.DEFAULT_TASK in S.TASKS


# ------------------------------------------------------------------------------ auto-reset
@pytest.mark.parametrize("name", VARIANTS)
def test_auto_reset_keeps_fluents_of_last_step(name):
    env, params = rbil_jax.make(name, max_steps_in_episode=1, start_x=6, start_y=1)
    obs0, s0 = env.reset(KEY, params)
    obs, s, r, term, trunc, info = env.step(KEY, s0, BEEP, params)  # (6, 1) is red
    assert bool(trunc) and not bool(term)
    assert np.asarray(info["fluents"]).tolist() == [True, False, False, False]
    assert not np.asarray(env.fluents(s)).any()  # the new episode's state
    assert int(s.time) == 0 and not bool(s.beeped.any())
    np.testing.assert_array_equal(obs, obs0)
    np.testing.assert_array_equal(info["final_observation"], obs0)  # BEEP does not move
    # a truncated episode after 50 steps by default
    env, params = rbil_jax.make(name)
    recs = rollout(env, params, [NOP] * 51)
    assert [t for t, (*_, trunc, _) in enumerate(recs) if trunc] == [49]


def test_determinism():
    env, params = rbil_jax.make("sapientino-diff")
    H.assert_deterministic(env, params, n_actions=6, seed=3)


# ------------------------------------------------------------------------------ properties
def reference_rollout(variant, grid, params, actions):
    """Pure-Python model of the rules (independent of the env's tables)."""
    rows, cols = grid.shape
    colors = S.resolved_task_colors(params)
    x, y, h = params.start_x, params.start_y, params.start_heading
    beeped = set()
    out = []
    for a in actions:
        r = params.reward_per_step
        dx = dy = 0
        if variant == "omni":
            dx, dy = {LEFT: (-1, 0), UP: (0, -1), RIGHT: (1, 0), DOWN: (0, 1)}.get(a, (0, 0))
        else:
            h, dx, dy = H.ref_diff_drive(h, a, TL, FW, TR, BW)
        x, y = x + dx, y + dy
        if not 0 <= x < cols:
            r += params.reward_outside_grid
            x = min(max(x, 0), cols - 1)
        if not 0 <= y < rows:
            r += params.reward_outside_grid
            y = min(max(y, 0), rows - 1)
        fl = [False] * (len(colors) + 1)
        if a == BEEP:
            c = S.COLORS[grid[y, x]]
            if c == "blank":
                fl[-1] = True
            elif c in colors:
                fl[colors.index(c)] = True
            if (x, y) in beeped:
                r += params.reward_duplicate_beep
            beeped.add((x, y))
        out.append((x, y, h, r, fl))
    return out


_ROLL = {}


def _jit_rollout(name, params):
    key = (name, params.n_colors, params.task_colors)
    if key not in _ROLL:
        env, _ = rbil_jax.make(name)
        _ROLL[key] = H.jit_rollout(env, params)
    return _ROLL[key]


@settings(max_examples=40, deadline=None)
@given(
    variant=st.sampled_from(["omni", "diff"]),
    actions=st.lists(st.integers(0, 5), min_size=30, max_size=30),
    n_colors=st.sampled_from([3, 7]),
)
def test_property_matches_reference_model(variant, actions, n_colors):
    name = f"sapientino-{variant}"
    _, params = rbil_jax.make(name, n_colors=n_colors)
    grid = S.parse_map(params.grid_map)
    xs, ys, hs, rs, fs, terms = _jit_rollout(name, params)(jnp.asarray(actions, jnp.int32))
    ref = reference_rollout(variant, grid, params, actions)
    for t, (x, y, h, r, fl) in enumerate(ref):
        assert (int(xs[t]), int(ys[t]), int(hs[t])) == (x, y, h), t
        assert float(rs[t]) == pytest.approx(r, abs=1e-5), t
        assert np.asarray(fs[t]).tolist() == fl, t
    # bounds, at most one fluent, bad_beep iff BEEP on blank, never terminates
    assert (np.asarray(xs) >= 0).all() and (np.asarray(xs) < 7).all()
    assert (np.asarray(ys) >= 0).all() and (np.asarray(ys) < 5).all()
    assert (np.asarray(fs).sum(-1) <= 1).all()
    assert not np.asarray(terms).any()
    on_blank = np.array([S.COLORS[grid[y, x]] == "blank" for x, y, *_ in ref])
    np.testing.assert_array_equal(np.asarray(fs)[:, -1], (np.array(actions) == BEEP) & on_blank)


# ------------------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"n_colors": 8}, "n_colors"),
        ({"n_colors": 2}, "n_colors"),
        ({"task_colors": ("red", "green", "cyan")}, "unknown task colour"),
        ({"task_colors": ("red", "red", "blue")}, "distinct"),
        ({"task_colors": ("red", "green")}, "n_colors"),
        ({"n_colors": 3, "task_colors": ("red", "green", "yellow")}, "do not appear"),
        ({"grid_map": "rgb|\nrg|"}, "same length"),
        ({"grid_map": "rgbx"}, "unknown Sapientino map character"),
        ({"grid_map": ""}, "empty"),
        ({"colour": 3}, "unknown parameter"),
    ]
    + H.bad_pose_and_horizon_cases(cols=7),
)
def test_bad_overrides_raise(overrides, match):
    H.assert_make_raises("sapientino-omni", overrides, match)


def test_bad_variant_and_name():
    with pytest.raises(ValueError, match="variant"):
        S.SapientinoEnv("teleport")
    with pytest.raises(ValueError, match="unknown environment"):
        rbil_jax.make("sapientino-xyz")


def test_custom_map():
    grid_map = "rgb |\nPp G|\nBbgr|"
    env, params = rbil_jax.make("sapientino-diff", grid_map=grid_map, start_x=3, start_y=0)
    assert env.observation_space(params).shape == (4 + 3 + 4,)
    recs = rollout(env, params, [BEEP, BW, BEEP])  # (3,0) blank; backward = south: (3,1) gray
    assert recs[0][2].tolist() == [False, False, False, True]
    assert (int(recs[1][0].x), int(recs[1][0].y)) == (3, 1)
    assert not recs[2][2].any()


# ------------------------------------------------------------------------------ picture
@pytest.mark.parametrize("name", VARIANTS)
def test_render_shows_agent(name):
    env, params = rbil_jax.make(name)
    _, s = env.reset(KEY, params)
    img = env.render(s, params)
    assert img.dtype == np.uint8 and img.shape == (5 * 32, 7 * 32, 3)
    centre = img[2 * 32 + 16, 3 * 32 + 12]
    np.testing.assert_array_equal(centre, rbil_jax.envs.render.PALETTE["agent"])
    s2 = rollout(env, params, [UP if name.endswith("omni") else FW])[0][0]
    img2 = env.render(s2, params)
    assert not np.array_equal(img, img2)
    np.testing.assert_array_equal(img2[1 * 32 + 16, 3 * 32 + 12],
                                  rbil_jax.envs.render.PALETTE["agent"])
    # cell colours come from the palette: (0, 0) is purple
    np.testing.assert_array_equal(img[28, 28], rbil_jax.envs.render.PALETTE["purple"])
