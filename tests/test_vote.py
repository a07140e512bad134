"""The vote oracle: ``TraceSet.voted`` and L* with ``oracle="vote"`` on noisy labels."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbil_jax.automata.dfa import accepts_symbols, equivalent, minimize, random_dfa
from rbil_jax.automata.learn import (
    ALGORITHMS,
    ORACLES,
    learn_dfa,
    noise_tolerant,
    tolerates_conflicts,
)
from rbil_jax.automata.traces import TraceSet, flip_labels

AB = ("a", "b")

counted = st.dictionaries(
    keys=st.lists(st.integers(1, 3), max_size=5).map(tuple),
    values=st.tuples(st.integers(0, 6), st.integers(0, 6)).filter(lambda c: sum(c) > 0),
    min_size=1, max_size=20,
)


def from_counts(data: dict) -> TraceSet:
    pos = [w for w, (k, _) in data.items() for _ in range(k)]
    neg = [w for w, (_, j) in data.items() for _ in range(j)]
    return TraceSet(AB, pos, neg, conflicts="keep")


def tail(n: int, k: int, p: float) -> float:
    """``P(Binomial(n, p) >= k)`` by the sum, for the check."""
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k, n + 1))


@settings(max_examples=100, deadline=None)
@given(counted, st.sampled_from([0.0, 0.1, 0.3]), st.sampled_from([0.01, 0.2]))
def test_voted_labels_follow_the_stated_rule(data, noise, alpha):
    voted = from_counts(data).voted(noise, alpha)
    assert voted.conflicts == "refuse" and not voted.conflicting()
    c = voted.counts()
    for w, (k, j) in data.items():
        n = k + j
        positive = k > j and (noise == 0 or tail(n, k, noise) <= alpha / len(data) * (1 + 1e-9))
        assert c[w] == ((n, 0) if positive else (0, n)), (w, k, j)


def test_majority_with_ties_negative_and_the_noise_test():
    ts = from_counts({(1,): (3, 1), (2,): (2, 2), (1, 2): (1, 0), (2, 1): (40, 10)})
    assert ts.voted().labels() == {(1,): True, (2,): False, (1, 2): True, (2, 1): True}
    # one positive vote in one is what a 20% flip rate gives a negative 20% of the time; 40
    # of 50 is not, even at the level 0.01 / 4 of four distinct traces
    strict = ts.voted(noise=0.2, alpha=0.01).labels()
    assert strict == {(1,): False, (2,): False, (1, 2): False, (2, 1): True}
    # 6 of 6 positive: P = 0.2**6 = 6.4e-5 passes a level 0.01 / 4, not 0.001 / 4
    six = from_counts({(1,): (6, 0), (2,): (0, 1), (1, 1): (0, 1), (2, 2): (0, 1)})
    assert six.voted(noise=0.2, alpha=0.01).labels()[(1,)]
    assert not six.voted(noise=0.2, alpha=0.0001).labels()[(1,)]


@pytest.mark.parametrize("kwargs, match", [
    ({"noise": 0.5}, r"noise must be a number in \[0, 0.5\)"),
    ({"noise": -0.1}, r"noise must be a number in \[0, 0.5\)"),
    ({"noise": True}, r"noise must be a number in \[0, 0.5\)"),
    ({"alpha": 0.0}, r"alpha must be a number in \(0, 1\)"),
    ({"alpha": "x"}, r"alpha must be a number in \(0, 1\)"),
])
def test_bad_vote_parameters_raise(kwargs, match):
    ts = from_counts({(1,): (1, 1)})
    with pytest.raises(ValueError, match=match):
        ts.voted(**kwargs)
    with pytest.raises(ValueError, match=match):
        learn_dfa(ts, "lstar", oracle="vote", **kwargs)


def test_vote_parameters_take_numpy_floats():
    """The vote's checker is the noise-tolerant learners' (``traces.number_in``): a numpy float
    is a number, as ``edsm_noisy``'s tolerance check already took it."""
    ts = from_counts({(1,): (3, 1), (2,): (0, 2)})
    assert ts.voted(noise=np.float32(0.2), alpha=np.float64(0.01)).labels() == \
        ts.voted(noise=0.2, alpha=0.01).labels()


