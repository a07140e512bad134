"""The game API: a game of two envs of one's own with a labeller runs through the pipeline;
registration refuses bad games naming the culprit; our games are registered the same way."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_games import TeleportLine, WalkLine, buttons

from rbil_jax.envs.wrappers import Labelled
from rbil_jax.pipeline import games
from rbil_jax.pipeline.games import Game, get_game, register_game, validate

TASKS = {"left_then_right": "F(left & F right)"}


def line_game(**changes) -> Game:
    kw = dict(name="line", expert_env=TeleportLine(), learner_env=WalkLine(),
              fluents=("left", "right"), labeller=buttons, tasks=TASKS)
    return Game(**{**kw, **changes})


def test_our_games_are_registered_through_the_api():
    for name in ("sapientino", "minecraft", "breakout"):
        game = get_game(name)
        validate(game)
        assert game.task(None).name == game.default_task
    assert {"rgb", "seq4", "seq7"} <= set(get_game("sapientino").tasks)
    assert len(get_game("minecraft").tasks) == 10


def test_labelled_env_keeps_the_transition_fluents_and_auto_resets():
    env = Labelled(WalkLine(), ("left", "right"), buttons)
    params = env.default_params
    _, s = env.reset(jax.random.PRNGKey(0), params)
    np.testing.assert_array_equal(env.fluents(s), [False, False])
    step = jax.jit(env.step)
    for a in (1, 1, 2):  # walk to the right end and press
        _, s, _, term, trunc, info = step(jax.random.PRNGKey(1), s, a, params)
    np.testing.assert_array_equal(info["fluents"], [False, True])
    np.testing.assert_array_equal(env.fluents(s), [False, True])
    for _ in range(30):
        _, s, _, term, trunc, info = step(jax.random.PRNGKey(1), s, 0, params)
        if bool(trunc):
            break
    assert bool(trunc) and int(s.env_state.time) == 0  # truncated at the horizon, then reset


def test_a_user_game_runs_end_to_end(tmp_path):
    from rbil_jax.pipeline import imitate

    register_game(line_game())
    try:
        rep = imitate("line", {"quick": True, "algorithm": "rpni"}, out_dir=tmp_path,
                      artifacts=False)
    finally:
        games._GAMES.pop("line", None)
    assert rep["task.fluents"] == ["left", "right"] and rep["learner.env"] == "WalkLine"
    assert 0.0 <= rep["learner.success_rate"] <= 1.0
    assert rep["learner.stop_reason"] in ("target", "plateau", "budget")
    assert (tmp_path / "report.json").exists()


def wrong_shape(state, action, next_state, params):
    return jnp.zeros(3, bool)


def wrong_dtype(state, action, next_state, params):
    return jnp.zeros(2, jnp.int32)


def not_jittable(state, action, next_state, params):
    return np.array([bool(next_state.pressed == 1), bool(next_state.pressed == 2)])


class OtherFluents(WalkLine):
    fluent_names = ("left", "middle")

    def fluents(self, s):
        return jnp.stack([s.pressed == 1, s.pos == 2])


@pytest.mark.parametrize("changes, match", [
    (dict(labeller=wrong_shape), r"learner|expert.*bool\[3\].*expected bool\[2\]"),
    (dict(labeller=wrong_dtype), r"int32\[2\].*expected bool\[2\]"),
    (dict(labeller=not_jittable), "cannot be traced"),
    (dict(tasks={}), "has no tasks"),
    (dict(tasks={"bad": "F(left & F up)"}), r"task 'bad'.*unknown atom 'up'"),
    (dict(tasks={"bad": "F(left &"}), r"task 'bad'"),
])
def test_registration_names_the_culprit(changes, match):
    with pytest.raises(ValueError, match=match):
        register_game(line_game(**changes))
    assert "line" not in games._GAMES


def test_fluents_that_differ_between_the_envs_are_refused():
    env_a = OtherFluents()
    env_b = Labelled(WalkLine(), ("left", "right"), buttons)
    game = Game("mixed", expert_env=env_a, learner_env=env_b,
                tasks={"t": games.Task("t", "F left", "ltlf", ("left",))})
    with pytest.raises(ValueError, match=r"expert env's fluents \['left', 'middle'\] differ"):
        validate(game)


def test_an_env_without_sensors_needs_a_labeller():
    """Without a labeller the game's fluents are read from ``info["fluents"]``, which these
    envs do not give; without fluents either, the env has no sensors at all."""
    with pytest.raises(ValueError, match="sensors cannot be traced.*KeyError"):
        validate(line_game(labeller=None))
    with pytest.raises(ValueError, match="no fluent_names/fluents"):
        validate(line_game(labeller=None, fluents=None, tasks={"t": games.Task(
            "t", "F left", "ltlf", ("left", "right"))}))
