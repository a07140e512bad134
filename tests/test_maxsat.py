"""MaxSAT learning from noisy labels: minimum overruled traces (brute force), the size criteria,
the robust clique's soundness, few negatives, the time limit, errors."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rbil_jax.automata import maxsat as M
from rbil_jax.automata.dfa import DFA, equivalent, minimize, pad_symbols, random_dfa
from rbil_jax.automata.learn import learn_dfa
from rbil_jax.automata.passive import build_apta_counts
from rbil_jax.automata.traces import TraceSet, flip_labels, random_walks, sample_traces

AB = ("a", "b")

# words over 2 local symbols with (times positive, times negative) counts, conflicts allowed
counted = st.dictionaries(
    keys=st.lists(st.integers(0, 1), max_size=4).map(tuple),
    values=st.tuples(st.integers(0, 2), st.integers(0, 2)).filter(lambda c: sum(c) > 0),
    min_size=1, max_size=8,
)


def apta_of(data: dict) -> M.APTA:
    words = list(data)
    syms, lengths = pad_symbols(words)
    return build_apta_counts(syms, lengths, np.array([data[w] for w in words]), 2)


def tables(n: int, m: int = 2):
    for flat in itertools.product(range(n), repeat=n * m):
        yield np.array(flat).reshape(n, m)


def cost_of(table: np.ndarray, data: dict, acc: np.ndarray | None = None) -> int:
    """Overruled traces of a table: with ``acc``, that acceptance; else each state's best."""
    finals: dict[int, list[int]] = {}
    for w, (p, q) in data.items():
        s = 0
        for a in w:
            s = int(table[s, a])
        c = finals.setdefault(s, [0, 0])
        c[0] += p
        c[1] += q
    if acc is None:
        return sum(min(p, q) for p, q in finals.values())
    return sum(q if acc[s] else p for s, (p, q) in finals.items())


def brute_min_cost(data: dict, n: int) -> int:
    return min(cost_of(t, data) for t in tables(n))


# ------------------------------------------------------------------ minimum overruled traces
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.sampled_from([True, False]))
def test_maxsat_minimum_overruled_matches_brute_force(data, clique):
    apta = apta_of(data)
    for n in (1, 2, 3):
        res = M.solve_size(apta, n, None, clique=clique)
        assert res.status == "optimal"
        assert res.cost == brute_min_cost(data, n)
        # the returned DFA overrules exactly that many traces
        assert cost_of(res.table, data, res.accepting) == res.cost


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.integers(0, 6))
def test_budget_and_robust_clique_keep_the_optimum_within_the_budget(data, budget):
    """With a budget the robust clique is fixed and heavy labels made hard: still exact when
    the optimum is within the budget, and 'over_budget' exactly when it is not."""
    apta = apta_of(data)
    for n in (2, 3):
        best = brute_min_cost(data, n)
        res = M.solve_size(apta, n, budget)
        if best <= budget:
            assert res.status == "optimal" and res.cost == best
        else:
            assert res.status == "over_budget" and res.cost > budget


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted)
def test_merge_lower_bound_is_sound(data):
    """Every DFA (<= 3 states) in which two nodes reach one state overrules at least the
    irreducible traces plus merge_lower_bound of them."""
    apta = apta_of(data)
    words = sorted({w[:t] for w in data for t in range(len(w) + 1)}, key=lambda w: (len(w), w))
    irr = M.irreducible_cost(apta)
    pairs = list(itertools.combinations(range(min(apta.n_nodes, 6)), 2))
    bounds = {(u, v): M.merge_lower_bound(apta, u, v) for u, v in pairs}
    for n in (2, 3):
        for t in tables(n):
            state = {}
            for i, w in enumerate(words):
                s = 0
                for a in w:
                    s = int(t[s, a])
                state[i] = s
            c = cost_of(t, data)
            for (u, v), lb in bounds.items():
                if state[u] == state[v]:
                    assert c >= irr + lb


