"""The imitation pipeline (rbil_jax.pipeline) end to end on tiny budgets: artifacts, resume,
determinism, the learning defaults and the task's settings."""

from __future__ import annotations

import json

import pytest

from rbil_jax.automata.dfa import DFA
from rbil_jax.automata.traces import TraceSet
from rbil_jax.envs.base import make
from rbil_jax.pipeline import ImitationConfig, imitate, stages
from rbil_jax.pipeline.games import get_game


def strip_timings(data: dict) -> dict:
    """Report data without wall-clock figures (everything else must be reproducible)."""
    d = json.loads(json.dumps(data, default=str))
    d.pop("timings_s", None)
    d.pop("versions", None)

    def drop(node):
        if isinstance(node, dict):
            node.pop("time_s", None)
            for value in node.values():
                drop(value)
        elif isinstance(node, list):
            for value in node:
                drop(value)

    drop(d)
    return d


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run_a")
    report = imitate("sapientino", {"quick": True, "seed": 3}, out_dir=out)
    return out, report


def test_quick_pipeline_writes_every_artifact(quick_run):
    out, report = quick_run
    for name in ("report.json", "config.json", "traces.json", "true_dfa.json",
                 "learned_dfa.json", "learned_dfa.dot", "curves.png", "learner.gif"):
        assert (out / name).exists(), name
    data = json.loads((out / "report.json").read_text())
    for dotted in ("expert.success_rate", "traces.n_positive", "traces.n_negative",
                   "dfa.algorithm", "dfa.n_states", "dfa.equivalent", "dfa.heldout_accuracy",
                   "learner.success_rate", "timings_s.expert", "timings_s.learner"):
        node = data
        for k in dotted.split("."):
            node = node[k]
        assert node is not None or dotted == "dfa.heldout_accuracy", dotted
    assert data["learner"]["judged_by"] == "true DFA"
    assert 0.0 <= data["learner"]["success_rate"] <= 1.0
    assert data["traces"]["n_positive"] + data["traces"]["n_negative"] > 0
    # the learned DFA is consistent with every trace it was learned from
    traces = TraceSet.load(str(out / "traces.json"))
    dfa = DFA.from_json(str(out / "learned_dfa.json"))
    assert all(dfa.accepts(list(t)) for t in traces.positive)
    assert not any(dfa.accepts(list(t)) for t in traces.negative)
    assert report["dfa.n_states"] == dfa.n_states
    # no temporary files left behind
    assert not list(out.rglob("*.tmp"))


def test_same_seed_same_report(quick_run, tmp_path):
    out, report = quick_run
    again = imitate("sapientino", {"quick": True, "seed": 3}, out_dir=tmp_path / "b",
                       artifacts=False)
    assert strip_timings(again.data) == strip_timings(report.data)


def test_resume_after_a_crash_gives_the_same_report(quick_run, tmp_path, monkeypatch,
                                                     crashing_learner):
    _, report = quick_run
    out = tmp_path / "c"
    real = crashing_learner
    with pytest.raises(RuntimeError, match="simulated crash"):
        imitate("sapientino", {"quick": True, "seed": 3}, out_dir=out, artifacts=False)
    assert (out / "traces.json").exists() and (out / "learned_dfa.json").exists()
    assert not (out / "report.json").exists()
    calls = []

    def no_expert(*args, **kwargs):
        calls.append(1)
        raise AssertionError("resume must not retrain the expert")

    monkeypatch.setattr(stages, "train_learner", real)
    monkeypatch.setattr(stages, "train_expert", no_expert)
    resumed = imitate("sapientino", {"quick": True, "seed": 3}, out_dir=out, resume=True,
                         artifacts=False)
    assert not calls
    assert strip_timings(resumed.data) == strip_timings(report.data)
    # resuming a finished run over another configuration is refused
    with pytest.raises(ValueError, match="another configuration"):
        imitate("sapientino", {"quick": True, "seed": 4}, out_dir=out, resume=True)


@pytest.mark.parametrize("stop", ["accept", "accept_or_fail"])
def test_trace_stop_decides_whether_episodes_run_on_after_a_failure(stop):
    """With ``trace_stop="accept"`` (default) random Sapientino episodes go on after the first
    wrong beep, so negatives show what follows it; with ``"accept_or_fail"`` none does."""
    import jax
    import numpy as np

    from rbil_jax.automata.dfa import is_sink

    cfg = ImitationConfig(game="sapientino", quick=True, trace_stop=stop,
                             heldout_episodes=64)
    _, true_dfa = stages.true_task(cfg)
    traces = stages.heldout_traces(cfg, true_dfa, jax.random.PRNGKey(0))
    sink = is_sink(true_dfa)
    delta = np.asarray(true_dfa.transitions)

    def runs_on_after_failure(trace) -> bool:
        q = int(true_dfa.initial)
        for i, s in enumerate(trace):
            q = delta[q, int(s)]
            if sink[q]:
                return i < len(trace) - 1
        return False

    symbols = traces.negative
    after = sum(runs_on_after_failure(t) for t in symbols)
    if stop == "accept":
        assert after > 0
    else:
        assert after == 0


