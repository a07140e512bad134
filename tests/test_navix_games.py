"""The navix DoorKey game: the gymnax-API wrapper, the labeller against the env's own state on
scripted episodes (a plain-Python planner drives the agent), the variants' differences, the
registration, and a quick end-to-end run."""

from __future__ import annotations

from collections import deque

import jax
import numpy as np
import pytest

pytest.importorskip("navix")  # the envs extra

from rbil_jax.envs import navix_games as ng  # noqa: E402
from rbil_jax.pipeline.games import get_game, validate  # noqa: E402

TURN_LEFT, TURN_RIGHT, FORWARD, PICKUP, DROP, TOGGLE = range(6)  # the learner's actions
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0))  # navix's directions: east, south, west, north


class Script:
    """Plays the learner variant step by step and records each transition's fluents."""

    def __init__(self, seed: int):
        self.env, self.params = ng.doorkey("learner")
        self.step = jax.jit(self.env.step_env)
        _, self.state = self.env.reset_env(jax.random.PRNGKey(seed), self.params)
        self.fluents: list[tuple[str, ...]] = []
        self.terminated = False

    @property
    def inner(self):
        return self.state.env_state.navix

    def act(self, action: int) -> None:
        assert not self.terminated
        _, self.state, _, term, info = self.step(jax.random.PRNGKey(0), self.state, action,
                                                 self.params)
        fl = np.asarray(info["fluents"])
        np.testing.assert_array_equal(fl, np.asarray(self.env.fluents(self.state)))
        self.fluents.append(tuple(n for n, b in zip(ng.FLUENTS, fl, strict=True) if b))
        self.terminated = bool(term)

    def cells(self):
        """Host view of the grid: the player, blocked cells, key, door (open?), goal."""
        s = self.inner
        blocked = {tuple(map(int, p)) for p in np.argwhere(np.asarray(s.grid) != 0)}
        blocked |= {tuple(map(int, p)) for p in np.asarray(s.entities["wall"].position)}
        key = tuple(map(int, np.asarray(s.get_keys().position)[0]))
        door = tuple(map(int, np.asarray(s.get_doors().position)[0]))
        door_open = bool(np.asarray(s.get_doors().open)[0])
        goal = tuple(map(int, np.asarray(s.get_goals().position)[0]))
        p = s.get_player()
        player = (tuple(map(int, np.asarray(p.position))), int(p.direction))
        if not door_open:
            blocked.add(door)
        blocked.add(key)
        return player, blocked, key, door, goal

    def face(self, target: tuple[int, int]) -> None:
        """Walk (turns and forward steps, breadth-first) until facing ``target``."""
        (pos, d), blocked, *_ = self.cells()
        start = (pos, d)
        seen, queue = {start: None}, deque([start])
        while queue:
            node = queue.popleft()
            (r, c), d = node
            if (r + MOVES[d][0], c + MOVES[d][1]) == target:
                break
            ahead = (r + MOVES[d][0], c + MOVES[d][1])
            nexts = [(((r, c), (d - 1) % 4), TURN_LEFT), (((r, c), (d + 1) % 4), TURN_RIGHT)]
            if ahead not in blocked:
                nexts.append(((ahead, d), FORWARD))
            for nxt, a in nexts:
                if nxt not in seen:
                    seen[nxt] = (node, a)
                    queue.append(nxt)
        else:
            raise AssertionError(f"cannot face {target}")
        plan = []
        while seen[node] is not None:
            node, a = seen[node]
            plan.append(a)
        for a in reversed(plan):
            self.act(a)


def key_door_goal(seed: int, twice: bool = False) -> tuple[Script, list[int]]:
    """The scripted episode; returns it and the step indices of pickup(s), toggle, goal."""
    s = Script(seed)
    _, _, key, door, goal = s.cells()
    s.face(key)
    marks = [len(s.fluents)]
    s.act(PICKUP)
    if twice:
        s.act(DROP)  # the key back where it lay, in front
        marks.append(len(s.fluents))
        s.act(PICKUP)
    s.face(door)
    marks.append(len(s.fluents))
    s.act(TOGGLE)
    s.face(goal)
    marks.append(len(s.fluents))
    s.act(FORWARD)
    return s, marks


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_labeller_fires_exactly_on_pickup_door_and_goal(seed):
    s, (pick, door, goal) = key_door_goal(seed)
    expected = [()] * len(s.fluents)
    expected[pick], expected[door], expected[goal] = ("has_key",), ("door_open",), ("at_goal",)
    assert s.fluents == expected
    assert s.terminated  # navix ends the episode on the goal
    assert int(s.inner.get_player().pocket) == 3 and bool(s.inner.get_doors().open[0])
    dfa = ng.TASKS["key_door_goal"].dfa()
    trace = [set(f) for f in s.fluents]
    assert dfa.accepts(trace) and not ng.TASKS["key_twice"].dfa().accepts(trace)


