"""Tests of the DFA table, its jittable step/run, and the host algorithms."""

import itertools
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rbil_jax
from rbil_jax.automata import dfa as D

FLUENTS = ("a", "b")


def words(n_symbols, max_len):
    for n in range(max_len + 1):
        yield from itertools.product(range(n_symbols), repeat=n)


def seq_dfa():
    """a then b (anything else in between ignored): accept after seeing a, later b."""
    # states: 0 start, 1 seen a, 2 seen a then b (accepting, absorbing)
    t = np.zeros((3, 4), np.int32)
    for s in range(4):
        a, b = s & 1, (s >> 1) & 1
        t[0, s] = 1 if a else 0
        t[1, s] = 2 if b else 1
        t[2, s] = 2
    return D.DFA.create(t, [False, False, True], 0, FLUENTS)


@st.composite
def random_dfas(draw, max_states=6, k=2):
    n = draw(st.integers(1, max_states))
    seed = draw(st.integers(0, 2**31 - 1))
    return D.random_dfa(np.random.default_rng(seed), n, ("a", "b", "c")[:k])


def test_symbol_encoding():
    assert rbil_jax.symbol(set(), FLUENTS) == 0
    assert rbil_jax.symbol({"a"}, FLUENTS) == 1
    assert rbil_jax.symbol(["b"], FLUENTS) == 2
    assert rbil_jax.symbol({"a", "b"}, FLUENTS) == 3
    assert D.valuation(3, FLUENTS) == {"a", "b"}
    with pytest.raises(ValueError, match="unknown fluent 'c'"):
        rbil_jax.symbol({"c"}, FLUENTS)
    with pytest.raises(ValueError, match="out of range"):
        rbil_jax.symbol(4, FLUENTS)


def test_accepts_host():
    d = seq_dfa()
    assert d.accepts([{"a"}, {"b"}])
    assert d.accepts([{"a"}, set(), {"a", "b"}])
    assert not d.accepts([{"b"}, {"a"}])
    assert not d.accepts([])
    assert d.accepts([1, 2])
    np.testing.assert_array_equal(
        d.accepts_batch([[{"a"}, {"b"}], [{"b"}], [], [3, 3]]), [True, False, False, True]
    )


@pytest.mark.parametrize("use_jit", [False, True])
def test_step_run_jit_vmap(use_jit):
    d = seq_dfa().jax()
    run = jax.jit(D.DFA.run) if use_jit else D.DFA.run
    q = run(d, jnp.array([1, 0, 2], jnp.int32))
    chex.assert_shape(q, ())
    chex.assert_type(q, jnp.int32)
    assert int(q) == 2
    # ragged batch through vmap with lengths
    syms = jnp.array([[1, 2, 0], [2, 1, 0], [1, 0, 0]], jnp.int32)
    lengths = jnp.array([2, 2, 1], jnp.int32)
    qs = jax.vmap(lambda s, n: d.run(s, n))(syms, lengths)
    np.testing.assert_array_equal(np.asarray(qs), [2, 1, 1])
    # step broadcasts and is one gather
    np.testing.assert_array_equal(
        np.asarray(d.step(jnp.array([0, 1, 2]), jnp.array([1, 2, 0]))), [1, 2, 2]
    )
    # a DFA is a pytree: it can be passed through jit as an argument
    f = jax.jit(lambda dfa, s: dfa.is_accepting(dfa.step(dfa.initial, s)))
    assert not bool(f(d, jnp.int32(1)))


@settings(max_examples=40, deadline=None)
@given(random_dfas(k=2), st.lists(st.lists(st.integers(0, 3), max_size=6), max_size=8))
def test_pad_symbols_and_padded_walk_match_a_plain_loop(d, traces):
    syms, lengths = D.pad_symbols(traces)
    chex.assert_type([syms, lengths], [np.int32, np.int32])
    chex.assert_shape(syms, (len(traces), max(map(len, traces), default=0)))
    for row, n, tr in zip(syms, lengths, traces, strict=True):
        assert list(row[:n]) == tr and not row[n:].any()
    expect = [d.run_host(tr) for tr in traces]
    np.testing.assert_array_equal(D.final_states(d, traces), np.asarray(expect, np.int32))
    np.testing.assert_array_equal(
        D.accepts_padded(d, syms, lengths), [d.accepts(tr) for tr in traces]
    )
    np.testing.assert_array_equal(D.walk_padded(d.transitions, syms, lengths), expect)


