"""Refinement rounds: a probe agent trained behind the learned bolt, its play labelled by the
task, and the DFA relearned where it accepts a shortcut (``ImitationConfig.refine_rounds``);
and the TraceSet pieces it uses (``reordered``, ``merged``)."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from rbil_jax.automata.dfa import DFA, accepts_symbols
from rbil_jax.automata.traces import TraceSet
from rbil_jax.pipeline import ImitationConfig, imitate, stages
from rbil_jax.pipeline import rollout as ro
from rbil_jax.pipeline.config import REFINE_ROUNDS

# --------------------------------------------------------------------------------------------
# TraceSet.reordered / merged
# --------------------------------------------------------------------------------------------


def test_reordered_permutes_each_symbols_bits_and_keeps_the_labels():
    ts = TraceSet(("a", "b", "c"), [[{"a"}, {"b", "c"}]], [[{"c"}], []])
    back = ts.reordered(("c", "a", "b"))
    assert back.fluents == ("c", "a", "b")
    # a -> bit 1, {b, c} -> bits 2 and 0, c -> bit 0
    assert back.positive == ((0b010, 0b101),)
    assert back.negative == ((0b001,), ())
    assert back.reordered(("a", "b", "c")) == ts
    assert ts.reordered(ts.fluents) is ts
    with pytest.raises(ValueError, match="not the same fluents"):
        ts.reordered(("a", "b"))


def test_merged_appends_the_other_set_in_this_sets_order():
    a = TraceSet(("x", "y"), [[{"x"}, {"y"}]], [[{"y"}]])
    b = TraceSet(("y", "x"), [[{"y"}, {"y"}]], [[{"x"}]])
    m = a.merged(b)
    assert m.fluents == ("x", "y")
    assert m.positive == ((1, 2), (2, 2))
    assert m.negative == ((2,), (1,))
    assert m.conflicts == "refuse"


def test_merged_keeps_conflicts_when_either_set_does_and_refuses_them_otherwise():
    a = TraceSet(("x",), [[{"x"}]], [])
    b = TraceSet(("x",), [], [[{"x"}]], conflicts="keep")
    m = a.merged(b)
    assert m.conflicts == "keep" and m.counts()[(1,)] == (1, 1)
    with pytest.raises(ValueError, match="labelled both positive and negative"):
        a.merged(TraceSet(("x",), [], [[{"x"}]]))
    with pytest.raises(ValueError, match="drop_empty"):
        a.merged(TraceSet(("x",), [], [[{"x"}]], drop_empty=True))
    with pytest.raises(ValueError, match="only merge a TraceSet"):
        a.merged([[1]])
    with pytest.raises(ValueError, match="not the same fluents"):
        a.merged(TraceSet(("z",), [[{"z"}]], []))


# --------------------------------------------------------------------------------------------
# the config
# --------------------------------------------------------------------------------------------


def test_refine_rounds_default_to_ten_and_to_none_under_quick():
    assert ImitationConfig().refine_rounds == REFINE_ROUNDS == 10
    assert ImitationConfig(quick=True).refine_rounds == 0
    assert ImitationConfig(quick=True, refine_rounds=2).refine_rounds == 2
    assert ImitationConfig().refine_algo == "q_crm"  # sapientino-diff has the tabular protocol


@pytest.mark.parametrize("fields, match", [
    ({"refine_rounds": -1}, r"refine_rounds must be in \[0, 50\]"),
    ({"refine_rounds": 51}, r"refine_rounds must be in \[0, 50\]"),
    ({"refine_rounds": 1.0}, "refine_rounds must be an integer"),
    ({"refine_share": 0.0}, r"refine_share must be in \(0, 1\]"),
    ({"refine_share": 1.5}, r"refine_share must be in \(0, 1\]"),
    ({"refine_algo": "magic"}, "unknown refine_algo 'magic'"),
])
def test_bad_refinement_settings_are_refused(fields, match):
    with pytest.raises(ValueError, match=match):
        ImitationConfig(**fields)


def test_a_tabular_probe_agent_needs_the_tabular_protocol():
    pytest.importorskip("navix")
    assert ImitationConfig(game="doorkey").refine_algo == "ppo"  # navix envs have no table
    with pytest.raises(ValueError, match="tabular"):
        ImitationConfig(game="doorkey", refine_algo="q_crm")


# --------------------------------------------------------------------------------------------
# the probe, against a host count of the same episodes
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def agent():
    cfg = ImitationConfig(quick=True, eval_episodes=32)
    _, true = stages.true_task(cfg)
    return cfg, true, stages.train_probe_agent(cfg, true, jax.random.PRNGKey(0))


def test_probe_counts_the_episodes_where_dfa_and_labels_disagree(agent):
    cfg, true, trained = agent
    key = jax.random.PRNGKey(5)
    eps = stages.play(cfg, trained, key)  # what the probe plays with this key
    names = trained.env.fluent_names
    label = ro.judge(eps, true, names)
    table = np.zeros((1, 1 << len(true.fluents)), np.int32)
    everything = DFA.create(table, np.array([True]), 0, true.fluents)  # every word
    nothing = DFA.create(table, np.array([False]), 0, true.fluents)
    pa = stages.probe(cfg, trained, everything, true, key)
    pn = stages.probe(cfg, trained, nothing, true, key)
    pt = stages.probe(cfg, trained, true, true, key)
    assert pa.episodes == pn.episodes == len(label) == 2 * cfg.eval_episodes
    assert pa.false_accepts == pytest.approx(float((~label).mean())) and pa.false_rejects == 0
    assert pn.false_rejects == pytest.approx(float(label.mean())) and pn.false_accepts == 0
    assert pt.false_accepts == pt.false_rejects == 0 and not pt.refine
    assert pa.refine == (pa.false_accepts >= cfg.refine_share)
    # the probe's traces are the episodes labelled by the task, every prefix included
    words, labels = pa.traces.words_and_labels()
    d = true.numpy()
    np.testing.assert_array_equal(
        accepts_symbols(d, [list(w) for w in pa.traces.reordered(true.fluents).positive]), True)
    assert len(words) == len(labels) and len(pa.traces) >= pa.episodes


# --------------------------------------------------------------------------------------------
# the loop, in a run: user traces that leave a shortcut
# --------------------------------------------------------------------------------------------

SMALL = dict(eval_episodes=64, heldout_episodes=64, confidence=False, algorithm="rpni",
             learner_ppo={"total_timesteps": 8192, "num_envs": 16, "num_steps": 32})


def shortcut_traces() -> TraceSet:
    """rgb's one positive and a few prefixes: RPNI's DFA accepts more than "red, green, blue"."""
    fl = ("red", "green", "blue", "bad_beep")
    r, g, b = [{"red"}], [{"green"}], [{"blue"}]
    return TraceSet(fl, [r + g + b], [[], r, r + g, g, r + r], drop_empty=True)


LOOP = {**SMALL, "refine_rounds": 3}


@pytest.fixture(scope="module")
def refined_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("refined") / "run"
    return out, imitate("sapientino", LOOP, out_dir=out, traces=shortcut_traces(),
                        artifacts=False)


def test_a_probe_round_relearns_a_dfa_that_accepts_a_shortcut(refined_run):
    out, report = refined_run
    traces = shortcut_traces()
    ref = report.data["refinement"]
    first = ref["rounds"][0]
    assert first["refine"] and first["false_accepts"] >= 0.05 and first["n_negative"] > 0
    assert (out / "probe_r1.json").exists() and (out / "learned_dfa_r1.json").exists()
    probe = TraceSet.load(str(out / "probe_r1.json"))
    stage3 = DFA.from_json(str(out / "learned_dfa.json"))
    refined = DFA.from_json(str(out / "learned_dfa_r1.json"))
    negatives = [list(w) for w in probe.reordered(refined.fluents).negative]
    # stage 3's DFA accepted some of the probe's negatives; the relearned one accepts none
    assert accepts_symbols(stage3.numpy(), negatives).any()
    assert not accepts_symbols(refined.numpy(), negatives).any()
    # the report's traces are the user's plus every refining round's probe traces
    refining = [x["round"] for x in ref["rounds"] if x["refine"]]
    added = sum(len(TraceSet.load(str(out / f"probe_r{r}.json"))) for r in refining)
    assert len(report.traces) == len(traces) + added
    last = DFA.from_json(str(out / f"learned_dfa_r{refining[-1]}.json"))
    assert report.data["dfa"]["n_states"] == last.n_states == report.learned_dfa.n_states
    assert len(ref["rounds"]) <= 3 and all(x["agent_env_steps"] > 0 for x in ref["rounds"])


def test_a_run_killed_after_its_probe_rounds_resumes_to_the_same_report(refined_run, tmp_path,
                                                                          monkeypatch,
                                                                          crashing_learner):
    from test_pipeline import strip_timings

    _, report = refined_run
    out = tmp_path / "c"
    real = crashing_learner
    with pytest.raises(RuntimeError, match="simulated crash"):
        imitate("sapientino", LOOP, out_dir=out, traces=shortcut_traces(), artifacts=False)
    assert (out / "refinement.json").exists() and not (out / "report.json").exists()

    def no_probe(*args, **kwargs):
        raise AssertionError("resume must not train the probe agents again")

    monkeypatch.setattr(stages, "train_learner", real)
    monkeypatch.setattr(stages, "train_probe_agent", no_probe)
    resumed = imitate("sapientino", LOOP, out_dir=out, traces=shortcut_traces(), resume=True,
                      artifacts=False)
    assert strip_timings(resumed.data) == strip_timings(report.data)
    assert resumed.traces == report.traces


def test_learn_bolt_returns_the_dfa_after_the_probe_rounds(tmp_path):
    from rbil_jax.automata.dfa import equivalent
    from rbil_jax.pipeline.run import learn_bolt

    cfg = {"quick": True, "refine_rounds": 2, "refine_share": 0.01, "confidence": False}
    dfa = learn_bolt("sapientino", cfg, out_dir=tmp_path / "b")
    rounds = json.loads((tmp_path / "b" / "refinement.json").read_text())["refinement"]
    refining = [x["round"] for x in rounds["rounds"] if x["refine"]]
    want = DFA.from_json(str(tmp_path / "b" / (f"learned_dfa_r{refining[-1]}.json"
                                               if refining else "learned_dfa.json")))
    assert equivalent(dfa, want)[0]


def test_no_refinement_rounds_keeps_stage_3s_dfa():
    traces = shortcut_traces()
    report = imitate("sapientino", {**SMALL, "refine_rounds": 0}, traces=traces)
    assert report.data["refinement"]["rounds"] == []
    assert report.traces == traces


def test_a_probe_agent_of_the_learners_own_learner_is_the_learner(monkeypatch):
    """With ``learner_algo == refine_algo`` a round's agent is trained as the learner would be
    (its key, config and budget), so the last round's agent is the learner: the same learner
    as a run given the final DFA, trained once less."""
    calls = []
    real = stages.train_learner

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(stages, "train_learner", counted)
    cfg = {**SMALL, "learner_algo": "q_crm", "refine_rounds": 4}
    report = imitate("sapientino", cfg, traces=shortcut_traces())
    rounds = report.data["refinement"]["rounds"]
    assert not rounds[-1]["refine"], "the shortcut traces should settle within 4 rounds"
    assert len(calls) == len(rounds)  # no training after the rounds
    calls.clear()
    given = imitate("sapientino", {**cfg, "refine_rounds": 0}, learned_dfa=report.learned_dfa)
    assert len(calls) == 1
    for k in ("success_rate", "env_steps", "success_rate_greedy"):
        assert given.data["learner"][k] == report.data["learner"][k]
    assert given.data["learner"]["curve"] == report.data["learner"]["curve"]


def test_label_noise_share_is_the_rate_of_negative_labels_on_accepted_traces():
    fl = ("red", "green", "blue", "bad_beep")
    r, g, b = (1,), (2,), (4,)
    _, true = stages.true_task(ImitationConfig())
    clean = TraceSet(fl, [r + g + b] * 8, [r, r + g] * 10)
    assert stages.label_noise_share(clean, true) == 0.0
    noisy = TraceSet(fl, [r + g + b] * 8 + [r] * 2, [r, r + g] * 10 + [r + g + b] * 2,
                     conflicts="keep")
    assert stages.label_noise_share(noisy, true) == pytest.approx(2 / 10)
    table = np.zeros((1, 1 << len(true.fluents)), np.int32)
    nothing = DFA.create(table, np.array([False]), 0, true.fluents)
    assert stages.label_noise_share(noisy, nothing) == 0.0


def test_label_noise_alone_does_not_make_a_probe_refine(agent):
    """With 20% label noise the true DFA "accepts" about a fifth of the successful probe
    episodes that their labels reject; discounted by that rate, the round does not refine.
    The discount is the stated one: false accepts minus the rate times the accepted ones."""
    cfg, true, trained = agent
    noisy = dataclasses.replace(cfg, label_noise=0.2, algorithm="maxsat")
    key = jax.random.PRNGKey(5)
    raw = stages.probe(noisy, trained, true, true, key)
    assert raw.false_accepts > noisy.refine_share and raw.refine  # undiscounted: refines
    calm = stages.probe(noisy, trained, true, true, key, noise_share=0.2)
    assert calm.false_accepts == raw.false_accepts and not calm.refine
    assert calm.entry()["noise_share"] == 0.2
    # the host count: the same whole episodes, labelled with the same noise
    eps = stages.play(noisy, trained, key)
    whole = stages._noisy_traces(dataclasses.replace(noisy, prefixes=False), eps, true,
                                 trained.env.fluent_names, 1).reordered(true.fluents)
    table = np.zeros((1, 1 << len(true.fluents)), np.int32)
    everything = DFA.create(table, np.array([True]), 0, true.fluents)
    for dfa in (true, everything):
        fa = accepts_symbols(dfa.numpy(), list(whole.negative)).sum()
        ta = accepts_symbols(dfa.numpy(), list(whole.positive)).sum()
        for share in (0.0, 0.1, 0.2):
            p = stages.probe(noisy, trained, dfa, true, key, noise_share=share)
            assert p.false_accepts == pytest.approx(fa / len(whole))
            excess = (fa - share * (fa + ta)) / len(whole)
            assert p.refine == bool(excess >= noisy.refine_share), (dfa.n_states, share)
