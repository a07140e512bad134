"""dfa_confidence: determinism, strict JSON, the figures on clean and scarce data, errors."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from rbil_jax.automata.confidence import dfa_confidence
from rbil_jax.automata.dfa import accepts_symbols, minimize, random_dfa
from rbil_jax.automata.learn import learn_dfa
from rbil_jax.automata.traces import TraceSet, flip_labels, sample_traces

AB = ("a", "b")


def complete(target, max_len: int, copies: int = 1) -> TraceSet:
    words = [w for n in range(max_len + 1) for w in itertools.product([1, 2], repeat=n)]
    words *= copies
    acc = accepts_symbols(target, words)
    return TraceSet(AB, [w for w, y in zip(words, acc, strict=True) if y],
                    [w for w, y in zip(words, acc, strict=True) if not y])


def test_confidence_is_deterministic_and_strict_json():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    ts = sample_traces(target, 60, 6, seed=0)
    a = dfa_confidence(ts, "rpni", seed=3, folds=3, resamples=4)
    b = dfa_confidence(ts, "rpni", seed=3, folds=3, resamples=4)
    a.pop("time_s"), b.pop("time_s")
    assert a == b
    json.dumps(a, allow_nan=False)
    assert set(a) >= {"cv_accuracy", "n_overruled", "stability", "disagreements", "states"}
    c = dfa_confidence(ts, "rpni", seed=4, folds=3, resamples=4)
    assert c["cv_accuracy_folds"] != a["cv_accuracy_folds"]


def test_a_characteristic_sample_is_stable_and_accurate():
    target = minimize(random_dfa(np.random.default_rng(1), 3, AB))
    ts = complete(target, 6, copies=3)
    c = dfa_confidence(ts, "rpni", seed=0, folds=3, resamples=5)
    assert c["stability"] == 1.0 and c["n_distinct_dfas"] == 1
    assert c["disagreements"] == [] and c["n_overruled"] == 0
    # a held-out word (with its copies) is unseen in training; most are still classified right
    assert 0.95 < c["cv_accuracy"] <= 1.0


def test_scarce_data_is_unstable_and_disagreements_are_real():
    target = minimize(random_dfa(np.random.default_rng(2), 5, AB))
    ts = sample_traces(target, 25, 6, seed=1)
    c = dfa_confidence(ts, "rpni", seed=0, folds=3, resamples=8, n_words=5)
    assert c["stability"] < 1.0 and c["n_distinct_dfas"] > 1
    assert 1 <= len(c["disagreements"]) <= 5
    reference = learn_dfa(ts, "rpni")
    lengths = [len(d["trace"]) for d in c["disagreements"]]
    assert lengths == sorted(lengths)
    for d in c["disagreements"]:
        assert reference.accepts([set(s) for s in d["trace"]]) == d["reference"]
        assert d["accepted_by"] != float(d["reference"])  # some resample disagrees


def test_noisy_labels_show_in_the_figures():
    target = minimize(random_dfa(np.random.default_rng(0), 3, AB))
    clean = complete(target, 5, copies=4)
    noisy = flip_labels(clean, 0.1, seed=0)
    c = dfa_confidence(noisy, "edsm_noisy", seed=0, folds=3, resamples=3)
    assert c["n_overruled"] > 0 and c["overruled_fraction"] == c["n_overruled"] / len(noisy)
    assert 0.8 < c["cv_accuracy"] < 1.0  # held-out labels are 10% wrong


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"algorithm": "gold"}, "unknown algorithm 'gold'"),
        ({"folds": 1}, "folds must be an int >= 2"),
        ({"resamples": 0}, "resamples must be an int >= 1"),
        ({"n_words": -1}, "n_words must be an int >= 0"),
        ({"folds": 50}, "at least 50 distinct traces"),
    ],
)
def test_bad_arguments(kwargs, match):
    ts = TraceSet(AB, [[1], [1, 2]], [[2], [2, 2]])
    with pytest.raises(ValueError, match=match):
        dfa_confidence(ts, **{"algorithm": "rpni", **kwargs})
    with pytest.raises(ValueError, match="TraceSet"):
        dfa_confidence([[1]])


def test_until_accept_counts_dfas_that_differ_only_after_acceptance_as_the_same(monkeypatch):
    """Traces stopped at their first acceptance say nothing after it: resampled DFAs that
    differ from the reference only there are stable up to acceptance, not as whole DFAs."""
    import rbil_jax.automata.confidence as conf
    from rbil_jax.automata.dfa import DFA

    # "F a": the reference stays accepting after an a; the other rejects after "a, a"
    ref = DFA.create([[0, 1, 0, 1], [1, 1, 1, 1]], [False, True], 0, AB)
    other = DFA.create([[0, 1, 0, 1], [1, 2, 1, 2], [2, 2, 2, 2]], [False, True, False], 0, AB)

    def fake(traces, algorithm, return_info=False, **options):
        return (ref, {}) if return_info else other

    monkeypatch.setattr(conf, "learn_dfa", fake)
    ts = TraceSet(AB, [(1,), (2, 1)], [(), (2,), (2, 2)])
    whole = dfa_confidence(ts, "rpni", seed=0, folds=2, resamples=3)
    until = dfa_confidence(ts, "rpni", seed=0, folds=2, resamples=3, until_accept=True)
    assert whole["stability"] == 0.0 and whole["disagreements"][0]["trace"] == [["a"], ["a"]]
    assert until["stability"] == 1.0 and until["disagreements"] == []
    assert (whole["until_accept"], until["until_accept"]) == (False, True)
    with pytest.raises(ValueError, match="until_accept must be a bool"):
        dfa_confidence(ts, "rpni", until_accept="yes")


def test_the_pipelines_report_compares_up_to_the_first_acceptance():
    from rbil_jax.pipeline import stages
    from rbil_jax.pipeline.config import ImitationConfig

    target = minimize(random_dfa(np.random.default_rng(1), 3, AB))
    ts = complete(target, 4, copies=30)  # every word in every resample
    conf = stages.confidence(ImitationConfig(game="minecraft", quick=True), ts)
    assert conf["until_accept"] is True and conf["algorithm"] == "rpni"
    assert conf["stability"] == 1.0