def test_picking_the_key_up_twice_fires_twice_and_satisfies_key_twice():
    s, (pick1, pick2, door, goal) = key_door_goal(3, twice=True)
    fired = [i for i, f in enumerate(s.fluents) if f]
    assert fired == [pick1, pick2, door, goal]
    assert [s.fluents[i] for i in fired] == [("has_key",), ("has_key",), ("door_open",),
                                             ("at_goal",)]
    trace = [set(f) for f in s.fluents]
    assert ng.TASKS["key_twice"].dfa().accepts(trace)
    assert ng.TASKS["key_door_goal"].dfa().accepts(trace)


def test_nothing_fires_without_an_event():
    """Toggling a wall, picking up nothing, turning: no fluent; bumping into the locked door
    does not open it."""
    s = Script(0)
    for a in (PICKUP, TOGGLE, TURN_LEFT, TURN_RIGHT, DROP, FORWARD, FORWARD, FORWARD):
        s.act(a)
    assert all(f == () for f in s.fluents)
    assert not bool(s.inner.get_doors().open[0])


def test_variants_differ_in_observations_and_actions():
    game = get_game("doorkey")
    (ex, exp), (le, lep) = game.make_env("expert"), game.make_env("learner")
    assert ex.observation_space(exp).shape == (6 * 6 * 15,)
    assert le.observation_space(lep).shape == (7 * 7 * 15,)
    assert (ex.action_space(exp).n, le.action_space(lep).n) == (9, 6)
    assert game.env_name("expert") == "doorkey-expert"
    assert game.env_name("learner") == "doorkey-learner"
    obs, _ = ex.reset(jax.random.PRNGKey(0), exp)
    assert obs.dtype == np.float32 and obs.shape == (540,)
    # each cell one tag and one state: 36 ones in each one-hot block
    np.testing.assert_allclose(np.asarray(obs).reshape(36, 15).sum(axis=1), 2.0)


def test_expert_steps_sideways_without_turning():
    env, params = ng.doorkey("expert")
    _, st = env.reset_env(jax.random.PRNGKey(0), params)
    p0 = st.env_state.navix.get_player()
    _, st, *_ = env.step_env(jax.random.PRNGKey(0), st, 3, params)  # step right (south)
    p1 = st.env_state.navix.get_player()
    assert int(p1.direction) == int(p0.direction) == 0
    assert tuple(np.asarray(p1.position)) == (int(p0.position[0]) + 1, int(p0.position[1]))


def test_auto_reset_at_the_horizon_and_navix_dynamics():
    """The wrapper's step auto-resets at the horizon; its transition is navix's own."""
    env, params = ng.doorkey("learner", max_steps_in_episode=5)
    inner = env.env.env
    obs, st = env.reset(jax.random.PRNGKey(1), params)
    ts = inner.reset(jax.random.PRNGKey(1))
    np.testing.assert_array_equal(obs, ng.one_hot_symbolic(ts.observation))
    navix_step = jax.jit(inner.step)
    for t in range(5):
        obs, st, _, term, trunc, info = env.step(jax.random.PRNGKey(t), st, FORWARD, params)
        ts = navix_step(ts, FORWARD)
        if t < 4:
            np.testing.assert_array_equal(obs, ng.one_hot_symbolic(ts.observation))
    assert bool(trunc) and not bool(term) and int(st.env_state.time) == 0


def test_registration_validates_and_refuses_bad_overrides():
    validate(get_game("doorkey"))
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['colour'\] for doorkey"):
        get_game("doorkey").make_env("expert", {"colour": 1})
    with pytest.raises(ValueError, match="size must be one of"):
        ng.doorkey("learner", size=7)


def test_the_registry_registers_doorkey_through_register_game(monkeypatch):
    """Asked for by name, the game comes from importing its module, which registers it with
    the public register_game, as a user's module would."""
    import sys

    from rbil_jax.pipeline import games

    seen = []
    games.games()  # the built-in games loaded before the registry is swapped
    monkeypatch.setattr(games, "_GAMES", {k: v for k, v in games._GAMES.items()
                                           if k != "doorkey"})
    monkeypatch.delitem(sys.modules, "rbil_jax.envs.navix_games")
    real = games.register_game
    monkeypatch.setattr(games, "register_game", lambda g, **kw: seen.append(g.name) or
                        real(g, **kw))
    game = get_game("doorkey")
    assert seen == ["doorkey"] and set(game.tasks) == {"key_door_goal", "key_twice"}


@pytest.mark.slow
def test_rbil_run_doorkey_quick_end_to_end(tmp_path, capsys):
    import json

    from rbil_jax.cli import main

    assert main(["run", "doorkey", "--quick", "--quiet", "--out", str(tmp_path / "r")]) == 0
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    assert rep["task"]["fluents"] == list(ng.FLUENTS)
    assert (rep["expert"]["env"], rep["learner"]["env"]) == ("doorkey-expert", "doorkey-learner")
    for role in ("expert", "learner"):
        assert 0.0 <= rep[role]["success_rate"] <= 1.0