def test_robust_clique_for_no_noise_is_a_conflict_clique():
    target = minimize(random_dfa(np.random.default_rng(1), 4, AB))
    ts = sample_traces(target, 150, 8, seed=0)
    words, c = ts.words_and_counts()
    syms, lengths = pad_symbols(words)
    apta = build_apta_counts(syms, lengths, c, 4)
    clique = M.robust_clique(apta, 0)
    assert 2 <= len(clique) <= target.n_states
    for u, v in itertools.combinations(clique, 2):
        assert M.merge_lower_bound(apta, u, v) > 0


# ------------------------------------------------------------------ size criteria
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.sampled_from([0.1, 0.2, 0.3]))
def test_noise_criterion_is_the_smallest_size_within_the_bound(data, eps):
    apta = apta_of(data)
    total = sum(p + q for p, q in data.values())
    budget = int(np.floor(eps * total + 1e-9))
    costs = {n: brute_min_cost(data, n) for n in (1, 2, 3)}
    ok = [n for n in (1, 2, 3) if costs[n] <= budget]
    if M.irreducible_cost(apta) > budget or not ok:
        with pytest.raises(RuntimeError):
            M.maxsat_identify(apta, noise=eps, max_states=3)
        return
    table, acc, info = M.maxsat_identify(apta, noise=eps, max_states=3)
    assert info["maxsat_states"] == ok[0] and info["cost"] == costs[ok[0]]
    assert info["budget"] == budget and info["optimal"] and info["criterion"] == "noise"
    assert cost_of(table, data, acc) == info["cost"]


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted)
def test_mdl_criterion_picks_the_shortest_description(data):
    apta = apta_of(data)
    total = sum(p + q for p, q in data.values())
    bits = {n: M.description_length(n, 2, brute_min_cost(data, n), total) for n in (1, 2, 3)}
    want = min(bits, key=lambda n: (bits[n], n))
    table, acc, info = M.maxsat_identify(apta, noise=None, max_states=3)
    assert info["criterion"] == "mdl"
    assert info["description_length_bits"] == pytest.approx(bits[want])
    assert info["cost"] == brute_min_cost(data, want)
    assert cost_of(table, data, acc) == info["cost"]


def test_description_length():
    assert M.description_length(1, 4, 0, 10) == 1.0
    assert M.description_length(2, 4, 0, 10) == pytest.approx(2 * 4 * 1 + 2)
    # naming 1 of 10 traces costs log2(10) bits
    assert M.description_length(2, 4, 1, 10) - M.description_length(2, 4, 0, 10) == (
        pytest.approx(np.log2(10)))


# ------------------------------------------------------------------ through learn_dfa
def complete_sample(target: DFA, max_len: int) -> TraceSet:
    from rbil_jax.automata.dfa import accepts_symbols

    words = [w for n in range(max_len + 1) for w in itertools.product(range(4), repeat=n)]
    acc = accepts_symbols(target, words)
    return TraceSet(target.fluents, [w for w, y in zip(words, acc, strict=True) if y],
                    [w for w, y in zip(words, acc, strict=True) if not y], conflicts="keep")


@pytest.mark.parametrize("seed", [0, 1])
def test_without_noise_maxsat_equals_the_sat_learner(seed):
    target = minimize(random_dfa(np.random.default_rng(seed), 3, AB))
    ts = complete_sample(target, 3)
    sat = learn_dfa(TraceSet(AB, ts.positive, ts.negative), "sat")
    for noise in (0.0, None):
        dfa, info = learn_dfa(ts, "maxsat", noise=noise, return_info=True)
        assert equivalent(dfa, sat)[0] and dfa.n_states == sat.n_states
        assert info["n_overruled"] == 0 and info["overruled"] == [] and info["optimal"]