@pytest.mark.parametrize("stop", ["accept", "recover", "accept_or_fail"])
def test_trace_env_after_a_wrong_beep(stop):
    """A bad beep on the start cell, then red, green, blue (scripted on sapientino-omni): the
    trace bolt of ``"recover"`` ignores the failure (its DFA state stays at the start) and
    stops the episode at blue; ``"accept"`` runs on in the sink; ``"accept_or_fail"`` stops
    at the bad beep. The true DFA labels the word negative in every case."""
    import jax
    import numpy as np
    from grid_helpers import BEEP, RGB_SCRIPT

    script = [BEEP] + RGB_SCRIPT  # a bad beep on the (blank) start cell, then the task
    cfg = ImitationConfig(game="sapientino", trace_stop=stop)
    _, true_dfa = stages.true_task(cfg)
    env, params = make("sapientino-omni")
    benv = stages.trace_env(env, true_dfa, cfg, 0.99)
    key = jax.random.PRNGKey(0)
    _, state = benv.reset_env(key, params)
    q0 = int(true_dfa.initial)
    ended_at, word = None, []
    for i, a in enumerate(script):
        _, state, _, term, info = benv.step_env(key, state, a, params)
        fl = np.asarray(info["fluents"])
        if fl.any():
            word.append({n for n, v in zip(benv.fluent_names, fl, strict=True) if v})
        if i == 0 and stop == "recover":
            assert int(info["dfa_state"][0]) == q0  # the failure is ignored
        if bool(term):
            ended_at = i
            break
    assert not true_dfa.accepts(word)
    if stop == "recover":
        assert ended_at == len(script) - 1
        assert word == [{"bad_beep"}, {"red"}, {"green"}, {"blue"}]
    elif stop == "accept":
        assert ended_at is None and len(word) == 4
    else:
        assert ended_at == 0


def test_learning_defaults_are_the_games():
    """``algorithm``, ``oracle``, ``trace_stop`` and ``terminate_on`` left unset take the
    game's default (the table's choice: Sapientino L* closed on "recover" episodes, the others
    RPNI; Breakout's training episodes end at a failure); a value the user gives wins, and the
    resolved values are what the config (and its digest) records."""
    sap = ImitationConfig(game="sapientino")
    assert (sap.algorithm, sap.oracle, sap.trace_stop) == ("lstar", "closed", "recover")
    mc = ImitationConfig(game="minecraft")
    assert (mc.algorithm, mc.oracle, mc.trace_stop) == ("rpni", "open", "accept")
    mine = ImitationConfig(game="sapientino", algorithm="rpni", trace_stop="accept")
    assert (mine.algorithm, mine.oracle, mine.trace_stop) == ("rpni", "closed", "accept")
    assert sap.to_dict()["algorithm"] == "lstar"
    explicit = ImitationConfig(game="sapientino", algorithm="lstar", oracle="closed",
                                  trace_stop="recover", terminate_on="accept")
    assert explicit.digest() == sap.digest()
    # terminate_on too: Breakout's training episodes end at a failure, the others' run on
    assert (sap.terminate_on, mc.terminate_on) == ("accept", "accept")
    bo = ImitationConfig(game="breakout")
    assert bo.terminate_on == "accept_or_fail" and bo.to_dict()["terminate_on"] == "accept_or_fail"
    assert ImitationConfig(game="breakout", terminate_on="accept_or_fail").digest() == bo.digest()
    assert ImitationConfig(game="breakout", terminate_on="accept").digest() != bo.digest()


def test_trace_stop_validation():
    with pytest.raises(ValueError, match="trace_stop"):
        ImitationConfig(trace_stop="never")


def test_a_task_brings_its_env_overrides():
    """Sapientino's seq4 needs four colours and Breakout's 4-column task four columns: the task
    sets the envs' overrides, and the learner's env then has the task's fluents; one preset
    (no per-task budget) serves every task of a game."""
    from rbil_jax.pipeline.config import ppo_config

    cfg = ImitationConfig(game="sapientino", task="seq4")
    assert cfg.env_kwargs == {"n_colors": 4}
    env, _ = stages.get_game("sapientino").make_env("learner", cfg.env_kwargs)
    assert env.fluent_names == ("red", "green", "blue", "pink", "bad_beep")
    assert ImitationConfig(game="breakout", task="left_to_right4").env_kwargs == {"cols": 4}
    steps = {t: ppo_config("minecraft-diff", ImitationConfig(game="minecraft", task=t)
                           .learner_ppo, False).total_timesteps
             for t in ("get_gold", "make_bridge")}
    assert steps["get_gold"] == steps["make_bridge"]


