"""The MinAtar Breakout game: the fluents against each env's own wall step by step (a scripted
bullets episode; a ball-tracking policy in gymnax's MinAtar, checked against its observation's
brick channel by a plain-Python count), the shared wall, the variants, registration, and a
quick end-to-end run."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("gymnax")  # the envs extra

from rbil_jax.envs import minatar_games as mg  # noqa: E402
from rbil_jax.envs.breakout import FIRE, LEFT, NOP, RIGHT  # noqa: E402
from rbil_jax.pipeline.games import get_game, validate  # noqa: E402


def expected_events(before: np.ndarray, after: np.ndarray) -> tuple[bool, bool]:
    """Plain Python: (left, right) half had a brick before and none after."""
    def count(wall, cols):
        return sum(int(wall[r][c]) for r in range(len(wall)) for c in cols)

    halves = (range(0, 5), range(5, 10))
    return tuple(count(before, h) > 0 and count(after, h) == 0 for h in halves)


def shoot(columns: list[int]) -> tuple[list[tuple[bool, bool]], list[np.ndarray], bool]:
    """A bullets episode on MinAtar's wall: for each column, move under it and fire until the
    bullet is gone; the fluents and walls after every step, and whether it terminated."""
    env, params = get_game("minatar-breakout").make_env("expert")
    step = jax.jit(env.step_env)
    _, s = env.reset_env(jax.random.PRNGKey(0), params)
    fluents, walls, term = [], [np.asarray(s.env_state.bricks)], False

    def act(a):
        nonlocal s, term
        _, s, _, t, info = step(jax.random.PRNGKey(0), s, a, params)
        fluents.append(tuple(bool(b) for b in np.asarray(info["fluents"])))
        walls.append(np.asarray(s.env_state.bricks))
        term = bool(t)

    for col in columns:
        while int(s.env_state.paddle) != col:
            act(RIGHT if int(s.env_state.paddle) < col else LEFT)
        act(FIRE)
        while bool(s.env_state.bullet_active):
            act(NOP)
    return fluents, walls, term


def test_bullets_fluents_fire_when_a_half_is_cleared():
    order = [c for c in range(10) for _ in range(3)]  # left to right, three shots a column
    fluents, walls, term = shoot(order)
    assert term and not walls[-1].any()
    for t, f in enumerate(fluents):
        assert f == expected_events(walls[t], walls[t + 1])
    assert [f for f in fluents if any(f)] == [(True, False), (False, True)]
    trace = [{n for n, b in zip(mg.FLUENTS, f, strict=True) if b} for f in fluents]
    assert mg.TASKS["left_then_right"].dfa().accepts(trace)
    assert not mg.TASKS["right_then_left"].dfa().accepts(trace)


def test_bullets_right_first_fails_left_then_right():
    fluents, _, _ = shoot([c for c in range(9, -1, -1) for _ in range(3)])
    assert [f for f in fluents if any(f)] == [(False, True), (True, False)]
    trace = [{n for n, b in zip(mg.FLUENTS, f, strict=True) if b} for f in fluents]
    assert not mg.TASKS["left_then_right"].dfa().accepts(trace)
    assert mg.TASKS["right_then_left"].dfa().accepts(trace)


def track_ball(obs: jax.Array) -> jax.Array:
    """MinAtar: move the paddle (channel 0, row 9) under the ball (channel 1)."""
    ball = jnp.argmax(jnp.any(obs[..., 1] > 0, axis=0))
    paddle = jnp.argmax(obs[9, :, 0])
    return jnp.where(ball < paddle, 1, jnp.where(ball > paddle, 2, 0))


def test_minatar_fluents_match_its_brick_channel_step_by_step():
    env, params = get_game("minatar-breakout").make_env("learner")
    n, steps = 8, 1000

    @jax.jit
    def run(key):
        obs, s = jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(key, n), params)

        def body(c, k):
            obs, s, done = c
            a = jax.vmap(track_ball)(obs)
            obs2, s2, _, term, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k, n), s, a, params)
            out = (obs[..., 3], obs2[..., 3], info["fluents"], done)
            return (obs2, s2, done | term), out

        init = (obs, s, jnp.zeros(n, bool))
        return jax.lax.scan(body, init, jax.random.split(key, steps))[1]

    before, after, fluents, done = (np.asarray(x) for x in run(jax.random.PRNGKey(0)))
    fired = 0
    for t in range(steps):
        for i in range(n):
            if done[t, i]:
                continue
            want = expected_events(before[t, i, 1:4], after[t, i, 1:4])
            assert tuple(bool(b) for b in fluents[t, i]) == want, (t, i)
            fired += sum(want)
    assert fired >= 2  # the tracking policy clears halves: the check is not vacuous


def test_the_wall_is_the_same_in_both_envs():
    import gymnax

    genv, gparams = gymnax.make("Breakout-MinAtar")
    _, gs = genv.reset_env(jax.random.PRNGKey(0), gparams)
    env = mg.WallBullets(**mg.WALL)
    _, bs = env.reset_env(jax.random.PRNGKey(0), env.default_params)
    grid = np.asarray(gs.brick_map) > 0
    assert (env.height, env.width) == grid.shape == (10, 10)
    np.testing.assert_array_equal(grid[1:4], np.asarray(bs.bricks))
    assert not grid[[0, *range(4, 10)]].any()


def test_variants_differ_and_registration_validates():
    game = get_game("minatar-breakout")
    validate(game)
    (ex, exp), (le, lep) = game.make_env("expert"), game.make_env("learner")
    assert ex.observation_space(exp).shape == (10 + 30,)
    assert le.observation_space(lep).shape == (10, 10, 4)
    assert (ex.action_space(exp).n, le.action_space(lep).n) == (4, 3)
    assert (game.env_name("expert"), game.env_name("learner")) == (
        "breakout-bullets-wall", "Breakout-MinAtar")
    with pytest.raises(ValueError, match=r"cannot set \['cols'\].*MinAtar's"):
        game.make_env("expert", {"cols": 4})


def test_the_game_learns_with_rpni_sinks_unless_told_otherwise():
    """The game's DFA learner is RPNI with ``sinks`` (its expert never shows the wrong half,
    then the other, then the wrong one again); the user's options go over the game's, and
    another learner gets those it takes (L*: none)."""
    from rbil_jax.automata.learn import learn_dfa
    from rbil_jax.automata.traces import TraceSet
    from rbil_jax.pipeline.config import ImitationConfig
    from rbil_jax.pipeline.stages import learner_options

    cfg = ImitationConfig(game="minatar-breakout")
    assert learner_options(cfg) == {"algorithm": "rpni", "sinks": True}
    assert ImitationConfig(game="minatar-breakout", dfa_options={"sinks": False}).dfa_options \
        == {"sinks": False}
    assert ImitationConfig(game="minatar-breakout", algorithm="edsm").dfa_options \
        == {"sinks": True}
    assert ImitationConfig(game="minatar-breakout", algorithm="lstar").dfa_options == {}
    assert ImitationConfig(game="minatar-breakout", algorithm="maxsat", label_noise=0.1,
                           dfa_options={"time_limit": 5}).dfa_options \
        == {"sinks": True, "time_limit": 5}
    L, R = {"left_clear"}, {"right_clear"}
    # what the expert's episodes show: the task, or a wrong first half and then the other
    ts = TraceSet(mg.FLUENTS, [[L, R]], [[], [L], [R], [R, L]])
    dfa = learn_dfa(ts, **learner_options(cfg))
    true = mg.TASKS["left_then_right"].dfa()
    for word in ([R, L, R], [R, L, R, L, R], [L, R], [R, R]):
        assert dfa.accepts(word) == true.accepts(word)


@pytest.mark.slow
def test_rbil_run_minatar_breakout_quick_end_to_end(tmp_path, capsys):
    import json

    from rbil_jax.cli import main

    out = tmp_path / "r"
    assert main(["run", "minatar-breakout", "--quick", "--quiet", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["task"]["name"] == "left_then_right"
    assert rep["learner"]["env"] == "Breakout-MinAtar"
    for role in ("expert", "learner"):
        assert 0.0 <= rep[role]["success_rate"] <= 1.0