def test_vote_options_need_the_vote_oracle():
    ts = TraceSet(AB, [[1]], [[2]])
    with pytest.raises(ValueError, match=r"options \['noise'\] are for oracle='vote'"):
        learn_dfa(ts, "lstar", oracle="closed", noise=0.1)
    with pytest.raises(ValueError, match="labelled both positive and negative"):
        learn_dfa(from_counts({(1,): (2, 1)}), "lstar", oracle="closed")


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("oracle", ORACLES)
def test_the_noise_tolerant_form_learns_from_conflicting_labels(algorithm, oracle):
    """Every learner's form takes the conflicting set its exact form refuses: L* votes, an
    exact passive learner becomes MaxSAT, a tolerant learner stays itself."""
    alg, orc = noise_tolerant(algorithm, oracle)
    assert tolerates_conflicts(alg, orc)
    if tolerates_conflicts(algorithm, oracle):
        assert (alg, orc) == (algorithm, oracle)
    else:
        assert (alg, orc) == (("lstar", "vote") if algorithm == "lstar" else ("maxsat", oracle))
    ts = from_counts({(1,): (5, 1), (2,): (0, 4), (1, 2): (1, 3)})
    dfa = learn_dfa(ts, alg, oracle=orc)
    assert accepts_symbols(dfa, [(1,), (2,), (1, 2)]).tolist() == [True, False, False]


def test_noise_tolerant_refuses_an_unknown_learner():
    with pytest.raises(ValueError, match="unknown algorithm 'dfa-identify'"):
        noise_tolerant("dfa-identify")


def _target_set(seed: int, copies: int) -> tuple:
    target = minimize(random_dfa(np.random.default_rng(seed), 4, AB))
    words = [w for n in range(6) for w in itertools.product([1, 2], repeat=n)] * copies
    acc = accepts_symbols(target, words)
    ts = TraceSet(AB, [w for w, y in zip(words, acc, strict=True) if y],
                  [w for w, y in zip(words, acc, strict=True) if not y])
    return target, ts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_without_noise_vote_is_the_closed_oracle(seed):
    _, ts = _target_set(seed, 1)
    closed = learn_dfa(ts, "lstar", oracle="closed")
    voted, info = learn_dfa(ts, "lstar", oracle="vote", return_info=True)
    assert equivalent(voted, closed)[0]
    assert info["oracle"] == "vote" and info["n_overruled"] == 0 and info["overruled"] == []


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vote_recovers_the_target_under_twenty_percent_noise(seed):
    """Every word up to length 5, 40 times each, 20% of the labels flipped: the vote gives
    every word its true label, so L* learns the target and overrules exactly the flips."""
    target, ts = _target_set(seed, 40)
    noisy = flip_labels(ts, 0.2, seed=seed)
    assert noisy.conflicting()
    dfa, info = learn_dfa(noisy, "lstar", oracle="vote", noise=0.22, return_info=True)
    assert equivalent(dfa, target, symbols=[1, 2])[0]
    words, counts = noisy.words_and_counts()
    truth = accepts_symbols(target, words)
    flips = int(np.where(truth, counts[:, 1], counts[:, 0]).sum())
    assert info["n_overruled"] == flips > 0
    assert all(o["label"] != bool(accepts_symbols(target, [noisy_word(o, AB)])[0])
               for o in info["overruled"])


def noisy_word(entry: dict, fluents: tuple) -> tuple[int, ...]:
    """An ``overruled`` entry's trace (fluent-name lists) back as a symbol word."""
    return tuple(sum(1 << fluents.index(f) for f in step) for step in entry["trace"])


def test_the_pipeline_learns_with_the_vote_oracle_and_its_options():
    """``ImitationConfig(oracle="vote", dfa_options=...)`` takes label noise, and stage 3
    learns with those options (a flip-rate bound that keeps a twice-flipped negative out)."""
    from rbil_jax.pipeline import ImitationConfig, stages

    cfg = ImitationConfig(game="sapientino", label_noise=0.2, oracle="vote",
                          dfa_options={"noise": 0.22})
    assert stages.learner_options(cfg) == {"algorithm": "lstar", "oracle": "vote",
                                           "passive": "rpni", "noise": 0.22}
    fl = ("red", "green", "blue", "bad_beep")
    rgb = (1, 2, 4)
    # (4,): two positive labels and no negative one, which a 22% flip rate gives a negative
    # trace 4.8% of the time, above the level 0.01 / 4 of 4 distinct traces
    ts = TraceSet(fl, [rgb] * 30 + [(1,), (2,)] * 2 + [(4,)] * 2,
                  [rgb] * 5 + [(1,), (2,)] * 20, conflicts="keep")
    learned = stages.learn(cfg, ts)
    assert learned.info["oracle"] == "vote" and learned.info["n_overruled"] == 5 + 4 + 2
    words = [rgb, (1,), (2,), (4,)]
    assert accepts_symbols(learned.dfa, words).tolist() == [True, False, False, False]
    plain = stages.learn(ImitationConfig(game="sapientino", label_noise=0.2, oracle="vote"), ts)
    assert plain.info["n_overruled"] == 5 + 4  # the majority: (4,) is positive
    assert accepts_symbols(plain.dfa, words).tolist() == [True, False, False, True]