def test_a_formula_is_a_task():
    """``formula`` (and ``logic``) give the task instead of a name, read over the game's
    fluents; a formula over unknown fluents, a bad formula, a bad logic, or both a task and a
    formula are refused naming the problem."""
    cfg = ImitationConfig(game="sapientino", formula="<(!red)*; red; (!green)*; green>tt",
                          logic="ldlf")
    task, dfa = stages.true_task(cfg)
    assert task.name == "formula" and task.fluents == ("red", "green", "blue", "bad_beep")
    assert dfa.accepts([{"red"}, set(), {"green"}]) and not dfa.accepts([{"green"}])
    for bad, match in ((dict(formula="F(red & F purple)"), "unknown atom 'purple'"),
                       (dict(formula="F(red &"), "LTLf"),
                       (dict(formula="F red", logic="ctl"), "unknown logic"),
                       (dict(formula="F red", task="rgb"), "not both")):
        with pytest.raises(ValueError, match=match):
            ImitationConfig(game="sapientino", **bad)


def test_a_craft_task_runs_on_the_craft_map():
    """Minecraft's craft tasks are over the craft map's items (gold, gem): ``--task get_gem``
    builds both variants on that map (``ImitationConfig.env_kwargs``); user overrides win."""
    cfg = ImitationConfig(game="minecraft", task="get_gem", quick=True)
    assert cfg.env_kwargs == {"map": "craft"}
    assert ImitationConfig(game="minecraft", quick=True).env_kwargs == {}
    assert ImitationConfig(game="minecraft", task="get_gem",
                           env_overrides={"map": "craft", "max_steps_in_episode": 80}
                           ).env_kwargs["max_steps_in_episode"] == 80
    craft = {"wood", "grass", "iron", "toolshed", "workbench", "factory", "gold", "gem"}
    game = get_game("minecraft")
    for role in ("expert", "learner"):
        env, _ = game.make_env(role, cfg.env_kwargs)
        assert set(env.fluent_names) == craft
        env, _ = game.make_env(role, {})
        assert not {"gold", "gem"} <= set(env.fluent_names)


@pytest.mark.slow
def test_a_craft_task_runs_end_to_end():
    rep = imitate(ImitationConfig(game="minecraft", task="get_gem", quick=True))
    assert set(rep.learned_dfa.fluents) == {"wood", "grass", "iron", "toolshed", "workbench",
                                            "factory", "gold", "gem"}
    assert 0.0 <= rep["learner.success_rate"] <= 1.0


def test_rollout_fn_compiles_once_for_every_parameter_set_of_its_actor():
    """``rollout_fn`` takes the actor's parameters as an argument of the compiled program: a
    second parameter set traces nothing again, and each set plays exactly the episodes
    ``rollout`` plays with those parameters closed over."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from rbil_jax.pipeline import rollout as ro

    env, params = make("sapientino-omni")
    n_act = int(env.action_space(params).n)
    traced = []

    def act(logits, key, obs):
        traced.append(1)
        return jax.random.categorical(key, jnp.broadcast_to(logits, (obs.shape[0], n_act)))

    run, key = ro.rollout_fn(env, params, act, 8), jax.random.PRNGKey(5)
    sets = [jnp.zeros(n_act), 3.0 * jnp.arange(n_act, dtype=jnp.float32)]
    got = [run(key, sets[0])]
    traces_after_first = len(traced)
    got.append(run(key, sets[1]))
    assert len(traced) == traces_after_first > 0
    for logits, eps in zip(sets, got, strict=True):
        want = ro.rollout(env, params, lambda k, o, z=logits: act(z, k, o), key, 8)
        np.testing.assert_array_equal(eps.fluents, want.fluents)
        np.testing.assert_array_equal(eps.lengths, want.lengths)
        np.testing.assert_array_equal(eps.returns, want.returns)
    assert not np.array_equal(got[0].fluents, got[1].fluents)  # the parameters do matter


def test_judge_agrees_with_the_dfa_read_trace_by_trace():
    """``rollout.judge`` (one host table walk over every episode) against ``DFA.accepts`` on
    each episode's trace up to its length, with the env's fluents in another order than the
    DFA's and ragged lengths (0 and the whole horizon included)."""
    import numpy as np

    from rbil_jax.automata.dfa import random_dfa
    from rbil_jax.pipeline import rollout as ro

    rng = np.random.default_rng(4)
    names = ("c", "a", "b")
    for _ in range(5):
        dfa = random_dfa(rng, 5, ("a", "b", "c"))
        fl = rng.random((64, 12, 3)) < 0.4
        lengths = rng.integers(0, 13, 64).astype(np.int32)
        lengths[:2] = (0, 12)
        eps = ro.Episodes(fluents=fl, lengths=lengths, returns=np.zeros(64, np.float32))
        want = [dfa.accepts([{names[i] for i in range(3) if fl[n, t, i]}
                             for t in range(lengths[n])]) for n in range(64)]
        np.testing.assert_array_equal(ro.judge(eps, dfa, names), want)
