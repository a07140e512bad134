"""Noise-tolerant state merging (edsm_noisy): EDSM at tolerance 0, the overrule bound, the
Hoeffding test, recovery under label noise, errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbil_jax.automata.dfa import accepts_symbols, equivalent, minimize, pad_symbols, random_dfa
from rbil_jax.automata.learn import learn_dfa
from rbil_jax.automata.noisy import edsm_noisy
from rbil_jax.automata.passive import build_apta, build_apta_counts, edsm
from rbil_jax.automata.traces import TraceSet, flip_labels

AB = ("a", "b")

labelled = st.dictionaries(
    keys=st.lists(st.integers(0, 2), max_size=7).map(tuple), values=st.booleans(), max_size=40
)
counted = st.dictionaries(
    keys=st.lists(st.integers(0, 2), max_size=6).map(tuple),
    values=st.tuples(st.integers(0, 3), st.integers(0, 3)).filter(lambda c: sum(c) > 0),
    min_size=1, max_size=30,
)


def apta_of(data: dict):
    words = list(data)
    syms, lengths = pad_symbols(words)
    return build_apta_counts(syms, lengths, np.array([data[w] for w in words]), 3)


@settings(max_examples=100, deadline=None)
@given(labelled, st.sampled_from([None, 0.05, 0.5]))
def test_tolerance_zero_is_edsm(data, alpha):
    words = list(data)
    labels = np.array([data[w] for w in words], dtype=bool)
    ref_t, ref_a, _ = edsm(build_apta(words, labels, 3))
    counts = np.stack([labels, ~labels], 1).astype(np.int64)
    syms, lengths = pad_symbols(words)
    t, a, info = edsm_noisy(build_apta_counts(syms, lengths, counts, 3), 0.0, alpha)
    np.testing.assert_array_equal(t, ref_t)
    np.testing.assert_array_equal(a, ref_a)
    assert info["cost"] == 0


@settings(max_examples=100, deadline=None)
@given(counted, st.sampled_from([0.0, 0.05, 0.2, 0.5]), st.sampled_from([None, 0.05, 0.3]))
def test_overruled_traces_within_the_documented_bound(data, tolerance, alpha):
    apta = apta_of(data)
    total = sum(p + q for p, q in data.values())
    irreducible = sum(min(c) for c in data.values())
    table, acc, info = edsm_noisy(apta, tolerance, alpha)
    assert info["irreducible"] == irreducible
    assert info["overrule_bound"] == irreducible + int(np.floor(tolerance * total + 1e-9))
    # the hypothesis overrules exactly its cost, and no more than the bound
    over = 0
    for w, (p, q) in data.items():
        s = 0
        for a in w:
            s = int(table[s, a])
        over += q if acc[s] else p
    assert over == info["cost"] <= info["overrule_bound"]


def test_hoeffding_test_refuses_a_repeated_disagreement_not_a_single_one():
    """The root's word and the chain 0, 00, ... are negative, 20 times and once each; [1]
    (positive) followed by 0s (negative) is folded onto the root by a merge: one positive
    against 30 negatives passes Alergia's test, five do not (both within the tolerance of
    overruled labels: 11 pairs folded, 5.5 overruled allowed)."""
    for n_pos, merged in ((1, True), (5, False)):
        data = {(): (0, 20), (1,): (n_pos, 0)}
        data.update({(0,) * k: (0, 1) for k in range(1, 11)})
        data.update({(1,) + (0,) * k: (0, 1) for k in range(1, 11)})
        table, acc, info = edsm_noisy(apta_of(data), tolerance=0.5, alpha=0.05)
        assert (table.shape[0] == 1) == merged
        assert info["cost"] == (n_pos if merged else 0)


def test_a_merge_overrules_at_most_a_tolerance_share_of_its_pairs():
    data = {(): (0, 20), (1,): (1, 0)}  # the merge folds one pair and would overrule 1 label
    table, _, info = edsm_noisy(apta_of(data), tolerance=0.5, alpha=None)
    assert table.shape[0] == 2 and info["cost"] == 0


@pytest.mark.parametrize("seed", [4, 6, 9])
def test_recovers_the_target_under_ten_percent_label_noise(seed):
    """Every word up to length 5 over two symbols, five times each, 10% of the labels flipped:
    edsm_noisy identifies the target (measured while writing: 9 of seeds 0-9, these among them);
    with tolerance 0 it overrules only the traces labelled both ways."""
    target = minimize(random_dfa(np.random.default_rng(seed), 4, AB))
    words = [w for n in range(6) for w in itertools.product([1, 2], repeat=n)] * 5
    acc = accepts_symbols(target, words)
    ts = TraceSet(AB, [w for w, y in zip(words, acc, strict=True) if y],
                  [w for w, y in zip(words, acc, strict=True) if not y])
    noisy = flip_labels(ts, 0.1, seed=seed)
    dfa, info = learn_dfa(noisy, "edsm_noisy", return_info=True)
    assert equivalent(dfa, target, symbols=[1, 2])[0]
    assert info["n_overruled"] == info["cost"] <= info["overrule_bound"]
    _, strict = learn_dfa(noisy, "edsm_noisy", tolerance=0.0, return_info=True)
    assert strict["n_overruled"] == noisy.summary()["n_minority"]


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"tolerance": 1.0}, r"tolerance must be in \[0, 1\)"),
        ({"tolerance": -0.1}, r"tolerance must be in \[0, 1\)"),
        ({"tolerance": "x"}, r"tolerance must be in \[0, 1\)"),
        ({"alpha": 0.0}, r"alpha must be None or in \(0, 1\)"),
        ({"alpha": True}, r"alpha must be None or in \(0, 1\)"),
        ({"noise": 0.1}, "unknown options"),
    ],
)
def test_bad_parameters_raise(opts, match):
    ts = TraceSet(AB, [[1], [1, 2]], [[2], [1]], conflicts="keep")
    with pytest.raises(ValueError, match=match):
        learn_dfa(ts, "edsm_noisy", **opts)
    with pytest.raises(ValueError, match="APTA with counts"):
        edsm_noisy(build_apta([(1,)], [True], 3))