def test_noisy_labels_overruled_and_listed():
    target = minimize(random_dfa(np.random.default_rng(0), 3, AB))
    clean = sample_traces(target, 200, 8, seed=1)
    noisy = flip_labels(clean, 0.05, seed=0)
    dfa, info = learn_dfa(noisy, "maxsat", return_info=True)  # MDL
    json.dumps(info, allow_nan=False)
    assert equivalent(dfa, target)[0]  # measured while writing: MDL recovers it
    assert info["n_overruled"] == info["cost"] == sum(o["count"] for o in info["overruled"])
    for o in info["overruled"]:
        assert dfa.accepts([set(s) for s in o["trace"]]) != o["label"]
        c = noisy.counts()[tuple(sum(1 << AB.index(f) for f in s) for s in o["trace"])]
        assert o["count"] == (c[0] if o["label"] else c[1])
    # the truth overrules every flipped label, the optimum no more than that
    wrong = sum(not target.accepts(w) for w in noisy.positive) + sum(
        target.accepts(w) for w in noisy.negative)
    assert info["n_overruled"] <= wrong


def test_time_limit_returns_the_best_so_far():
    target = minimize(random_dfa(np.random.default_rng(0), 3, AB))
    noisy = flip_labels(sample_traces(target, 200, 8, seed=1), 0.05, seed=0)
    dfa, info = learn_dfa(noisy, "maxsat", noise=0.05, time_limit=1e-3, return_info=True)
    assert info["timed_out"] and not info["optimal"] and info["fallback"] == "incumbent"
    assert info["n_overruled"] == info["cost"]
    assert any(s["status"] == "timeout" for s in info["sizes"])


# ------------------------------------------------------------------ few negatives
def test_few_negatives_smallest_dfa_accepting_the_fewest_walks():
    """Positives hard, random walks soft: for each size, the fewest walks accepted by a DFA
    that accepts every positive and rejects every given negative (brute force); the size by
    MDL over the walks."""
    pos = [(1,), (1, 2, 1), (1, 1, 2)]
    neg = [(2,)]
    ts = TraceSet(AB, pos, neg)
    walks = random_walks(ts, 40, seed=3)
    local = {1: 0, 2: 1}
    hard = {tuple(local[s] for s in w): y
            for w, y in [(w, True) for w in pos] + [(w, False) for w in neg]}
    wl = [tuple(local[s] for s in w) for w in walks]

    def walks_accepted(table, acc):
        def end(w):
            q = 0
            for a in w:
                q = int(table[q, a])
            return q
        if any(bool(acc[end(w)]) != y for w, y in hard.items()):
            return None
        return sum(bool(acc[end(w)]) for w in wl)

    best = {}
    for n in (1, 2, 3):
        vals = [walks_accepted(t, a)
                for t in tables(n) for a in itertools.product([0, 1], repeat=n)]
        vals = [v for v in vals if v is not None]
        best[n] = min(vals) if vals else None
    bits = {n: M.description_length(n, 2, c, len(wl)) for n, c in best.items() if c is not None}
    want = min(bits, key=lambda n: (bits[n], n))
    dfa, info = learn_dfa(ts, "maxsat", random_walks=40, seed=3, max_states=3, return_info=True)
    assert info["walks_accepted"] == best[want] and info["maxsat_states"] == want
    assert info["n_overruled"] == 0 and info["random_walks"] == 40
    assert all(dfa.accepts(w) for w in pos) and not any(dfa.accepts(w) for w in neg)
    with pytest.raises(ValueError, match="random_walks is for maxsat"):
        learn_dfa(TraceSet(AB, [[1]], [[1]], conflicts="keep"), "maxsat", random_walks=5)


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    "opts, match",
    [
        ({"noise": 1.0}, "noise must be None or in"),
        ({"noise": "0.1"}, "noise must be None or in"),
        ({"max_states": 0}, "max_states must be"),
        ({"time_limit": -1}, "time_limit must be"),
        ({"solver": "cadical153"}, r"unknown RC2 solver 'cadical153'; valid: \['g3'"),
        ({"random_walks": -2}, "non-negative int"),
        ({"tolerance": 0.1}, "unknown options"),
    ],
)
def test_bad_parameters_raise_value_errors(opts, match):
    ts = TraceSet(AB, [[1], [1, 2]], [[2], [1]], conflicts="keep")
    with pytest.raises(ValueError, match=match):
        learn_dfa(ts, "maxsat", **opts)