def test_create_validation():
    t = np.zeros((2, 4), np.int32)
    with pytest.raises(ValueError, match="columns"):
        D.DFA.create(np.zeros((2, 3), np.int32), [True, False], 0, FLUENTS)
    with pytest.raises(ValueError, match="out of range"):
        D.DFA.create(t + 2, [True, False], 0, FLUENTS)
    with pytest.raises(ValueError, match="duplicate"):
        D.DFA.create(t, [True, False], 0, ("a", "a"))
    with pytest.raises(ValueError, match="initial"):
        D.DFA.create(t, [True, False], 5, FLUENTS)
    with pytest.raises(ValueError, match="accepting"):
        D.DFA.create(t, [True], 0, FLUENTS)


def test_json_roundtrip_and_errors(tmp_path):
    d = seq_dfa()
    path = tmp_path / "d.json"
    d.to_json(str(path))
    e = D.DFA.from_json(str(path))
    assert e.fluents == d.fluents
    np.testing.assert_array_equal(e.transitions, d.transitions)
    np.testing.assert_array_equal(e.accepting, d.accepting)
    good = d.to_dict()
    cases = {
        "missing keys": {k: v for k, v in good.items() if k != "accepting"},
        "out of range": {**good, "transitions": [[0, 0, 0, 9]] * 3},
        "different lengths": {**good, "transitions": [[0, 0, 0, 0], [0, 0], [0, 0, 0, 0]]},
        "duplicate": {**good, "fluents": ["a", "a"]},
        "booleans": {**good, "accepting": [0, 1, 0]},
        "integers": {**good, "transitions": [[0, 0.5, 0, 0]] * 3},
    }
    for msg, bad in cases.items():
        with pytest.raises(ValueError, match=msg):
            D.DFA.from_json(json.dumps(bad))
    with pytest.raises(ValueError, match="invalid DFA JSON"):
        D.DFA.from_json("{not json")
    with pytest.raises(ValueError, match="cannot read"):
        D.DFA.from_json(str(tmp_path / "missing.json"))


def test_dot_labels_are_formulas():
    dot = seq_dfa().to_dot()
    assert '"a"' in dot and '"b"' in dot  # 0 -a-> 1, 1 -b-> 2
    assert '"!a"' in dot  # 0 self-loop on !a (symbols 0 and 2) is drawn, not only ∅
    assert "label=\"true\"" in dot  # absorbing accepting state
    assert "doublecircle" in dot


def test_formula_of_symbols():
    fl = ("a", "b", "c")
    for syms in [{1}, {1, 3, 5, 7}, {0}, {0, 1, 2, 3, 4, 5, 6}, {3, 5, 6}]:
        f = D.formula_of_symbols(syms, fl)
        # evaluate the DNF back
        got = set()
        for s in range(8):
            env = {x: bool((s >> i) & 1) for i, x in enumerate(fl)}
            val = any(
                all((not env[lit[1:]]) if lit.startswith("!") else env[lit]
                    for lit in term.split(" & "))
                for term in f.split(" | ")
            ) if f not in ("true", "false") else f == "true"
            if val:
                got.add(s)
        assert got == syms, (syms, f)


@settings(max_examples=60, deadline=None)
@given(random_dfas())
def test_minimize_preserves_language_and_is_minimal(d):
    m = D.minimize(d)
    for w in words(d.n_symbols, 4):
        assert m.accepts(list(w)) == d.accepts(list(w))
    ok, cex = D.equivalent(d, m)
    assert ok and cex is None
    # cross-check the state count against AALpy's minimisation
    aalpy_dfa = to_aalpy(d)
    aalpy_dfa.minimize()
    assert m.n_states == len(aalpy_dfa.states)
    # idempotent and canonical
    m2 = D.minimize(m)
    np.testing.assert_array_equal(m2.transitions, m.transitions)


def to_aalpy(d):
    from aalpy.automata import Dfa, DfaState

    d = D.canonical(d)
    states = [DfaState(str(q), is_accepting=bool(d.accepting[q])) for q in range(d.n_states)]
    for q in range(d.n_states):
        for s in range(d.n_symbols):
            states[q].transitions[s] = states[int(d.transitions[q, s])]
    return Dfa(states[0], states)


@settings(max_examples=60, deadline=None)
@given(random_dfas(), random_dfas())
def test_equivalence_counterexample_is_shortest(a, b):
    ok, cex = D.equivalent(a, b)
    shortest = None
    for w in words(a.n_symbols, 5):
        if a.accepts(list(w)) != b.accepts(list(w)):
            shortest = len(w)
            break
    if ok:
        assert shortest is None
    else:
        assert a.accepts(cex) != b.accepts(cex)
        if shortest is not None:
            assert len(cex) == shortest


