"""MaxSAT's local-search incumbent: its label counts against a host loop, its optimum against
brute force on tiny sets, its size criterion, determinism, errors, and its use by maxsat."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_maxsat import apta_of, brute_min_cost, cost_of, counted

from rbil_jax.automata import local_search as LS
from rbil_jax.automata.dfa import minimize, pad_symbols, random_dfa
from rbil_jax.automata.learn import _best_heuristic, learn_dfa
from rbil_jax.automata.maxsat import description_length
from rbil_jax.automata.noisy import edsm_noisy
from rbil_jax.automata.passive import build_apta_counts
from rbil_jax.automata.traces import flip_labels, sample_traces

AB = ("a", "b")


def traces_apta(ts):
    """The APTA with counts of a trace set, over its global symbols."""
    words, counts = ts.words_and_counts()
    syms, lengths = pad_symbols(words)
    return build_apta_counts(syms, lengths, counts, 1 << len(ts.fluents))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_counts_match_a_host_loop(data, n, seed):
    """Each table's per-state labels are those of running every word through it by hand."""
    apta = apta_of(data)
    tree = LS.LabelTree(apta)
    tables = np.random.default_rng(seed).integers(0, n, (4, n, apta.n_symbols))
    pos, neg = tree.counts(tables)
    for k, table in enumerate(tables):
        want = np.zeros((n, 2))
        for w, (p, q) in data.items():
            s = 0
            for a in w:
                s = int(table[s, a])
            want[s] += (p, q)
        np.testing.assert_array_equal(np.stack([pos[k], neg[k]], 1), want)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.integers(2, 3))
def test_search_reaches_the_brute_force_optimum_on_tiny_sets(data, n):
    fit = LS.search_size(LS.LabelTree(apta_of(data)), n, np.random.default_rng(0))
    assert fit.cost == brute_min_cost(data, n)
    assert fit.cost == cost_of(fit.table, data, fit.accepting)  # majority acceptance


def test_search_finds_a_noisy_target_and_is_deterministic():
    target = minimize(random_dfa(np.random.default_rng(3), 4, AB))
    noisy = flip_labels(sample_traces(target, 400, 10, seed=2), 0.1, seed=1)
    wrong = sum(not target.accepts(w) for w in noisy.positive) + sum(
        target.accepts(w) for w in noisy.negative)
    apta = traces_apta(noisy)
    a = LS.mdl_local_search(apta, seed=5)
    b = LS.mdl_local_search(apta, seed=5)
    np.testing.assert_array_equal(a.table, b.table)
    assert a.cost == b.cost and a.cost <= wrong  # fits at least as well as the truth


def test_mdl_keeps_the_shortest_description_among_its_sizes():
    target = minimize(random_dfa(np.random.default_rng(1), 3, AB))
    noisy = flip_labels(sample_traces(target, 300, 8, seed=0), 0.1, seed=0)
    apta = traces_apta(noisy)
    total = int(apta.counts.sum())
    fit = LS.mdl_local_search(apta, seed=0)
    n = fit.table.shape[0]
    bits = description_length(n, apta.n_symbols, fit.cost, total)
    tree = LS.LabelTree(apta)
    for k in range(1, n + 3):  # the sizes it tried (patience 2) do no better
        other = LS.search_size(tree, k, np.random.default_rng(0))
        assert bits <= description_length(k, apta.n_symbols, other.cost, total) + 1e-9


def test_a_past_deadline_begins_no_size_beyond_one():
    apta = apta_of({(0, 1): (3, 0), (1,): (0, 3), (0,): (0, 2)})
    fit = LS.mdl_local_search(apta, deadline=0.0)
    assert fit.table.shape[0] == 1


@pytest.mark.parametrize("kw", [{"patience": 0}, {"patience": True}, {"max_states": 0},
                                {"max_states": 1.5}])
def test_bad_arguments_raise(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        LS.mdl_local_search(apta_of({(0,): (1, 0)}), **kw)


def test_an_apta_without_counts_is_refused():
    apta = apta_of({(0,): (1, 0)})
    with pytest.raises(ValueError, match="counts"):
        LS.LabelTree(type(apta)(apta.delta, apta.label, apta.parent, apta.parent_sym, None))


def test_maxsat_incumbent_is_the_shortest_of_edsm_noisy_and_the_search():
    target = minimize(random_dfa(np.random.default_rng(2), 4, AB))
    noisy = flip_labels(sample_traces(target, 300, 10, seed=3), 0.15, seed=2)
    apta = traces_apta(noisy)
    total, m = int(apta.counts.sum()), apta.n_symbols

    def bits(table, cost):
        return description_length(table.shape[0] + int((table < 0).any()), m, cost, total)

    table, _, cost = _best_heuristic(apta, None, 0, None)
    fit = LS.mdl_local_search(apta, seed=0)
    assert bits(table, cost) <= bits(fit.table, fit.cost) + 1e-9
    for tol in (0.05, 0.1, 0.2):
        t, _, e = edsm_noisy(apta, tol)
        assert bits(table, cost) <= bits(t, e["cost"]) + 1e-9
    # and a maxsat that runs out of time returns a DFA no longer than it
    _, info = learn_dfa(noisy, "maxsat", time_limit=1e-3, return_info=True)
    assert info["fallback"] == "incumbent" and math.isfinite(info["description_length_bits"])


def test_batches_give_the_same_scores(monkeypatch):
    """Splitting the neighbours into batches (large alphabets) changes no score."""
    apta = apta_of({(0, 1, 1): (3, 1), (1,): (0, 3), (0, 0): (2, 2), (1, 0, 1): (1, 0)})
    tree = LS.LabelTree(apta)
    tables = LS._neighbours(np.array([[1, 0], [2, 1], [0, 2]]), np.ones((3, 2), bool))
    whole = LS._scores(tree, tables)
    monkeypatch.setattr(LS, "_BATCH", apta.n_nodes * 2)  # two tables per batch
    parts = LS._scores(tree, tables)
    np.testing.assert_array_equal(whole[0], parts[0])
    np.testing.assert_array_equal(whole[1], parts[1])
    assert len(tables) == 3 * 2 * 2