def test_infeasible_noise_bounds_raise_runtime_errors():
    ts = TraceSet(AB, [[1]] * 3 + [[2]], [[1]] * 2 + [[1, 2]], conflicts="keep")
    with pytest.raises(RuntimeError, match="more than the noise bound allows"):
        learn_dfa(ts, "maxsat", noise=0.1)  # [1] is labelled both ways: 2 always overruled
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    clean = TraceSet(AB, *(sample_traces(target, 100, 8, seed=0).positive,
                           sample_traces(target, 100, 8, seed=0).negative), conflicts="keep")
    with pytest.raises(RuntimeError, match="at most 1 states"):
        learn_dfa(clean, "maxsat", noise=0.0, max_states=1)


def test_options_are_checked_even_when_there_is_nothing_to_learn():
    empty = TraceSet(AB, [[]], [[]], conflicts="keep")
    with pytest.raises(ValueError, match="noise must be"):
        learn_dfa(empty, "maxsat", noise=2)
    with pytest.raises(ValueError, match="tolerance must be"):
        learn_dfa(empty, "edsm_noisy", tolerance=2)
    dfa, info = learn_dfa(empty, "maxsat", return_info=True)
    assert dfa.n_states == 1 and info["n_overruled"] == 1


# ------------------------------------------------------------------ sinks after learning
def _taken(table: np.ndarray, data: dict) -> set[tuple[int, int]]:
    """The transitions some prefix of some word takes (a plain walk)."""
    out = set()
    for w in data:
        s = 0
        for a in w:
            out.add((s, int(a)))
            s = int(table[s, a])
    return out


def _live(table: np.ndarray, acc: np.ndarray) -> set[int]:
    """States from which an accepting state is reachable (a plain search from each)."""
    def reaches(q: int) -> bool:
        seen, stack = {q}, [q]
        while stack:
            s = stack.pop()
            if acc[s]:
                return True
            for t in table[s]:
                if int(t) not in seen:
                    seen.add(int(t))
                    stack.append(int(t))
        return False
    return {q for q in range(len(acc)) if reaches(q)}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(counted, st.integers(1, 3), st.data())
def test_sink_ties_never_overrule_more_and_stop_at_a_fixpoint(data, n, draw):
    """Checked against plain walks of the words: the costs before and after; transitions no
    word takes go to the sink; and no transition a word takes into a live state could go to
    the sink without overruling more (the fixpoint)."""
    from rbil_jax.automata.passive import sink_ties

    table = np.array(draw.draw(st.lists(st.integers(0, n - 1), min_size=2 * n, max_size=2 * n)),
                     np.int32).reshape(n, 2)
    acc = np.array(draw.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    res = sink_ties(apta_of(data), table, acc)
    t, a = res.table, res.accepting
    assert t.shape == (n + 1, 2) and (t[n] == n).all() and not a[n]
    np.testing.assert_array_equal(a[:n], acc)
    assert res.cost_before == cost_of(table, data, acc)
    assert res.cost == cost_of(t, data, a) <= res.cost_before
    taken, live = _taken(t, data), _live(t, a)
    for q in range(n):
        for s in range(2):
            if (q, s) not in _taken(table, data):
                assert t[q, s] == n  # no evidence: the sink
            elif (q, s) in taken and int(t[q, s]) in live:
                moved = t.copy()
                moved[q, s] = n
                assert cost_of(moved, data, a) > res.cost
    assert res.untaken == sum(int(table[q, s]) != n for q in range(n) for s in range(2)
                              if (q, s) not in _taken(table, data))