@settings(max_examples=40, deadline=None)
@given(random_dfas(), random_dfas())
def test_boolean_operations(a, b):
    i, u, c = D.intersection(a, b), D.union(a, b), D.complement(a)
    x = D.product(a, b, "xor")
    for w in words(a.n_symbols, 3):
        w = list(w)
        assert i.accepts(w) == (a.accepts(w) and b.accepts(w))
        assert u.accepts(w) == (a.accepts(w) or b.accepts(w))
        assert c.accepts(w) == (not a.accepts(w))
        assert x.accepts(w) == (a.accepts(w) != b.accepts(w))


def test_product_aligns_fluent_order():
    d = seq_dfa()  # over (a, b)
    t = np.asarray(d.transitions)[:, [0, 2, 1, 3]]  # same language over (b, a)
    e = D.DFA.create(t, d.accepting, 0, ("b", "a"))
    assert D.equivalent(d, e)[0]
    with pytest.raises(ValueError, match="different fluents"):
        D.equivalent(d, D.DFA.create(t, d.accepting, 0, ("b", "c")))


def test_distance_to_accept_and_sinks():
    t = np.array([[1, 3], [2, 3], [2, 2], [3, 3]])  # 3 is a rejecting sink
    d = D.DFA.create(t, [False, False, True, False], 0, ("x",))
    np.testing.assert_array_equal(D.distance_to_accept(d), [2, 1, 0, -1])
    np.testing.assert_array_equal(D.is_sink(d), [False, False, False, True])


def test_equivalence_restricted_to_symbols():
    d = seq_dfa()
    # same as d except that {a, b} at once (symbol 3) is a failure from the start
    t = np.asarray(d.transitions).copy()
    t = np.vstack([t, np.full((1, 4), 3)])
    t[0, 3] = 3
    e = D.DFA.create(t, [False, False, True, False], 0, FLUENTS)
    ok, cex = D.equivalent(d, e)
    assert not ok and cex == [frozenset({"a", "b"}), frozenset({"b"})]
    assert D.equivalent(d, e, symbols=[0, 1, 2]) == (True, None)


@settings(max_examples=60, deadline=None)
@given(random_dfas(k=2))
def test_ignore_failures_skips_exactly_the_steps_into_a_sink(d):
    """A run of ``ignore_failures(d)`` is the run of ``d`` on the word with every step that
    would take a live state into a rejecting sink dropped (checked on every word up to
    length 4, by a host loop over ``d``'s own table); same states, acceptance, initial."""
    r = D.ignore_failures(d)
    assert r.n_states == d.n_states and int(r.initial) == int(d.initial)
    np.testing.assert_array_equal(r.accepting, d.accepting)
    t, sink = np.asarray(d.transitions), D.is_sink(d)
    for w in words(d.n_symbols, 4):
        q = int(d.initial)
        for s in w:
            nxt = int(t[q, s])
            q = q if sink[nxt] and not sink[q] else nxt
        assert r.run_host(list(w)) == q, w


def test_ignore_failures_on_a_sequence_task():
    """rgb: a bad beep (or blue first) is a failure for the true DFA and is skipped by
    ignore_failures, so "bad_beep; red; green; blue" is accepted by the latter only."""
    from rbil_jax.envs.sapientino import TASKS

    true = TASKS["rgb"].dfa()
    r = D.ignore_failures(true)
    word = [{"bad_beep"}, {"red"}, {"green"}, {"blue"}]
    assert not true.accepts(word) and r.accepts(word)
    assert r.accepts([{"red"}, {"blue"}, {"green"}, {"blue"}])
    assert not r.accepts([{"green"}, {"blue"}])
    assert true.accepts(word[1:]) and r.accepts(word[1:])
    # the sink is still in the table, but no longer reachable
    assert D.is_sink(r).any() and not D.reachable(r)[D.is_sink(r)].any()


@settings(max_examples=60, deadline=None)
@given(random_dfas(k=2))
def test_stop_at_accept_accepts_the_words_with_an_accepted_prefix(d):
    s = D.stop_at_accept(d)
    assert s.n_states == d.n_states
    for w in words(d.n_symbols, 4):
        w = list(w)
        assert s.accepts(w) == any(d.accepts(w[:i]) for i in range(len(w) + 1)), w
