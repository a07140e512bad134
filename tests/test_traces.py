"""TraceSet: encoding, conflicts, drop_empty, JSON, summary, episodes, split, sampling."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rbil_jax.automata.dfa import DFA, minimize, random_dfa
from rbil_jax.automata.traces import TraceSet, sample_traces

FL = ("red", "green", "blue")


def seq_dfa() -> DFA:
    """red; green; blue in order, empty steps ignored, anything else -> sink; 3 accepts
    forever (a Sapientino-like toy over red=1, green=2, blue=4)."""
    t = np.full((5, 8), 4)
    for q, nxt in ((0, 1), (1, 2), (2, 4)):
        t[q, 0] = q
        t[q, nxt] = q + 1
    t[3, :] = 3
    return DFA.create(t, [False, False, False, True, False], 0, FL)


def test_steps_as_sets_or_symbols_are_the_same():
    a = TraceSet(FL, [[{"red"}, {"green", "blue"}, set()]], [[{"blue"}]])
    b = TraceSet(FL, [[1, 6, 0]], [[4]])
    assert a == b
    assert a.positive == ((1, 6, 0),)
    assert a.negative == ((4,),)
    assert a.n_symbols == 8


def test_conflicting_label_names_the_trace():
    with pytest.raises(ValueError, match=r"\[\['red'\], \['blue', 'green'\]\].*both positive"):
        TraceSet(FL, [[{"red"}, {"green", "blue"}]], [[1, 6]])


@pytest.mark.parametrize(
    "trace, match",
    [
        ([{"yellow"}], "unknown fluent 'yellow'"),
        ([8], "symbol 8 out of range"),
        ("red", "got the string"),
        ([None], "a step must be"),
        (5, "sequence of steps"),
    ],
)
def test_bad_traces_raise(trace, match):
    with pytest.raises(ValueError, match=match):
        TraceSet(FL, [trace], [])


def test_bad_fluents_raise():
    with pytest.raises(ValueError, match="duplicate"):
        TraceSet(("a", "a"), [], [])
    with pytest.raises(ValueError, match="non-empty strings"):
        TraceSet(("a", ""), [], [])


def test_drop_empty_removes_empty_steps_and_can_conflict():
    ts = TraceSet(FL, [[0, 1, 0, 2, 0]], [[0, 0]], drop_empty=True)
    assert ts.positive == ((1, 2),)
    assert ts.negative == ((),)
    with pytest.raises(ValueError, match=r"\[\['red'\]\] is labelled both"):
        TraceSet(FL, [[1]], [[0, 1]], drop_empty=True)


def test_summary():
    ts = TraceSet(FL, [[1, 2], [1, 2], [4]], [[], [2, 2, 2]])
    s = ts.summary()
    assert s["n_positive"] == 3 and s["n_unique_positive"] == 2
    assert s["n_negative"] == 2 and s["n_unique_negative"] == 2
    assert (s["length_min"], s["length_max"]) == (0, 3)
    assert s["length_mean"] == pytest.approx(8 / 5)
    assert s["alphabet"] == [1, 2, 4]
    assert s["alphabet_fluents"] == [["red"], ["green"], ["blue"]]
    json.dumps(s)


def test_json_roundtrip(tmp_path):
    ts = TraceSet(FL, [[{"red"}, set(), {"green", "blue"}], [1]], [[], [4, 4]], drop_empty=False)
    path = tmp_path / "traces.json"
    ts.save(str(path))
    back = TraceSet.load(str(path))
    assert back == ts
    assert back.to_dict() == ts.to_dict()
    ts2 = TraceSet(FL, [[1, 0, 2]], [[4]], drop_empty=True)
    ts2.save(str(path))
    assert TraceSet.load(str(path)) == ts2


@pytest.mark.parametrize(
    "payload, match",
    [
        ([], "JSON object"),
        ({"fluents": ["a"], "positive": []}, "missing keys"),
        ({"fluents": "a", "positive": [], "negative": []}, "'fluents' must be a list"),
        ({"fluents": ["a"], "positive": [[["b"]]], "negative": []}, "unknown fluent 'b'"),
        ({"fluents": ["a"], "positive": [["a"]], "negative": []}, "a step must be"),
        ({"fluents": ["a"], "positive": "x", "negative": []}, "must be a list of traces"),
        ({"fluents": ["a"], "positive": [3], "negative": []}, "must be a list of steps"),
        ({"fluents": ["a"], "positive": [], "negative": [], "drop_empty": 1}, "boolean"),
        ({"format": "x", "fluents": [], "positive": [], "negative": []}, "unknown trace set"),
    ],
)
def test_json_validation(tmp_path, payload, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match=match):
        TraceSet.load(str(path))


def test_load_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        TraceSet.load(str(tmp_path / "nope.json"))


def test_from_episodes_dfa_and_callable_agree():
    d = seq_dfa()
    eps = [
        [{"red"}, {"green"}, {"blue"}],
        [{"green"}],
        [{"red"}, set(), {"green"}, {"blue"}, {"red"}],
    ]
    by_dfa = TraceSet.from_episodes(eps, d, FL)
    by_fn = TraceSet.from_episodes(eps, d.accepts, FL)
    assert by_dfa == by_fn
    assert by_dfa.positive == ((1, 2, 4), (1, 0, 2, 4, 1))
    assert by_dfa.negative == ((2,),)


def test_from_episodes_prefixes():
    d = seq_dfa()
    eps = [[{"red"}, {"green"}, {"blue"}], [{"green"}, {"blue"}]]
    ts = TraceSet.from_episodes(eps, d, FL, prefixes=True)
    assert set(ts.positive) == {(1, 2, 4)}
    assert set(ts.negative) == {(), (1,), (1, 2), (2,), (2, 4)}
    assert ts == TraceSet.from_episodes(eps, d.accepts, FL, prefixes=True)


def test_from_episodes_array_matches_lists():
    rng = np.random.default_rng(0)
    arr = rng.random((6, 5, 3)) < 0.3
    lengths = np.array([5, 0, 3, 1, 4, 2])
    d = seq_dfa()
    lists = [
        [{f for i, f in enumerate(FL) if arr[n, t, i]} for t in range(lengths[n])]
        for n in range(6)
    ]
    for prefixes in (False, True):
        a = TraceSet.from_episodes(arr, d, FL, prefixes=prefixes, lengths=lengths)
        b = TraceSet.from_episodes(lists, d, FL, prefixes=prefixes)
        assert a == b
    with pytest.raises(ValueError, match=r"bool\[N, T, 3\]"):
        TraceSet.from_episodes(arr[..., :2], d, FL)
    with pytest.raises(ValueError, match="lengths must be"):
        TraceSet.from_episodes(arr, d, FL, lengths=np.array([9] * 6))


def test_from_episodes_other_fluent_order():
    d = seq_dfa()
    other = ("blue", "red", "green")
    eps = [[{"red"}, {"green"}, {"blue"}], [{"blue"}]]
    ts = TraceSet.from_episodes(eps, d, other)
    assert ts.fluents == other
    assert len(ts.positive) == 1 and len(ts.negative) == 1
    assert ts.positive[0] == (2, 4, 1)  # red=bit1, green=bit2, blue=bit0 in `other`
    with pytest.raises(ValueError, match="labeller DFA"):
        TraceSet.from_episodes(eps, d, ("red", "green"))
    with pytest.raises(ValueError, match="DFA or a callable"):
        TraceSet.from_episodes(eps, "yes", FL)


def test_split_is_deterministic_and_partitions():
    d = minimize(random_dfa(np.random.default_rng(3), 4, ("a", "b")))
    ts = sample_traces(d, 120, 6, seed=2)
    tr1, te1 = ts.split(0.3, seed=5)
    tr2, te2 = ts.split(0.3, seed=5)
    assert tr1 == tr2 and te1 == te2
    assert len(tr1) + len(te1) == len(ts)
    assert not set(tr1.labels()) & set(te1.labels())
    assert tr1.labels() | te1.labels() == ts.labels()
    _, te3 = ts.split(0.3, seed=6)
    assert te3 != te1
    with pytest.raises(ValueError, match="test_fraction"):
        ts.split(1.5)


def test_sample_traces_labels_and_determinism():
    d = minimize(random_dfa(np.random.default_rng(1), 5, ("a", "b")))
    ts = sample_traces(d, 200, 8, seed=0)
    assert len(ts) == 200
    assert all(d.accepts(w) for w in ts.positive)
    assert not any(d.accepts(w) for w in ts.negative)
    assert all(len(w) <= 8 for w in ts.positive + ts.negative)
    assert sample_traces(d, 200, 8, seed=0) == ts
    assert sample_traces(d, 200, 8, seed=1) != ts


def test_sample_traces_balanced():
    d = seq_dfa()  # random traces are nearly always negative
    ts = sample_traces(d, 40, 6, seed=0, balanced=True, symbols=[0, 1, 2, 4])
    assert len(ts.positive) == 20 and len(ts.negative) == 20
    with pytest.raises(ValueError, match="symbols must be"):
        sample_traces(d, 10, 3, symbols=[9])


# ------------------------------------------------------------------ conflicts kept, counted
def test_conflicts_kept_and_counted():
    ts = TraceSet(FL, [[1], [1], [1, 2], [4]], [[1], [2], [4], [4], [4]], conflicts="keep")
    assert ts.conflicts == "keep"
    assert ts.counts() == {(1,): (2, 1), (1, 2): (1, 0), (4,): (1, 3), (2,): (0, 1)}
    assert ts.conflicting() == [(1,), (4,)]
    words, counts = ts.words_and_counts()
    assert words == [(1,), (2,), (4,), (1, 2)]
    np.testing.assert_array_equal(counts, [[2, 1], [0, 1], [1, 3], [1, 0]])
    assert counts.dtype == np.int64
    s = ts.summary()
    assert (s["n_positive"], s["n_negative"]) == (4, 5)
    assert (s["conflicts"], s["n_conflicting"], s["n_minority"]) == ("keep", 2, 2)
    with pytest.raises(ValueError, match=r"\[\['red'\]\] is labelled positive 2 and negative 1"):
        ts.labels()
    with pytest.raises(ValueError, match="noise-tolerant learner"):
        ts.words_and_labels()
    # a refusing set is unchanged: no conflict keys in its summary
    plain = TraceSet(FL, [[1]], [[2]])
    assert "conflicts" not in plain.summary() and plain.conflicting() == []
    assert plain.counts() == {(1,): (1, 0), (2,): (0, 1)}
    assert plain != TraceSet(FL, [[1]], [[2]], conflicts="keep")
    with pytest.raises(ValueError, match=r"conflicts='keep'\) keeps both"):
        TraceSet(FL, [[1]], [[1]])


@pytest.mark.parametrize("bad", ["drop", None, 1, ["keep"]])
def test_bad_conflicts_value_raises(bad):
    with pytest.raises(ValueError, match=r"unknown conflicts .*valid: \['keep', 'refuse'\]"):
        TraceSet(FL, [], [], conflicts=bad)


def test_conflicts_json_roundtrip_and_old_files(tmp_path):
    ts = TraceSet(FL, [[1], [1, 2]], [[1], []], conflicts="keep", drop_empty=True)
    path = tmp_path / "noisy.json"
    ts.save(str(path))
    assert json.loads(path.read_text())["conflicts"] == "keep"
    back = TraceSet.load(str(path))
    assert back == ts and back.counts() == ts.counts()
    # files written before the key existed (and refusing sets now) have no "conflicts" key
    old = {"format": "rbil_jax.traces/1", "fluents": list(FL), "drop_empty": False,
           "positive": [[["red"]]], "negative": [[]]}
    assert "conflicts" not in TraceSet.from_dict(old).to_dict()
    assert TraceSet.from_dict(old) == TraceSet(FL, [[1]], [[]])
    with pytest.raises(ValueError, match="both positive and negative"):
        TraceSet.from_dict({**old, "negative": [[["red"]]]})
    with pytest.raises(ValueError, match="'conflicts' must be one of"):
        TraceSet.from_dict({**old, "conflicts": "ignore"})


def test_split_keeps_conflicts_and_duplicates_together():
    ts = TraceSet(FL, [[1]] * 3 + [[2], [4], [1, 2]], [[1], [2, 2], [4]], conflicts="keep")
    train, test = ts.split(0.5, seed=0)
    assert train.conflicts == test.conflicts == "keep"
    assert not set(train.counts()) & set(test.counts())
    merged = {**train.counts(), **test.counts()}
    assert merged == ts.counts()


# ------------------------------------------------------------------ noise helpers
def test_flip_labels_flips_about_p_and_is_deterministic():
    from rbil_jax.automata.traces import flip_labels

    ts = sample_traces(seq_dfa(), 2000, 5, seed=0, symbols=[1, 2, 4])
    noisy = flip_labels(ts, 0.1, seed=3)
    assert noisy.conflicts == "keep" and len(noisy) == len(ts)
    assert noisy == flip_labels(ts, 0.1, seed=3) and noisy != flip_labels(ts, 0.1, seed=4)
    d = seq_dfa()
    wrong = sum(d.accepts(w) for w in noisy.negative) + sum(
        not d.accepts(w) for w in noisy.positive)
    assert 150 < wrong < 250  # Binomial(2000, 0.1): mean 200, sd 13.4
    assert flip_labels(ts, 0.0) == TraceSet(FL, ts.positive, ts.negative, conflicts="keep")
    everything = flip_labels(ts, 1.0)
    assert sorted(everything.positive) == sorted(ts.negative)
    for bad in (-0.1, 1.5, "0.1", True):
        with pytest.raises(ValueError, match="probability in"):
            flip_labels(ts, bad)


def test_flip_fluents_and_observed_episodes():
    from rbil_jax.automata.traces import flip_fluents

    rng = np.random.default_rng(0)
    arr = rng.random((400, 6, 3)) < 0.3
    lengths = rng.integers(0, 7, 400)
    noisy = flip_fluents(arr, 0.2, seed=1, lengths=lengths)
    assert noisy.shape == arr.shape and noisy.dtype == bool
    inside = np.arange(6)[None, :] < lengths[:, None]
    assert not (noisy != arr)[~inside].any()
    rate = (noisy != arr)[inside].mean()
    assert 0.18 < rate < 0.22
    np.testing.assert_array_equal(noisy, flip_fluents(arr, 0.2, seed=1, lengths=lengths))
    d = seq_dfa()
    ts = TraceSet.from_episodes(arr, d, FL, prefixes=True, lengths=lengths, observed=noisy,
                                conflicts="keep")
    true = TraceSet.from_episodes(arr, d, FL, prefixes=True, lengths=lengths)
    seen = TraceSet.from_episodes(noisy, d, FL, prefixes=True, lengths=lengths,
                                  conflicts="keep")
    # labels from the true episodes, words from the observed ones
    assert len(ts.positive) == len(true.positive) and len(ts.negative) == len(true.negative)
    assert sorted(map(len, ts.positive)) == sorted(map(len, true.positive))
    assert set(ts.positive + ts.negative) == set(seen.positive + seen.negative)
    with pytest.raises(ValueError, match="same number and lengths"):
        TraceSet.from_episodes([[1, 2]], d, FL, observed=[[1]])
    with pytest.raises(ValueError, match="probability"):
        flip_fluents(arr, 2.0)
    with pytest.raises(ValueError, match=r"bool\[N, T, k\]"):
        flip_fluents(arr[0], 0.1)


def test_random_walks_have_the_positives_lengths():
    from rbil_jax.automata.traces import random_walks

    ts = TraceSet(FL, [[1, 2, 4], [1, 2, 4, 0], [1, 2, 4]], [[2]])
    walks = random_walks(ts, 500, seed=0)
    assert len(walks) == 500 and walks == random_walks(ts, 500, seed=0)
    assert {len(w) for w in walks} == {3, 4}
    assert {s for w in walks for s in w} == set(ts.alphabet())
    assert sum(len(w) == 3 for w in walks) > 250  # two of the three positives have length 3
    assert {s for w in random_walks(ts, 50, symbols=[1]) for s in w} == {1}
    with pytest.raises(ValueError, match="non-negative int"):
        random_walks(ts, -1)
    with pytest.raises(ValueError, match="symbols must be in"):
        random_walks(ts, 5, symbols=[8])
    assert random_walks(TraceSet(FL, [[]], []), 3) == [(), (), ()]
